"""Obstacles a 16 cm foot can really avoid, checked against the whole leg (foot boxes, shins, thighs).

Why these obstacles.  Steps are at most 12 cm long and the foot is 16 cm long, so the start and
goal footprints of a forward step overlap in x, and a swing that moves the foot straight sweeps no
floor area outside them: any object standing on the floor in the swing's way lies under the foot
at the start or at the goal (the old 1.5 cm ball lay under the toe before lift-off).  What a foot
*can* avoid is the part of the sweep outside both footprints, which exists when the step also moves
the foot sideways: a step from lateral sole separation ``w0`` to ``w1 > w0`` (0.09 -> 0.105 m in the
data's range) leaves two notches outside both footprints,

* outside, behind the goal heel and beside the start foot: a **post** (a vertical capsule) there
  is hit by a swing that moves out linearly (its outer edge crosses the post while its heel is still
  behind it) and is passed by moving out late, after the heel has passed;
* inside, ahead of the start toe: a **low box ahead of the support foot** (in the support foot's
  lane, its outer face a few mm inside the goal footprint's inner edge) is hit by the inner edge of
  the swing foot mid-swing (the foot there is lifted about 1.3-1.5 cm, the box is 2.5 cm high) and
  cleared by lifting the toe higher or by moving out earlier.

:func:`obstacle_steps` draws such steps, :func:`place_obstacles` puts the obstacles at measured
gaps from the start and goal footprints (from the FK of the generated start and goal poses); the
default is the post alone.  The box's notch is about 6 mm wide: with the plain position targets the
swing foot's tracking error in MuJoCo is larger (measured on free swings: the foot sags 11-12 mm
toward the support side and rides about 10 mm lower than planned mid-swing), so an unconstrained
swing misses the box; with the static feed-forward of :mod:`skillgeo.robots.nao.feedforward` the
foot follows the plan within about 1 mm, but the box scene has not been validated: it is kept as
an option (``which``).

Both avoidance methods, on the swing manifold, with the leg geometry of
:mod:`skillgeo.robots.nao.leg_geometry` (exact distances, frame S):

* :func:`avoid_joint_space` (the paper's Algorithm 1): the obstacle points are manifold poses (a
  pool of training samples and generated swings, plus the unconstrained swing resampled densely)
  whose leg geoms come within ``margin`` of an obstacle, plus the floor no-go points of
  :func:`skillgeo.robots.nao.obstacles.floor_points`;
* :func:`avoid_task_space`: :class:`skillgeo.geodesics.task_space.TaskSpaceConstrained` with
  ``h(q) = [leg-obstacle distances - margin (6 x (m + k) rows), floor row]``, the floor row keeping
  the swing foot's lowest corner above a tent ``min(lift, slope * distance of the sole from the
  nearer endpoint) - slack``, so shortening cannot drag the foot along the floor.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.driver import map_batch
from skillgeo.geodesics.multistart import bent_starts, shortest_deliverable
from skillgeo.geodesics.path import resample
from skillgeo.geodesics.task_space import TaskSpaceConstrained, task_space_path
from skillgeo.robots.generic.distances import safe_norm
from skillgeo.robots.nao import leg_geometry as lg
from skillgeo.robots.nao.constants import FOOT_HALF, FOOT_X
from skillgeo.robots.nao import skills as sk
from skillgeo.robots.nao.generate import sole_paths
from skillgeo.robots.nao.obstacles import FLOOR_DEPTHS, floor_points
from skillgeo.robots.nao.refine import lift_swing

__all__ = ["ObstacleSet", "obstacle_steps", "place_obstacles", "leg_clearance", "LegConstraintData",
           "leg_constraint_left", "leg_constraint_right", "avoid_task_space", "avoid_joint_space", "LOW_SOLE_DEPTHS"]


class ObstacleSet(NamedTuple):
    """Obstacles per case (frame S): capsules ``[B, m, 7]`` (a, b, radius) and boxes ``[B, k, 6]``
    (centre, half sizes)."""

    capsules: np.ndarray
    boxes: np.ndarray


def obstacle_steps(n: int, rng: np.random.Generator, *, length=(0.10, 0.12), w0=(0.090, 0.092),
                   w1=(0.103, 0.105), offset=(-0.005, 0.005)):
    """``(start [n, 2], goal [n, 2])`` left-swing targets (frame S) that move the foot out by
    ``w1 - w0`` (module docstring)."""
    L = rng.uniform(*length, n)
    sx = -L / 2 + rng.uniform(*offset, n)
    return np.stack([sx, rng.uniform(*w0, n)], 1), np.stack([sx + L, rng.uniform(*w1, n)], 1)


def _footprint(q, leg):
    """Foot box corners' x-y extent ``(x_lo, x_hi, y_lo, y_hi)`` of the swing foot at ``q [11]``."""
    _, _, _, bp, br, bh = lg.leg_geometry_S(jnp.asarray(q), leg)
    k = 0 if leg == 0 else 1
    c = np.asarray(lg.box_corners(bp[k], br[k], bh[k]))
    return c[:, 0].min(), c[:, 0].max(), c[:, 1].min(), c[:, 1].max()


def place_obstacles(swing, leg: int = 0, *, post_radius: float = 0.004, post_height: float = 0.2,
                    post_gap: float = 0.004, post_behind: float = 0.01, box_height: float = 0.025,
                    box_gap: float = 0.004, box_length: float = 0.08, box_width: float = 0.04, support_gap: float = 0.006,
                    which=("post",)) -> ObstacleSet:
    """A post and a low box per step (module docstring), placed from the start and goal footprints.

    Post: centre ``post_gap + post_radius`` outside the start footprint's outer edge, ``post_behind +
    post_radius`` behind the goal heel.  Box: from ``support_gap`` ahead of the support toe, ``box_length``
    long, ``box_width`` wide up to ``box_gap`` inside the goal footprint's inner edge, ``box_height``
    tall (the sizes are the same in every case: MJX moves one scene's obstacles per case).  ``which`` selects the obstacles; ``swing [B, P, 11]``: the swings (first and
    last pose: the start and goal stances)."""
    legs = np.asarray(swing)
    caps, boxes = [], []
    sup_toe = FOOT_X + FOOT_HALF[0]
    for b in range(legs.shape[0]):
        q0 = legs[b, 0]
        q1 = legs[b, -1]
        s = _footprint(q0, leg)
        g = _footprint(q1, leg)
        c, bx = [], []
        if "post" in which:
            x = g[0] - post_behind - post_radius
            y = s[3] + post_gap + post_radius
            c.append(lg.post(x, y, post_radius, post_height))
        if "box" in which:
            x0 = sup_toe + support_gap
            bx.append(lg.floor_box(x0, x0 + box_length, g[2] - box_gap - box_width, g[2] - box_gap, box_height))
        caps.append(np.array(c).reshape(-1, 7))
        boxes.append(np.array(bx).reshape(-1, 6))
    return ObstacleSet(np.stack(caps), np.stack(boxes))


def leg_clearance(paths, leg: int, obstacles: ObstacleSet) -> np.ndarray:
    """Smallest leg-obstacle distance ``[B, P]`` at every pose of ``paths [B, P, 11]``."""
    return np.asarray(_clearance_jit(jnp.asarray(paths), jnp.asarray(obstacles.capsules, paths.dtype),
                                     jnp.asarray(obstacles.boxes, paths.dtype), int(leg)))


@partial(jit, static_argnames=("leg",))
def _clearance_jit(paths, caps, boxes, leg):
    def one(p, c, b):
        return jax.vmap(lambda q: lg.min_distance(q, leg, c, b))(p)

    return jax.vmap(one)(paths, caps, boxes)


class LegConstraintData(NamedTuple):
    """Data of :func:`leg_constraint_left`: capsules ``[m, 7]``, boxes ``[k, 6]`` (frame S), margin [],
    start / goal sole x-y ``[2]``, the floor tent's lift [], slope [] and slack []."""

    capsules: jax.Array
    boxes: jax.Array
    margin: jax.Array
    start: jax.Array
    goal: jax.Array
    lift: jax.Array
    slope: jax.Array
    slack: jax.Array


def _leg_constraint(q, c: LegConstraintData, leg: int):
    rows = []
    if c.capsules.shape[0]:
        rows.append((lg.obstacle_distances(q, leg, c.capsules) - c.margin).reshape(-1))
    if c.boxes.shape[0]:
        rows.append((lg.box_obstacle_distances(q, leg, c.boxes) - c.margin).reshape(-1))
    p = sk.swing_sole_rel(q, leg)
    dend = jnp.minimum(safe_norm(p[:2] - c.start), safe_norm(p[:2] - c.goal))
    tent = jnp.minimum(c.lift, c.slope * dend) - c.slack
    rows.append(jnp.atleast_1d(lg.foot_floor_height(q, leg) - tent))
    return jnp.concatenate(rows)


#: h(q, LegConstraintData) of left / right swings (hashable module-level functions: static solver fields)
leg_constraint_left = partial(_leg_constraint, leg=0)
leg_constraint_right = partial(_leg_constraint, leg=1)


@jit
def _task_jit(model, paths, data, solver):
    return map_batch(lambda p, d: task_space_path(model, p, solver, d), paths, data)


def avoid_task_space(model, leg: int, swing, obstacles: ObstacleSet, *, margin: float = 0.003,
                     lift: float = 0.012, slope: float = 0.4, slack: float = 0.001, skin: float = 0.003,
                     max_iter: int = 400, starts: int = 1):
    """Swings ``[B, n, 11]`` (on the swing manifold ``model``, endpoints kept) moved around the obstacles
    through the FK (module docstring): a batched :class:`~skillgeo.geodesics.task_space.TaskPathResult`.
    ``starts`` > 1: solved also from the first ``starts - 1`` bent copies of each swing
    (:func:`skillgeo.geodesics.multistart.bent_starts`; a swing started through the post can rest
    about its far side), keeping each swing's shortest deliverable result (numpy leaves)."""
    dt = model.theta.dtype
    swing = jnp.asarray(swing, dt)
    B = swing.shape[0]
    ends = sole_paths(swing[:, jnp.array([0, -1])], leg)[..., :2]
    full = lambda v: jnp.full((B,), v, dt)  # noqa: E731
    data = LegConstraintData(jnp.asarray(obstacles.capsules, dt), jnp.asarray(obstacles.boxes, dt), full(margin),
                             ends[:, 0], ends[:, 1], full(lift), full(slope),
                             full(slack))
    solver = TaskSpaceConstrained(leg_constraint_left if leg == 0 else leg_constraint_right, skin=skin,
                                  max_iter=int(max_iter))
    solver = solver.anchored(model)
    if starts <= 1:
        return _task_jit(model, swing, data, solver)
    # the swing and its first starts - 1 bent copies (skillgeo.geodesics.multistart), the shortest deliverable kept
    paths = jax.vmap(bent_starts, in_axes=(None, 0))(model, swing)[:, :starts]  # [B, C, n, 11]
    C = paths.shape[1]
    data_c = jax.tree_util.tree_map(lambda a: jnp.repeat(a, C, axis=0), data)
    res = _task_jit(model, paths.reshape(B * C, *paths.shape[2:]), data_c, solver)
    _, best = shortest_deliverable(jax.tree_util.tree_map(lambda a: np.asarray(a).reshape(B, C, *np.shape(a)[1:]), res))
    return best


#: Sole depths (m; negative: heights above the floor) of the joint-space floor no-go points of
#: :func:`avoid_joint_space`: with the floor alone (:data:`~skillgeo.robots.nao.obstacles.FLOOR_DEPTHS`)
#: Algorithm 1 flattens the swing onto the floor (measured: apex 0.0 mm, the foot drags and the robot
#: falls in MuJoCo), so poses with the sole less than 8 mm up are no-go points too.
LOW_SOLE_DEPTHS = (-0.008, -0.004, 0.0) + FLOOR_DEPTHS


def avoid_joint_space(skills: sk.SkillSet, leg: int, swing, obstacles: ObstacleSet, pool, *,
                      margin: float = 0.008, dense: int = 64, max_iter: int = 1500, floor_depths=LOW_SOLE_DEPTHS,
                      min_apex: float = 0.0, lift_iter: int = 80):
    """Swings around the obstacles by joint-space obstacle points (the paper's Algorithm 1, module
    docstring).  ``swing [B, n, 11]`` (endpoints kept), ``pool [M, 11]``.  Returns ``(ConstrainedResult, candidates [B, N, 11], mask [B, N])``;
    the obstacle points are the candidates whose leg geoms come within ``margin`` of an obstacle
    or whose sole is less than ``-min(floor_depths)`` above the floor, plus the floor points (as
    :func:`skillgeo.robots.nao.obstacles.avoid_joint_space`), except those within the force range
    (2.05 segment lengths of the swing) of an endpoint.  ``min_apex > 0``: the result is then lifted to
    the floor clearance profile of step generation (:func:`skillgeo.robots.nao.refine.lift_swing`, at
    most ``lift_iter`` iterations, the floor only): Algorithm 1 starts from the manifold geodesic,
    which runs along (here up to 2 cm below) the floor, and the no-go points do not hold it up.
    The lifted paths are returned in ``res.path``; ``res``'s certificates are Algorithm 1's.  Measured
    (4 post cases): the lift restores the 1.6 cm apex but also the generated swing's outward bulge,
    so the post is hit again (leg clearance -9 to -12 mm); off by default (the experiment lifts with
    the obstacle distances as constraints instead, :mod:`skillgeo.experiments.nao_walk.obstacle_scene`).
    Measured: started from the generated swing instead of the geodesic, Algorithm 1 neither clears
    the post nor keeps the lift (the dense obstacle points lie on the start path itself, where the
    force has no direction)."""
    import skillgeo as sg

    model = skills.swing(leg)
    swing = np.asarray(swing)
    n = swing.shape[1]
    dense_pts = np.asarray(jax.vmap(lambda p: resample(p, dense))(jnp.asarray(swing)))
    B = swing.shape[0]
    cand = np.concatenate([np.broadcast_to(pool, (B,) + pool.shape), dense_pts], 1)
    hit = leg_clearance(jnp.asarray(cand), leg, obstacles) < margin
    geo = np.asarray(sg.geodesic(model, swing[:, 0], swing[:, -1], n_points=n).path)
    if len(floor_depths):
        sole = np.asarray(sole_paths(jnp.asarray(cand), leg))
        fp, fok = floor_points(skills, leg, np.concatenate([swing, geo], 1), depths=floor_depths)
        hit = np.concatenate([hit | (sole[..., 2] < -min(floor_depths)), fok], 1)
        cand = np.concatenate([cand, fp], 1)
    # points within the force range of an endpoint would make the endpoint itself infeasible
    seg = np.linalg.norm(np.diff(geo, axis=1), axis=-1).sum(1) / (n - 1)
    end_d = np.minimum(np.linalg.norm(cand - swing[:, :1], axis=-1), np.linalg.norm(cand - swing[:, -1:], axis=-1))
    mask = hit & (end_d > 2.05 * seg[:, None])
    mask[:, 0] |= ~mask.any(1)
    res = sg.constrained_geodesic(model, swing[:, 0], swing[:, -1], cand, mask=mask, n_points=n,
                                  max_iter=max_iter)
    if min_apex > 0:
        res = dataclasses.replace(res, path=_lift_jit(model, res.path, float(min_apex), int(leg), int(lift_iter)))
    return res, cand, mask


@partial(jit, static_argnames=("leg", "max_iter"))
def _lift_jit(model, paths, min_apex, leg, max_iter):
    return jax.vmap(lambda p: lift_swing(model, p, leg, min_apex, max_iter))(paths)

