"""Benchmark: fit, geodesic and constrained geodesic at the paper's Nao setting.

Synthetic skill manifold: a smooth 4-D manifold in R^12, x = W2 tanh(W1 y + b),
y uniform in [-1, 1]^4 (n=500 samples, d=4, 20 RBFs: the paper's Nao setting).
Reports, after compilation: fit time; one geodesic and one constrained geodesic
(20 points); batch throughput (paths/s) for batch sizes 1..4096; compile times
separately.  Baseline in the same run: the geodesic as direct numerical
optimisation, scipy least_squares (TRF) over the 18 free waypoints with the
learnt tangent model's err_M as the manifold residual (the per-trajectory
optimisation the paper compares against), as a ratio.

    python benchmarks/bench_core.py [--out benchmarks/results/core_cpu.json] [--max-batch 4096] [--x64]

The pieces (problem set-up, timing with compile time measured separately, the
TRF baseline) are importable; ``python -m benchmarks.run`` builds the full suite
from them.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BATCHES = (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)


def synthetic(n, D=12, d=4, seed=0):
    rng = np.random.default_rng(seed)
    W1 = rng.normal(size=(16, d)) * 0.8
    b = rng.normal(size=16) * 0.3
    W2 = rng.normal(size=(D, 16)) / 4.0

    def f(y):
        return np.tanh(y @ W1.T + b) @ W2.T

    return f, rng


def sample_cap(rng, n, max_polar_deg=70.0):
    """[n, 3] uniform samples of the unit sphere's cap with polar angle < max_polar_deg."""
    u = rng.uniform(np.cos(np.deg2rad(max_polar_deg)), 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    s = np.sqrt(1 - u**2)
    return np.stack([s * np.cos(phi), s * np.sin(phi), u], axis=1)


class CompileMeter:
    """Counts what jax compiles inside a ``with`` block, from jax's monitoring events.

    After the block: ``compile_s`` (tracing + lowering + backend compile, or the
    persistent-cache read on a hit), ``n_compiles`` (backend compiles or cache reads),
    ``cache_hits`` / ``cache_misses`` (persistent compilation cache).
    """

    _DUR = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
            "/jax/core/compile/backend_compile_duration")

    def __init__(self):
        self.compile_s, self.n_compiles, self.cache_hits, self.cache_misses = 0.0, 0, 0, 0
        self._on = False

    def _duration(self, event, duration, **_):
        if self._on and event in self._DUR:
            self.compile_s += duration
            self.n_compiles += event == self._DUR[2]

    def _event(self, event, **_):
        if self._on:
            self.cache_hits += event == "/jax/compilation_cache/cache_hits"
            self.cache_misses += event == "/jax/compilation_cache/cache_misses"

    def __enter__(self):
        from jax import monitoring

        monitoring.register_event_duration_secs_listener(self._duration)
        monitoring.register_event_listener(self._event)
        self._on = True
        return self

    def __exit__(self, *exc):
        self._on = False
        from jax._src import monitoring as m  # the public module has no unregister in every version

        for unreg, cb in (("unregister_event_duration_listener", self._duration),
                          ("unregister_event_listener", self._event)):
            try:
                getattr(m, unreg)(cb)
            except Exception:  # noqa: BLE001 - listener stays registered but switched off
                pass
        return False

    def as_dict(self):
        return {"compile_s": self.compile_s, "n_compiles": self.n_compiles, "cache_hits": self.cache_hits,
                "cache_misses": self.cache_misses}


def timeit(fn, reps=5):
    fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def measure(fn, reps=3, max_s=None, warmup=0):
    """First call (compile + run) with its compile time from jax's events, ``warmup`` untimed
    calls, then the median of ``reps`` further calls (fewer, at least one, once they have taken
    ``max_s`` seconds in all): dict(first_call_s, compile_s, n_compiles, cache_hits, cache_misses,
    run_s, cpu_s (the median process CPU time of those calls: less sensitive to other work on a
    shared machine than the wall clock), reps)."""
    with CompileMeter() as cm:
        t = time.perf_counter()
        jax.block_until_ready(fn())
        first = time.perf_counter() - t
    for _ in range(warmup):
        jax.block_until_ready(fn())
    ts, cs = [], []
    while len(ts) < max(reps, 1) and not (ts and max_s is not None and sum(ts) > max_s):
        t, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return {"first_call_s": first, **cm.as_dict(), "run_s": float(np.median(ts)), "cpu_s": float(np.median(cs)),
            "reps": len(ts)}


def core_problem(n=500, D=12, d=4, max_batch=4096, n_obs=8, seed=0):
    """The core setting's samples and endpoint pairs: X [n, D], QA, QB [B, D], OBS [B, n_obs, D]
    (obstacle points: training samples near each pair's chord midpoint, a no-go patch)."""
    f, rng = synthetic(n, D, d, seed)
    X = f(rng.uniform(-1, 1, (n, d)))
    QA, QB, OBS = endpoint_pairs(X, max_batch, rng, n_obs)
    return X, QA, QB, OBS


def endpoint_pairs(X, B, rng, n_obs=8, block=4096):
    """B random pairs of samples, drawn in blocks of ``block`` so that the first k pairs are the same
    whatever B >= k (runs with different batch caps share their pairs), and their obstacle points."""
    idx = np.concatenate([rng.integers(0, len(X), (2, block)) for _ in range(-(-B // block))], axis=1)[:, :B]
    QA, QB = np.asarray(X[idx[0]]), np.asarray(X[idx[1]])
    mid = 0.5 * (QA + QB)
    OBS = np.empty((B, n_obs, X.shape[1]))
    for s in range(0, B, 1024):  # chunks keep the [chunk, n, D] distances small at large B
        d2 = np.sum((mid[s:s + 1024, None, :] - X[None]) ** 2, axis=-1)
        OBS[s:s + 1024] = X[np.argsort(d2, axis=1)[:, :n_obs]]
    return QA, QB, OBS


def fit_timed(sg, X, E, dim, n_rbf, run_meter=None, **kw):
    """Two fits with different keys (same shapes): the first with its compile time, the second timed
    (inside ``run_meter``, a context manager such as a memory meter, when given)."""
    with CompileMeter() as cm:
        t = time.perf_counter()
        m = sg.fit(X, E, dim, n_rbf, key=jax.random.key(0), **kw)
        jax.block_until_ready(m.theta)
        first = time.perf_counter() - t
    with run_meter if run_meter is not None else contextlib.nullcontext():
        t = time.perf_counter()
        m = sg.fit(X, E, dim, n_rbf, key=jax.random.key(1), **kw)
        jax.block_until_ready(m.theta)
        run = time.perf_counter() - t
    return m, {"first_call_s": first, **cm.as_dict(), "run_s": run, "iterations": int(m.diagnostics.n_iter),
               "residual": float(m.diagnostics.residual)}


def trf_baseline(model, QA, QB, n_points, reps=3):
    """Seconds per path of the geodesic as direct numerical optimisation: scipy least_squares (TRF)
    over the interior waypoints, residuals = segment vectors and 10 x their normal components at the
    midpoints (err_M of the learnt model), Jacobian by jax.jacfwd.  Rows 1..reps of QA/QB are timed
    (row 0 warms the jitted residual and Jacobian).  Returns (seconds per path, dict of per-path
    lengths, nfev, njev)."""
    from scipy.optimize import least_squares

    from skillgeo.manifold.model import tangent_basis

    def residual_fn(z, qa, qb):
        P = jnp.concatenate([qa[None], z.reshape(n_points - 2, -1), qb[None]])
        d = jnp.diff(P, axis=0)
        Q = jax.vmap(tangent_basis, in_axes=(None, 0))(model, 0.5 * (P[1:] + P[:-1]))
        nrm = d - jnp.einsum("nDd,nd->nD", Q, jnp.einsum("nDd,nD->nd", Q, d))
        return jnp.concatenate([d.ravel(), 10.0 * nrm.ravel()])

    r_j = jax.jit(residual_fn)
    J_j = jax.jit(jax.jacfwd(residual_fn))

    def solve(k):
        z0 = np.linspace(QA[k], QB[k], n_points)[1:-1].ravel()
        return least_squares(lambda z: np.asarray(r_j(z, QA[k], QB[k])), z0,
                             jac=lambda z: np.asarray(J_j(z, QA[k], QB[k])), method="trf")

    solve(0)
    t = time.perf_counter()
    info = {"lengths": [], "nfev": [], "njev": []}
    for k in range(1, reps + 1):
        sol = solve(k)
        P = np.concatenate([QA[k][None], sol.x.reshape(n_points - 2, -1), QB[k][None]])
        info["lengths"].append(float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1))))
        info["nfev"].append(int(sol.nfev))
        info["njev"].append(int(sol.njev or 0))
    return (time.perf_counter() - t) / reps, info


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-batch", type=int, default=4096)
    ap.add_argument("--constrained-max-batch", type=int, default=None, help="default: --max-batch")
    ap.add_argument("--batches", default="", help="comma list of batch sizes (default: powers of 4 up to the caps)")
    ap.add_argument("--x64", action="store_true")
    ap.add_argument("--n-points", type=int, default=20)
    ap.add_argument("--single-reps", type=int, default=30, help="calls of the single-path latency (median)")
    ap.add_argument("--polish-iter", type=int, default=None,
                    help="constrained_geodesic's polish_iter (default: its own; 0: no length polish)")
    a = ap.parse_args(argv)
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(ROOT))
    import skillgeo as sg

    dev = jax.devices()[0]
    device = f"{dev.platform}:{getattr(dev, 'device_kind', '')}"
    asked = [int(n) for n in a.batches.split(",") if n]
    grid = asked or BATCHES
    X, QA, QB, OBS = core_problem(max_batch=max([a.max_batch] + asked))
    res = {"device": device, "jax": jax.__version__, "machine": platform.node(), "cpu_count": os.cpu_count(),
           "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
           "x64": bool(a.x64), "setting": {"n": 500, "D": 12, "dim": 4, "n_rbf": 20, "n_points": a.n_points}}

    t = time.perf_counter()
    E = sg.neighborhood_graph(X)
    res["graph_s"] = time.perf_counter() - t
    m, ft = fit_timed(sg, X, E, 4, 20)
    res.update(fit_first_call_s=ft["first_call_s"], fit_s=ft["run_s"], fit_iterations=ft["iterations"],
               fit_residual=ft["residual"])

    np_ = a.n_points
    con_kw = {} if a.polish_iter is None else {"polish_iter": a.polish_iter}
    res["polish_iter"] = a.polish_iter
    g = measure(lambda: sg.geodesic(m, QA[1], QB[1], n_points=np_).path, reps=a.single_reps)
    res["geodesic_compile_s"], res["geodesic_single_s"] = g["first_call_s"], g["run_s"]
    res["geodesic_single_cpu_s"], res["geodesic_single_iterations"] = g["cpu_s"], int(
        sg.geodesic(m, QA[1], QB[1], n_points=np_).iterations)
    c = measure(lambda: sg.constrained_geodesic(m, QA[1], QB[1], OBS[1], n_points=np_, **con_kw).path, reps=a.single_reps)
    res["constrained_compile_s"], res["constrained_single_s"] = c["first_call_s"], c["run_s"]
    res["constrained_single_cpu_s"], res["constrained_single_iterations"] = c["cpu_s"], int(
        sg.constrained_geodesic(m, QA[1], QB[1], OBS[1], n_points=np_, **con_kw).iterations)
    res["single_reps"] = a.single_reps

    out = Path(a.out) if a.out else Path(__file__).parent / "results" / f"core_{dev.platform}.json"
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():  # after every step, so that a run cut short keeps what it measured
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(res, indent=2))
        tmp.replace(out)

    try:  # scipy TRF baseline: one trajectory as direct numerical optimisation of its waypoints
        res["scipy_trf_per_path_s"], _ = trf_baseline(m, QA, QB, np_)
        res["speedup_single_vs_trf"] = res["scipy_trf_per_path_s"] / res["geodesic_single_s"]
    except Exception as e:  # pragma: no cover
        res["scipy_trf_error"] = repr(e)
    save()

    thr = {"geodesic": {}, "constrained": {}}
    its = {"geodesic": {}, "constrained": {}}
    conv = {"geodesic": {}, "constrained": {}}  # fraction SUCCESS (certified converged) per batch
    counts = {"geodesic": {}, "constrained": {}}  # status name -> paths
    res["throughput_paths_per_s"], res["iterations_max_median"] = thr, its
    res["fraction_converged"], res["status_counts"] = conv, counts
    calls = {"geodesic": lambda b: sg.geodesic(m, QA[:b], QB[:b], n_points=np_),
             "constrained": lambda b: sg.constrained_geodesic(m, QA[:b], QB[:b], OBS[:b], n_points=np_, **con_kw)}
    caps = {"geodesic": a.max_batch, "constrained": a.constrained_max_batch or a.max_batch}
    for k, call in calls.items():  # the whole geodesic sweep first: it carries the throughput target
        for b in [n for n in grid if n <= caps[k]]:
            thr[k][b] = b / timeit(lambda: call(b).path, reps=3)
            r = call(b)
            it, st = np.asarray(r.iterations), np.asarray(r.status).ravel()
            its[k][b] = [int(it.max()), float(np.median(it))]
            conv[k][b] = float(np.mean(st == int(sg.Status.SUCCESS)))
            counts[k][b] = {sg.Status(int(v)).name: int(c) for v, c in zip(*np.unique(st, return_counts=True))}
            print(f"{k} batch {b}: {thr[k][b]:.0f}/s, iterations max {its[k][b][0]} median {its[k][b][1]}, "
                  f"converged {conv[k][b]:.3f}", flush=True)
            if k == "geodesic" and "scipy_trf_per_path_s" in res:
                res["speedup_batched_vs_trf"] = res["scipy_trf_per_path_s"] * max(thr["geodesic"].values())
            save()
    print(json.dumps({k: v for k, v in res.items() if k not in ("throughput_paths_per_s", "iterations_max_median",
                                                                "fraction_converged", "status_counts")},
                     indent=2))


if __name__ == "__main__":
    main()
