"""skillgeo.sim.rotations against scipy.spatial.transform.Rotation (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from skillgeo.sim import rotations as rot


@pytest.fixture(scope="module", autouse=True)
def x64():
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", prev)


def _rotvecs(n=64, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    ang = rng.uniform(0.0, 3.1, n)  # below pi: unique axis
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * ang[:, None]
    return np.concatenate([v, [[0.0, 0.0, 0.0], [1e-8, 0.0, 0.0], [0.0, 0.0, 3.14]]])


def _wxyz(r: Rotation):
    q = r.as_quat()  # x, y, z, w
    return np.concatenate([q[..., 3:], q[..., :3]], -1)


def test_quat_to_mat_and_back():
    v = _rotvecs()
    r = Rotation.from_rotvec(v)
    q = _wxyz(r)
    np.testing.assert_allclose(np.asarray(rot.quat_to_mat(jnp.asarray(q))), r.as_matrix(), atol=1e-14)
    for k in range(len(v)):
        qk = np.asarray(rot.mat_to_quat(jnp.asarray(r[k].as_matrix())))
        ref = q[k] * np.sign(q[k, 0] if q[k, 0] != 0 else 1.0)
        np.testing.assert_allclose(qk, ref, atol=1e-12)
        assert qk[0] >= 0


def test_rotvec_and_axis_angle():
    for v in _rotvecs(16, seed=1):
        r = Rotation.from_rotvec(v)
        np.testing.assert_allclose(np.asarray(rot.rotvec_to_quat(jnp.asarray(v))), _wxyz(r), atol=1e-12)
        ang = np.linalg.norm(v)
        if ang > 0:
            axis = v / ang
            np.testing.assert_allclose(np.asarray(rot.axis_angle_to_mat(axis, jnp.asarray(ang))), r.as_matrix(),
                                       atol=1e-12)
        m = r.as_matrix()
        np.testing.assert_allclose(np.asarray(rot.vee_skew(jnp.asarray(m))), np.sin(ang) * v / max(ang, 1e-300),
                                   atol=1e-12)
        for a in (m, jnp.asarray(m)):  # numpy and JAX paths
            assert float(rot.rotation_angle_deg(a)) == pytest.approx(np.degrees(r.magnitude()), abs=1e-5)
    # rotvec_to_quat is smooth at 0 (its small-angle branch): a finite gradient
    g = jax.jacfwd(rot.rotvec_to_quat)(jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(g), np.vstack([np.zeros(3), 0.5 * np.eye(3)]), atol=1e-12)


def test_tilt_and_rpy():
    rng = np.random.default_rng(2)
    for _ in range(16):
        r = Rotation.from_rotvec(rng.normal(size=3))
        q = _wxyz(r)
        ref = np.degrees(np.arccos(np.clip(r.as_matrix()[2, 2], -1, 1)))
        t_np = rot.tilt_deg(3.0 * q)  # normalised inside
        t_jx = rot.tilt_deg(jnp.asarray(3.0 * q))
        assert isinstance(t_np, np.floating) and isinstance(t_jx, jax.Array)
        assert float(t_np) == pytest.approx(ref, abs=1e-6) and float(t_jx) == pytest.approx(ref, abs=1e-6)
        rpy = rng.uniform(-np.pi, np.pi, 3)
        np.testing.assert_allclose(rot.rpy_to_mat(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14)
