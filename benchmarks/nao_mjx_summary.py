"""Summarise a ``skillgeo run configs/nao_walk.yaml`` run folder as ``nao_mjx_gpu.json``.

    python -m benchmarks.nao_mjx_summary RUN_DIR/metrics.json [--out benchmarks/results/nao_mjx_gpu.json]

The nao_walk experiment measures everything #6 asks of the big GPU batch in one job: batched step
generation against scipy TRF on the same machine, the MJX rollouts of every generated step, and C MuJoCo
serially on a subset.  This keeps the headline figures in the flat form other tools read.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def summary(m: dict, device_kind: str | None = None) -> dict:
    """The flat summary dict of one nao_walk metrics dict (device_kind: for runs that predate
    the metrics' own ``device_kind``)."""
    mjx, cpu, t = m["mjx"], m["cpu_agreement"], m["timing"]
    mjx_s = cpu["mjx_s_per_rollout_batched"]
    return {
        "source": "skillgeo run configs/nao_walk.yaml (metrics.json)",
        "device": m.get("device_kind") or device_kind or m["device"],
        "jax": m["jax"],
        "n_steps": mjx["n_random_steps"],
        "n_rollouts": mjx["n_rollouts"],
        "stable_fraction": mjx["stable_fraction"],
        "stable_fraction_generated_ok": mjx["stable_fraction_gen_ok"],
        "generated_ok_fraction": m["generation"]["status_counts"]["ok"] / mjx["n_random_steps"],
        "median_foot_error_m": mjx["foot_error_m"]["median"],
        "p90_foot_error_m": mjx["foot_error_m"]["p90"],
        "median_support_slip_m": mjx["support_slip_m"]["median"],
        "max_step_length_m": mjx["max_step_length_m"],
        "non_finite": mjx["non_finite"],
        "steps_per_s": mjx["rollouts_per_s"],
        "mjx_compile_s": mjx["compile_s"],
        "cpu_serial_s_per_rollout": cpu["cpu_s_per_rollout"],
        "speedup_vs_cpu_serial": cpu["cpu_s_per_rollout"] / mjx_s,
        "cpu_n": cpu["n"],
        "cpu_agreement_rate": cpu["agreement_rate"],
        "generation_s_per_step_batched": t["batched_s_per_step"],
        "generation_s_single_step": t["single_step_s"],
        "scipy_trf_s_per_trajectory": t["scipy_trf_s_per_traj"],
        "generation_speedup_batched_vs_scipy_trf": t["speedup_batched_vs_scipy"],
        "generation_speedup_single_vs_scipy_trf": t["speedup_single_vs_scipy"],
        **_obstacles(m["mjx_obstacle"]),
        "total_seconds": m["total_seconds"],
    }


def _obstacles(ob: dict) -> dict:
    """The obstacle part: the former ball scene's keys, or the post scene's (obstacles colliding in
    MJX, `skillgeo.experiments.nao_walk.obstacle_scene.mjx_obstacles`) per method."""
    if "n_unconstrained_hits" in ob:
        return {"obstacle_contacts_among_unconstrained_hits": {
            k: ob[k]["contacts_among_unconstrained_hits"] for k in ("joint", "task")},
            "n_unconstrained_hits": ob["n_unconstrained_hits"]}
    if not ob.get("n_cases"):
        return {"obstacle_cases": 0}
    return {"obstacle_cases": ob["n_cases"], "obstacle_mjx": {
        k: {"cases_with_contact": ob[k]["cases_with_contact"], "stable": ob[k]["stable"],
            "median_foot_error_m": ob[k]["foot_error_m"].get("median")} for k in ("unconstrained", "joint", "task")}}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("metrics", type=Path)
    ap.add_argument("--device-kind", help="GPU model, for runs whose metrics lack device_kind")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "nao_mjx_gpu.json")
    a = ap.parse_args(argv)
    s = summary(json.loads(a.metrics.read_text()), a.device_kind)
    a.out.write_text(json.dumps(s, indent=2) + "\n")
    return s


if __name__ == "__main__":
    main()
