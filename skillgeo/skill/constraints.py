"""The constraints of a robot plan as one function h(q) >= 0 (`robot_constraints`).

Rows, in order (`ConstraintLayout` names them):
  * obstacle clearance: for every collision geom g of the robot's chain and every sphere / box
    obstacle o, the proxy distance d_go(q) - margin (`skillgeo.robots.generic` capsule proxies,
    conservative: a proxy distance never exceeds the true one);
  * self clearance: for every allowed self-collision pair, d_p(q) - self_margin;
  * joint limits: q - lower and upper - q (finite limits only; infinite ones give a constant row).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.robots.generic import box_distances, self_distances, sphere_distances

__all__ = ["RobotConstraints", "robot_constraints", "constraint_data", "ConstraintLayout", "LIMIT_CAP"]

LIMIT_CAP = 1e3  # the value of a joint-limit row of an unlimited joint (never active)


class RobotConstraints(NamedTuple):
    """The data of `robot_constraints` (a pytree): kin, col: the robot's `Kinematics` and
    `CollisionModel`; spheres [m, 4] (x, y, z, radius); boxes [k, 6] (centre, half sizes);
    margin [] obstacle clearance required; self_margin []; lower, upper [D] joint limits (+-inf: none)."""

    kin: object
    col: object
    spheres: jax.Array
    boxes: jax.Array
    margin: jax.Array
    self_margin: jax.Array
    lower: jax.Array
    upper: jax.Array


class ConstraintLayout(NamedTuple):
    """Row counts of `robot_constraints`: n_geoms x (n_spheres + n_boxes) obstacle rows (geom-major per
    obstacle kind), n_self self rows, 2 D limit rows."""

    n_geoms: int
    n_spheres: int
    n_boxes: int
    n_self: int
    n_joints: int

    def split(self, h):
        """(spheres [..., G, m], boxes [..., G, k], self [..., P], limits [..., 2D]) views of rows h [..., K]."""
        G, m, k, P = self.n_geoms, self.n_spheres, self.n_boxes, self.n_self
        a, b, c = G * m, G * m + G * k, G * m + G * k + P
        sh = h.shape[:-1]
        return (h[..., :a].reshape(*sh, G, m), h[..., a:b].reshape(*sh, G, k), h[..., b:c], h[..., c:])


def robot_constraints(q: jax.Array, c: RobotConstraints) -> jax.Array:
    """[K] constraint values h(q) >= 0 at the pose q [D] (module docstring)."""
    rows = []  # obstacle kinds with no obstacle add no code (shapes are static)
    if c.spheres.shape[0]:
        rows.append((sphere_distances(c.kin, c.col, q, c.spheres) - c.margin).reshape(-1))
    if c.boxes.shape[0]:
        rows.append((box_distances(c.kin, c.col, q, c.boxes) - c.margin).reshape(-1))
    rows.append(self_distances(c.kin, c.col, q) - c.self_margin)
    lo = jnp.where(jnp.isfinite(c.lower), q - c.lower, LIMIT_CAP)
    hi = jnp.where(jnp.isfinite(c.upper), c.upper - q, LIMIT_CAP)
    return jnp.concatenate([*rows, lo, hi])


def constraint_data(robot, spheres=None, boxes=None, margin: float = 0.0, self_margin: float = 0.0,
                    dtype=None) -> tuple[RobotConstraints, ConstraintLayout]:
    """`RobotConstraints` of a robot and its obstacles (numpy inputs; spheres [m, 4], boxes [k, 6]) and the row layout."""
    dt = jnp.asarray(0.0).dtype if dtype is None else dtype
    sp = np.zeros((0, 4)) if spheres is None or len(spheres) == 0 else np.asarray(spheres, float).reshape(-1, 4)
    bx = np.zeros((0, 6)) if boxes is None or len(boxes) == 0 else np.asarray(boxes, float).reshape(-1, 6)
    key = (robot, jnp.dtype(dt).name)
    if key not in _ROBOT_PARTS:  # the robot's arrays cast once and its row counts (shapes only, jax.eval_shape)
        cast = lambda t: jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else a, t)  # noqa: E731
        kin, col = cast(robot.kin), cast(robot.col)
        q0 = jax.ShapeDtypeStruct((len(robot.joint_names),), dt)
        n_self = jax.eval_shape(lambda q: self_distances(kin, col, q), q0).shape[0]
        n_geoms = jax.eval_shape(lambda q: sphere_distances(kin, col, q, jnp.zeros((1, 4), dt)), q0).shape[0]
        _ROBOT_PARTS[key] = (kin, col, jnp.asarray(robot.lower, dt), jnp.asarray(robot.upper, dt), int(n_geoms), int(n_self))
    kin, col, lower, upper, n_geoms, n_self = _ROBOT_PARTS[key]
    data = RobotConstraints(kin, col, jnp.asarray(sp, dt), jnp.asarray(bx, dt), jnp.asarray(margin, dt),
                            jnp.asarray(self_margin, dt), lower, upper)
    return data, ConstraintLayout(n_geoms, len(sp), len(bx), n_self, len(robot.joint_names))


_ROBOT_PARTS: dict = {}  # (robot, dtype) -> (kin, col, lower, upper, collision geoms, self pairs)
