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
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def synthetic(n, D=12, d=4, seed=0):
    rng = np.random.default_rng(seed)
    W1 = rng.normal(size=(16, d)) * 0.8
    b = rng.normal(size=16) * 0.3
    W2 = rng.normal(size=(D, 16)) / 4.0

    def f(y):
        return np.tanh(y @ W1.T + b) @ W2.T

    return f, rng


def timeit(fn, reps=5):
    fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-batch", type=int, default=4096)
    ap.add_argument("--x64", action="store_true")
    ap.add_argument("--n-points", type=int, default=20)
    a = ap.parse_args(argv)
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import skillgeo as sg

    dev = jax.devices()[0]
    device = f"{dev.platform}:{getattr(dev, 'device_kind', '')}"
    f, rng = synthetic(500)
    Y = rng.uniform(-1, 1, (500, 4))
    X = f(Y)
    res = {"device": device, "jax": jax.__version__, "machine": platform.node(), "cpu_count": os.cpu_count(),
           "x64": bool(a.x64), "setting": {"n": 500, "D": 12, "dim": 4, "n_rbf": 20, "n_points": a.n_points}}

    t = time.perf_counter()
    E = sg.neighborhood_graph(X)
    res["graph_s"] = time.perf_counter() - t
    t = time.perf_counter()
    m = sg.fit(X, E, 4, 20, key=jax.random.key(0))
    jax.block_until_ready(m.theta)
    res["fit_first_call_s"] = time.perf_counter() - t
    t = time.perf_counter()
    m = sg.fit(X, E, 4, 20, key=jax.random.key(1))
    jax.block_until_ready(m.theta)
    res["fit_s"] = time.perf_counter() - t
    res["fit_iterations"] = int(m.diagnostics.n_iter)
    res["fit_residual"] = float(m.diagnostics.residual)

    B = a.max_batch
    ia, ib = rng.integers(0, 500, (2, B))
    QA, QB = np.asarray(X[ia]), np.asarray(X[ib])
    # obstacle points: training samples near each pair's chord midpoint (a no-go patch on the manifold)
    mid = 0.5 * (QA + QB)
    d2 = np.sum((mid[:, None, :] - X[None]) ** 2, axis=-1)
    nn = np.argsort(d2, axis=1)[:, :8]
    OBS = X[nn]
    np_ = a.n_points

    t = time.perf_counter()
    jax.block_until_ready(sg.geodesic(m, QA[0], QB[0], n_points=np_).path)
    res["geodesic_compile_s"] = time.perf_counter() - t
    res["geodesic_single_s"] = timeit(lambda: sg.geodesic(m, QA[1], QB[1], n_points=np_).path)
    t = time.perf_counter()
    jax.block_until_ready(sg.constrained_geodesic(m, QA[0], QB[0], OBS[0], n_points=np_).path)
    res["constrained_compile_s"] = time.perf_counter() - t
    res["constrained_single_s"] = timeit(lambda: sg.constrained_geodesic(m, QA[1], QB[1], OBS[1], n_points=np_).path)

    thr = {"geodesic": {}, "constrained": {}}
    for b in [k for k in (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536) if k <= B]:
        thr["geodesic"][b] = b / timeit(lambda: sg.geodesic(m, QA[:b], QB[:b], n_points=np_).path, reps=3)
        thr["constrained"][b] = b / timeit(
            lambda: sg.constrained_geodesic(m, QA[:b], QB[:b], OBS[:b], n_points=np_).path, reps=3)
        print(f"batch {b}: geodesic {thr['geodesic'][b]:.0f}/s constrained {thr['constrained'][b]:.0f}/s", flush=True)
    res["throughput_paths_per_s"] = thr

    # scipy TRF baseline: one trajectory as direct numerical optimisation of its waypoints
    try:
        from scipy.optimize import least_squares

        from skillgeo.geodesic.path import err_manifold  # noqa: F401
        from skillgeo.manifold.model import _tangent_basis

        def residual_fn(z, qa, qb):
            P = jnp.concatenate([qa[None], z.reshape(np_ - 2, -1), qb[None]])
            d = jnp.diff(P, axis=0)
            Q = jax.vmap(_tangent_basis, in_axes=(None, 0))(m, 0.5 * (P[1:] + P[:-1]))
            nrm = d - jnp.einsum("nDd,nd->nD", Q, jnp.einsum("nDd,nD->nd", Q, d))
            return jnp.concatenate([d.ravel(), 10.0 * nrm.ravel()])

        r_j = jax.jit(residual_fn)
        J_j = jax.jit(jax.jacfwd(residual_fn))
        z0 = np.linspace(QA[1], QB[1], np_)[1:-1].ravel()
        least_squares(lambda z: np.asarray(r_j(z, QA[1], QB[1])), z0, jac=lambda z: np.asarray(J_j(z, QA[1], QB[1])), method="trf")
        t = time.perf_counter()
        reps = 3
        for k in range(reps):
            z0 = np.linspace(QA[k], QB[k], np_)[1:-1].ravel()
            least_squares(lambda z: np.asarray(r_j(z, QA[k], QB[k])), z0,
                          jac=lambda z: np.asarray(J_j(z, QA[k], QB[k])), method="trf")
        res["scipy_trf_per_path_s"] = (time.perf_counter() - t) / reps
        res["speedup_single_vs_trf"] = res["scipy_trf_per_path_s"] / res["geodesic_single_s"]
        res["speedup_batched_vs_trf"] = res["scipy_trf_per_path_s"] * max(thr["geodesic"].values())
    except Exception as e:  # pragma: no cover
        res["scipy_trf_error"] = repr(e)

    out = Path(a.out) if a.out else Path(__file__).parent / "results" / f"core_{dev.platform}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: v for k, v in res.items() if k != "throughput_paths_per_s"}, indent=2))


if __name__ == "__main__":
    main()
