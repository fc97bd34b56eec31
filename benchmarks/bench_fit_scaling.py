"""Benchmark: cost model of `skillgeo.fit` (time vs n, D, dim, n_rbf, restarts), the issue-20 targets,
memory vs n at a fixed chunk, and the neighbourhood graph at n = 100,000.

The baseline is the fit as it was before the chunked alternation (`skillgeo/manifold/lsml.py` at
``--baseline-rev``, loaded from git into a module of its own), measured in the same run on the same
data: every row carries both times and their ratio where the baseline was run (it is skipped above
``--baseline-max-s`` of predicted time).  Times are of a second call (the first compiles), float32
unless ``--x64``, on the synthetic sum-of-sines manifold of `benchmarks.run`.

    python -m benchmarks.bench_fit_scaling [--quick] [--out benchmarks/results]

Writes ``<out>/fit_scaling_cpu.json`` and ``<out>/fit_scaling_cpu.png`` (log-log, with the fitted
exponents).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import types
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BASE = {"n": 500, "D": 12, "dim": 4, "n_rbf": 20, "restarts": 8}
SWEEPS = {
    "n": (250, 500, 1000, 2000, 5000),
    "D": (6, 12, 20, 30),
    "dim": (2, 4, 6),
    "n_rbf": (10, 20, 40),
    "restarts": (2, 4, 8),
}
QUICK = {"n": (250, 500, 1000, 2000), "D": (6, 12, 20), "dim": (2, 4, 6), "n_rbf": (10, 20, 40), "restarts": (2, 8)}
TARGETS = [
    {"name": "n5000_D12_dim4_rbf20", "n": 5000, "D": 12, "dim": 4, "n_rbf": 20, "restarts": 8, "limit_s": 15.0},
    {"name": "n2000_D30_dim6_rbf40", "n": 2000, "D": 30, "dim": 6, "n_rbf": 40, "restarts": 8, "limit_s": 30.0},
]


def load_baseline(rev: str):
    """The module skillgeo.manifold.lsml as it was at git revision ``rev`` (its `fit` is the baseline)."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:skillgeo/manifold/lsml.py"],
                         capture_output=True, text=True, check=True).stdout
    mod = types.ModuleType("lsml_baseline")
    mod.__file__ = f"lsml@{rev}"
    sys.modules[mod.__name__] = mod
    exec(compile(src, mod.__file__, "exec"), mod.__dict__)
    return mod


def timed_fit(fit, X, E, cfg, **kw):
    """(model, first-call seconds, second-call seconds, peak-RSS dict of the second call, with its
    process CPU seconds as ``cpu_s``: less sensitive than the wall clock to other jobs on the VM)."""
    from benchmarks.run import MemoryMeter

    args = (X, E, cfg["dim"], cfg["n_rbf"])
    t = time.perf_counter()
    jax.block_until_ready(fit(*args, key=jax.random.key(0), restarts=cfg["restarts"], store_paths=False, **kw).theta)
    first = time.perf_counter() - t
    with MemoryMeter() as mm:
        t, c = time.perf_counter(), time.process_time()
        m = fit(*args, key=jax.random.key(1), restarts=cfg["restarts"], store_paths=False, **kw)
        jax.block_until_ready(m.theta)
        run = time.perf_counter() - t
    return m, first, run, {**mm.result, "cpu_s": time.process_time() - c}


def row_for(sg, base_mod, cfg, baseline_max_s, predict, tangent_tol, max_iter=None):
    """One configuration: the new fit, optionally its "tangent" stop, and the baseline where its
    predicted time is under baseline_max_s.  max_iter: both run exactly that many alternations
    (tol=0), so that per-alternation costs are compared; default the defaults (100, tol 1e-4)."""
    from benchmarks.run import sines_manifold

    X = sines_manifold(cfg["n"], cfg["D"], cfg["dim"])
    E = sg.neighborhood_graph(X)
    new_kw = {} if max_iter is None else {"options": sg.FitOptions(tol=0.0, max_iter=max_iter)}
    base_kw = {} if max_iter is None else {"options": base_mod.FitOptions(tol=0.0, max_iter=max_iter)}
    m, first, run, mem = timed_fit(sg.fit, X, E, cfg, **new_kw)
    row = {**cfg, "n_edges": int(len(E)), "first_call_s": first, "run_s": run, "cpu_s": mem["cpu_s"],
           "iterations": int(m.diagnostics.n_iter),
           "residual": float(m.diagnostics.residual), "peak_rss_bytes": mem.get("host_peak_rss_bytes"),
           "peak_rss_delta_bytes": mem.get("host_peak_rss_delta_bytes")}
    if tangent_tol is not None:  # the other stopping rules: "tangent", and "heldout" (early stopping)
        for stop, opts in (("tangent", sg.FitOptions(stop="tangent", tol_tangent=tangent_tol)),
                           ("heldout", sg.FitOptions(stop="heldout"))):
            mt, _, run_t, mem_t = timed_fit(sg.fit, X, E, cfg, options=opts)
            k = int(mt.diagnostics.n_iter)
            row.update({f"{stop}_stop_run_s": run_t, f"{stop}_stop_cpu_s": mem_t["cpu_s"], f"{stop}_stop_iterations": k,
                        f"{stop}_stop_residual": float(mt.diagnostics.residual)})
            if stop == "heldout":
                row["heldout_stop_heldout_residual"] = float(mt.diagnostics.heldout_history[k - 1])
    guess = predict(cfg, len(E)) * (1.0 if max_iter is None else max_iter / 100)
    row["baseline_predicted_s"] = guess
    if guess <= baseline_max_s:
        mb, first_b, run_b, mem_b = timed_fit(base_mod.fit, X, E, cfg, **base_kw)
        Pn = np.asarray(jax.vmap(sg.projector, in_axes=(None, 0))(m, X[:200]), np.float64)
        Pb = np.asarray(jax.vmap(sg.projector, in_axes=(None, 0))(mb, X[:200]), np.float64)
        row.update(baseline_first_call_s=first_b, baseline_run_s=run_b, baseline_cpu_s=mem_b["cpu_s"], baseline_iterations=int(mb.diagnostics.n_iter),
                   baseline_peak_rss_delta_bytes=mem_b.get("host_peak_rss_delta_bytes"), speedup=run_b / run,
                   max_projector_diff_vs_baseline=float(np.abs(Pn - Pb).max()))
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}), flush=True)
    return row


def exponent(xs, ts):
    """Least-squares slope of log t against log x."""
    xs, ts = np.log(np.asarray(xs, float)), np.log(np.asarray(ts, float))
    return float(np.polyfit(xs, ts, 1)[0]) if len(xs) > 1 else float("nan")


def baseline_predictor(base_rows):
    """Predicted baseline seconds from the suite's own before numbers (~ E^1 D^2 ...): a crude guard."""
    def predict(cfg, n_edges):
        return 2.9 * (n_edges / 2573) * (cfg["D"] / 12) ** 2 * (cfg["dim"] / 4) ** 2 * (cfg["n_rbf"] / 20) ** 1.5 \
            * (cfg["restarts"] / 8)
    return predict


def bench_graph(sg, n=100_000, D=12, dim=4, methods=("auto",)):
    """The neighbourhood graph of n sines-manifold samples in R^D, per neighbour-search method
    (`skillgeo.manifold.neighbors`): seconds, edges, peak memory; with several methods, whether
    they gave the same edges."""
    from benchmarks.run import MemoryMeter, sines_manifold

    X = sines_manifold(n, D, dim)
    rows, edges = [], []
    for m in methods:
        with MemoryMeter() as mm:
            t = time.perf_counter()
            E = sg.neighborhood_graph(X, method=m)
            s = time.perf_counter() - t
        edges.append(E)
        rows.append({"method": m, "graph_s": s, "n_edges": int(len(E)), **mm.result, "met_10s": s <= 10.0})
    out = {"n": n, "D": D, "dim": dim, **rows[0]}
    if len(rows) > 1:
        out.update(methods=rows, same_edges=all(np.array_equal(edges[0], e) for e in edges[1:]))
    return out


def bench_memory(sg, ns, chunk):
    """Peak RSS of fits of growing n at a fixed chunk (max_iter=3: memory, not time)."""
    from benchmarks.run import sines_manifold

    rows = []
    for n in ns:
        cfg = dict(BASE, n=n)
        X = sines_manifold(n, cfg["D"], cfg["dim"])
        E = sg.neighborhood_graph(X)
        _, _, run, mem = timed_fit(sg.fit, X, E, cfg, options=sg.FitOptions(max_iter=3, chunk=chunk))
        E_pad = -(-len(E) // chunk) * chunk
        f, D, d, R = cfg["n_rbf"], cfg["D"], cfg["dim"], cfg["restarts"]
        item = 8 if jax.config.jax_enable_x64 else 4
        rows.append({"n": n, "n_edges": int(len(E)), "chunk": chunk, "run_s": run, **mem,
                     "edge_arrays_bytes": E_pad * (2 * f + D + R * d) * item,
                     "chunk_temporaries_bytes": R * min(chunk, E_pad) * (D * d + f * d + d * D + (f * (f + 1)) // 2) * item})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def plot(sweeps, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(sweeps), figsize=(4 * len(sweeps), 3.4))
    for ax, (p, rows) in zip(np.atleast_1d(axes), sweeps.items()):
        x = [r[p] for r in rows]
        ax.loglog(x, [r["run_s"] for r in rows], "o-", label=f"new ({exponent(x, [r['run_s'] for r in rows]):.2f})")
        b = [(r[p], r["baseline_run_s"]) for r in rows if "baseline_run_s" in r]
        if b:
            ax.loglog(*zip(*b), "s--", label=f"before ({exponent(*zip(*b)):.2f})")
        t = [(r[p], r["tangent_stop_run_s"]) for r in rows if "tangent_stop_run_s" in r]
        if t:
            ax.loglog(*zip(*t), "^:", label="stop='tangent'")
        ax.set_xlabel(p)
        ax.set_ylabel("fit s (2nd call)")
        ax.set_title(f"fit vs {p}", fontsize=8)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--x64", action="store_true")
    ap.add_argument("--baseline-rev", default="8aa0810")
    ap.add_argument("--baseline-max-s", type=float, default=25.0)
    ap.add_argument("--tangent-tol", type=float, default=1e-4)
    ap.add_argument("--only", default="sweeps,targets,memory,graph")
    ap.add_argument("--graph-n", type=int, default=100_000)
    ap.add_argument("--graph-D", type=int, default=12)
    ap.add_argument("--graph-methods", default="auto", help="comma list of neighborhood_graph methods")
    ap.add_argument("--max-iter", type=int, default=None,
                    help="targets and sweeps: exactly this many alternations (tol=0) for both, per-alternation costs")
    a = ap.parse_args(argv)
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(ROOT))
    import skillgeo as sg
    from benchmarks.run import machine_info

    base_mod = load_baseline(a.baseline_rev)
    predict = baseline_predictor(None)
    only = set(a.only.split(","))
    out = Path(a.out)
    stem = "fit_scaling_cpu" + ("_quick" if a.quick else "") + (f"_it{a.max_iter}" if a.max_iter else "")
    path = out / f"{stem}.json"
    R = json.loads(path.read_text()) if path.exists() else {}
    R.update(machine=machine_info("cpu", "shared 2-core VM: timings noisy"), dtype="float64" if a.x64 else "float32",
             baseline_rev=a.baseline_rev, base=BASE, sweep_max_iter=a.max_iter)

    def save():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(R, indent=1, default=float))

    if "targets" in only:
        R["targets"] = []
        for tg in TARGETS:
            cfg = {k: tg[k] for k in BASE}
            row = row_for(sg, base_mod, cfg, a.baseline_max_s, predict, None if a.max_iter else a.tangent_tol,
                          a.max_iter)
            row.update(name=tg["name"], limit_s=tg["limit_s"])
            if a.max_iter is None:
                row.update(met_default=row["run_s"] <= tg["limit_s"],
                           met_tangent_stop=row.get("tangent_stop_run_s", np.inf) <= tg["limit_s"],
                           met_heldout_stop=row.get("heldout_stop_run_s", np.inf) <= tg["limit_s"])
            R["targets"].append(row)
            save()
    if "sweeps" in only:
        R["sweeps"], R["exponents"] = {}, {}
        for p, values in (QUICK if a.quick else SWEEPS).items():
            rows = [row_for(sg, base_mod, dict(BASE, **{p: v}), a.baseline_max_s, predict, None, a.max_iter)
                    for v in values]
            R["sweeps"][p] = rows
            xs = [r[p] for r in rows]
            b = [(r[p], r["baseline_run_s"]) for r in rows if "baseline_run_s" in r]
            R["exponents"][p] = {"new": exponent(xs, [r["run_s"] for r in rows]),
                                 "new_per_iteration": exponent(xs, [r["run_s"] / r["iterations"] for r in rows]),
                                 "before": exponent(*zip(*b)) if len(b) > 1 else None}
            save()
        plot(R["sweeps"], out / f"{stem}.png")
    if "memory" in only:
        R["memory"] = bench_memory(sg, (1000, 4000, 16000), 4096)
        save()
    if "graph" in only:
        key = "graph" if (a.graph_n, a.graph_D) == (100_000, 12) else f"graph_n{a.graph_n}_D{a.graph_D}"
        R[key] = bench_graph(sg, a.graph_n, a.graph_D, methods=tuple(a.graph_methods.split(",")))
        save()
    return R


if __name__ == "__main__":
    main()
