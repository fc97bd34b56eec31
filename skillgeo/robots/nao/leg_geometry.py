"""The Nao legs' collision geometry in the support-sole frame S, and capsule obstacles (pure JAX).

The generic machinery (:mod:`skillgeo.robots.generic`) measures a robot whose root is held; the
Nao's skills live in the support-sole frame S instead (the torso follows from the leg angles, see
:mod:`skillgeo.robots.nao.skills`), so its leg geometry is built here from the same leg-chain FK
(:func:`skillgeo.robots.nao.kinematics.leg_chain`, torso at the origin) and re-expressed in S,
``x^S = R_sup^T (x - p_sup)``, for leg angles ``q [11]``:

* the thigh and shin capsules of both legs (``LThigh_geom`` ... ``RTibia_geom``: segments and radii,
  exact);
* the two foot boxes (``l_foot`` / ``r_foot``: centre, rotation, half sizes, exact).

Obstacles (frame S): capsules ``[m, 7]`` (segment ends ``a``, ``b`` and a radius: a vertical
:func:`post`, a ball when ``a = b``) and boxes ``[k, 6]`` (centre, half sizes, axes of S: a low
:func:`floor_box`).  Distances (signed, negative: overlap) are exact and differentiable
(:mod:`skillgeo.robots.generic.distances`): capsule-capsule by the segment-segment distance,
capsule-box by the segment's distance to the box in the box's own frame
(``segment_box_distance``, a lower bound within 6e-13 |b - a|), and box-box (foot box vs an
obstacle box) as the smaller of the 12 edges of each box measured against the other box: two
disjoint convex polyhedra have a closest pair with one point on an edge of one of them, and an
overlap puts some edge inside the other box (negative).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from skillgeo.robots.generic.distances import segment_box_distance, segment_segment_distance
from skillgeo.robots.nao.kinematics import leg_chain, swing_support
from skillgeo.robots.nao.model import packaged_model
from skillgeo.sim.rotations import axis_angle_to_mat, quat_to_mat

__all__ = ["LEG_GEOMS", "LegGeometry", "leg_geometry", "leg_geometry_S", "obstacle_distances",
           "box_obstacle_distances", "min_distance", "foot_floor_height", "post", "floor_box", "box_corners", "box_edges"]

#: The leg geoms measured, in row order (capsules first, then the foot boxes).
LEG_GEOMS = ("LThigh_geom", "LTibia_geom", "RThigh_geom", "RTibia_geom", "l_foot", "r_foot")
_SIGNS = np.array(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0], indexing="ij")).reshape(3, -1).T  # [8, 3]
_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(_SIGNS[i] != _SIGNS[j]) == 1])  # [12, 2]


class LegGeometry(NamedTuple):
    """Static geometry of :data:`LEG_GEOMS` in their bodies' frames (numpy): capsule bodies ``cap_body
    [4]``, ends ``cap_a``, ``cap_b [4, 3]``, radii ``cap_r [4]``; foot boxes ``box_body [2]``,
    centres ``box_pos [2, 3]``, rotations ``box_rot [2, 3, 3]``, half sizes ``box_half [2, 3]``."""

    cap_body: tuple
    cap_a: np.ndarray
    cap_b: np.ndarray
    cap_r: np.ndarray
    box_body: tuple
    box_pos: np.ndarray
    box_rot: np.ndarray
    box_half: np.ndarray


@functools.cache
def leg_geometry() -> LegGeometry:
    """The :class:`LegGeometry` of the packaged model (built once)."""
    m = packaged_model()
    cb, ca, cbb, cr, bb, bp, br, bh = [], [], [], [], [], [], [], []
    for name in LEG_GEOMS:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[g])  # numpy (not JAX): the first call may come while tracing
        rot = rot.reshape(3, 3)
        if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
            half = rot @ np.array([0.0, 0.0, m.geom_size[g, 1]])
            cb.append(int(m.geom_bodyid[g]))
            ca.append(m.geom_pos[g] - half)
            cbb.append(m.geom_pos[g] + half)
            cr.append(float(m.geom_size[g, 0]))
        else:
            bb.append(int(m.geom_bodyid[g]))
            bp.append(m.geom_pos[g].copy())
            br.append(rot)
            bh.append(m.geom_size[g].copy())
    return LegGeometry(tuple(cb), np.array(ca), np.array(cbb), np.array(cr), tuple(bb), np.array(bp), np.array(br),
                       np.array(bh))


def _leg_bodies(q: jax.Array) -> tuple[dict, dict]:
    """World (= torso, at the origin) positions and rotations of the leg bodies for ``q [11]``."""
    pr = leg_chain()
    tree, dt = pr.tree, q.dtype
    z = jnp.concatenate([jnp.zeros(6, dt), q])
    xpos, xmat = {1: jnp.zeros(3, dt)}, {1: jnp.eye(3, dtype=dt)}
    for b, p, col, j in pr.legs:
        x = xpos[p] + xmat[p] @ jnp.asarray(tree.pos[b], dt)
        r = xmat[p] @ quat_to_mat(jnp.asarray(tree.quat[b], dt))
        r = r @ axis_angle_to_mat(tree.jnt_axis[j], z[col]).astype(dt)
        xpos[b], xmat[b] = x, r
    return xpos, xmat


def leg_geometry_S(q: jax.Array, swing_leg: int):
    """The leg geoms at ``q [11]`` in frame S of ``swing_leg``'s support sole.

    Returns ``(cap_a [4, 3], cap_b [4, 3], cap_r [4], box_pos [2, 3], box_rot [2, 3, 3], box_half [2, 3])``.
    """
    geo = leg_geometry()
    pr = leg_chain()
    dt = q.dtype
    xpos, xmat = _leg_bodies(q)
    soles = []
    for sid in pr.tree.sites[1:3]:
        b = pr.tree.site_body[sid]
        soles.append((xpos[b] + xmat[b] @ jnp.asarray(pr.tree.site_pos[sid], dt), xmat[b]))
    (lp, lr), (rp, rr) = soles
    _, _, su_p, su_r = swing_support(lp, lr, rp, rr, swing_leg)

    def to_s(b, local):
        return su_r.T @ (xpos[b] + xmat[b] @ jnp.asarray(local, dt) - su_p)

    ca = jnp.stack([to_s(b, a) for b, a in zip(geo.cap_body, geo.cap_a)])
    cb = jnp.stack([to_s(b, a) for b, a in zip(geo.cap_body, geo.cap_b)])
    bp = jnp.stack([to_s(b, p) for b, p in zip(geo.box_body, geo.box_pos)])
    br = jnp.stack([su_r.T @ xmat[b] @ jnp.asarray(r, dt) for b, r in zip(geo.box_body, geo.box_rot)])
    return ca, cb, jnp.asarray(geo.cap_r, dt), bp, br, jnp.asarray(geo.box_half, dt)


def obstacle_distances(q: jax.Array, swing_leg: int, obstacles: jax.Array) -> jax.Array:
    """Signed distances ``[6, m]`` (rows: :data:`LEG_GEOMS`) between the leg geoms at ``q [11]`` and
    capsule obstacles ``[m, 7]`` (a [3], b [3], radius; frame S)."""
    ca, cb, cr, bp, br, bh = leg_geometry_S(q, swing_leg)
    ob = jnp.asarray(obstacles, q.dtype).reshape(-1, 7)
    oa, obb, orad = ob[:, :3], ob[:, 3:6], ob[:, 6]
    dc = segment_segment_distance(ca[:, None], cb[:, None], oa[None], obb[None]) - cr[:, None] - orad[None]
    # the obstacle segments in each box's frame (from its centre), then the box's own distance
    la = jnp.einsum("kji,kmj->kmi", br, oa[None] - bp[:, None])
    lb = jnp.einsum("kji,kmj->kmi", br, obb[None] - bp[:, None])
    db = segment_box_distance(la, lb, jnp.zeros(3, q.dtype), bh[:, None]) - orad[None]
    return jnp.concatenate([dc, db])


def box_corners(centre, rot, half):
    """The 8 corners ``[8, 3]`` of a box (centre [3], rotation [3, 3], half sizes [3])."""
    return centre + (jnp.asarray(_SIGNS, half.dtype) * half) @ rot.T


def box_edges(centre, rot, half):
    """The 12 edges ``(a [12, 3], b [12, 3])`` of a box (centre [3], rotation [3, 3], half sizes [3])."""
    corners = box_corners(centre, rot, half)
    return corners[_EDGES[:, 0]], corners[_EDGES[:, 1]]


def box_obstacle_distances(q: jax.Array, swing_leg: int, boxes: jax.Array) -> jax.Array:
    """Signed distances ``[6, k]`` (rows: :data:`LEG_GEOMS`) between the leg geoms at ``q [11]`` and
    axis-aligned boxes ``[k, 6]`` (centre, half sizes; frame S)."""
    ca, cb, cr, bp, br, bh = leg_geometry_S(q, swing_leg)
    bx = jnp.asarray(boxes, q.dtype).reshape(-1, 6)
    c, h = bx[:, :3], bx[:, 3:]
    dc = segment_box_distance(ca[:, None], cb[:, None], c[None], h[None]) - cr[:, None]
    eye = jnp.eye(3, dtype=q.dtype)
    rows = []
    for k in range(2):  # the two foot boxes
        fa, fb = box_edges(bp[k], br[k], bh[k])  # [12, 3] in S
        d1 = jnp.min(segment_box_distance(fa[:, None], fb[:, None], c[None], h[None]), axis=0)  # [k]
        oa, ob = jax.vmap(lambda cc, hh: box_edges(cc, eye, hh))(c, h)  # [k, 12, 3]
        la = jnp.einsum("ji,mej->mei", br[k], oa - bp[k])
        lb = jnp.einsum("ji,mej->mei", br[k], ob - bp[k])
        d2 = jnp.min(segment_box_distance(la, lb, jnp.zeros(3, q.dtype), bh[k]), axis=1)
        rows.append(jnp.minimum(d1, d2))
    return jnp.concatenate([dc, jnp.stack(rows)])


def min_distance(q: jax.Array, swing_leg: int, obstacles=None, boxes=None) -> jax.Array:
    """The smallest signed distance ``[]`` between the leg geoms at ``q [11]`` and capsules ``[m, 7]``
    and boxes ``[k, 6]`` (frame S; ``inf`` with none)."""
    out = [jnp.asarray(jnp.inf, q.dtype)]
    if obstacles is not None and np.size(obstacles):
        out.append(jnp.min(obstacle_distances(q, swing_leg, obstacles)))
    if boxes is not None and np.size(boxes):
        out.append(jnp.min(box_obstacle_distances(q, swing_leg, boxes)))
    return jnp.min(jnp.stack(out))


def foot_floor_height(q: jax.Array, swing_leg: int) -> jax.Array:
    """The lowest corner height ``[]`` (frame S z) of the swing foot box at ``q [11]``."""
    _, _, _, bp, br, bh = leg_geometry_S(q, swing_leg)
    k = 0 if swing_leg == 0 else 1
    return jnp.min(box_corners(bp[k], br[k], bh[k])[:, 2])


def post(x: float, y: float, radius: float, height: float) -> np.ndarray:
    """A vertical post ``[7]`` standing on the floor at ``(x, y)`` (frame S): a capsule whose core runs
    from ``z = radius`` to ``z = height - radius`` (so it spans the floor to ``height``)."""
    return np.array([x, y, radius, x, y, height - radius, radius], float)


def floor_box(x0: float, x1: float, y0: float, y1: float, height: float) -> np.ndarray:
    """A box ``[6]`` (centre, half sizes) standing on the floor over ``[x0, x1] x [y0, y1]`` (frame S)."""
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2, height / 2, (x1 - x0) / 2, (y1 - y0) / 2, height / 2], float)
