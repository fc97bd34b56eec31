"""Nao skill manifolds, step generation, obstacle avoidance and MJX validation (issue 6).

Shared, module-scoped fixtures keep the compiles (fit, the fused step program, the MJX scan) to one
each; the persistent compilation cache of conftest.py makes re-runs much faster.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skillgeo as sg
from skillgeo.manifold import select
from skillgeo.robots import nao
from skillgeo.robots.nao import data as nd
from skillgeo.robots.nao import generate as gen
from skillgeo.robots.nao import obstacles as obs
from skillgeo.robots.nao import skills as sk

# one xdist worker runs this file, so its module fixtures (the fused step program: ~90 s cold) are built once
pytestmark = pytest.mark.xdist_group("nao_walk")

ROOT = Path(__file__).resolve().parents[1]
ROPTS = dict(rows_per_segment=3, n_substeps=10, settle_steps=150)


@pytest.fixture(scope="module")
def left_data():
    cfg = nd.NaoDataConfig(seed=3, n_traj_per_leg=12, points_per_phase=12, apex=(0.015, 0.04), oversample=2.5,
                           playback=False)
    ds, _ = nd.generate(cfg, progress=False)
    return ds["left"]


@pytest.fixture(scope="module")
def left_skills(left_data):
    models, info = {}, {}
    for i, kind in enumerate(("swing", "shift")):
        s = sk.skill_samples(left_data, kind)
        models[f"{kind}_left"], info[f"{kind}_left"], _ = sk.learn_skill(s, 4, 20, key=jax.random.key(i), restarts=4)
    return sk.SkillSet(models, info)


OPTS = gen.StepOptions(n_swing=12, n_shift=10, lift_iter=100)


@pytest.fixture(scope="module")
def two_steps(left_skills):
    start = np.array([[-0.03, 0.10], [-0.05, 0.095]])
    goal = np.array([[0.03, 0.10], [0.05, 0.10]])
    return gen.generate_steps(left_skills, 0, start, goal, opts=OPTS), start, goal


def test_step_status_is_success_only_when_every_stage_is():
    """A step is SUCCESS only when its three reaches and both paths are (a shift geodesic that ends
    off the manifold fails the step: 4 of 64 random steps did, reported as success before); the first
    failing stage decides, against a plain-Python reading of the rule."""
    import itertools

    codes = [sg.Status.SUCCESS, sg.Status.MAX_ITER, sg.Status.OUTSIDE_SUPPORT, sg.Status.STALLED, sg.Status.OFF_MANIFOLD]
    combos = np.array(list(itertools.product(codes, repeat=5)), np.int32)  # [3125, 5]
    finite = np.arange(len(combos)) % 7 != 0
    status, stage = jax.jit(jax.vmap(gen.step_status))(jnp.asarray(combos), jnp.asarray(finite))
    for row, fin, s, k in zip(combos, finite, np.asarray(status), np.asarray(stage)):
        fails = [i + 1 for i, c in enumerate(row) if (c != 0 if i >= 3 else c in (sg.Status.MAX_ITER, sg.Status.OUTSIDE_SUPPORT))]
        assert k == (fails[0] if fails else 0)
        assert s == (sg.Status.NON_FINITE if not fin else row[fails[0] - 1] if fails else sg.Status.SUCCESS)
    names = gen.outcome_names(gen.StepBatch(*([None] * 2), status, stage, *([None] * 8)))
    assert set(names) <= set(gen.OUTCOMES) and "shift path off manifold" in gen.OUTCOMES


def test_leg_chart_roundtrip_and_base(left_data):
    q = left_data.qpos[0, 3]
    q11 = sk.leg_vector(q)
    assert q11.shape == (11,)
    assert np.allclose(np.asarray(sk.leg12(q11)), q[nao.LEG_QPOS_IDX])
    sup = left_data.support_pos[0, :2]
    qp = np.asarray(sk.leg_to_qpos(jnp.asarray(q11), 0, jnp.asarray(sup)))
    from skillgeo.robots.nao.kinematics import forward_kinematics

    fk = forward_kinematics(qp)
    assert np.allclose(np.asarray(fk.r_sole_pos), [*sup, 0.0], atol=1e-9)
    assert np.allclose(np.asarray(fk.r_sole_rot), np.eye(3), atol=1e-9)
    assert np.allclose(np.asarray(fk.l_sole_pos), left_data.swing_target[0, 3], atol=2e-4)


def test_manifold_fit_small(left_skills, left_data):
    m = left_skills.models["swing_left"]
    assert m.ambient_dim == 11 and m.dim == 4
    assert left_skills.info["swing_left"]["fit_residual"] < 1e-2
    s = sk.skill_samples(left_data, "swing")
    assert select.heldout_residual(m, s["X"], select.temporal_edges(s["traj"])) < 0.05


def test_reach_hits_goal(left_skills):
    m = left_skills.swing(0)
    tasks = np.asarray(jax.vmap(sk.swing_task_left)(m.samples))
    x = np.array([0.04, 0.1, 0.0])
    q0 = np.asarray(m.samples)[np.argmin(((tasks - x) ** 2).sum(1))]
    r = sg.reach(m, q0, sk.swing_task_left, x, tol=1e-4)
    assert int(r.status) == 0 and float(r.residual) <= 1e-4
    far = sg.reach(m, q0, sk.swing_task_left, np.array([0.4, 0.1, 0.0]), tol=1e-4)
    assert int(far.status) != 0  # a goal far outside the data gets a status


def test_batched_step_generation(two_steps, left_skills):
    b, start, goal = two_steps
    assert b.qpos.shape == (2, OPTS.n_swing + OPTS.n_shift - 1, 33)
    assert np.all(np.asarray(b.status) == 0)
    sole = np.asarray(b.sole)
    assert np.allclose(sole[:, 0, :2], start, atol=5e-4) and np.allclose(sole[:, -1, :2], goal, atol=1e-3)
    assert np.all(sole[:, : OPTS.n_swing, 2].max(1) > 0.01)  # the foot is lifted
    with pytest.raises(ValueError, match="goal"):
        gen.generate_steps(left_skills, 0, start, goal[:1])
    with pytest.raises(ValueError, match="swing_leg"):
        gen.generate_steps(left_skills, 2, start, goal)


def test_obstacle_avoidance_clears_ball(left_skills, two_steps):
    b, _, _ = two_steps
    sole = np.asarray(b.sole)[:, : OPTS.n_swing]
    centre = sole[:, OPTS.n_swing // 2].copy()
    centre[:, 2] -= 0.006
    radius = np.full(2, 0.012)
    d0 = np.linalg.norm(sole - centre[:, None], axis=-1).min(1) - radius
    assert np.all(d0 < 0)
    paths, clear = obs.avoid_task_space(left_skills, 0, b, centre, radius, margin=0.005, opts=OPTS)
    assert np.all(np.asarray(clear) > 0.004)
    new = np.asarray(gen.sole_paths(paths, 0))
    assert np.all(new[:, :, 2].max(1) > sole[:, :, 2].max(1))  # goes over: higher apex
    assert np.allclose(new[:, [0, -1]], sole[:, [0, -1]], atol=1e-9)


_CHOLESKY_SCRIPT = textwrap.dedent("""
    import jax
    jax.config.update("jax_platforms", "cpu")
    import skillgeo.robots.nao.rollout  # noqa: F401  (importing changes nothing process-wide)
    from skillgeo.sim import jax_compat, use_xla_cholesky_on_cpu
    before = (jax_compat.xla_cholesky_on_cpu_in_use(), jax_compat.cpu_cholesky_uses_lapack())
    ok = use_xla_cholesky_on_cpu()
    print("RESULT", before, ok, jax_compat.xla_cholesky_on_cpu_in_use(), jax_compat.cpu_cholesky_uses_lapack())
    back = jax_compat.restore_lapack_cholesky_on_cpu()
    print("RESTORED", back, jax_compat.xla_cholesky_on_cpu_in_use(), jax_compat.cpu_cholesky_uses_lapack())
""")


def test_cholesky_workaround_is_explicit_opt_in():
    r = subprocess.run([sys.executable, "-c", _CHOLESKY_SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=120)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, r.stdout[-2000:] + r.stderr[-2000:]
    # before the call: LAPACK's custom call; after it: XLA's own lowering
    assert line[0] == "RESULT (False, True) True True False", line[0]
    # and undone (the test suite's conftest does so after each test): LAPACK's lowering again
    assert "RESTORED True False True" in r.stdout, r.stdout[-2000:]


@pytest.mark.timeout(400)
def test_mjx_rollout_agrees_with_cpu(two_steps):
    from skillgeo.robots.nao import rollout as ro
    from skillgeo.status import Status

    b, _, goal = two_steps
    q = np.asarray(b.qpos)
    tg = np.asarray(nao.ctrl_from_qpos(jnp.asarray(q)))
    np.testing.assert_array_equal(tg, nao.ctrl_from_qpos(q))  # the JAX and numpy paths agree
    gw = goal + gen.default_support_xy(0)
    mx, m = ro.make_mjx_model()
    opts = ro.RolloutOptions(**ROPTS)
    out = ro.rollout_batch(mx, m, q[:, 0], tg, [0, 0], gw, opts=opts)
    c = ro.cpu_outcomes(m, q[:, 0], tg, [0, 0], gw, opts)
    assert np.array_equal(np.asarray(out.stable), c["stable"])
    assert np.allclose(np.asarray(out.foot_error), c["foot_error"], atol=1e-4)
    st = np.asarray(out.status)
    np.testing.assert_array_equal(st == Status.SUCCESS, np.asarray(out.stable))
    np.testing.assert_array_equal(st == Status.FELL, np.asarray(out.fell) & np.asarray(out.finite))
    # NaN state -> outcome (status NON_FINITE), not a crash; same shapes: no recompile
    q0 = q[:, 0].copy()
    q0[1, 10] = np.nan
    o2 = ro.rollout_batch(mx, m, q0, tg, [0, 0], gw, opts=opts)
    assert list(np.asarray(o2.status)) == [int(st[0]), Status.NON_FINITE]
    assert not bool(np.asarray(o2.stable)[1])
    with pytest.raises(ValueError, match="qpos0"):
        ro.rollout_batch(mx, m, q[:, 0, :5], tg, [0, 0], gw, opts=opts)


_SHARD_SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    from skillgeo.robots import nao
    from skillgeo.robots.nao import rollout as ro
    assert len(jax.devices()) == 4, jax.devices()
    mx, m = ro.make_mjx_model()
    q0 = nao.default_pose()
    B = 6
    rng = np.random.default_rng(0)
    qpos0 = np.tile(q0, (B, 1))
    tg = np.tile(nao.ctrl_from_qpos(q0), (B, 3, 1))
    tg[:, 1:, 2] += rng.uniform(-0.6, 0.6, (B, 1))  # some fall, some stand
    opts = ro.RolloutOptions(rows_per_segment=2, n_substeps=10, settle_steps=100)
    legs = np.zeros(B, int); goal = np.tile([0.0, 0.05], (B, 1))
    a = ro.outcome_dict(ro.rollout_batch(mx, m, qpos0, tg, legs, goal, opts=opts))
    b = ro.outcome_dict(ro.rollout_sharded(mx, m, qpos0, tg, legs, goal, opts=opts))
    same = {k: bool(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")) for k in a}
    close = {k: bool(np.allclose(a[k], b[k], equal_nan=True, atol=1e-12)) for k in a}
    # batch step generation, sharded the same way (skillgeo.sharded)
    import skillgeo as sg
    from skillgeo.robots.nao import data as nd, generate as gen, skills as sk
    ds, _ = nd.generate(nd.NaoDataConfig(seed=3, n_traj_per_leg=8, points_per_phase=10, apex=(0.015, 0.04),
                                         oversample=2.5, playback=False), progress=False)
    models = {}
    for i, kind in enumerate(("swing", "shift")):
        models[f"{kind}_left"] = sk.learn_skill(sk.skill_samples(ds["left"], kind), 4, 12, key=jax.random.key(i),
                                                restarts=2)[0]
    skills = sk.SkillSet(models, {})
    st = np.array([[-0.03, 0.10], [-0.05, 0.095], [-0.02, 0.1], [-0.04, 0.1], [-0.01, 0.1]])
    go = st + np.array([0.06, 0.0])
    o = gen.StepOptions(n_swing=10, n_shift=8, lift_iter=40)
    g1 = gen.generate_steps(skills, 0, st, go, opts=o)
    g2 = sg.sharded(lambda s, g: gen.generate_steps(skills, 0, s, g, opts=o), st, go)
    close["steps_qpos"] = bool(np.allclose(np.asarray(g1.qpos), np.asarray(g2.qpos), atol=1e-9))
    close["steps_status"] = bool(np.array_equal(np.asarray(g1.status), np.asarray(g2.status)))
    print("RESULT" + json.dumps({"same": same, "close": close, "stable": a["stable"].tolist()}))
""")


@pytest.mark.slow
@pytest.mark.timeout(500)
def test_sharded_equals_unsharded():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    env["JAX_COMPILATION_CACHE_DIR"] = str(ROOT / ".jax_cache")
    r = subprocess.run([sys.executable, "-c", _SHARD_SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=480)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, r.stdout[-2000:] + r.stderr[-2000:]
    res = json.loads(line[0][6:])
    assert all(res["close"].values()), res


def _pose_rows():
    q = nao.default_pose()
    return {"a": np.tile(q, (4, 1)), "b": np.tile(q, (4, 1))}


def test_render_step_writes_png_or_skips(tmp_path):
    from skillgeo.robots.nao import plots

    ball = np.array([0.05, 0.05, 0.01, 0.015])
    soles = {k: np.tile([0.0, 0.05, 0.02], (4, 1)) for k in ("a", "b")}
    r = plots.render_step_over_ball(tmp_path / "strip.png", _pose_rows(), ball=ball, soles=soles, n_frames=2)
    if "skipped" in r:  # a machine without offscreen GL: a reason, no file
        assert "no offscreen GL context" in r["skipped"] and not (tmp_path / "strip.png").exists()
    else:
        assert r["backend"] in ("egl", "osmesa") and (r["rows"], r["frames"]) == (2, 2)
        assert (tmp_path / "strip.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_skips_with_reason(tmp_path, monkeypatch):
    from skillgeo.robots.nao import plots
    from skillgeo.sim import render

    r = plots.render_step_over_ball(tmp_path / "x.png", _pose_rows(), n_frames=2, backends=("no-such-gl",))
    assert "no-such-gl" in r["skipped"] and "MUJOCO_GL" in r["skipped"]  # mujoco's own message
    monkeypatch.setattr(render, "try_backend", lambda be, *a: f"{be}: cannot open display")
    r = plots.render_step_over_ball(tmp_path / "x.png", _pose_rows(), n_frames=2)
    assert r["skipped"].startswith("no offscreen GL context") and "egl" in r["skipped"] and "osmesa" in r["skipped"]
    assert not (tmp_path / "x.png").exists()
    assert "skipped" in render.render_strip("<mujoco/>", np.full((1, 2, 3), np.nan), tmp_path / "y.png")


def test_floor_points_below_floor(left_skills, two_steps):
    b, _, _ = two_steps
    fp, ok = obs.floor_points(left_skills, 0, np.asarray(b.leg[:, :OPTS.n_swing]), depths=(0.004, 0.012), n=8)
    assert fp.shape == (2, 16, 11) and ok.mean() > 0.9
    z = np.asarray(gen.sole_paths(jnp.asarray(fp), 0))[..., 2]
    assert np.allclose(z[ok].reshape(-1), np.where(np.arange(16) % 2 == 0, -0.004, -0.012)[None].repeat(2, 0)[ok], atol=1e-3)
    assert np.abs(np.asarray(select.heldout_residual(left_skills.swing(0), fp[0], select.temporal_edges(np.zeros(16, int))))) < 0.05  # on the manifold


def _manifold_3d_in_8d(n_traj=16, n_pts=15, seed=0):
    """Trajectories (straight lines in the chart u in [0, 1]^3) on a curved 3-D surface in R^8, rotated."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.1, 0.9, (n_traj, 1, 3))
    v = rng.normal(size=(n_traj, 1, 3))
    u = a + 0.6 * v / np.linalg.norm(v, axis=-1, keepdims=True) * np.linspace(-0.5, 0.5, n_pts)[None, :, None]
    u = u.reshape(-1, 3)
    f = np.concatenate([u, 0.3 * np.sin(2 * u[:, :1]), 0.3 * np.cos(2 * u[:, 1:2]), 0.2 * u[:, :1] * u[:, 2:],
                        0.2 * u[:, 1:2] ** 2, 0.1 * np.sin(3 * u[:, 2:])], 1)
    Q, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    return dict(X=f @ Q.T, task=u, traj=np.repeat(np.arange(n_traj), n_pts))


@pytest.mark.timeout(300)
def test_cv_dimension_finds_known_dimension():
    s = _manifold_3d_in_8d()
    # dimensions 2-4 about the true one (1 and 5 as well cost two more fits per fold, ~20 s of the default run)
    cv = select.cv_dimension(s, (2, 3, 4), 12, key=jax.random.key(0), n_folds=2, restarts=2)
    assert cv["chosen_dim"] == 3, cv  # the generating dimension, not chosen by us
    e = np.asarray(cv["heldout_error"])
    assert e[0] > 30 * e[1] and e[1] < 5 * e[2]  # the knee: dimension 3 explains all but the fit error
    # the same held-out curve under other prices: free dimensions pick the lowest error, dear ones fewer
    assert select.cv_dimension(s, (2, 3), 12, key=jax.random.key(0), n_folds=2, restarts=2, penalty=3.0)["chosen_dim"] == 2
    with pytest.raises(ValueError, match="floor"):
        select.cv_dimension(s, (2, 3), 12, key=jax.random.key(0), n_folds=2, floor=0.0)
