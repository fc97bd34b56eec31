"""Benchmark the Nao training-data generation on CPU: scipy TRF vs the batched JAX solver.

Writes ``benchmarks/results/nao_data_cpu.json``.  Usage:
``python benchmarks/bench_nao_data.py [--n-scipy 4] [--out PATH] [--figure PATH]``.
The paper reports about 45 s per trajectory for its optimisation.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-scipy", type=int, default=4, help="trajectories per leg solved with scipy TRF")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "nao_data_cpu.json"))
    ap.add_argument("--figure", default="", help="optional PNG of the swing-foot paths")
    args = ap.parse_args(argv)

    import jax

    from skillgeo.robots.nao import data as D
    from skillgeo.robots.nao import steps as S

    cfg = D.NaoDataConfig()
    t0 = time.perf_counter()
    datasets, metrics = D.generate(cfg, progress=True)
    wall = time.perf_counter() - t0

    # scipy TRF on the first candidates of each leg (same targets as the JAX run)
    rng = np.random.default_rng(cfg.seed)
    n_cand = int(np.ceil(cfg.n_traj_per_leg * cfg.oversample))
    tg = [D.sample_steps(cfg, leg, n_cand, rng) for leg in (0, 1)]
    sub = S.StepTargets(*(np.concatenate([a[: args.n_scipy], b[: args.n_scipy]]) if i != 4 else a
                          for i, (a, b) in enumerate(zip(*tg))))
    sci = S.solve_scipy(sub, tol=cfg.tolerances)
    jx = S.solve_jax(sub, n_iter=cfg.n_iter, n_warm=cfg.n_warm, tol=cfg.tolerances)
    both_ok = (sci.status == 0) & (jx.status == 0)
    n_total = 2 * n_cand
    result = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "jax": jax.__version__,
                    "device": str(jax.devices()[0])},
        "paper_seconds_per_trajectory": 45.0,
        "points_per_trajectory": 2 * cfg.points_per_phase,
        "jax": {
            "n_trajectories_solved": n_total,
            "solve_seconds": metrics["solve_seconds"],
            "compile_seconds": metrics["compile_seconds"],
            "seconds_per_trajectory": metrics["solve_seconds"] / n_total,
            "seconds_per_trajectory_incl_compile": metrics["solve_wall_seconds_incl_compile"] / n_total,
        },
        "scipy_trf": {
            "n_trajectories_solved": int(sub.swing_leg.shape[0]),
            "solve_seconds": sci.seconds,
            "seconds_per_trajectory": sci.seconds / sub.swing_leg.shape[0],
            "compile_seconds_of_jax_residuals": sci.compile_seconds,
        },
        "solver_agreement_on_scipy_subset": {
            "frac_poses_ok_scipy": float((sci.status == 0).mean()),
            "frac_poses_ok_jax": float((jx.status == 0).mean()),
            "max_constraint_residual_scipy": float(sci.residual[both_ok].max()),
            "max_constraint_residual_jax": float(jx.residual[both_ok].max()),
            "max_rel_cost_diff": float(np.max(np.abs(jx.cost - sci.cost)[both_ok] / sci.cost[both_ok])),
            "max_abs_qpos_diff_rad": float(np.abs(jx.qpos - sci.qpos)[both_ok].max()),
            "median_abs_qpos_diff_rad": float(np.median(np.abs(jx.qpos - sci.qpos)[both_ok])),
        },
        "data_generation_wall_seconds": wall,
        "metrics": {k: v for k, v in metrics.items() if k != "config"},
        "config": metrics["config"],
    }
    result["speedup_jax_vs_scipy_per_trajectory"] = (result["scipy_trf"]["seconds_per_trajectory"]
                                                     / result["jax"]["seconds_per_trajectory"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float))
    if args.figure:
        from skillgeo.robots.nao.plots import plot_swing_trajectories

        plot_swing_trajectories(datasets, args.figure)
    print(json.dumps({k: result[k] for k in ("jax", "scipy_trf", "solver_agreement_on_scipy_subset",
                                               "data_generation_wall_seconds")}, indent=2))
    return result


if __name__ == "__main__":
    main()
