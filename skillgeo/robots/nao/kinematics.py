"""Kinematics of the Nao in pure JAX: the full FK, the leg chain, and support-frame quantities.

Full FK (:func:`make_fk`, :func:`forward_kinematics`), built from the compiled ``MjModel``'s body frames.

For body ``b`` with parent ``p`` (MuJoCo's convention, hinge anchors ``jnt_pos``):

    R_b = R_p Rot(body_quat_b),   x_b = x_p + R_p body_pos_b
    hinge j of b:  a = x_b + R_b jnt_pos_j;  R_b <- R_b Rot(axis_j, q_j);  x_b = a - R_b jnt_pos_j
    free joint:    x_b = qpos[0:3],  R_b = Rot(qpos[3:7] / |qpos[3:7]|)

Sites: ``x_s = x_b + R_b site_pos``, ``R_s = R_b Rot(site_quat)``.
Centre of mass: ``c = sum_b m_b (x_b + R_b ipos_b) / sum_b m_b`` (= ``subtree_com`` of the root).

This unrolled chain (28 bodies) compiles in about a second, much faster than ``mjx.kinematics``,
and equals C MuJoCo's ``mj_kinematics`` to float64 round-off (see tests/test_nao_kinematics.py).

Leg chain (:func:`leg_fk`): the same maths on the torso and the two legs only (12 bodies; arms
and head at the hold pose are a constant lump rigidly attached to the torso): the same frames and
COM, a much smaller program to compile.  It is what the training-data IK (``steps``) and the skill
task maps (``skills``) differentiate.

Support frame (swing_leg 0 = left swings, support right; 1 = right swings): :func:`swing_support`
orders the sole frames as (swing, support); :func:`swing_sole_rel` / :func:`com_rel` are the swing
sole and the COM in the support-sole frame ``S``, ``p^S = R_sup^T (p - p_sup)``, for leg angles
``q [11]`` with the torso at the origin.  :func:`foot_box_distance` measures a point against a
sole's collision box.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from skillgeo._jit import jit
from skillgeo.robots.nao.constants import FOOT_HALF, FOOT_OFFSET, Z_JOINTS
from skillgeo.robots.nao.model import default_pose, packaged_model
from skillgeo.sim.rotations import axis_angle_to_mat, quat_to_mat, rotvec_to_quat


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
        from skillgeo.robots.nao.model import load_model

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


# ----------------------------------------------------------------------------------------------
# Leg chain


@dataclass(frozen=True)
class LegChain:
    """Static pieces of the leg-chain FK (numpy), from the packaged model at the hold pose.

    tree: the :class:`KinematicTree`; legs: per leg body in tree order ``(body, parent, z column,
    joint id)``; m_c, s_c [3]: mass and first moment (torso frame) of the constant lump (torso,
    arms, head); m_tot: total mass; q0 [nq]: :func:`default_pose` (arms/head at the hold pose).
    """

    tree: KinematicTree
    legs: tuple
    m_c: float
    s_c: np.ndarray
    m_tot: float
    q0: np.ndarray


@functools.cache
def leg_chain() -> LegChain:
    """The :class:`LegChain` of the packaged model (built on the first call, then shared)."""
    from skillgeo.robots.nao.constants import JOINT_NAMES, LEG_JOINTS

    model = packaged_model()
    tree = kinematic_tree(model)
    q0 = default_pose()
    # qpos[7:] layout: head (2), left leg (6), right leg (6), arms (12)
    assert JOINT_NAMES[2:14] == LEG_JOINTS
    # leg bodies (in tree order) and the z index of their hinge
    zcol = {n: 6 + i for i, n in enumerate(Z_JOINTS)}
    zcol["RHipYawPitch"] = zcol["LHipYawPitch"]
    legs = []
    for b in range(2, model.nbody):
        jn = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.body_jntadr[b])
        if jn in zcol:
            legs.append((b, int(model.body_parentid[b]), zcol[jn], int(model.body_jntadr[b])))
    leg_ids = {b for b, *_ in legs}
    # constant lump (torso + arms + head) in the torso frame, at the hold pose
    d = mujoco.MjData(model)
    d.qpos[:] = q0
    d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(model, d)
    lump = [b for b in range(1, model.nbody) if b not in leg_ids]
    m_c = float(model.body_mass[lump].sum())
    s_c = sum(model.body_mass[b] * d.xipos[b] for b in lump)
    return LegChain(tree=tree, legs=tuple(legs), m_c=m_c, s_c=s_c, m_tot=float(model.body_mass.sum()), q0=q0)


def leg_fk(z: jax.Array):
    """Leg-chain FK of ``z [17]`` (torso position [3], torso rotation vector [3], 11 leg angles in
    :data:`Z_JOINTS` order; RHipYawPitch = LHipYawPitch), arms/head at the hold pose.

    Returns ``(l_pos [3], l_rot [3, 3], r_pos [3], r_rot [3, 3], com [3], torso_rot [3, 3])`` (world):
    the sole sites, the centre of mass and the torso rotation (same maths as :func:`body_frames`).
    """
    pr = leg_chain()
    tree, dt = pr.tree, z.dtype
    xt, rt = z[0:3], quat_to_mat(rotvec_to_quat(z[3:6]))
    xpos, xmat = {1: xt}, {1: rt}
    first = jnp.zeros(3, dt)
    for b, p, col, j in pr.legs:
        x = xpos[p] + xmat[p] @ jnp.asarray(tree.pos[b], dt)
        r = xmat[p] @ quat_to_mat(jnp.asarray(tree.quat[b], dt))
        r = r @ axis_angle_to_mat(tree.jnt_axis[j], z[col]).astype(dt)
        xpos[b], xmat[b] = x, r
        first = first + tree.mass[b] * (x + r @ jnp.asarray(tree.ipos[b], dt))
    com = (first + pr.m_c * xt + rt @ jnp.asarray(pr.s_c, dt)) / pr.m_tot
    soles = []
    for sid in tree.sites[1:3]:
        b = tree.site_body[sid]
        soles.append((xpos[b] + xmat[b] @ jnp.asarray(tree.site_pos[sid], dt), xmat[b]))
    (lp, lr), (rp, rr) = soles
    return lp, lr, rp, rr, com, rt


# ----------------------------------------------------------------------------------------------
# Support frame


def swing_support(l_pos, l_rot, r_pos, r_rot, swing_leg):
    """Sole frames ordered by role: ``(swing_pos [3], swing_rot [3, 3], support_pos [3], support_rot
    [3, 3])`` for ``swing_leg`` 0 (left swings) or 1 (right swings; may be traced)."""
    left = swing_leg == 0
    return (jnp.where(left, l_pos, r_pos), jnp.where(left, l_rot, r_rot), jnp.where(left, r_pos, l_pos),
            jnp.where(left, r_rot, l_rot))


def leg_frames(q: jax.Array):
    """FK of leg angles ``q [11]`` with the torso at the origin, upright (:func:`leg_fk`).

    Returns ``(l_pos [3], l_rot [3, 3], r_pos [3], r_rot [3, 3], com [3])`` in the torso frame.
    """
    lp, lr, rp, rr, com, _ = leg_fk(jnp.concatenate([jnp.zeros(6, q.dtype), q]))
    return lp, lr, rp, rr, com


def support_frames(q: jax.Array, swing_leg):
    """``(swing_pos, swing_rot, support_pos, support_rot, com)`` of leg angles ``q [11]`` (torso frame)."""
    lp, lr, rp, rr, com = leg_frames(q)
    return (*swing_support(lp, lr, rp, rr, swing_leg), com)


def swing_sole_rel(q: jax.Array, swing_leg) -> jax.Array:
    """``p_sw^S [3]``: swing sole position in the support-sole frame."""
    sw_p, _, su_p, su_r, _ = support_frames(q, swing_leg)
    return su_r.T @ (sw_p - su_p)


def com_rel(q: jax.Array, swing_leg) -> jax.Array:
    """``c^S [3]``: centre of mass in the support-sole frame."""
    _, _, su_p, su_r, com = support_frames(q, swing_leg)
    return su_r.T @ (com - su_p)


def box_distance(local: jax.Array, half) -> jax.Array:
    """Distance ``[]`` of a point at ``local [3]`` (box frame, from the box centre) to a box of half
    sizes ``half [3]`` (0 inside; the gradient is finite everywhere)."""
    excess = jnp.maximum(jnp.abs(local) - half, 0.0)
    s = jnp.sum(excess * excess)
    return jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)


def foot_box_distance(sole_pos: jax.Array, sole_rot: jax.Array, centre: jax.Array) -> jax.Array:
    """Distance [] from ``centre [3]`` to the foot collision box of a sole frame (0 inside).

    ``sole_pos [3]``, ``sole_rot [3, 3]``: the sole site; the box is :data:`FOOT_HALF` around
    :data:`FOOT_OFFSET` in that frame (as ``l_foot``/``r_foot`` in nao.xml).
    """
    local = sole_rot.T @ (centre - sole_pos) - jnp.asarray(FOOT_OFFSET, centre.dtype)
    return box_distance(local, jnp.asarray(FOOT_HALF, centre.dtype))


__all__ = ["FKResult", "KinematicTree", "kinematic_tree", "body_frames", "fk_single", "make_fk",
           "forward_kinematics", "LegChain", "leg_chain", "leg_fk", "swing_support", "leg_frames",
           "support_frames", "swing_sole_rel", "com_rel", "box_distance", "foot_box_distance"]
