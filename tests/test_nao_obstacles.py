"""Obstacles a 16 cm foot can really avoid (skillgeo.robots.nao.leg_obstacles): the leg geometry in
frame S against MuJoCo, the placement hit by an unconstrained swing and cleared in task space by the
leg's geometry (fast, no MJX); the MuJoCo scene with colliding obstacles (slow)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from skillgeo.robots.nao import data as nd
from skillgeo.robots.nao import leg_geometry as lg
from skillgeo.robots.nao import leg_obstacles as lo
from skillgeo.robots.nao import skills as sk
from skillgeo.robots.nao import steps as st
from skillgeo.robots.nao.model import packaged_model

N_SWING = 8  # via points of the test swing (the data has 12 per phase)


@pytest.fixture(scope="module")
def swing_model():
    cfg = nd.NaoDataConfig(seed=3, n_traj_per_leg=12, points_per_phase=12, apex=(0.015, 0.04), oversample=2.5,
                           playback=False)
    ds, _ = nd.generate(cfg, progress=False)
    s = sk.skill_samples(ds["left"], "swing")
    model, _, _ = sk.learn_skill(s, 4, 20, key=jax.random.key(0), restarts=2)
    return model


@pytest.fixture(scope="module")
def outward_swing():
    """A left swing (data IK, not in the training set) that moves the foot out: [1, N_SWING, 11]."""
    sup = np.array([[0.0, -0.05]])
    tgt = st.step_targets(np.zeros(1, int), np.array([[-0.055, 0.041]]), np.array([[0.055, 0.054]]),
                          np.full(1, 0.016), sup, N_SWING)
    sol = st.solve_jax(tgt)
    return sk.leg_vector(np.asarray(sol.qpos)[:, :N_SWING])


def test_leg_geometry_matches_mujoco():
    m = packaged_model()
    d = mujoco.MjData(m)
    q = jnp.asarray(np.random.default_rng(1).normal(0, 0.15, 11))
    for leg in (0, 1):
        d.qpos[:] = np.asarray(sk.leg_to_qpos(q, leg, jnp.zeros(2)))
        mujoco.mj_kinematics(m, d)
        sup = d.site("r_sole" if leg == 0 else "l_sole")
        R, p = sup.xmat.reshape(3, 3), sup.xpos
        ca, cb, cr, bp, br, bh = (np.asarray(a) for a in lg.leg_geometry_S(q, leg))
        for i, name in enumerate(lg.LEG_GEOMS[:4]):
            g = d.geom(name)
            ax = g.xmat.reshape(3, 3)[:, 2] * m.geom(name).size[1]
            np.testing.assert_allclose(R.T @ (g.xpos - ax - p), ca[i], atol=1e-12)
            np.testing.assert_allclose(R.T @ (g.xpos + ax - p), cb[i], atol=1e-12)
            assert cr[i] == m.geom(name).size[0]
        for i, name in enumerate(lg.LEG_GEOMS[4:]):
            g = d.geom(name)
            np.testing.assert_allclose(R.T @ (g.xpos - p), bp[i], atol=1e-12)
            np.testing.assert_allclose(R.T @ g.xmat.reshape(3, 3), br[i], atol=1e-12)
            np.testing.assert_allclose(m.geom(name).size, bh[i])


def test_distances_match_mujoco():
    """Leg-obstacle distances (capsule-capsule, capsule-box, box-box) against mj_geomDistance."""
    from skillgeo.robots.nao import scene

    q = jnp.asarray(np.random.default_rng(2).normal(0, 0.1, 11)).at[2].add(-0.35).at[3].add(0.7).at[4].add(-0.35)
    caps = np.stack([lg.post(0.02, 0.16, 0.004, 0.2)])
    boxes = np.stack([lg.floor_box(0.11, 0.19, 0.0, 0.05, 0.025)])
    dc = np.asarray(lg.obstacle_distances(q, 0, caps))[:, 0]
    db = np.asarray(lg.box_obstacle_distances(q, 0, boxes))[:, 0]
    sup = np.array([0.0, -0.05])
    cw, bw = scene.to_world(caps, boxes, sup)
    m = scene.scene_model(cw, bw)
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(sk.leg_to_qpos(q, 0, jnp.asarray(sup)))
    mujoco.mj_kinematics(m, d)
    for i, name in enumerate(lg.LEG_GEOMS):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        for o, ref in (("obstacle0", dc[i]), ("obstacle1", db[i])):
            true = mujoco.mj_geomDistance(m, d, g, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, o), 1.0, None)
            assert abs(true - ref) < 1e-6, (name, o, true, ref)


@pytest.mark.slow  # about 2 minutes on 2 cores (task-space solves with the KKT certificate); the default run of
# configs/nao_obstacle.yaml and tests/test_task_space.py cover the solver
def test_placement_hit_without_avoidance_cleared_in_task_space(swing_model, outward_swing):
    swing = outward_swing
    ob = lo.place_obstacles(swing, 0)
    c0 = lo.leg_clearance(jnp.asarray(swing), 0, ob)[0]
    assert min(c0[0], c0[-1]) >= 0.0035  # the start and goal stances are clear (gap 4 mm)
    assert c0.min() < -0.003  # the unconstrained swing runs into an obstacle
    res = lo.avoid_task_space(swing_model, 0, swing, ob, margin=0.003, max_iter=200)
    assert float(res.min_constraint[0]) >= 0.0, int(res.status[0])
    ct = lo.leg_clearance(res.path, 0, ob)[0]
    assert ct.min() >= 0.003 - 1e-6
    np.testing.assert_allclose(np.asarray(res.path)[0, [0, -1]], swing[0, [0, -1]])


@pytest.mark.slow
def test_scene_contacts_unconstrained_not_task_space(swing_model, outward_swing):
    """C MuJoCo with the post as a colliding geom: the unconstrained swing touches it, the task-space
    swing touches nothing and stands."""
    from skillgeo.robots import nao
    from skillgeo.robots.nao import scene

    swing = outward_swing
    ob = lo.place_obstacles(swing, 0)
    res = lo.avoid_task_space(swing_model, 0, swing, ob, margin=0.003, max_iter=300)
    sup = np.array([0.0, -0.05])
    cw, bw = scene.to_world(ob.capsules[0], ob.boxes[0], sup)
    model = scene.scene_model(cw, bw)
    goal = np.asarray(sk.swing_sole_rel(jnp.asarray(swing[0, -1]), 0))[:2] + sup
    out = {}
    for name, path in (("unconstrained", swing[0]), ("task", np.asarray(res.path)[0])):
        qpos = np.asarray(jax.vmap(lambda q: sk.leg_to_qpos(q, 0, jnp.asarray(sup)))(jnp.asarray(path)))
        out[name] = scene.play_cpu(model, qpos[0], nao.ctrl_from_qpos(qpos), 0, goal)
    assert out["unconstrained"]["contact_steps"] > 0
    assert out["task"]["contact_steps"] == 0 and out["task"]["min_distance"] > 0 and out["task"]["stable"]


@pytest.fixture(scope="module")
def data_step():
    """A data-IK left step (swing then weight shift, N_SWING poses each) that moves the foot out: qpos
    [2 N_SWING, 33], its world goal [2]."""
    sup = np.array([[0.0, -0.05]])
    goal = np.array([[0.055, 0.054]])
    tgt = st.step_targets(np.zeros(1, int), np.array([[-0.055, 0.041]]), goal, np.full(1, 0.016), sup, N_SWING)
    return np.asarray(st.solve_jax(tgt, dtype=jnp.float64).qpos)[0], goal[0]


def test_feedforward_swing_tracks_the_plan(data_step):
    """Static feed-forward targets (gravity + the support wrench over kp): the swing sole follows the
    plan within 5 mm in C MuJoCo on this coarse 8-pose swing (about 1 mm at 12-16 poses) and lands within
    3 mm; the plain targets let it sag about a centimetre."""
    from skillgeo.robots import nao
    from skillgeo.robots.nao import feedforward as ff
    from skillgeo.robots.nao import scene

    q, goal = data_step
    m = scene.scene_model(np.zeros((0, 7)))
    d = mujoco.MjData(m)
    plan = []
    for qq in q[:N_SWING]:
        d.qpos[:] = qq
        mujoco.mj_kinematics(m, d)
        plan.append(d.site("l_sole").xpos.copy())
    sups = ["r"] * N_SWING + ["lr"] * N_SWING
    dev = {}
    for name, tg in (("plain", nao.ctrl_from_qpos(q)), ("ff", ff.feedforward_targets(m, q, sups))):
        r = scene.play_cpu(m, q[0], tg, 0, goal, rows_per_segment=5)
        assert r["stable"]
        dev[name] = (np.abs(r["sole_rows"][np.arange(N_SWING) * 5] - np.array(plan)).max(), r["foot_error"])
    assert dev["ff"][0] < 0.005 and dev["ff"][1] < 0.003, dev
    assert dev["plain"][0] > 0.008 and dev["plain"][0] > 2 * dev["ff"][0], dev


@pytest.mark.slow  # the MJX compile: about 2 minutes on 2 cores
def test_mjx_scene_contacts_agree_with_cpu(data_step):
    """The obstacle scene in MJX (obstacles moved per case) and in C MuJoCo: the same contacts,
    stability and foot error for a swing that runs into the post and one whose post is moved away."""
    from skillgeo.robots.nao import feedforward as ff
    from skillgeo.robots.nao import scene, scene_mjx
    from skillgeo.robots.nao.rollout import RolloutOptions

    q, goal = data_step
    sup = np.array([0.0, -0.05])
    ob = lo.place_obstacles(sk.leg_vector(q[None, :N_SWING]), 0)
    cw, _ = scene.to_world(ob.capsules[0], ob.boxes[0], sup)
    far = cw + np.r_[0.0, 0.3, 0.0, 0.0, 0.3, 0.0, 0.0]
    m = scene.scene_model(cw)
    tg = ff.feedforward_targets(m, q, ["r"] * N_SWING + ["lr"] * N_SWING)
    pos = np.stack([0.5 * (c[:, :3] + c[:, 3:6]) for c in (cw, far)])
    o = scene_mjx.rollout_obstacles(m, np.stack([q[0]] * 2), np.stack([tg] * 2), np.zeros(2, int), np.stack([goal] * 2),
                                    pos, RolloutOptions(rows_per_segment=5))
    for k, c in enumerate((cw, far)):
        r = scene.play_cpu(scene.scene_model(c), q[0], tg, 0, goal, rows_per_segment=5)
        assert bool(o["stable"][k]) == r["stable"]
        assert (o["contact_steps"][k] > 0) == (r["contact_steps"] > 0), (k, o["contact_steps"][k], r["contact_steps"])
        assert abs(o["foot_error"][k] - r["foot_error"]) < 1e-3
    assert o["contact_steps"][0] > 0 and o["contact_steps"][1] == 0


def test_obstacle_draws_repeat_until_enough_cases_generate(monkeypatch):
    """`obstacle_rounds`: drawn steps whose generation is refused are replaced by further draws of the
    same size (one compiled generator), until n_obstacle cases generate or the rounds run out; one
    round is the plain draw.  The generator is a stand-in with scripted statuses."""
    import dataclasses

    from skillgeo.experiments.nao_walk.config import NaoWalkConfig
    from skillgeo.experiments.nao_walk.obstacle_scene import draw_steps
    from skillgeo.robots.nao import generate as gen

    script = iter([[0, 6, 6, 0], [6, 0, 6, 0], [0, 0, 0, 0]])
    sizes = []

    def fake(skills, leg, s, g, opts=None):
        sizes.append(len(s))
        st_ = jnp.asarray(next(script), jnp.int32)
        return gen.StepBatch(*([st_] * 12))

    monkeypatch.setattr(gen, "generate_steps", fake)
    cfg = dataclasses.replace(NaoWalkConfig(), n_obstacle=4, obstacle_rounds=3)
    s, g, b = draw_steps(cfg, None, 0, None, np.random.default_rng(0))
    assert sizes == [4, 4] and s.shape == (8, 2) and g.shape == (8, 2)  # 2 + 2 cases: a third draw not needed
    np.testing.assert_array_equal(np.asarray(b.status), [0, 6, 6, 0, 6, 0, 6, 0])
    rng = np.random.default_rng(0)  # the same rng, continued: the same targets as two plain draws
    np.testing.assert_array_equal(s, np.concatenate([lo.obstacle_steps(4, rng)[0] for _ in range(2)]))
    script = iter([[6, 6, 6, 0]])
    sizes.clear()
    s, _, b = draw_steps(dataclasses.replace(cfg, obstacle_rounds=1), None, 0, None, np.random.default_rng(0))
    assert sizes == [4] and len(s) == 4  # one round: the plain draw, whatever generates
