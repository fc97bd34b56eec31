"""The Nao obstacle stage alone, from a finished (or partial) nao_walk run's learnt skill manifolds:
draw obstacle steps until ``--cases`` generate (at most ``--rounds`` draws of that many), avoid the
post by both methods (joint-space points, task space through the FK), then the obstacle swings in
MJX and in C MuJoCo with the obstacles as colliding geoms.  Writes one JSON (the experiment's
``obstacle``, ``mjx_obstacle`` and ``obstacle_scene`` metrics, and seconds per stage).

    python benchmarks/nao_obstacle_cases.py RUN_FOLDER --cases 64 --rounds 4 --out results/x.json

RUN_FOLDER: the run's folder (or its ``.run.partial``) holding ``config.yaml`` and
``stages/learn`` (the skill manifolds: a CPU run can validate the cases of a GPU run's models).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--cases", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--seed", type=int, default=None, help="default: the run's seed")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    from skillgeo.experiments.config import parse_config, read_yaml
    from skillgeo.experiments.nao_walk import obstacle_scene, stages
    from skillgeo.experiments.nao_walk.experiment import load_skills

    run = Path(a.run)
    full = parse_config(read_yaml((run / "config.yaml").read_text(), str(run / "config.yaml")))
    cfg = dataclasses.replace(full.params, n_obstacle=a.cases, obstacle_rounds=a.rounds)
    seed = full.seed if a.seed is None else a.seed
    skills, _, _ = load_skills(run / "stages" / "learn")
    out, R = Path(a.out), {"run": str(run), "cases": a.cases, "rounds": a.rounds, "seed": seed,
                           "device": jax.devices()[0].device_kind, "seconds": {}}

    def stage(name, fn):
        t = time.perf_counter()
        v = fn()
        R["seconds"][name] = time.perf_counter() - t
        print(name, f"{R['seconds'][name]:.1f} s", flush=True)
        return v

    obst, R["obstacle"] = stage("obstacles", lambda: obstacle_scene.obstacles(cfg, skills, stages.step_options(cfg), seed))
    out.write_text(json.dumps(R, indent=1, default=float))
    R["mjx_obstacle"] = stage("mjx", lambda: obstacle_scene.mjx_obstacles(cfg, obst))
    out.write_text(json.dumps(R, indent=1, default=float))
    R["obstacle_scene_cpu"] = stage("cpu", lambda: obstacle_scene.scene_validation(cfg, obst))
    out.write_text(json.dumps(R, indent=1, default=float))
    return R


if __name__ == "__main__":
    main()
