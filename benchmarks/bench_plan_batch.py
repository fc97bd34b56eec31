"""Throughput of the batched planner (`skillgeo.skill.plan.plan_many`, geometric stages: on-manifold
reach of the task-space goals, pose checks, geodesic segments, the constrained solve around a sphere
with the arm's own geometry) on the 7-DoF cup-carrying skill, after compilation.

    python -m benchmarks.bench_plan_batch prepare DIR      # on a machine with MuJoCo: the learnt skill + robot
    python -m benchmarks.bench_plan_batch run DIR [--batches 1,64,4096] [--chunk 1024] [--out results/plan_batch_<dev>.json]

`--chunk C` plans a batch of B requests as B / C calls of one compiled C-request program (the
batch CLI's way through more queries than one program should hold); the row then records each
chunk's wall time.

`run` needs only JAX (the robot travels as a pickle of its JAX pytrees); TOPP-RA timing runs on the
CPU per plan and is measured separately (`cpu_timing_ms`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np


def prepare(d: Path) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    from skillgeo.robots.arm7.demos import save_carry_demos
    from skillgeo.robots.arm7.model import MJCF_PATH
    from skillgeo.skill.learn import LearnOptions
    from skillgeo.skill.workflow import learn_files, open_skill

    d.mkdir(parents=True, exist_ok=True)
    save_carry_demos(d / "demos.npz", n_traj=30, n_per_traj=20, seed=0)
    learn_files(d / "demos.npz", MJCF_PATH, d / "model.npz", task_site="tool", options=LearnOptions(dim=3, n_rbf=20, n_folds=2))
    _, robot, _ = open_skill(d / "model.npz", MJCF_PATH)
    (d / "robot.pkl").write_bytes(pickle.dumps(dataclasses.replace(robot, mj_model=None)))


def requests(n: int, model, robot, seed: int = 0):
    """n transfers from random demonstration samples to random cup positions >= 0.3 m away, each around
    a sphere (r 3 cm) on the straight line's midpoint."""
    from skillgeo.skill.learn import task_positions
    from skillgeo.skill.plan import PlanRequest, task_map

    X = np.asarray(model.samples)
    xs = task_positions(task_map(robot, robot.kin), X)
    rng = np.random.default_rng(seed)
    lo, hi = np.array([0.38, -0.22, 0.23]), np.array([0.57, 0.22, 0.42])
    out = []
    while len(out) < n:
        k = int(rng.integers(len(X)))
        a, b = xs[k], rng.uniform(lo, hi)
        if np.linalg.norm(b - a) < 0.3:
            continue
        out.append(PlanRequest(start=k, goal=tuple(b), spheres=(tuple(np.r_[0.5 * (a + b), 0.03]),), n_points=20,
                               vmax=2.0, amax=10.0))
    return out


def run(d: Path, batches, out: Path, chunk: int | None = None) -> None:
    import jax

    jax.config.update("jax_enable_x64", False)  # float32: what users get on a GPU
    import skillgeo as sg
    from skillgeo.skill.plan import plan_many

    model = sg.load(d / "model.npz")
    robot = pickle.loads((d / "robot.pkl").read_bytes())
    rows = []
    for B in batches:
        reqs = requests(B, model, robot)
        C = min(chunk or B, B)
        parts = [reqs[i:i + C] for i in range(0, B, C)]
        t0 = time.perf_counter()
        first = plan_many(model, robot, parts[0], timing=False)
        compile_s = time.perf_counter() - t0
        row = {"batch": B, "chunk": C, "first_call_s": compile_s, "statuses": _count(first)}
        rows.append(row)  # kept if the timed calls are cut short
        print(json.dumps(row), flush=True)
        save(out, rows)
        plans, walls = [], []
        for part in parts:
            t0 = time.perf_counter()
            plans += plan_many(model, robot, part, timing=False)
            walls.append(time.perf_counter() - t0)
            its = [max(p.certificates.get("segment_iterations", [0])) for p in plans if "segment_iterations" in p.certificates]
            row.update({"planned": len(plans), "wall_s": sum(walls), "chunk_wall_s": walls,
                        "plans_per_s": len(plans) / sum(walls), "statuses": _count(plans),
                        "iterations_median": float(np.median(its)) if its else None,
                        "iterations_max": int(max(its)) if its else None})
            print(json.dumps(row), flush=True)
            save(out, rows)


def _count(plans) -> dict:
    st = [p.status.name.lower() for p in plans]
    return {s: st.count(s) for s in sorted(set(st))}


def save(out: Path, rows) -> None:
    import jax

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"device": str(jax.devices()[0]), "jax": jax.__version__, "rows": rows}, indent=1))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("prepare", "run"))
    ap.add_argument("dir")
    ap.add_argument("--batches", default="1,64,4096")
    ap.add_argument("--chunk", type=int, default=None, help="requests per compiled call (default: the whole batch)")
    ap.add_argument("--out", default="benchmarks/results/plan_batch.json")
    a = ap.parse_args(argv)
    if a.what == "prepare":
        prepare(Path(a.dir))
    else:
        run(Path(a.dir), [int(b) for b in a.batches.split(",")], Path(a.out), a.chunk)


if __name__ == "__main__":
    sys.exit(main())
