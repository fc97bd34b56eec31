"""float32 vs float64 `fit` agreement over a grid of (n, n_rbf, dim) (issue 18's table).

Samples: a cap (polar angle < 70 deg) of the unit dim-sphere in R^(dim+1), the same samples and key
for both precisions.  Reported per cell: the largest |P32 - P64| (spectral norm of the projector
difference at the training samples, where P = Q Q^T), and whether either model is non-finite.

    python -m benchmarks.fit_float32_grid [--quick] [--ns 60,200] [--rbfs 5,20] [--dims 1,2] [--out benchmarks/results/fit_float32_grid.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)


def sphere_cap(rng, n, d, max_polar_deg=70.0):
    out, c = [], np.cos(np.deg2rad(max_polar_deg))
    while sum(len(o) for o in out) < n:
        z = rng.normal(size=(4 * n + 100, d + 1))
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        out.append(z[z[:, -1] > c])
    return np.concatenate(out)[:n]


def cell(n, n_rbf, dim, restarts):
    import skillgeo as sg

    X = sphere_cap(np.random.default_rng(0), n, dim)
    E = sg.neighborhood_graph(X)
    P = {}
    for name, x64 in (("f32", False), ("f64", True)):
        with jax.enable_x64(x64):
            try:
                m = sg.fit(X, E, dim, n_rbf, key=jax.random.key(0), restarts=restarts, store_paths=False)
            except ValueError as e:
                return {"error": f"{name}: {e}"}
            Xs = jnp.asarray(X[:: max(1, n // 500)], m.theta.dtype)
            P[name] = np.asarray(jax.vmap(sg.projector, in_axes=(None, 0))(m, Xs), np.float64)
    finite = bool(np.all(np.isfinite(P["f32"])) and np.all(np.isfinite(P["f64"])))
    diff = float(np.max(np.linalg.norm(P["f32"] - P["f64"], ord=2, axis=(1, 2)))) if finite else float("nan")
    return {"max_projector_diff": diff, "finite": finite}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="benchmarks/results/fit_float32_grid.json")
    ap.add_argument("--ns", help="comma-separated sample counts (overrides the grid's)")
    ap.add_argument("--rbfs", help="comma-separated RBF counts")
    ap.add_argument("--dims", help="comma-separated manifold dimensions")
    a = ap.parse_args(argv)
    pick = lambda arg, quick, full: tuple(int(v) for v in arg.split(",")) if arg else (quick if a.quick else full)
    ns = pick(a.ns, (60, 200, 1000), (60, 200, 1000, 5000))
    rbfs = pick(a.rbfs, (5, 20, 40), (5, 20, 40, 80))
    dims = pick(a.dims, (1, 2, 4), (1, 2, 4, 6))
    rows = []
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for n in ns:
        for k in rbfs:
            if k > n:
                continue
            for d in dims:
                t0 = time.perf_counter()
                r = {"n": n, "n_rbf": k, "dim": d, **cell(n, k, d, restarts=4), "seconds": time.perf_counter() - t0}
                rows.append(r)
                print(json.dumps(r), flush=True)
                out.write_text(json.dumps({"device": str(jax.devices()[0]), "rows": rows}, indent=1))
    ok = [r for r in rows if "error" not in r]
    print(f"cells {len(rows)}, non-finite {sum(not r['finite'] for r in ok)}, "
          f"max diff {max(r['max_projector_diff'] for r in ok):.2e}, errors {len(rows) - len(ok)}")


if __name__ == "__main__":
    main()
