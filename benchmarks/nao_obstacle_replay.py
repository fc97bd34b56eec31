"""Replay the obstacle cases of a ``nao_obstacle`` run folder in C MuJoCo, without re-planning.

    python -m benchmarks.nao_obstacle_replay RUN_DIR [--rows-per-segment R] [--out results/nao_obstacle_replay.json]

RUN_DIR is a finished or unfinished run folder (``skillgeo run configs/nao_obstacle.yaml --out RUN_DIR``)
whose ``obstacles`` stage is done.  The swings of both avoidance methods are played as the ``cpu`` stage
plays them (:func:`skillgeo.experiments.nao_walk.obstacle_scene.scene_validation`), optionally at
another time scaling, and each planned swing's regularity is measured in task space (the swing
sole's largest step between consecutive poses, how far it moves back against the step direction):
a fall with the planned clearance intact points at the plan, a contact at the execution.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import yaml


def sole_regularity(sole: np.ndarray) -> dict:
    """sole [K, P, 3] planned swing-sole paths: per case the largest step (m) and the largest move back
    in x (m, against the step's own direction, x grows from start to goal)."""
    step = np.linalg.norm(np.diff(sole, axis=1), axis=2).max(1)
    x = sole[:, :, 0]
    back = (np.maximum.accumulate(x, axis=1) - x).max(1)
    return {"max_sole_step_m": step.tolist(), "max_back_m": back.tolist()}


def replay(run: Path, rows_per_segment: int | None = None) -> dict:
    from skillgeo.experiments.context import PICKLE
    from skillgeo.experiments.nao_walk.config import NaoWalkConfig
    from skillgeo.experiments.nao_walk.obstacle_scene import scene_validation

    obst, _ = PICKLE[1](run / "stages" / "obstacles")
    raw = yaml.safe_load((run / "config.yaml").read_text())["nao_walk"]
    cfg = NaoWalkConfig(**{k: v for k, v in raw.items() if k in {f.name for f in dataclasses.fields(NaoWalkConfig)}})
    if rows_per_segment:
        cfg = dataclasses.replace(cfg, rows_per_segment=int(rows_per_segment))
    out = {"run": str(run), "rows_per_segment": cfg.rows_per_segment, "n_cases": obst.n,
           "play": scene_validation(cfg, obst),
           "plan": {k: sole_regularity(s) for k, s in (("joint", obst.sole_joint), ("task", obst.sole_task))}}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--rows-per-segment", type=int, default=None)
    ap.add_argument("--out", default="benchmarks/results/nao_obstacle_replay.json")
    a = ap.parse_args(argv)
    res = replay(Path(a.run), a.rows_per_segment)
    Path(a.out).write_text(json.dumps(res, indent=1, default=float))
    for meth in ("unconstrained", "joint", "task"):
        p = res["play"][meth]
        print(f"{meth}: contact cases {p['cases_with_contact']}, stable {p['stable']}/{res['n_cases']}, "
              f"median foot error {p['foot_error_m']['median'] * 1e3:.2f} mm, fell {p['fell_cases']}")


if __name__ == "__main__":
    sys.exit(main())
