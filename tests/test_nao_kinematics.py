"""JAX forward kinematics vs C MuJoCo and pytorch-kinematics (float64), gradients vs finite differences."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import skillgeo.robots.nao as nao
from skillgeo.robots.nao.kinematics import make_fk


@pytest.fixture(scope="module", autouse=True)
def x64():
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", prev)


@pytest.fixture(scope="module")
def model():
    return nao.load_model()


@pytest.fixture(scope="module")
def fk(model, x64):
    return make_fk(model)


def random_qpos(model, n, seed=0):
    rng = np.random.default_rng(seed)
    q = np.tile(nao.default_pose(), (n, 1))
    q[:, 7:] = rng.uniform(model.jnt_range[1:, 0], model.jnt_range[1:, 1], (n, 26))
    q[:, :3] += rng.normal(size=(n, 3)) * 0.2
    quat = rng.normal(size=(n, 4))
    q[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return q


def test_fk_matches_mujoco(model, fk):
    q = random_qpos(model, 50)
    res = fk(q)
    assert res.l_sole_pos.dtype == jnp.float64 and res.com.shape == (50, 3)
    d = mujoco.MjData(model)
    err = 0.0
    for i in range(len(q)):
        d.qpos[:] = q[i]
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        for s, p, r in (("l_sole", res.l_sole_pos, res.l_sole_rot), ("r_sole", res.r_sole_pos, res.r_sole_rot),
                        ("torso", res.torso_pos, res.torso_rot), ("pelvis", res.pelvis_pos, None)):
            err = max(err, np.abs(d.site(s).xpos - p[i]).max())
            if r is not None:
                err = max(err, np.abs(d.site(s).xmat.reshape(3, 3) - r[i]).max())
        err = max(err, np.abs(d.subtree_com[1] - res.com[i]).max())
    assert err <= 1e-9


def test_fk_batch_shapes_and_errors(fk):
    q = np.tile(nao.default_pose(), (2, 3, 1))
    res = fk(q)
    assert res.l_sole_rot.shape == (2, 3, 3, 3)
    np.testing.assert_allclose(res.l_sole_pos[..., 2], 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="qpos"):
        fk(np.zeros(7))


def test_fk_matches_pytorch_kinematics(model, fk):
    torch = pytest.importorskip("torch")
    pk = pytest.importorskip("pytorch_kinematics")
    import pytorch_kinematics.mjcf as pkm

    # pk's JOINT_TYPE_MAP is keyed by mujoco enums that do not equal numpy ints: re-key by int.
    pkm.JOINT_TYPE_MAP = {int(k): v for k, v in pkm.JOINT_TYPE_MAP.items()}
    # pk cannot parse free joints: fixed-base variant (torso at the world origin).
    xml = nao.model_xml().replace('<freejoint name="root"/>', "").replace(
        '<body name="torso" pos="0 0 0.333"', '<body name="torso" pos="0 0 0"')
    # MuJoCo normalises joint axes, pk does not: give pk the normalised hip yaw-pitch axes.
    h = repr(float(np.sqrt(0.5)))
    xml = xml.replace("0.707106 -0.707106", f"{h} -{h}").replace("0.707106 0.707106", f"{h} {h}")
    # pk parses frame offsets into float32 Transform3d's (then cast): expect ~4e-8 agreement.
    chain = pk.build_chain_from_mjcf(xml, body="torso").to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    assert sorted(names) == sorted(nao.JOINT_NAMES)
    q = random_qpos(model, 40, seed=1)
    q[:, :3] = 0.0
    q[:, 3:7] = [1.0, 0, 0, 0]
    th = torch.as_tensor(q[:, nao.qpos_indices(names)])
    frames = chain.forward_kinematics(th)
    sole = np.array([0.0, 0.0, -0.04511])
    res = fk(q)
    for frame, p, r in (("l_ankle", res.l_sole_pos, res.l_sole_rot), ("r_ankle", res.r_sole_pos, res.r_sole_rot)):
        m = frames[frame].get_matrix().numpy()
        np.testing.assert_allclose(m[:, :3, :3], r, rtol=0, atol=1e-6)
        np.testing.assert_allclose(m[:, :3, 3] + m[:, :3, :3] @ sole, p, rtol=0, atol=1e-6)


def test_fk_gradient_vs_finite_differences(model, fk):
    q0 = jnp.asarray(random_qpos(model, 1, seed=2)[0])

    @jax.jit
    def f(q):
        r = fk(q)
        return jnp.concatenate([r.l_sole_pos, r.r_sole_rot.ravel(), r.com, r.torso_pos])

    jac = np.asarray(jax.jit(jax.jacfwd(f))(q0))
    eps = 1e-6
    fd = np.stack([(np.asarray(f(q0.at[k].add(eps))) - np.asarray(f(q0.at[k].add(-eps)))) / (2 * eps)
                   for k in range(q0.shape[0])], axis=1)
    np.testing.assert_allclose(jac, fd, atol=1e-7)
