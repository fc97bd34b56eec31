"""Benchmark: the LSML alternation's two edge passes (`skillgeo.manifold.alternation`) at issue 20's GPU
size, alone, on synthetic arrays: E edges (default 4,881,867, the 100,000-sample sines graph's, padded to
a multiple of each chunk), R = 8 restarts, f = 40 RBFs, d = 6, D = 30, float32.  Times `normal_equations`
and `eps_and_data` (compiled apart, median of --reps calls after the first) in each of --layouts
(`alternation.LAYOUTS`), each against the first layout in the same run (ratio), and checks that the
sums agree with it.

    python -m benchmarks.bench_fit_kernels [--E 4881867] [--chunks 8192,65536] --out results/fit_kernels_<card>.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.manifold import alternation as alt


def _timed(fn, args, reps):
    out = jax.block_until_ready(fn(*args))  # compiles
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def _rel(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--E", type=int, default=4_881_867)
    ap.add_argument("--R", type=int, default=8)
    ap.add_argument("--f", type=int, default=40)
    ap.add_argument("--d", type=int, default=6)
    ap.add_argument("--D", type=int, default=30)
    ap.add_argument("--chunks", default="8192,65536")
    ap.add_argument("--layouts", default="restart,edge", help="alternation layouts to time")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    jax.config.update("jax_default_matmul_precision", "highest")  # as skillgeo's fit (skillgeo._jit)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dev = jax.devices()[0]
    res = {"device": dev.device_kind, "jax": jax.__version__,
           "shape": {"E": a.E, "R": a.R, "f": a.f, "d": a.d, "D": a.D}, "rows": []}
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    Phi = jax.random.uniform(k[0], (a.E, a.f), jnp.float32)
    Delta = jax.random.normal(k[1], (a.E, a.D), jnp.float32)
    eps = jax.random.normal(k[2], (a.R, a.E, a.d), jnp.float32)
    theta = jax.random.normal(k[3], (a.R, a.f, a.D, a.d), jnp.float32)
    for chunk in (int(c) for c in a.chunks.split(",")):
        ref = {}
        Ec = -(-a.E // chunk) * chunk  # zero rows pad the edges to a multiple of the chunk, as `fit` does
        Phi_c, Delta_c = (jnp.pad(v, ((0, Ec - a.E), (0, 0))) for v in (Phi, Delta))
        eps_c = jnp.pad(eps, ((0, 0), (0, Ec - a.E), (0, 0)))
        for layout in a.layouts.split(","):
            ne = jax.jit(lambda e, P, De, c=chunk, lay=layout: alt.normal_equations(e, P, De, c, layout=lay))
            ed = jax.jit(lambda th, P, De, c=chunk, lay=layout: alt.eps_and_data(th, P, De, 1e-6, c, layout=lay))
            row = {"chunk": chunk, "layout": layout, "E_padded": Ec}
            row["normal_equations_s"], ne_out = _timed(ne, (eps_c, Phi_c, Delta_c), a.reps)
            row["eps_and_data_s"], ed_out = _timed(ed, (theta, Phi_c, Delta_c), a.reps)
            if not ref:
                ref = {"ne": ne_out, "ed": ed_out}
            else:
                row["ZtZ_rel"] = _rel(ne_out[0], ref["ne"][0])
                row["ZtD_rel"] = _rel(ne_out[1], ref["ne"][1])
                row["eps_rel"] = _rel(ed_out[0], ref["ed"][0])
                row["data_rel"] = _rel(ed_out[1], ref["ed"][1])
                first = next(r for r in res["rows"] if r["chunk"] == chunk)
                row["speedup_normal_equations"] = first["normal_equations_s"] / row["normal_equations_s"]
                row["speedup_eps_and_data"] = first["eps_and_data_s"] / row["eps_and_data_s"]
            res["rows"].append(row)
            print(json.dumps(row), flush=True)
            out.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
