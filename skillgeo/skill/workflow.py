"""Files in, files out: the Python API behind `skillgeo learn / plan / check` (the commands are thin
wrappers of these functions).

* `learn_files(demos, robot, ...)`: demonstrations file + robot file -> MODEL.npz (the model and
  its metadata: the robot file's sha256, joints, task site, the report), MODEL.report.json,
  MODEL.cv.png, MODEL.tangents.png.
* `open_skill(model, robot)`: the model and the robot it was learnt on (a different robot file,
  other joints or another task site are refused).
* `plan_files(model, robot, request, out)`: TRAJ.csv (t, joints), TRAJ.npz, TRAJ.png, TRAJ.json
  (certificates); `plan_batch(...)` many queries (a JSON list) into one folder, one compile.
* `check_files(traj, robot, ...)`: the `CheckReport` (and its JSON).
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.manifold.io import load, load_metadata, save
from skillgeo.manifold.model import tangent_basis
from skillgeo.robots.generic import load_demos, load_robot, validate_demos
from skillgeo.skill.check import CheckReport, check_trajectory
from skillgeo.skill.files import read_trajectory, write_json, write_trajectory
from skillgeo.skill.learn import LearnOptions, learn, skill_metadata, task_positions
from skillgeo.skill.plan import Plan, PlanRequest, padded, plan, plan_many, task_map
from skillgeo.skill.plots import plot_cv, plot_plan, plot_tangents

__all__ = ["learn_files", "open_skill", "plan_files", "plan_batch", "check_files", "request_from_dict"]


def _sidecar(model_path: Path, suffix: str) -> Path:
    return model_path.with_name(model_path.stem + suffix)


def learn_files(demos_path, robot_path, out, *, joints=None, task_site=None, task_frame=None,
                options: LearnOptions = LearnOptions(), log=lambda msg: None) -> dict:
    """Learn from the demonstrations file on the robot file; write the model and its report (module
    docstring).  Returns the report dict with the written paths under "files"."""
    demos = load_demos(demos_path)
    robot = load_robot(robot_path, joints=list(demos.joint_names) if joints is None else joints, task_site=task_site,
                       task_frame=task_frame)
    demos = validate_demos(demos, robot)
    task_fn = task_map(robot, robot.kin)
    model, report = learn(demos.qpos, demos.traj, task_fn, options, log=log)
    out = Path(out)
    out = out if out.suffix == ".npz" else out.with_name(out.name + ".npz")
    save(out, model, skill_metadata(robot, report))
    rep = {**report.as_dict(), "robot": robot.path, "robot_sha256": robot.sha256, "joints": list(robot.joint_names),
           "task_site": robot.task_site, "task_frame": robot.task_frame}
    files = {"model": str(out), "report": str(write_json(_sidecar(out, ".report.json"), rep))}
    cv = plot_cv(rep, _sidecar(out, ".cv.png"))
    if cv:
        files["cv_figure"] = str(cv)
    X = np.asarray(model.samples)
    every = max(1, len(X) // 300)
    JQ = _task_tangents(model, task_fn, jnp.asarray(X[::every]))
    files["tangent_figure"] = str(plot_tangents(task_positions(task_fn, X[::every]), np.asarray(JQ),
                                                _sidecar(out, ".tangents.png")))
    rep["files"] = files
    return rep


def open_skill(model_path, robot_path):
    """(model, robot, metadata): the model file and the robot it records (same file bytes, joints and
    task site); ValueError naming the mismatch otherwise."""
    model = load(model_path)
    meta = load_metadata(model_path)
    if meta.get("kind") != "skillgeo.skill":
        raise ValueError(f"model: {model_path} was not written by `skillgeo learn` (no robot recorded)")
    robot = load_robot(robot_path, joints=meta["joints"], task_site=meta["task_site"], task_frame=meta.get("task_frame"))
    if robot.sha256 != meta["robot_sha256"]:
        raise ValueError(f"robot: {robot_path} is not the robot file the model was learnt on "
                         f"({meta['robot_file']}, sha256 {meta['robot_sha256'][:12]}...; this file {robot.sha256[:12]}...)")
    return model, robot, meta


def request_from_dict(d: dict, **defaults) -> PlanRequest:
    """A `PlanRequest` from a JSON query {"start", "goal", "vias", "spheres", "boxes", ...} (missing
    keys from `defaults`); ValueError naming an unknown key."""
    known = set(PlanRequest.__dataclass_fields__)
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"query: unknown key(s) {unknown}; expected some of {sorted(known)}")
    kw = {**defaults, **d}
    for k in ("vias", "spheres", "boxes"):
        kw[k] = tuple(tuple(float(x) for x in row) for row in kw.get(k, ()) or ())
    return PlanRequest(**kw)


def _write_plan(p: Plan, robot, model, req: PlanRequest, out: Path) -> dict:
    files = {"json": str(out.with_suffix(".json"))}
    if p.timed is not None:
        csv, npz = write_trajectory(out, p.timed.t, p.timed.q, robot.joint_names)
        files.update(csv=str(csv), npz=str(npz))
        task_fn = task_map(robot, robot.kin)
        xyz = padded(lambda q: task_positions(task_fn, q), jnp.asarray(p.timed.q[:: max(1, len(p.timed.q) // 400)]), 512)
        files["figure"] = str(plot_plan(xyz, out.with_suffix(".png"),
                                        demos_xyz=task_positions(task_fn, np.asarray(model.samples)),
                                        spheres=req.spheres, boxes=req.boxes, vias=req.vias,
                                        title=f"plan: {p.status.name.lower()}"))
    write_json(out.with_suffix(".json"), {**p.certificates, "files": files})
    return files


@partial(jit, static_argnames=("task_fn",))
def _task_tangents(model, task_fn, q):
    """[n, 3, d] the learnt tangents at q [n, D] mapped to task space, J(q) Q(q) (one program)."""
    Q = jax.vmap(tangent_basis, in_axes=(None, 0))(model, q)
    return jax.vmap(jax.jacfwd(task_fn))(q) @ Q


def plan_files(model_path, robot_path, req: PlanRequest, out) -> tuple[Plan, dict]:
    """Plan one request and write its files (module docstring); (plan, files)."""
    model, robot, _ = open_skill(model_path, robot_path)
    with jax.default_matmul_precision("highest"):
        p = plan(model, robot, req)
    return p, _write_plan(p, robot, model, req, Path(out).with_suffix(".csv"))


def plan_batch(model_path, robot_path, queries_path, out_dir, **defaults) -> dict:
    """Plan every query of a JSON list (`request_from_dict`) into out_dir/query<i>.*: `plan_many`, one
    batched program per query shape.  Returns and writes out_dir/summary.json."""
    try:
        queries = json.loads(Path(queries_path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"queries: {queries_path} is not a readable JSON list of queries ({e})") from None
    if not isinstance(queries, list) or not all(isinstance(q, dict) for q in queries):
        raise ValueError(f"queries: {queries_path} must hold a JSON list of objects")
    model, robot, _ = open_skill(model_path, robot_path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    reqs = [request_from_dict(q, **defaults) for q in queries]
    with jax.default_matmul_precision("highest"):
        plans = plan_many(model, robot, reqs)
    rows = []
    for i, (req, p) in enumerate(zip(reqs, plans)):
        _write_plan(p, robot, model, req, out_dir / f"query{i}.csv")
        rows.append({"query": i, "status": p.status.name.lower(), "reason": p.reason,
                     "duration_s": p.certificates.get("duration_s")})
    summary = {"n": len(rows), "success": sum(r["status"] == "success" for r in rows), "queries": rows}
    write_json(out_dir / "summary.json", summary)
    return summary


def check_files(traj_path, robot_path, *, joints=None, spheres=None, boxes=None, margin=0.0, vmax=None, amax=None,
                track_tol=0.02, kinematic=False, json_out=None) -> CheckReport:
    """Check the trajectory file on the robot file (`check_trajectory`); the JSON beside it (or at json_out)."""
    t, q, names = read_trajectory(traj_path)
    robot = load_robot(robot_path, joints=list(names) if joints is None else joints)
    if tuple(names) != tuple(robot.joint_names):
        raise ValueError(f"joints: the trajectory's columns {list(names)} are not the robot's joints {list(robot.joint_names)}")
    rep = check_trajectory(robot, t, q, spheres=spheres, boxes=boxes, margin=margin, vmax=vmax, amax=amax,
                           track_tol=track_tol, kinematic=kinematic)
    write_json(Path(json_out) if json_out else Path(traj_path).with_suffix(".check.json"), rep.as_dict())
    return rep
