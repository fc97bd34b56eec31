"""Forward kinematics of the Nao in pure JAX, built from the compiled ``MjModel``'s body frames.

For body ``b`` with parent ``p`` (MuJoCo's convention, hinge anchors ``jnt_pos``):

    R_b = R_p Rot(body_quat_b),   x_b = x_p + R_p body_pos_b
    hinge j of b:  a = x_b + R_b jnt_pos_j;  R_b <- R_b Rot(axis_j, q_j);  x_b = a - R_b jnt_pos_j
    free joint:    x_b = qpos[0:3],  R_b = Rot(qpos[3:7] / |qpos[3:7]|)

Sites: ``x_s = x_b + R_b site_pos``, ``R_s = R_b Rot(site_quat)``.
Centre of mass: ``c = sum_b m_b (x_b + R_b ipos_b) / sum_b m_b`` (= ``subtree_com`` of the root).

This unrolled chain (28 bodies) compiles in about a second, much faster than ``mjx.kinematics``,
and equals C MuJoCo's ``mj_kinematics`` to float64 round-off (see tests/test_nao_kinematics.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from skillgeo._jit import jit


_FREE = int(mujoco.mjtJoint.mjJNT_FREE)  # mujoco enums do not compare equal to numpy ints
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)


class FKResult(NamedTuple):
    """Frames in world coordinates; leading batch dims ``[...]`` follow ``qpos``."""

    torso_pos: jax.Array  # [..., 3]
    torso_rot: jax.Array  # [..., 3, 3] (columns: torso axes in world)
    l_sole_pos: jax.Array  # [..., 3]
    l_sole_rot: jax.Array  # [..., 3, 3]
    r_sole_pos: jax.Array  # [..., 3]
    r_sole_rot: jax.Array  # [..., 3, 3]
    com: jax.Array  # [..., 3]
    pelvis_pos: jax.Array  # [..., 3] (pelvis site: torso frame at hip height)


@dataclass(frozen=True)
class KinematicTree:
    """Static (numpy) description of the kinematic tree taken from an ``MjModel``.

    Arrays per body ``[nbody]`` (body 0 = world): parent, pos [nbody, 3], quat [nbody, 4],
    mass, ipos [nbody, 3]; per body a tuple of joint ids; per joint type, qposadr,
    axis [njnt, 3], anchor pos [njnt, 3]; site ids of torso, l_sole, r_sole, pelvis.
    """

    nq: int
    parent: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    mass: np.ndarray
    ipos: np.ndarray
    body_joints: tuple
    jnt_type: np.ndarray
    jnt_qposadr: np.ndarray
    jnt_axis: np.ndarray
    jnt_pos: np.ndarray
    site_body: np.ndarray
    site_pos: np.ndarray
    site_quat: np.ndarray
    sites: tuple  # (torso, l_sole, r_sole, pelvis) site ids


def kinematic_tree(model: mujoco.MjModel) -> KinematicTree:
    """Extract the kinematic tree of ``model`` (needs sites torso, l_sole, r_sole, pelvis)."""
    body_joints = []
    for b in range(model.nbody):
        start, n = model.body_jntadr[b], model.body_jntnum[b]
        body_joints.append(tuple(range(start, start + n)) if n > 0 else ())
    sites = []
    for name in ("torso", "l_sole", "r_sole", "pelvis"):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        if sid < 0:
            raise ValueError(f"model: missing site {name!r}")
        sites.append(sid)
    for t in model.jnt_type:
        if int(t) not in (_FREE, _HINGE):
            raise ValueError("model: only free and hinge joints are supported")
    return KinematicTree(
        nq=int(model.nq), parent=model.body_parentid.copy(), pos=model.body_pos.copy(),
        quat=model.body_quat.copy(), mass=model.body_mass.copy(), ipos=model.body_ipos.copy(),
        body_joints=tuple(body_joints), jnt_type=model.jnt_type.copy(),
        jnt_qposadr=model.jnt_qposadr.copy(), jnt_axis=model.jnt_axis.copy(),
        jnt_pos=model.jnt_pos.copy(), site_body=model.site_bodyid.copy(),
        site_pos=model.site_pos.copy(), site_quat=model.site_quat.copy(), sites=tuple(sites),
    )


def quat_to_mat(q: jax.Array) -> jax.Array:
    """Rotation matrix ``[..., 3, 3]`` of a unit quaternion ``q [..., 4]`` (w, x, y, z)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def axis_angle_to_mat(axis: np.ndarray, angle: jax.Array) -> jax.Array:
    """Rodrigues: ``R = I + sin(t) K + (1 - cos(t)) K^2`` for a unit ``axis [3]``, scalar angle."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def body_frames(tree: KinematicTree, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World positions ``[nbody, 3]`` and rotations ``[nbody, 3, 3]`` of all bodies for ``qpos [nq]``."""
    dtype = qpos.dtype
    xpos = [jnp.zeros(3, dtype)]
    xmat = [jnp.eye(3, dtype=dtype)]
    for b in range(1, len(tree.parent)):
        p = tree.parent[b]
        x = xpos[p] + xmat[p] @ jnp.asarray(tree.pos[b], dtype)
        r = xmat[p] @ quat_to_mat(jnp.asarray(tree.quat[b], dtype))
        for j in tree.body_joints[b]:
            adr = tree.jnt_qposadr[j]
            if int(tree.jnt_type[j]) == _FREE:
                x = qpos[adr:adr + 3]
                quat = qpos[adr + 3:adr + 7]
                r = quat_to_mat(quat / jnp.linalg.norm(quat))
            else:
                jp = jnp.asarray(tree.jnt_pos[j], dtype)
                anchor = x + r @ jp
                r = r @ axis_angle_to_mat(tree.jnt_axis[j], qpos[adr]).astype(dtype)
                x = anchor - r @ jp
        xpos.append(x)
        xmat.append(r)
    return jnp.stack(xpos), jnp.stack(xmat)


def fk_single(tree: KinematicTree, qpos: jax.Array) -> FKResult:
    """Un-jitted FK of one configuration ``qpos [nq]`` (helper; see :func:`make_fk`)."""
    xpos, xmat = body_frames(tree, qpos)
    out = []
    for sid in tree.sites:
        b = tree.site_body[sid]
        out.append((xpos[b] + xmat[b] @ jnp.asarray(tree.site_pos[sid], qpos.dtype),
                    xmat[b] @ quat_to_mat(jnp.asarray(tree.site_quat[sid], qpos.dtype))))
    mass = jnp.asarray(tree.mass, qpos.dtype)
    ipos_w = xpos + jnp.einsum("bij,bj->bi", xmat, jnp.asarray(tree.ipos, qpos.dtype))
    com = (mass[:, None] * ipos_w).sum(0) / mass.sum()
    (tp, tr), (lp, lr), (rp, rr), (pp, _) = out
    return FKResult(tp, tr, lp, lr, rp, rr, com, pp)


def make_fk(model: mujoco.MjModel | None = None):
    """Jitted, batched FK ``qpos [..., nq] -> FKResult`` (vmapped over leading dims; differentiable)."""
    if model is None:
        from skillgeo.robots.nao import load_model

        model = load_model()
    tree = kinematic_tree(model)

    @jit
    def fk(qpos):
        qpos = jnp.asarray(qpos)
        if qpos.ndim == 0 or qpos.shape[-1] != tree.nq:
            raise ValueError(f"qpos: expected shape [..., {tree.nq}], got {qpos.shape}")
        if not jnp.issubdtype(qpos.dtype, jnp.floating):
            qpos = qpos.astype(jnp.result_type(float))
        lead = qpos.shape[:-1]
        flat = qpos.reshape((-1, tree.nq))
        res = jax.vmap(lambda q: fk_single(tree, q))(flat)
        return FKResult(*(a.reshape(lead + a.shape[1:]) for a in res))

    return fk


@lru_cache(maxsize=1)
def _default_fk():
    return make_fk()


def forward_kinematics(qpos) -> FKResult:
    """FK of the packaged Nao model for ``qpos [..., 33]`` (jitted, batched, differentiable)."""
    return _default_fk()(qpos)


__all__ = ["FKResult", "KinematicTree", "kinematic_tree", "body_frames", "fk_single", "make_fk",
           "forward_kinematics", "quat_to_mat", "axis_angle_to_mat"]
