"""The benchmark suite: one command, one JSON per machine kind, cost-growth plots.

    python -m benchmarks.run --machine cpu [--quick] [--out benchmarks/results]
    python -m benchmarks.run --machine gpu            # on a CUDA machine (jax[cuda])

Sections (``--only a,b`` / ``--skip a,b``):

* ``fit``: fit time vs n, D, dim, n_rbf, each varied around n=500, D=12, d=4, n_rbf=20 on a synthetic
  smooth d-manifold in R^D (a random rotation of the graph of a sum of sines), neighbourhood graph from
  ``skillgeo.neighborhood_graph``; compile time (from jax's compile events) separately from the run
  time; memory (peak device memory where the backend reports it, else the process's peak RSS over
  the fit) and an analytic estimate of the biggest arrays.
* ``geodesic``: at the core setting (``bench_core``: D=12, d=4, 20 RBFs, 20 points) the single-path
  latency after compilation, time vs points per path, throughput vs batch size (1..65536 on GPU,
  capped on CPU: the cap is recorded), for the geodesic and the constrained geodesic, compile times
  separately.
* ``hlo``: the compiled geodesic programs' kernels (fusions, custom calls such as the small Cholesky
  and triangular solves, while loops) and XLA's flop / byte estimates (for ``benchmarks/ROOFLINE.md``).
* ``precision``: the same batch in the other float width (float32 <-> float64): speed and path-length change.
* ``trf``: scipy least_squares (TRF) per-waypoint optimisation of one path (``bench_core``), as ratios.
* ``isomap``: scikit-learn Isomap graph geodesic distances vs ours on a sphere cap, against the exact
  great-circle distance (accuracy and time); skipped with a note when scikit-learn is missing.
* ``mjx``: Nao rollouts, MJX batched vs C MuJoCo serial (``skillgeo.robots.nao.rollout``) at small batches.
* ``compile_cache``: ``benchmarks/cache_probe.py`` in two fresh processes sharing one cache directory.
* ``nao_data`` (full runs only): ``bench_nao_data`` (Nao training data, batched JAX vs scipy TRF).

The suite uses jax's persistent compilation cache (``--cache-dir``, default ``.jax_cache``; ``''``
switches it off); every compile-time figure carries the cache hits/misses seen while it was measured.
Writes ``<out>/suite_<kind>[_quick].json`` and ``<out>/{fit,geodesic}_scaling_<kind>[_quick].png``.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SECTIONS = ("fit", "geodesic", "hlo", "precision", "trf", "isomap", "mjx", "compile_cache", "nao_data")

BASE = {"n": 500, "D": 12, "dim": 4, "n_rbf": 20}
# (sweeps around BASE, geodesic batch caps, points-per-path grid, ...) per mode
PLANS = {
    "quick": {
        "fit": {"n": (100, 250, 500, 1000), "D": (6, 12, 20), "dim": (2, 4, 6), "n_rbf": (10, 20, 40)},
        "points": (8, 20, 64), "points_batch": None,
        "geodesic_max_batch": 64, "constrained_max_batch": 16, "dtype_batch": 16,
        "isomap_n": (500,), "mjx_batches": (2,), "mjx_cpu_n": 2, "trf_reps": 3, "reps": 2, "max_call_s": 20.0,
    },
    "quick_gpu": {
        "fit": {"n": (100, 500, 2000), "D": (6, 12, 30), "dim": (2, 4, 8), "n_rbf": (10, 20, 80)},
        "points": (8, 64), "points_batch": None,  # every size is a compile (tens of s on a GPU)
        "geodesic_max_batch": 65536, "constrained_max_batch": 4096, "dtype_batch": 4096,
        "isomap_n": (500,), "mjx_batches": (16, 256), "mjx_cpu_n": 8, "trf_reps": 2, "reps": 2, "max_call_s": 30.0,
    },
    "cpu": {
        "fit": {"n": (100, 200, 500, 1000, 2000, 5000), "D": (5, 8, 12, 20, 30), "dim": (1, 2, 3, 4, 6, 8),
                "n_rbf": (5, 10, 20, 40, 80)},
        "points": (8, 16, 20, 32, 64, 128), "points_batch": 64,
        "geodesic_max_batch": 1024, "constrained_max_batch": 256, "dtype_batch": 256,
        "isomap_n": (500, 2000), "mjx_batches": (4, 16), "mjx_cpu_n": 16, "trf_reps": 3, "reps": 3,
        "max_call_s": 60.0,
    },
    "gpu": {
        "fit": {"n": (100, 200, 500, 1000, 2000, 5000), "D": (5, 8, 12, 20, 30), "dim": (1, 2, 3, 4, 6, 8),
                "n_rbf": (5, 10, 20, 40, 80)},
        "points": (8, 16, 20, 32, 64, 128), "points_batch": 4096,
        "geodesic_max_batch": 65536, "constrained_max_batch": 65536, "dtype_batch": 4096,
        "isomap_n": (500, 2000), "mjx_batches": (16, 256, 4096), "mjx_cpu_n": 32, "trf_reps": 3, "reps": 3,
        "max_call_s": 120.0,
    },
}


def _log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


# ----------------------------------------------------------------------------- machine and memory


def machine_info(kind: str, note: str) -> dict:
    import jax
    import numpy as np
    import scipy

    dev = jax.devices()[0]
    cpu_model = platform.processor()
    with contextlib.suppress(OSError):
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu_model = ln.split(":", 1)[1].strip()
                break
    info = {
        "kind": kind, "backend": jax.default_backend(), "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "device_kind": getattr(dev, "device_kind", ""), "n_devices": len(jax.devices()),
        "cpu_model": cpu_model, "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "hostname": platform.node(), "platform": platform.platform(), "python": platform.python_version(),
        "jax": jax.__version__, "jaxlib": getattr(__import__("jaxlib"), "__version__", ""),
        "numpy": np.__version__, "scipy": scipy.__version__,
        "loadavg_start": list(os.getloadavg()), "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "note": note,
    }
    for mod in ("sklearn", "mujoco", "matplotlib"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001
            info[mod] = None
    try:
        info["mujoco_mjx"] = __import__("importlib.metadata").metadata.version("mujoco-mjx")
    except Exception:  # noqa: BLE001
        info["mujoco_mjx"] = None
    with contextlib.suppress(Exception):
        git = lambda *a: subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout  # noqa: E731
        info["git_commit"] = git("rev-parse", "HEAD").strip()
        info["git_uncommitted"] = [ln[3:] for ln in git("status", "--porcelain").splitlines()
                                   if ln[3:].startswith("skillgeo/")]  # timings are of the tree as it was
    return info


def _proc_status_bytes(key):
    with contextlib.suppress(OSError, ValueError):
        for ln in Path("/proc/self/status").read_text().splitlines():
            if ln.startswith(key + ":"):
                return int(ln.split()[1]) * 1024
    return None


class MemoryMeter:
    """Peak memory over a ``with`` block.

    Device: ``memory_stats()['peak_bytes_in_use']`` where the backend reports it (a process-wide
    running peak: ``device_peak_delta_bytes`` is how far the block raised it).  Otherwise the host:
    the kernel's peak RSS (VmHWM) is reset on entry (``/proc/self/clear_refs``), so
    ``host_peak_rss_bytes`` is the block's own peak and ``host_peak_rss_delta_bytes`` its rise over the
    RSS at entry; without the reset, the rise of the process's lifetime peak (``ru_maxrss``).
    """

    def __enter__(self):
        import jax

        self.stats = None
        with contextlib.suppress(Exception):
            self.stats = jax.devices()[0].memory_stats()
        self.dev0 = self.stats or {}
        self.reset = False
        with contextlib.suppress(OSError):
            Path("/proc/self/clear_refs").write_text("5")
            self.reset = True
        self.rss0 = _proc_status_bytes("VmRSS")
        self.hwm0 = self._lifetime_peak()
        return self

    @staticmethod
    def _lifetime_peak():
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    def __exit__(self, *exc):
        import jax

        out = {}
        if self.stats:
            s = jax.devices()[0].memory_stats() or {}
            out["device_peak_bytes"] = s.get("peak_bytes_in_use")
            out["device_peak_delta_bytes"] = max(0, (s.get("peak_bytes_in_use") or 0) - (self.dev0.get("peak_bytes_in_use") or 0))
            out["device_bytes_in_use_before"] = self.dev0.get("bytes_in_use")
        hwm = _proc_status_bytes("VmHWM")
        if self.reset and hwm is not None and self.rss0 is not None:
            out["host_peak_rss_bytes"] = hwm
            out["host_peak_rss_delta_bytes"] = max(0, hwm - self.rss0)
        else:
            out["host_peak_rss_delta_bytes"] = max(0, self._lifetime_peak() - self.hwm0)
            out["host_peak_rss_note"] = "rise of the process's lifetime peak RSS (no VmHWM reset)"
        self.result = out
        return False


def fit_memory_estimate(n, D, dim, n_rbf, n_edges, restarts, itemsize):
    """Bytes of the biggest arrays of one fit (analytic, from the shapes).

    Edge arrays Phi, dPhi [E, f] and Delta [E, D] (E padded to a multiple of 512); per restart (all
    restarts run at once, vmapped) the per-edge tangents H [E, D, d], Z [E, f d] and eps [E, d]; the
    normal equations [f d, f d].  ``graph_paths`` is the optional all-pairs shortest-path step
    (``store_paths``: predecessors, hop counts int32 and distances float64, [n, n] each, host memory).
    """
    E = -(-n_edges // 512) * 512
    f = n_rbf
    inputs = E * (2 * f + D) * itemsize
    per_restart = E * (D * dim + f * dim + dim) * itemsize
    normal_eq = (f * dim) ** 2 * itemsize
    return {"edges_padded": E, "inputs_bytes": inputs, "als_bytes": restarts * per_restart,
            "normal_equations_bytes": normal_eq, "total_bytes": inputs + restarts * per_restart + normal_eq,
            "graph_paths_bytes": n * n * (4 + 4 + 8)}


# ----------------------------------------------------------------------------- data


def sines_manifold(n, D, d, seed=0):
    """[n, D] samples of a smooth embedded d-manifold: y ~ U[-1, 1]^d, z = (y, 0.5 sin(W y + b)) in R^D
    (the graph of a sum of sines, so an embedding for every D > d), x = R z with R a random rotation."""
    if not 0 < d < D:
        raise ValueError(f"need 0 < d < D, got d={d}, D={D}")
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(D - d, d)) * 1.5
    b = rng.uniform(0, 2 * np.pi, D - d)
    R, _ = np.linalg.qr(rng.normal(size=(D, D)))
    y = rng.uniform(-1, 1, (n, d))
    z = np.concatenate([y, 0.5 * np.sin(y @ W.T + b)], axis=1)
    return z @ R.T


def cast_model(model, dtype):
    """The model's floating arrays in ``dtype`` (integers untouched)."""
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(
        lambda x: x.astype(dtype) if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating) else x, model)


# ----------------------------------------------------------------------------- sections


def bench_fit(sg, core, plan, itemsize):
    """fit scaling sweeps: one dict per (parameter, value) with times, memory and the estimate."""
    from skillgeo.manifold.graph import shortest_path_predecessors

    out = {"base": dict(BASE), "restarts": 8, "store_paths": False, "sweeps": {}}
    cache = {}
    for param, values in plan["fit"].items():
        rows = []
        for v in values:
            cfg = dict(BASE, **{param: v})
            key = tuple(sorted(cfg.items()))
            if key in cache:
                rows.append(cache[key])
                continue
            X = sines_manifold(cfg["n"], cfg["D"], cfg["dim"])
            t = time.perf_counter()
            E = sg.neighborhood_graph(X)
            graph_s = time.perf_counter() - t
            mm = MemoryMeter()  # over the second (compiled) fit only
            _, tm = core.fit_timed(sg, X, E, cfg["dim"], cfg["n_rbf"], run_meter=mm, store_paths=False)
            row = {**cfg, "n_edges": int(len(E)), "graph_s": graph_s, **tm, **mm.result,
                   "estimate": fit_memory_estimate(cfg["n"], cfg["D"], cfg["dim"], cfg["n_rbf"], len(E), 8, itemsize)}
            if cfg["n"] <= 3000:  # the default store_paths limit of fit()
                t = time.perf_counter()
                shortest_path_predecessors(X, E)
                row["graph_paths_s"] = time.perf_counter() - t
            _log(f"fit {param}={v}: {len(E)} edges, compile {tm['compile_s']:.2f} s, run {tm['run_s']:.2f} s "
                 f"({tm['iterations']} it)")
            cache[key] = row
            rows.append(row)
        out["sweeps"][param] = rows
    return out


def _sweep_batches(fn_of_b, max_batch, plan, label):
    """measure(fn_of_b(b)) for b = 1, 4, 16, ... up to max_batch, stopping early once one call runs
    longer than plan['max_call_s'] (the cap is recorded)."""
    from benchmarks import bench_core as core

    rows, stopped = [], None
    for b in [k for k in core.BATCHES if k <= max_batch]:
        with MemoryMeter() as mm:
            r = core.measure(fn_of_b(b), reps=plan["reps"], max_s=plan["max_call_s"])
        r.update(batch=b, paths_per_s=b / r["run_s"], s_per_path=r["run_s"] / b, **mm.result)
        rows.append(r)
        _log(f"{label} batch {b}: {r['paths_per_s']:.1f} paths/s (call {r['run_s']:.3g} s, compile {r['compile_s']:.2f} s)")
        if r["run_s"] > plan["max_call_s"]:
            stopped = b
            break
    return {"max_batch_requested": max_batch, "stopped_after_batch": stopped, "rows": rows}


def bench_geodesic(sg, core, plan, problem, model):
    X, QA, QB, OBS = problem
    out = {"setting": dict(BASE, n_points=20, n_obstacle_points=OBS.shape[1])}
    geo = lambda a, b, npt=20: (lambda: sg.geodesic(model, a, b, n_points=npt).path)  # noqa: E731
    con = lambda a, b, o, npt=20: (lambda: sg.constrained_geodesic(model, a, b, o, n_points=npt).path)  # noqa: E731
    # single-path latencies are milliseconds and noisy on a shared VM: the median of 30 calls after
    # 10 untimed ones (the first calls after a compile run measurably slower)
    out["geodesic_single"] = core.measure(geo(QA[1], QB[1]), reps=30, max_s=plan["max_call_s"], warmup=10)
    out["constrained_single"] = core.measure(con(QA[1], QB[1], OBS[1]), reps=30, max_s=plan["max_call_s"], warmup=10)
    r = sg.geodesic(model, QA[1], QB[1], n_points=20)
    c = sg.constrained_geodesic(model, QA[1], QB[1], OBS[1], n_points=20)
    out["geodesic_single"].update(iterations=int(r.iterations), status=int(r.status))
    out["constrained_single"].update(iterations=int(c.iterations), status=int(c.status))
    _log(f"single geodesic {out['geodesic_single']['run_s'] * 1e3:.2f} ms, constrained "
         f"{out['constrained_single']['run_s'] * 1e3:.2f} ms")

    pts = {"geodesic": [], "constrained": []}
    pb = plan["points_batch"]
    for npt in plan["points"]:
        for name, mk in (("geodesic", lambda b: geo(QA[1:1 + b] if b > 1 else QA[1], QB[1:1 + b] if b > 1 else QB[1], npt)),
                         ("constrained", lambda b: con(QA[1:1 + b] if b > 1 else QA[1], QB[1:1 + b] if b > 1 else QB[1],
                                                       OBS[1:1 + b] if b > 1 else OBS[1], npt))):
            row = {"n_points": npt, "single": core.measure(mk(1), reps=plan["reps"], max_s=plan["max_call_s"])}
            if pb:
                r = core.measure(mk(pb), reps=plan["reps"], max_s=plan["max_call_s"])
                row["batch"] = {**r, "batch": pb, "s_per_path": r["run_s"] / pb}
            pts[name].append(row)
            _log(f"{name} n_points={npt}: single {row['single']['run_s'] * 1e3:.2f} ms")
    out["vs_points"] = pts
    # batches of pairs 1..b (pair 1 is the single-path one, so batch 1 repeats the single figure)
    out["vs_batch"] = {
        "geodesic": _sweep_batches(lambda b: geo(QA[1:1 + b], QB[1:1 + b]), plan["geodesic_max_batch"], plan,
                                   "geodesic"),
        "constrained": _sweep_batches(lambda b: con(QA[1:1 + b], QB[1:1 + b], OBS[1:1 + b]),
                                      plan["constrained_max_batch"], plan, "constrained"),
    }
    for k, call in (("geodesic", lambda b: sg.geodesic(model, QA[1:1 + b], QB[1:1 + b], n_points=20)),
                    ("constrained", lambda b: sg.constrained_geodesic(model, QA[1:1 + b], QB[1:1 + b], OBS[1:1 + b],
                                                                      n_points=20))):
        rows = out["vs_batch"][k]["rows"]
        best = max(rows, key=lambda r: r["paths_per_s"])
        out[f"{k}_best_throughput"] = {"batch": best["batch"], "paths_per_s": best["paths_per_s"]}
        # a vmapped while_loop runs as many iterations as the batch's slowest path
        it = np.asarray(call(rows[-1]["batch"]).iterations)
        out["vs_batch"][k]["iterations_at_largest_batch"] = {"batch": rows[-1]["batch"], "mean": float(it.mean()),
                                                             "median": float(np.median(it)), "max": int(it.max())}
    return out


def bench_precision(sg, core, plan, problem, model, primary):
    """The same geodesic batch in the other float width (x64 switched for this section only)."""
    import jax
    import jax.numpy as jnp

    _, QA, QB, _ = problem
    b = min(plan["dtype_batch"], len(QA))
    other = "float64" if primary == "float32" else "float32"
    res = {}
    for name in (primary, other):
        jax.config.update("jax_enable_x64", name == "float64")
        m = cast_model(model, jnp.dtype(name))
        fn = lambda: sg.geodesic(m, QA[:b], QB[:b], n_points=20)  # noqa: E731
        r = core.measure(lambda: fn().path, reps=plan["reps"], max_s=plan["max_call_s"])
        g = fn()
        res[name] = {**r, "paths_per_s": b / r["run_s"], "dtype": str(g.path.dtype),
                     "lengths": np.asarray(g.length, float), "iterations_mean": float(np.mean(np.asarray(g.iterations))),
                     "converged_frac": float(np.mean(np.asarray(g.converged)))}
    jax.config.update("jax_enable_x64", primary == "float64")
    L32, L64 = res["float32"].pop("lengths"), res["float64"].pop("lengths")
    rel = np.abs(L32 - L64) / np.maximum(np.abs(L64), 1e-30)
    _log(f"precision: float32 {res['float32']['paths_per_s']:.1f}/s, float64 {res['float64']['paths_per_s']:.1f}/s, "
         f"median length rel diff {np.median(rel):.2e}")
    return {"batch": b, **res, "length_rel_diff_median": float(np.median(rel)), "length_rel_diff_max": float(rel.max()),
            "speed_ratio_f32_over_f64": res["float32"]["paths_per_s"] / res["float64"]["paths_per_s"]}


def _hlo_stats(compiled) -> dict:
    """Kernel-level shape of a compiled program: fusions, custom calls (by target), while loops, and
    XLA's cost analysis (flops and bytes accessed; a while loop's body is counted once, not per trip)."""
    import collections

    txt = compiled.as_text()
    calls = collections.Counter(re.findall(r'custom_call_target="([^"]+)"', txt))
    out = {"n_fusion_kernels": len(re.findall(r"\sfusion\(", txt)), "n_while": len(re.findall(r"\swhile\(", txt)),
           "custom_calls": dict(calls), "hlo_lines": txt.count("\n")}
    with contextlib.suppress(Exception):
        ca = compiled.cost_analysis()
        ca = ca[0] if isinstance(ca, (list, tuple)) else ca
        out["xla_flops"] = float(ca.get("flops", float("nan")))
        out["xla_bytes_accessed"] = float(ca.get("bytes accessed", float("nan")))
        out["xla_flops_per_byte"] = out["xla_flops"] / max(out["xla_bytes_accessed"], 1.0)
    return out


def bench_hlo(sg, plan, problem, model):
    """What the compiled geodesic / constrained geodesic programs consist of, at batch 1 and at the
    points-per-path batch (the public call wrapped in an outer jit, so the whole thing is one module)."""
    import jax

    _, QA, QB, OBS = problem
    out = {}
    for b in sorted({1, plan["points_batch"] or 16}):
        sl = (lambda x: x[1]) if b == 1 else (lambda x: x[:b])  # noqa: E731
        g = jax.jit(lambda a, c: sg.geodesic(model, a, c, n_points=20).path).lower(sl(QA), sl(QB)).compile()
        c = jax.jit(lambda a, c, o: sg.constrained_geodesic(model, a, c, o, n_points=20).path).lower(
            sl(QA), sl(QB), sl(OBS)).compile()
        out[str(b)] = {"geodesic": _hlo_stats(g), "constrained": _hlo_stats(c)}
        _log(f"hlo batch {b}: geodesic {out[str(b)]['geodesic']['n_fusion_kernels']} fusions, custom calls "
             f"{out[str(b)]['geodesic']['custom_calls']}")
    return out


def bench_trf(sg, core, plan, problem, model, geo_res):
    """scipy TRF per path, with our single and best-batch figures re-measured right beside it (the
    same minutes of a shared machine), as ratios."""
    _, QA, QB, _ = problem
    single = lambda: sg.geodesic(model, QA[1], QB[1], n_points=20).path  # noqa: E731
    ours_before = core.measure(single, reps=5)["run_s"]
    per, info = core.trf_baseline(model, QA, QB, 20, reps=plan["trf_reps"])
    ours_after = core.measure(single, reps=5)["run_s"]
    lengths = np.asarray(info["lengths"])
    ours = np.asarray(sg.geodesic(model, QA[1:1 + len(lengths)], QB[1:1 + len(lengths)], n_points=20).length, float)
    ours_single = 0.5 * (ours_before + ours_after)
    out = {"scipy_trf_per_path_s": per, "reps": plan["trf_reps"], "nfev": info["nfev"], "njev": info["njev"],
           "length_ratio_ours_over_trf": (ours / lengths).tolist(),
           "ours_single_s_before_after": [ours_before, ours_after], "speedup_single_vs_trf": per / ours_single}
    if geo_res:
        b = geo_res["geodesic_best_throughput"]["batch"]
        r = core.measure(lambda: sg.geodesic(model, QA[1:1 + b], QB[1:1 + b], n_points=20).path, reps=plan["reps"],
                         max_s=plan["max_call_s"])
        out["ours_batched_paths_per_s"] = b / r["run_s"]
        out["speedup_batched_vs_trf"] = per * b / r["run_s"]
        out["speedup_batched_at_batch"] = b
        _log(f"scipy TRF {per * 1e3:.1f} ms/path: {out['speedup_single_vs_trf']:.0f}x single, "
             f"{out['speedup_batched_vs_trf']:.0f}x batched (batch {b})")
    return out


def bench_isomap(sg, core, plan):
    try:
        from sklearn.manifold import Isomap
    except ImportError as e:
        return {"skipped": f"scikit-learn not installed ({e}); Isomap baseline not run"}
    import jax

    out = []
    for n in plan["isomap_n"]:
        rng = np.random.default_rng(0)
        X = core.sample_cap(rng, n)
        P, Q = core.sample_cap(rng, 40, 65.0), core.sample_cap(rng, 40, 65.0)
        gc = np.arccos(np.clip(np.sum(P * Q, 1), -1, 1))
        t = time.perf_counter()
        E = sg.neighborhood_graph(X)
        graph_s = time.perf_counter() - t
        m, ft = core.fit_timed(sg, X, E, 2, 20)
        g = core.measure(lambda: sg.geodesic(m, P, Q).path, reps=plan["reps"], max_s=plan["max_call_s"])
        L = np.asarray(sg.geodesic(m, P, Q).length, float)
        rel = np.abs(L - gc) / gc
        allp = np.concatenate([X, P, Q])
        t = time.perf_counter()
        iso = Isomap(n_neighbors=8, n_components=2).fit(allp)
        iso_s = time.perf_counter() - t
        d_iso = iso.dist_matrix_[n + np.arange(40), n + 40 + np.arange(40)]
        rel_iso = np.abs(d_iso - gc) / gc
        row = {"n_samples": n, "n_pairs": 40, "isomap_n_neighbors": 8,
               "ours": {"graph_s": graph_s, "fit": ft, "geodesic_batch40": g, "rel_err_median": float(np.median(rel)),
                        "rel_err_max": float(rel.max()), "dtype": str(jax.numpy.asarray(m.theta).dtype)},
               "isomap": {"fit_s": iso_s, "rel_err_median": float(np.median(rel_iso)),
                          "rel_err_max": float(rel_iso.max())}}
        row["isomap_err_over_ours"] = row["isomap"]["rel_err_median"] / max(row["ours"]["rel_err_median"], 1e-30)
        row["isomap_time_over_ours_query"] = iso_s / g["run_s"]
        row["isomap_time_over_ours_fit_plus_query"] = iso_s / (graph_s + ft["run_s"] + g["run_s"])
        _log(f"isomap n={n}: ours median rel err {row['ours']['rel_err_median']:.2e} ({g['run_s'] * 1e3:.1f} ms for 40), "
             f"isomap {row['isomap']['rel_err_median']:.2e} ({iso_s:.2f} s)")
        out.append(row)
    return {"rows": out, "note": "Isomap's all-pairs graph distances include the 80 endpoints in its kNN graph; "
                                 "ours: fit on the n samples, then the 40 geodesics in one batch (32 points)."}


def nao_rollout_inputs(B, P=31, seed=0):
    """B quasi-static plays from the standing pose: position targets [B, P, nu] that sway the leg
    joints by up to +-0.05 rad and return (no generated steps needed).  Returns qpos0, targets, legs, goal
    (goal: the left sole's x-y at rest, so foot_error measures drift)."""
    import mujoco

    from skillgeo.robots import nao

    m = nao.load_model()
    q0 = nao.default_pose()
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_kinematics(m, d)
    rng = np.random.default_rng(seed)
    tg = np.tile(nao.ctrl_from_qpos(q0), (B, P, 1))
    nl = len(nao.LEG_QPOS_IDX)
    bump = np.sin(np.pi * np.arange(P) / (P - 1))[None, :, None]
    tg[:, :, :nl] += 0.05 * bump * rng.uniform(-1, 1, (B, 1, nl))
    return np.tile(q0, (B, 1)), tg, np.zeros(B, int), np.tile(d.site("l_sole").xpos[:2], (B, 1))


def bench_mjx(plan):
    from skillgeo.robots.nao import rollout as ro

    mx, m = ro.make_mjx_model()
    opts = ro.RolloutOptions()
    rows = []
    for B in plan["mjx_batches"]:
        q0, tg, legs, goal = nao_rollout_inputs(B)
        timing = {}
        from benchmarks.bench_core import CompileMeter

        with CompileMeter() as cm:
            o = ro.rollout_batch(mx, m, q0, tg, legs, goal, opts=opts, timing=timing)
        t = time.perf_counter()
        o = ro.rollout_batch(mx, m, q0, tg, legs, goal, opts=opts)
        stable = np.asarray(o.stable)
        run2 = time.perf_counter() - t
        run_s = min(timing["run_s"], run2)
        rows.append({"batch": B, "compile_s": timing["compile_s"], "cache_hits": cm.cache_hits,
                     "cache_misses": cm.cache_misses, "run_s": run_s, "s_per_rollout": run_s / B,
                     "rollouts_per_s": B / run_s, "stable_frac": float(stable.mean())})
        _log(f"mjx batch {B}: compile {timing['compile_s']:.1f} s, {B / run_s:.2f} rollouts/s")
    nc = plan["mjx_cpu_n"]
    q0, tg, legs, goal = nao_rollout_inputs(max(nc, max(plan["mjx_batches"])))
    c = ro.cpu_outcomes(m, q0[:nc], tg[:nc], legs[:nc], goal[:nc], opts)
    o = ro.outcome_dict(ro.rollout_batch(mx, m, q0[:rows[-1]["batch"]], tg[:rows[-1]["batch"]],
                                         legs[:rows[-1]["batch"]], goal[:rows[-1]["batch"]], opts=opts))
    k = min(nc, rows[-1]["batch"])
    cpu_per = c["seconds"] / nc
    P = tg.shape[1]
    env_steps = ((P - 1) * opts.rows_per_segment + 1 + opts.settle_rows) * opts.n_substeps
    best = max(rows, key=lambda r: r["rollouts_per_s"])
    _log(f"C MuJoCo serial {cpu_per * 1e3:.1f} ms/rollout; MJX best {best['rollouts_per_s']:.2f}/s")
    return {"rollout_options": {"rows_per_segment": opts.rows_per_segment, "n_substeps": opts.n_substeps,
                                "settle_steps": opts.settle_steps}, "targets_per_rollout": P,
            "env_steps_per_rollout": env_steps, "mjx_dtype": str(mx.body_mass.dtype), "mjx": rows,
            "cpu_serial": {"n": nc, "s_per_rollout": cpu_per, "env_steps_per_s": env_steps / cpu_per},
            "mjx_best_env_steps_per_s": best["rollouts_per_s"] * env_steps,
            "speedup_mjx_batched_vs_cpu_serial": best["rollouts_per_s"] * cpu_per,
            "speedup_at_batch": best["batch"],
            "agreement": {"n": k, "stable_agree": float(np.mean(c["stable"][:k] == o["stable"][:k])),
                          "foot_error_max_abs_diff_m": float(np.nanmax(np.abs(c["foot_error"][:k] - o["foot_error"][:k])))},
            "inputs": "standing pose, leg targets swayed by up to 0.05 rad (nao_rollout_inputs); "
                      "benchmarks/bench_nao_mjx_gpu.py runs generated steps"}


def bench_compile_cache():
    from benchmarks.cache_probe import two_processes

    with tempfile.TemporaryDirectory() as d:
        r = two_processes(Path(d) / "cache")
    r["second_recompiled_nothing"] = r["second"]["cache_misses"] == 0 and r["second"]["cache_hits"] > 0
    r["compile_s_saved"] = r["first"]["compile_s"] - r["second"]["compile_s"]
    _log(f"compile cache: first process {r['first']['compile_s']:.1f} s compile, second {r['second']['compile_s']:.1f} s "
         f"({r['second']['cache_hits']} hits, {r['second']['cache_misses']} misses)")
    return r


def bench_nao_data(quick):
    from benchmarks import bench_nao_data

    with tempfile.TemporaryDirectory() as d:
        return bench_nao_data.main(["--n-scipy", "1" if quick else "4", "--out", str(Path(d) / "nao_data.json")])


def targets(R, kind):
    """The issue's targets, evaluated where this run measured them."""
    t = {}
    g = R.get("geodesic") or {}
    if "constrained_single" in g and kind != "gpu":
        v = g["constrained_single"]["run_s"] * 1e3
        t["constrained_single_cpu_ms<=5"] = {"value": v, "met": v <= 5.0}
    if "geodesic_best_throughput" in g and kind == "gpu":
        v = g["geodesic_best_throughput"]["paths_per_s"]
        t["geodesics_per_s_gpu>=100000"] = {"value": v, "met": v >= 1e5}
    tr = R.get("trf") or {}
    if "speedup_batched_vs_trf" in tr:
        v = tr["speedup_batched_vs_trf"]
        t["speedup_vs_scipy_trf>=1000"] = {"value": v, "met": v >= 1000, "single_path_value": tr["speedup_single_vs_trf"]}
    return t


# ----------------------------------------------------------------------------- plots


def plot(R, stem: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    if R.get("fit") and "sweeps" in R["fit"]:
        sw = R["fit"]["sweeps"]
        fig, axes = plt.subplots(1, len(sw), figsize=(4 * len(sw), 3.4))
        for ax, (p, rows) in zip(np.atleast_1d(axes), sw.items()):
            x = [r[p] for r in rows]
            ax.loglog(x, [r["run_s"] for r in rows], "o-", label="fit (run)")
            ax.loglog(x, [100 * r["run_s"] / max(r["iterations"], 1) for r in rows], "o:", label="run per 100 ALS iterations")
            ax.loglog(x, [r["compile_s"] for r in rows], "s--", label="compile")
            ax.loglog(x, [r["graph_s"] + r.get("graph_paths_s", 0.0) for r in rows], "^:", label="graph + paths")
            ax.set_xlabel(p)
            ax.set_title(f"fit vs {p} (others: {', '.join(f'{k}={v}' for k, v in BASE.items() if k != p)})", fontsize=7)
            ax.grid(True, which="both", alpha=0.3)
        np.atleast_1d(axes)[0].set_ylabel("seconds")
        np.atleast_1d(axes)[0].legend(fontsize=7)
        fig.tight_layout()
        paths.append(stem.with_name(f"fit_scaling_{stem.name}.png"))
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    g = R.get("geodesic")
    if g and "vs_batch" in g:
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
        for name, mk in (("geodesic", "o"), ("constrained", "s")):
            rows = g["vs_points"][name]
            x = [r["n_points"] for r in rows]
            axes[0].loglog(x, [r["single"]["run_s"] for r in rows], mk + "-", label=f"{name}, single")
            if rows and "batch" in rows[0]:
                axes[0].loglog(x, [r["batch"]["s_per_path"] for r in rows], mk + "--",
                               label=f"{name}, per path at batch {rows[0]['batch']['batch']}")
            br = g["vs_batch"][name]["rows"]
            b = [r["batch"] for r in br]
            axes[1].loglog(b, [r["run_s"] for r in br], mk + "-", label=f"{name}: call")
            axes[1].loglog(b, [r["compile_s"] for r in br], mk + ":", label=f"{name}: compile")
            axes[2].loglog(b, [r["paths_per_s"] for r in br], mk + "-", label=name)
        axes[0].set(xlabel="points per path", ylabel="seconds", title="cost vs points per path")
        axes[0].set_xticks(x, [str(v) for v in x])
        axes[0].minorticks_off()
        axes[1].set(xlabel="batch size", ylabel="seconds", title="one batched call / its compile")
        axes[2].set(xlabel="batch size", ylabel="paths / s", title="throughput")
        for ax in axes:
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(f"{R['machine']['device']} ({R['machine']['cpu_model'] if R['machine']['backend'] == 'cpu' else R['machine']['device_kind']}), "
                     f"{R['dtype']}", fontsize=8)
        fig.tight_layout()
        paths.append(stem.with_name(f"geodesic_scaling_{stem.name}.png"))
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    return [str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p) for p in paths]


# ----------------------------------------------------------------------------- main


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def gpu_slug(device_kind: str) -> str:
    m = re.search(r"\b([A-Z]\d{2,3}[A-Z]?)\b", device_kind.upper().replace("NVIDIA", ""))
    return m.group(1).lower() if m else re.sub(r"[^a-z0-9]+", "_", device_kind.lower()).strip("_")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--machine", choices=("cpu", "gpu"), required=True,
                    help="machine kind: checked against jax's backend, names the output and picks the plan")
    ap.add_argument("--quick", action="store_true", help="small sweeps (validation run, minutes)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--only", default="", help=f"comma list of sections ({', '.join(SECTIONS)})")
    ap.add_argument("--skip", default="")
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    ap.add_argument("--cache-dir", default=str(ROOT / ".jax_cache"), help="persistent compilation cache ('' off)")
    ap.add_argument("--note", default="", help="free text stored in the JSON (e.g. machine shared, timings noisy)")
    ap.add_argument("--name", default="", help="output stem (default suite_<kind>[_quick])")
    ap.add_argument("--plan", action="append", default=[], metavar="KEY=VALUE",
                    help="override one plan entry (a JSON value), e.g. --plan constrained_max_batch=1024; "
                         "the plan used is stored in the JSON")
    ap.add_argument("--merge", action="store_true",
                    help="keep the sections of an existing output file that this run does not redo")
    a = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", a.dtype == "float64")
    if a.cache_dir:
        jax.config.update("jax_compilation_cache_dir", a.cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    backend = jax.default_backend()
    if (a.machine == "gpu") != (backend == "gpu"):
        raise SystemExit(f"--machine {a.machine} but jax's backend is {backend!r}")
    sys.path.insert(0, str(ROOT))
    import skillgeo as sg
    from benchmarks import bench_core as core

    kind = "cpu" if a.machine == "cpu" else f"gpu_{gpu_slug(jax.devices()[0].device_kind)}"
    plan = dict(PLANS[("quick" if a.machine == "cpu" else "quick_gpu") if a.quick else a.machine])
    for kv in a.plan:
        key, _, val = kv.partition("=")
        if key not in plan:
            raise SystemExit(f"--plan {kv}: unknown key {key!r}; choose from {sorted(plan)}")
        v = json.loads(val)
        plan[key] = tuple(v) if isinstance(v, list) else v
    want = [s.strip() for s in a.only.split(",") if s.strip()] or list(SECTIONS)
    want = [s for s in want if s not in {x.strip() for x in a.skip.split(",")}]
    if a.quick and not a.only:
        want = [s for s in want if s != "nao_data"]
    bad = set(want) - set(SECTIONS)
    if bad:
        raise SystemExit(f"unknown sections {sorted(bad)}; choose from {SECTIONS}")
    stem = a.name or f"suite_{kind}{'_quick' if a.quick else ''}"
    a.out.mkdir(parents=True, exist_ok=True)
    out_json = a.out / f"{stem}.json"

    note = a.note
    if backend == "cpu" and (os.cpu_count() or 1) <= 4:
        note = (note + " " if note else "") + (
            f"Small CPU ({os.cpu_count()} cores): timings are noisy when other jobs share it (see loadavg_*).")
    R = {"suite": "benchmarks/run.py", "mode": "quick" if a.quick else "full", "dtype": a.dtype,
         "machine": machine_info(kind, note), "plan": _jsonable(plan), "sections_run": want,
         "compile_cache_dir": a.cache_dir or None,
         "timing_method": "first call: wall time with jax's compile events summed (compile_s: trace + lower + "
                          "backend compile, or the persistent-cache read on a hit); run_s: median wall time of "
                          "further calls, blocked until ready"}
    if a.merge and out_json.exists():
        old = json.loads(out_json.read_text())
        kept = [k for k in (*SECTIONS, "core_fit") if k in old and k not in want]
        for k in kept:
            if isinstance(old[k], dict):
                old[k].setdefault("run_date", old.get("machine", {}).get("date"))
            R[k] = old[k]
        R["merged_from_earlier_run"] = {"sections": kept, "date": old.get("machine", {}).get("date"),
                                        "git_commit": old.get("machine", {}).get("git_commit")}
    itemsize = 8 if a.dtype == "float64" else 4
    problem = model = None
    t_all = time.perf_counter()

    def save():
        R["machine"]["loadavg_end"] = list(os.getloadavg())
        R["total_s"] = time.perf_counter() - t_all
        R["targets"] = targets(R, a.machine)
        out_json.write_text(json.dumps(_jsonable(R), indent=2))

    def need_model():
        nonlocal problem, model
        if model is None:
            problem = core.core_problem(max_batch=1 + max(plan["geodesic_max_batch"], plan["constrained_max_batch"],
                                                          plan["dtype_batch"], plan["points_batch"] or 1, 16))
            E = sg.neighborhood_graph(problem[0])
            model, R["core_fit"] = core.fit_timed(sg, problem[0], E, 4, 20)
            _log(f"core model: fit {R['core_fit']['run_s']:.2f} s (compile {R['core_fit']['compile_s']:.2f} s)")
        return problem, model

    for sec in want:
        _log(f"== {sec}")
        t = time.perf_counter()
        try:
            if sec == "fit":
                R[sec] = bench_fit(sg, core, plan, itemsize)
            elif sec == "geodesic":
                R[sec] = bench_geodesic(sg, core, plan, *need_model())
            elif sec == "hlo":
                R[sec] = bench_hlo(sg, plan, *need_model())
            elif sec == "precision":
                R[sec] = bench_precision(sg, core, plan, *need_model(), a.dtype)
            elif sec == "trf":
                R[sec] = bench_trf(sg, core, plan, *need_model(), R.get("geodesic"))
            elif sec == "isomap":
                R[sec] = bench_isomap(sg, core, plan)
            elif sec == "mjx":
                R[sec] = bench_mjx(plan)
            elif sec == "compile_cache":
                R[sec] = bench_compile_cache()
            elif sec == "nao_data":
                R[sec] = bench_nao_data(a.quick)
        except Exception as e:  # noqa: BLE001 - one failing section must not lose the others
            R[sec] = {"error": repr(e), "traceback": traceback.format_exc()[-4000:]}
            _log(f"{sec} FAILED: {e!r}")
        if isinstance(R.get(sec), dict):
            R[sec]["section_s"] = time.perf_counter() - t
            R[sec]["run_date"] = R["machine"]["date"]
        try:  # plots after every section, so that a run cut short still leaves them
            R["plots"] = plot(R, a.out / stem.replace("suite_", "", 1))
        except Exception as e:  # noqa: BLE001
            R["plots_error"] = repr(e)
        save()
    _log(f"wrote {out_json} and {R['plots']}")
    return R


if __name__ == "__main__":
    main()
