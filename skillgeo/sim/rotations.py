"""Rotation maths in MuJoCo's conventions (quaternions ``(w, x, y, z)``, matrices act on column vectors).

One module for every rotation formula of skillgeo (robot kinematics, IK residuals, rollout
outcomes); tested against ``scipy.spatial.transform.Rotation`` in tests/test_rotations.py.
JAX functions are pure ``jax.numpy`` (jit/vmap/grad); the ``xp``-generic ones (:func:`tilt_deg`,
:func:`rotation_angle_deg`) use numpy for numpy inputs (float64, as C MuJoCo) and jax.numpy for
JAX arrays and tracers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["quat_to_mat", "axis_angle_to_mat", "rotvec_to_quat", "mat_to_quat", "vee_skew",
           "rotation_angle_deg", "tilt_deg", "rpy_to_mat"]


def _xp(a):
    return jnp if isinstance(a, jax.Array) else np


def quat_to_mat(q: jax.Array) -> jax.Array:
    """Rotation matrix ``[..., 3, 3]`` of a unit quaternion ``q [..., 4]`` (w, x, y, z)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def axis_angle_to_mat(axis: np.ndarray, angle: jax.Array) -> jax.Array:
    """Rodrigues: ``R = I + sin(t) K + (1 - cos(t)) K^2`` ``[3, 3]`` for a unit ``axis [3]`` (numpy,
    static) and a scalar ``angle`` (JAX)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def rotvec_to_quat(v: jax.Array) -> jax.Array:
    """Unit quaternion ``[4]`` (w, x, y, z) of a rotation vector ``v [3]`` (smooth at 0)."""
    th2 = v @ v
    small = th2 < 1e-12
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    s = jnp.where(small, 0.5 - th2 / 48.0, jnp.sin(th / 2) / th)
    c = jnp.where(small, 1.0 - th2 / 8.0, jnp.cos(th / 2))
    return jnp.concatenate([c[None], s * v])


def mat_to_quat(r: jax.Array) -> jax.Array:
    """Unit quaternion ``[4]`` (w, x, y, z; ``w >= 0``) of a rotation matrix ``r [3, 3]`` (Shepperd's
    four branches)."""
    tr = jnp.trace(r)
    cands = jnp.stack([
        jnp.stack([1 + tr, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]),
        jnp.stack([r[2, 1] - r[1, 2], 1 + 2 * r[0, 0] - tr, r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]]),
        jnp.stack([r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1 + 2 * r[1, 1] - tr, r[1, 2] + r[2, 1]]),
        jnp.stack([r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1 + 2 * r[2, 2] - tr]),
    ])
    k = jnp.argmax(jnp.stack([tr, r[0, 0], r[1, 1], r[2, 2]]))
    qv = cands[k]
    qv = qv / jnp.linalg.norm(qv)
    return qv * jnp.where(qv[0] < 0, -1.0, 1.0)


def vee_skew(r: jax.Array) -> jax.Array:
    """``vee((R - R^T) / 2)`` ``[3]`` of ``r [3, 3]``: ``sin(angle) * axis`` for a rotation (zero iff
    ``R = I`` for angles below pi)."""
    return 0.5 * jnp.stack([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])


def rotation_angle_deg(r):
    """Rotation angle (deg) ``[]`` of a rotation matrix ``r [3, 3]``: ``arccos((tr R - 1) / 2)``."""
    xp = _xp(r)
    c = xp.clip((xp.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    return xp.degrees(xp.arccos(c))


def tilt_deg(quat):
    """Angle (deg) ``[]`` between the body z axis and world z for a quaternion ``quat [4]`` (w, x, y, z;
    normalised here).  The fall criterion of the CPU and MJX rollouts."""
    xp = _xp(quat)
    q = quat / xp.maximum(xp.linalg.norm(quat), 1e-30)
    c = xp.clip(1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2), -1.0, 1.0)
    return xp.degrees(xp.arccos(c))


def rpy_to_mat(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw ``[3]`` -> ``Rz(yaw) Ry(pitch) Rx(roll)`` ``[3, 3]`` (numpy)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx
