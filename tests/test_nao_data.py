"""Nao stepping data: both solvers agree, constraints hold, dataset format, playback stands."""

import dataclasses

import numpy as np
import pytest

import skillgeo.robots.nao as nao
from skillgeo.robots.nao import data as D
from skillgeo.robots.nao import steps as S
from skillgeo.status import Status

# one xdist worker runs this file: its module fixtures are built once
pytestmark = pytest.mark.xdist_group("nao_data")


@pytest.fixture(scope="module")
def targets():
    cfg = D.NaoDataConfig(points_per_phase=6)
    rng = np.random.default_rng(3)
    left, right = D.sample_steps(cfg, 0, 2, rng), D.sample_steps(cfg, 1, 2, rng)
    return S.StepTargets(*(np.concatenate([a, b]) if i != 4 else a for i, (a, b) in enumerate(zip(left, right))))


@pytest.fixture(scope="module")
def sol_jax(targets):
    return S.solve_jax(targets)


@pytest.fixture(scope="module")
def sol_scipy(targets):
    return S.solve_scipy(S.StepTargets(targets.swing_pos[[0, 2]], targets.com_xy[[0, 2]],
                                       targets.support_pos[[0, 2]], targets.swing_leg[[0, 2]], targets.phase))


def test_targets_shapes_and_profile(targets):
    b, p = 4, 12
    assert targets.swing_pos.shape == (b, p, 3) and targets.com_xy.shape == (b, p, 2)
    np.testing.assert_array_equal(targets.phase, [0] * 6 + [1] * 6)
    z = targets.swing_pos[..., 2]
    assert np.allclose(z[:, [0, 5]], 0) and np.all(z[:, 1:5] > 0) and np.allclose(z[:, 6:], 0)
    # COM over the support sole in the swing phase, ends over the goal sole
    np.testing.assert_allclose(targets.com_xy[:, :6], np.broadcast_to(targets.support_pos[:, None, :2], (b, 6, 2)))
    np.testing.assert_allclose(targets.com_xy[:, -1], targets.swing_pos[:, -1, :2])
    with pytest.raises(ValueError, match="start"):
        S.step_targets([0], np.zeros((2, 2)), np.zeros((1, 2)), [0.02], np.zeros((1, 2)))


def test_jax_solver_constraints(sol_jax, targets):
    assert sol_jax.qpos.shape == (4, 12, nao.NQ)
    assert np.all(sol_jax.status == Status.SUCCESS)
    assert sol_jax.swing_pos_err.max() < 1e-3 and sol_jax.support_pos_err.max() < 1e-3
    assert sol_jax.swing_rot_err.max() < 1.0 and sol_jax.support_rot_err.max() < 1.0
    assert sol_jax.torso_tilt.max() < 1.0 and sol_jax.com_err.max() < 1e-3
    lo, hi = nao.joint_limits(nao.LEG_JOINTS)
    q = sol_jax.qpos[..., nao.LEG_QPOS_IDX]
    assert np.all(q >= lo - 1e-6) and np.all(q <= hi + 1e-6)
    i, j = nao.qpos_indices(["LHipYawPitch", "RHipYawPitch"])
    np.testing.assert_array_equal(sol_jax.qpos[..., i], sol_jax.qpos[..., j])


def test_solvers_reach_same_residuals(sol_jax, sol_scipy):
    jx = S.StepSolution(*(a[[0, 2]] if isinstance(a, np.ndarray) else a for a in sol_jax))
    assert np.all(sol_scipy.status == Status.SUCCESS)
    # constraint residuals both at the solution (float32 JAX vs float64 scipy) and same optimum
    assert jx.residual.max() < 1e-4 and sol_scipy.residual.max() < 1e-4
    np.testing.assert_allclose(jx.cost, sol_scipy.cost, rtol=2e-2, atol=1e-9)
    # the optimum is a flat valley (11 joints, 16 constraints on 17 unknowns, weak 1e-3 regulariser):
    # poses agree closely but not exactly along it
    np.testing.assert_allclose(jx.qpos, sol_scipy.qpos, atol=0.1)
    np.testing.assert_allclose(np.median(np.abs(jx.qpos - sol_scipy.qpos)), 0.0, atol=2e-3)


def test_unreachable_goal_is_reported():
    tg = S.step_targets([0], [[0.0, 0.05]], [[0.3, 0.05]], [0.02], [[0.0, -0.05]], 3)
    sol = S.solve_jax(tg, n_iter=10, n_warm=4)
    assert sol.status[0, -1] == Status.MAX_ITER and sol.swing_pos_err[0, -1] > 0.01


def test_dataset_roundtrip_and_errors(tmp_path, targets, sol_jax):
    ds = D.dataset_from_solution(targets, sol_jax, np.ones(4, bool))
    path = D.save_dataset(tmp_path / "steps.npz", ds)
    back = D.load_dataset(path)
    for f in dataclasses.fields(D.NaoDataset):
        a, b = getattr(ds, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b
    assert back.qpos.shape == (4, 12, 33) and back.model_xml == nao.model_xml()
    m = D.pose_metrics(back)
    assert m["frac_swing_within_1mm"] == 1.0 and m["frac_within_limits"] == 1.0
    assert m["frac_feet_flat_within_1deg"] == 1.0
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ValueError, match="corrupt.npz"):
        D.load_dataset(bad)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, qpos=np.zeros((1, 2, 33)))
    with pytest.raises(ValueError, match="foreign"):
        D.load_dataset(foreign)
    old = tmp_path / "old.npz"
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["version"] = np.int64(0)
    np.savez(old, **d)
    with pytest.raises(ValueError, match="version"):
        D.load_dataset(old)
    with pytest.raises(ValueError, match="dataset"):
        D.save_dataset(tmp_path / "x.npz", {"qpos": 1})


def test_playback_stays_standing(targets, sol_jax):
    ds = D.dataset_from_solution(targets, sol_jax, np.array([True, False, True, False]))
    pb = D.playback(ds)
    assert pb["standing"].all() and pb["standing_fraction"] == 1.0


def test_rollout_cpu_detects_fall():
    from skillgeo.sim.cpu import rollout_cpu

    model = nao.load_model()
    q = nao.default_pose()
    q[3:7] = [np.cos(0.4), np.sin(0.4), 0, 0]  # tilted 46 deg: falls
    q[2] += 0.05
    out = rollout_cpu(model, q, nao.ctrl_from_qpos(q)[None].repeat(20, 0), n_substeps=10, settle_steps=10)
    assert not out["standing"] and out["fell_at"] == 0
    with pytest.raises(ValueError, match="ctrl_seq"):
        rollout_cpu(model, q, np.zeros((3, 2)))


def test_config_validation():
    with pytest.raises(ValueError, match="solver"):
        D.NaoDataConfig(solver="newton")
    with pytest.raises(ValueError, match="step_length"):
        D.NaoDataConfig(step_length=(0.1, 0.0))


def test_generate_small():
    cfg = D.NaoDataConfig(n_traj_per_leg=2, points_per_phase=4, oversample=1.5, playback=False)
    ds, m = D.generate(cfg, progress=False)
    assert set(ds) == {"left", "right"}
    assert ds["left"].n_traj == 2 and np.all(ds["left"].swing_leg == 0) and np.all(ds["right"].swing_leg == 1)
    assert ds["right"].qpos.shape == (2, 8, 33) and m["left"]["frac_within_limits"] == 1.0


def test_plot_swing_trajectories(tmp_path, targets, sol_jax):
    from skillgeo.robots.nao.plots import plot_swing_trajectories

    ds = D.dataset_from_solution(targets, sol_jax, np.ones(4, bool))
    out = plot_swing_trajectories({"both": ds}, tmp_path / "fig.png", use_fk=False)
    assert out.exists() and out.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="datasets"):
        plot_swing_trajectories([1], tmp_path / "x.png")
