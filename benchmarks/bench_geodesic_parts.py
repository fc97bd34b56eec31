"""Benchmark: where a batched geodesic's time goes as the batch grows (issue 20's "no drop past 4,096").

bench_core's setting (n=500, D=12, d=4, 20 RBFs, 20 points, float32).  For each batch B, after
compilation, each program timed alone (median of --reps calls):

* ``start``: the batch's initial paths (`initial_path`, the stored graph paths);
* ``step``: ONE vmapped `StickShorten.step` over all B paths (every lane stepped, none finished);
* ``solve``: the whole staged loop (`driver.solve`, mode "staged", the default stage sizes);
* ``finish``: the certificates of the B results;
* ``api``: `skillgeo.geodesic` on the batch, all of the above in one program.

From them: microseconds per path-step of one vmapped step (flat in B: the step's kernels scale; rising: the
step itself is what falls), the loop's total steps (the sum of the paths' iterations) and its time per
path-step, and the loop's trips (the largest iteration count of each stage).  Writes JSON after every batch.

    python -m benchmarks.bench_geodesic_parts --batches 1024,4096,16384,65536 --out results/geodesic_parts_<card>.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.bench_core import core_problem, measure

HERE = Path(__file__).resolve().parent


def median_time(fn, reps: int) -> float:
    """Median wall time of `reps` calls of fn after its first (compiling) call (`bench_core.measure`)."""
    return measure(fn, reps=reps)["run_s"]


def parts(max_batch: int, n: int):
    """bench_core's model and pairs QA, QB [max_batch, D], and the loop's parts as jitted programs
    (start, init, step, loop, finish; module docstring), traced at full matmul precision."""
    jax.config.update("jax_default_matmul_precision", "highest")  # as skillgeo's own programs
    import skillgeo as sg
    from skillgeo.geodesics.anchor import cached_anchor_field
    from skillgeo.geodesics.driver import solve
    from skillgeo.geodesics.initial import initial_path
    from skillgeo.geodesics.unconstrained import stick_shorten_solver

    X, QA, QB, _ = core_problem(max_batch=max_batch)
    model = sg.fit(X, sg.neighborhood_graph(X), 4, 20, key=jax.random.key(1))
    solver = stick_shorten_solver(model, 1e-6, 0.5, 0.5, 300).anchored(model, cached_anchor_field(model))
    start = jax.jit(lambda m, qa, qb: jax.vmap(initial_path, in_axes=(None, 0, 0, None, None, None))(m, qa, qb, n, "graph", 0))
    init = jax.jit(lambda m, p: jax.vmap(solver.init, in_axes=(None, 0, None))(m, p, None))
    step = jax.jit(lambda m, s: jax.vmap(solver.step, in_axes=(None, 0, None))(m, s, None))
    loop = jax.jit(lambda m, p: solve(solver, m, p, mode="staged"))
    finish = jax.jit(lambda m, s: jax.vmap(solver.finish, in_axes=(None, 0))(m, s))
    return model, QA, QB, (start, init, step, loop, finish)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1024,4096,16384,65536")
    ap.add_argument("--n-points", type=int, default=20)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--api-only", action="store_true", help="time skillgeo.geodesic alone (no parts)")
    ap.add_argument("--out", default=None, help="JSON path (default results/geodesic_parts_<platform>.json)")
    a = ap.parse_args(argv)
    import skillgeo as sg
    from skillgeo.geodesics.driver import stage_sizes

    batches = [int(b) for b in a.batches.split(",")]
    n = a.n_points
    model, QA, QB, (start, init, step, loop, finish) = parts(max(batches), n)
    out = Path(a.out) if a.out else HERE / "results" / f"geodesic_parts_{jax.default_backend()}.json"
    res = {"device": str(jax.devices()[0]), "jax": jax.__version__, "n_points": n, "setting": "bench_core",
           "batches": {}}

    def record(B, row):  # one batch's figures, the JSON rewritten after each
        row["paths_per_s_api"] = B / row["api_s"]
        res["batches"][str(B)] = row
        print(B, json.dumps(row), flush=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=1))

    for B in batches:
        qa, qb = jnp.asarray(QA[:B], jnp.float32), jnp.asarray(QB[:B], jnp.float32)
        if a.api_only:
            record(B, {"api_s": median_time(lambda: sg.geodesic(model, qa, qb, n_points=n).path, a.reps)})
            continue
        p0 = start(model, qa, qb)
        s0 = init(model, p0)
        s = loop(model, p0)
        its = np.asarray(s.it)
        sizes = stage_sizes(B)
        order = np.sort(its)[::-1]
        # stage k runs until at most sizes[k+1] paths are unfinished: its trips end at the (sizes[k+1]+1)-th
        # largest iteration count (the last stage at the largest)
        trips = [int(order[sizes[k + 1]]) if k + 1 < len(sizes) else int(order[0]) for k in range(len(sizes))]
        row = {
            "start_s": median_time(lambda: start(model, qa, qb), a.reps),
            "step_s": median_time(lambda: step(model, s0), a.reps),
            "solve_s": median_time(lambda: loop(model, p0), a.reps),
            "finish_s": median_time(lambda: finish(model, s), a.reps),
            "api_s": median_time(lambda: sg.geodesic(model, qa, qb, n_points=n).path, a.reps),
            "iterations_median_max": [float(np.median(its)), int(its.max())],
            "path_steps": int(its.sum()),
            "stage_sizes": list(sizes),
            "stage_trip_ends": trips,
        }
        row["step_us_per_path"] = 1e6 * row["step_s"] / B
        row["solve_us_per_path_step"] = 1e6 * row["solve_s"] / row["path_steps"]
        row["lane_steps"] = int(sum(c * (t - (trips[k - 1] if k else 0)) for k, (c, t) in enumerate(zip(sizes, trips))))
        row["solve_us_per_lane_step"] = 1e6 * row["solve_s"] / max(row["lane_steps"], 1)
        record(B, row)
    return res


if __name__ == "__main__":
    main()
