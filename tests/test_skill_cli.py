"""`skillgeo learn / plan / check` end to end on the 7-DoF arm's cup-carrying skill (a small setting).

References we did not write: the skill's own ground truth (`arm7.true_pose`: the redundancy
resolution the demonstrations came from, and the tool tilt it keeps at zero), MuJoCo's exact geom
distances (`check`), the analytic via-point positions.  One test function runs the pipeline and
the refusals (under pytest-xdist a module fixture runs once per worker that gets a test of the
module: one test keeps its compiles to one worker); the URDF comparison is slow-marked.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from skillgeo.cli import main
from skillgeo.robots.arm7.demos import save_carry_demos, upright_error_deg
from skillgeo.robots.arm7.model import MJCF_PATH, URDF_PATH
from skillgeo.skill.commands import INFEASIBLE, VIOLATED

SPHERE = (0.50, 0.075, 0.38, 0.035)  # between the via point and the goal
VIA = (0.45, -0.05, 0.40)
GOAL = (0.55, 0.20, 0.36)


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture(scope="module")
def skill(tmp_path_factory):
    d = tmp_path_factory.mktemp("skill")
    save_carry_demos(d / "demos.npz", n_traj=16, n_per_traj=14, seed=0)
    rc = main(["learn", str(d / "demos.npz"), "--robot", str(MJCF_PATH), "--task-site", "tool", "--dim", "3",
               "--n-rbf", "12", "--folds", "2", "-o", str(d / "model.npz")])
    assert rc == 0
    return d


def test_learn_plan_check_small(skill, capsys):
    """The default run's end-to-end CLI test (small: a free transfer to a task-space goal, no via or
    obstacle, so the constrained solve is not compiled): learn -> plan -> check, the skill's tilt
    invariant on the timed trajectory, and a goal off the skill refused with exit 4 and no file."""
    d = skill
    rep = json.loads((d / "model.report.json").read_text())
    assert rep["dim"] == 3 and rep["heldout_residual"] < 1e-3
    assert 0 <= rep["centre_residual_median"] <= rep["centre_residual_max"] and rep["weakest_centre"] >= 0
    assert 0 < rep["frame_condition_min"] <= rep["frame_condition_median"] <= 1 and rep["weakest_frame_centre"] >= 0
    fcs, kept = rep["restart_frame_conditions"], rep["kept_restart"]
    assert len(fcs) >= 1 and 0 <= kept < len(fcs) and fcs[kept] >= rep["min_frame_condition"] > 0
    rc, _, err = run(capsys, "plan", d / "model.npz", "--robot", MJCF_PATH, "--start", "demo:0", "--goal",
                     ",".join(map(str, VIA)), "--n-points", 20, "-o", d / "free.csv")
    assert rc == 0, err
    cert = json.loads((d / "free.json").read_text())
    assert cert["status"] == "success" and cert["vel_ratio"] <= 1.0 and cert["acc_ratio"] <= 1.0
    a = np.loadtxt(d / "free.csv", delimiter=",", skiprows=1)
    assert np.all(np.diff(a[:, 0]) > 0)
    tilt = upright_error_deg(a[:, 1:])  # never told to the planner
    assert np.median(tilt) <= 1.0 and tilt.max() <= 3.0, (np.median(tilt), tilt.max())
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(MJCF_PATH))
    data = mujoco.MjData(m)
    data.qpos[[m.joint(f"joint{i}").qposadr[0] for i in range(1, 8)]] = a[-1, 1:]
    mujoco.mj_kinematics(m, data)
    assert np.linalg.norm(data.site("tool").xpos - np.asarray(VIA)) <= 5e-3  # the goal, by MuJoCo's FK
    rc, out, err = run(capsys, "check", d / "free.csv", "--robot", MJCF_PATH)
    assert rc == 0, out
    assert json.loads((d / "free.check.json").read_text())["ok"]
    rc, _, err = run(capsys, "plan", d / "model.npz", "--robot", MJCF_PATH, "--start", "demo:0", "--goal",
                     "1.5,1.5,1.5", "-o", d / "far.csv")
    assert rc == INFEASIBLE and len(err.strip().splitlines()) == 1 and "goal" in err, err
    assert not (d / "far.csv").exists()


@pytest.mark.slow  # about 4 minutes cold on 2 cores (the planner compiles for about a minute): over the CI budget
def test_learn_plan_check_and_refusals(skill, capsys):
    _learn_plan_check(skill, capsys)
    _refusals(skill, capsys)


def _learn_plan_check(skill, capsys):
    d = skill
    rep = json.loads((d / "model.report.json").read_text())
    assert rep["dim"] == 3 and rep["task_site"] == "tool" and rep["heldout_residual"] < 1e-3
    assert rep["heldout_off_manifold_median"] <= rep["manifold_tol"]  # half the trajectories held out: the max is larger
    assert 0 <= rep["centre_residual_median"] <= rep["centre_residual_max"] and rep["weakest_centre"] >= 0
    assert (d / "model.tangents.png").stat().st_size > 1000
    rc, out, err = run(capsys, "plan", d / "model.npz", "--robot", MJCF_PATH, "--start", "demo:0", "--goal",
                       ",".join(map(str, GOAL)), "--via", ",".join(map(str, VIA)), "--sphere", ",".join(map(str, SPHERE)),
                       "--margin", 0.02, "-o", d / "traj.csv")
    assert rc == 0, err
    cert = json.loads((d / "traj.json").read_text())
    assert cert["status"] == "success"
    assert min(cert["sphere_clearance"]) >= 0.02 - 1e-9
    assert max(cert["via_error"]) <= 5e-3
    assert cert["vel_ratio"] <= 1.0 and cert["acc_ratio"] <= 1.0 and cert["joint_limit_margin"] >= 0
    header = (d / "traj.csv").read_text().splitlines()[0]
    assert header == "t," + ",".join(f"joint{i}" for i in range(1, 8))
    a = np.loadtxt(d / "traj.csv", delimiter=",", skiprows=1)
    tilt = upright_error_deg(a[:, 1:])  # the skill's invariant, never told to the planner
    assert np.median(tilt) <= 1.0 and tilt.max() <= 3.0, (np.median(tilt), tilt.max())
    rc, out, err = run(capsys, "check", d / "traj.csv", "--robot", MJCF_PATH, "--sphere", ",".join(map(str, SPHERE)),
                       "--margin", 0.02)
    assert rc == 0, out
    rep = json.loads((d / "traj.check.json").read_text())
    assert rep["ok"] and rep["playback"] == "actuated" and rep["samples"] >= 100
    assert rep["clearances"]["obstacles"][0]["min_distance"] >= 0.02  # MuJoCo's exact distance at 1 kHz
    # a bigger margin than planned: check fails with its own exit code, naming the obstacle
    rc, out, _ = run(capsys, "check", d / "traj.csv", "--robot", MJCF_PATH, "--sphere", ",".join(map(str, SPHERE)),
                     "--margin", 0.2)
    assert rc == VIOLATED and "obstacle_sphere0" in out


INFEASIBLE_CASES = [
    (["--goal", "1.5,1.5,1.5"], "goal"),  # far off the skill
    (["--goal", ",".join(map(str, GOAL)), "--sphere", "0.0,0.0,0.0,2.0"], "start is in collision"),
    (["--goal", ",".join(map(str, GOAL)), "--via", "0.0,0.9,0.1"], "via point 0"),
]
BAD_ARGUMENTS = [
    (["--start", "demo:99999", "--goal", "0.5,0,0.4"], "demo:99999"),
    (["--start", "1,2", "--goal", "0.5,0,0.4"], "start"),
    (["--start", "demo:0", "--goal", "0.5,nan,0.4"], "--goal"),
    (["--start", "demo:0", "--goal", "0.5,0,0.4", "--sphere", "1,2,3"], "--sphere"),
]


def _refusals(skill, capsys):
    """Infeasible requests exit 4 with one line and write no trajectory; bad arguments and another
    robot file exit 2 with one line naming the argument (one test: the programs compile once)."""
    for argv, needle in INFEASIBLE_CASES:
        rc, out, err = run(capsys, "plan", skill / "model.npz", "--robot", MJCF_PATH, "--start", "demo:0", *argv,
                           "-o", skill / "bad.csv")
        assert rc == INFEASIBLE, (argv, err)
        assert len(err.strip().splitlines()) == 1 and needle in err, err
        assert not (skill / "bad.csv").exists()  # never a confident path
    for argv, needle in BAD_ARGUMENTS:
        rc, _, err = run(capsys, "plan", skill / "model.npz", "--robot", MJCF_PATH, *argv, "-o", skill / "bad.csv")
        assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err, (argv, err)
    rc, _, err = run(capsys, "plan", skill / "model.npz", "--robot", URDF_PATH, "--start", "demo:0", "--goal", "0.5,0,0.4",
                     "-o", skill / "bad.csv")
    assert rc == 2 and "not the robot file the model was learnt on" in err


@pytest.mark.slow  # compiles the planner for a second robot (about a minute on 2 cores)
def test_urdf_and_mjcf_of_one_robot_give_the_same_plan(skill, capsys):
    """The same request planned on the URDF of the arm equals the MJCF plan (same FK, same geometry;
    a URDF has no acceleration limits: Franka's are given)."""
    import skillgeo as sg
    from skillgeo.robots.generic import load_robot
    from skillgeo.skill.plan import PlanRequest, plan

    model = sg.load(skill / "model.npz")
    from skillgeo.robots.arm7.constants import DDQ_MAX

    req = PlanRequest(start=0, goal=GOAL, vias=(VIA,), spheres=(SPHERE,), margin=0.02, amax=DDQ_MAX)
    plans = [plan(model, load_robot(path, task_site="tool"), req) for path in (MJCF_PATH, URDF_PATH)]
    assert all(p.ok for p in plans), [p.reason for p in plans]
    np.testing.assert_allclose(plans[0].path, plans[1].path, atol=1e-9)
    np.testing.assert_allclose(plans[0].timed.q, plans[1].timed.q, atol=1e-9)


@pytest.mark.slow  # compiles the batched planner for a batch of 3 (about a minute on 2 cores)
def test_plan_queries_in_one_batch_equal_single_plans(skill, capsys):
    queries = [{"start": 0, "goal": list(GOAL), "spheres": [list(SPHERE)]},
               {"start": 0, "goal": [0.45, -0.1, 0.3], "spheres": [[0.5, 0.2, 0.45, 0.03]]},
               {"start": 0, "goal": [1.5, 1.5, 1.5], "spheres": [list(SPHERE)]}]  # off the skill
    (skill / "queries.json").write_text(json.dumps(queries))
    rc, out, err = run(capsys, "plan", skill / "model.npz", "--robot", MJCF_PATH, "--queries", skill / "queries.json",
                       "-o", skill / "batch")
    summary = json.loads((skill / "batch" / "summary.json").read_text())
    assert rc == INFEASIBLE and summary["n"] == 3 and [q["status"] for q in summary["queries"]][:2] == ["success"] * 2
    assert summary["queries"][2]["status"] != "success" and "goal" in summary["queries"][2]["reason"]
    rc, _, err = run(capsys, "plan", skill / "model.npz", "--robot", MJCF_PATH, "--start", "demo:0", "--goal",
                     ",".join(map(str, GOAL)), "--sphere", ",".join(map(str, SPHERE)), "-o", skill / "one.csv")
    assert rc == 0, err
    one = json.loads((skill / "one.json").read_text())
    batch0 = json.loads((skill / "batch" / "query0.json").read_text())
    assert batch0["status"] == one["status"] == "success"
    # the segment around the sphere is certified optimal in both (SUCCESS, at a KKT point): before the SQP
    # step the solver rested short of optimality (STALLED) here, the batch of 3 and the single plan after
    # 95 and 134 iterations at lengths 1.26 and 1.00; now both reach the same KKT point
    assert batch0["optimal"] and one["optimal"], (batch0["segment_status"], one["segment_status"])
    np.testing.assert_allclose(batch0["length"], one["length"], rtol=1e-6)
    np.testing.assert_allclose(np.loadtxt(skill / "batch" / "query0.csv", delimiter=",", skiprows=1),
                               np.loadtxt(skill / "one.csv", delimiter=",", skiprows=1), atol=1e-6)
