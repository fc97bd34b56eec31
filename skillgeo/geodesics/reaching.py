"""Finding on-manifold poses: projection of a nearby point, and task-space goals.

The paper assumes both endpoints of a path already lie on the manifold and names locating them as
future work (section III-D).  Both solvers here move *along* the learnt tangent field, so the
result stays on the manifold through the sample they start from:

* `Project` (`project(model, q)`): start at the training sample nearest q and integrate
  dp/dt = P(p) (q - p) (midpoint rule, step alpha, n_steps steps); the fixed point is the foot of
  the perpendicular from q, (q - p) orthogonal to T_p.
* `Reach` (`reach(model, q_start, fk, x_goal)`): damped Gauss-Newton on 1/2 ||fk(q) - x_goal||^2 in
  tangent coordinates: with Q the orthonormal tangent basis and Jt = J(q) Q,
  q <- q + Q (Jt^T Jt + mu I)^{-1} Jt^T (x_goal - fk(q)), each step clipped to `max_step` (midpoint
  rule for the tangent frame).  A goal whose solution leaves the data's support is flagged
  (`Status.OUTSIDE_SUPPORT`), not silently extrapolated.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._checks import as_finite_array
from skillgeo._jit import jit
from skillgeo.geodesics.anchor import (
    AnchorField, anchor_field, anchor_residual, anchor_step, cached_anchor_field, manifold_tolerance,
)
from skillgeo.geodesics.driver import solve
from skillgeo.geodesics.inputs import check_count, check_number, check_real, concrete_or_traced
from skillgeo.geodesics.path import safe_norm
from skillgeo.manifold.model import TangentModel, tangent_basis
from skillgeo.status import Status

__all__ = ["Project", "ProjectResult", "Reach", "ReachResult", "ReachState", "project", "project_point", "reach",
           "reach_pose", "nearest_sample_distance"]


def nearest_sample_distance(model: TangentModel, q: jax.Array) -> jax.Array:
    """[] distance from q [D] to the nearest training sample."""
    return jnp.sqrt(jnp.min(jnp.sum((model.samples - q) ** 2, axis=1)))


def _tangent_move(model, p, v):
    Q = tangent_basis(model, p)
    return Q @ (Q.T @ v)


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["q", "distance", "start", "status", "support_distance", "off_manifold"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class ProjectResult:
    """q [D] on-manifold point; distance [] ||q_in - q||; start [] index of the seed sample;
    status [] int32 (`skillgeo.Status`: NON_FINITE; OUTSIDE_SUPPORT when distance or
    support_distance exceeds the model's support; OFF_MANIFOLD when off_manifold exceeds the
    manifold tolerance; else SUCCESS); support_distance [] q to the nearest sample; off_manifold
    [] |r(q)| (`skillgeo.geodesics.anchor`)."""

    q: jax.Array
    distance: jax.Array
    start: jax.Array
    status: jax.Array
    support_distance: jax.Array
    off_manifold: jax.Array


def _anchored(solver, model):
    """solver with the model's `AnchorField` (once per call, inside the jit)."""
    return solver if solver.anchor is not None else dataclasses.replace(solver, anchor=anchor_field(model))


def _onto_data(solver, model, q):
    """q [D] moved onto the data's surface: eta_anchor times the anchor step (normal to the tangent space)."""
    return q + solver.eta_anchor * anchor_step(model, solver.anchor, q[None])[0]


def _off(solver, model, q):
    return safe_norm(anchor_residual(model, solver.anchor, q[None])[0])


def _tolerance(solver):
    return manifold_tolerance(solver.manifold_tol, solver.anchor)


@partial(jax.tree_util.register_dataclass, data_fields=["alpha", "eta_anchor", "manifold_tol", "anchor"],
         meta_fields=["max_iter"])
@dataclasses.dataclass(frozen=True)
class Project:
    """The projection flow (module docstring) with a step onto the data after each flow step
    (eta_anchor r(p), `skillgeo.geodesics.anchor`): step alpha, eta_anchor, manifold_tol (<= 0:
    the default), anchor (traced); max_iter steps (static).
    y0 of `init`: the seed sample [D]; consts: the point q [D] to project."""

    alpha: jax.Array | float = 0.5
    max_iter: int = 60
    eta_anchor: jax.Array | float = 1.0
    manifold_tol: jax.Array | float = 0.0
    anchor: AnchorField | None = None

    def init(self, model, p0, q):
        return p0, jnp.asarray(0)

    def step(self, model, s, q):
        p, it = s
        k1 = _tangent_move(model, p, q - p)
        mid = p + 0.5 * self.alpha * k1
        return _onto_data(self, model, p + self.alpha * _tangent_move(model, mid, q - mid)), it + 1

    def terminate(self, model, s, q):
        return s[1] >= self.max_iter

    def finish(self, model, s, q, start=None) -> ProjectResult:
        p = s[0]
        sd = nearest_sample_distance(model, p)
        dist = safe_norm(q - p)
        off = _off(self, model, p)
        finite = jnp.all(jnp.isfinite(p)) & jnp.isfinite(dist) & jnp.isfinite(off)
        outside = (sd > model.support) | (dist > model.support)
        status = jnp.where(off > _tolerance(self), Status.OFF_MANIFOLD, Status.SUCCESS)
        status = jnp.where(~finite, Status.NON_FINITE, jnp.where(outside, Status.OUTSIDE_SUPPORT, status))
        return ProjectResult(p, dist, start, status.astype(jnp.int32), sd, off)


def project_point(model: TangentModel, q: jax.Array, solver: Project = Project()) -> ProjectResult:
    """Project one point q [D] (un-jitted kernel; see `project`), seeded at its nearest sample."""
    solver = _anchored(solver, model)
    k = jnp.argmin(jnp.sum((model.samples - q) ** 2, axis=1))
    s = solve(solver, model, model.samples[k], q, mode="scan")
    return solver.finish(model, s, q, start=k)


@partial(jit, static_argnames=())
def _project_jit(model, q, solver):
    if q.ndim == 2:
        return jax.vmap(project_point, in_axes=(None, 0, None))(model, q, solver)
    return project_point(model, q, solver)


def project(model: TangentModel, q, *, n_steps: int = 60, alpha: float = 0.5) -> ProjectResult:
    """Bring q [D] (or [B, D]) onto the learnt manifold, near where it is.

    The result's status is OUTSIDE_SUPPORT when q lies farther than the model's support from the
    point it projects to, or that point from every sample: the learnt normal spaces say nothing
    there (e.g. q far from the data).  n_steps >= 1 steps of size alpha in (0, 1]."""
    qa = _point_array(q, "q")
    if qa.ndim not in (1, 2) or qa.shape[-1] != model.ambient_dim:
        raise ValueError(f"q: expected shape [{model.ambient_dim}] or [B, {model.ambient_dim}], got {qa.shape}")
    check_number(alpha, "alpha", high=1.0)
    solver = Project(np.asarray(alpha, model.theta.dtype), check_count(n_steps, "n_steps"),
                     anchor=cached_anchor_field(model))
    return _project_jit(model, jnp.asarray(qa, model.theta.dtype), solver)


def _point_array(x, name: str):
    """x validated: real, finite when concrete (traced arrays pass: under a user's jit)."""
    a = concrete_or_traced(x)
    check_real(a, name)
    return as_finite_array(a, name) if isinstance(a, np.ndarray) else a


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["q", "x", "residual", "iterations", "status", "support_distance", "off_manifold"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class ReachResult:
    """q [D] final pose; x [T] fk(q); residual [] ||fk(q) - x_goal||; iterations [];
    status [] int32 (`skillgeo.Status`: SUCCESS when the residual <= tol with q inside the support;
    MAX_ITER, OUTSIDE_SUPPORT, NON_FINITE (a NaN/inf residual: fk, model or inputs));
    support_distance [] distance from q to the nearest training sample; off_manifold [] |r(q)|
    (`skillgeo.geodesics.anchor`; OFF_MANIFOLD beyond the manifold tolerance)."""

    q: jax.Array
    x: jax.Array
    residual: jax.Array
    iterations: jax.Array
    status: jax.Array
    support_distance: jax.Array
    off_manifold: jax.Array


class ReachState(NamedTuple):
    q: jax.Array  # [D]
    it: jax.Array  # []
    res: jax.Array  # [] ||fk(q) - x_goal||


@partial(jax.tree_util.register_dataclass,
         data_fields=["tol", "damping", "max_step", "support", "eta_anchor", "manifold_tol", "anchor"],
         meta_fields=["fk", "max_iter"])
@dataclasses.dataclass(frozen=True)
class Reach:
    """Damped Gauss-Newton in tangent coordinates (module docstring).  tol, damping (mu), max_step,
    support, eta_anchor (the step onto the data after each Gauss-Newton step), manifold_tol, anchor:
    traced; fk (a hashable JAX function q [D] -> x [T]), max_iter: static.
    y0 of `init`: q_start [D]; consts: x_goal [T]."""

    fk: Callable
    tol: jax.Array | float = 1e-6
    damping: jax.Array | float = 1e-6
    max_step: jax.Array | float = 0.1
    support: jax.Array | float = 1.0
    max_iter: int = 100
    eta_anchor: jax.Array | float = 1.0
    manifold_tol: jax.Array | float = 0.0
    anchor: AnchorField | None = None

    def residual(self, q, x_goal):
        return self.fk(q) - x_goal

    def direction(self, model, q, x_goal):
        """The clipped Gauss-Newton step [D] at q."""
        Q = tangent_basis(model, q)
        r = self.residual(q, x_goal)
        J = jax.jacfwd(self.residual)(q, x_goal)
        Jt = J @ Q
        A = Jt.T @ Jt + self.damping * jnp.eye(Q.shape[1], dtype=q.dtype)
        v = Q @ jnp.linalg.solve(A, -Jt.T @ r)
        n = safe_norm(v)
        return v * jnp.minimum(1.0, self.max_step / jnp.maximum(n, 1e-30))

    def init(self, model, q_start, x_goal) -> ReachState:
        return ReachState(q_start, jnp.asarray(0), safe_norm(self.residual(q_start, x_goal)))

    def step(self, model, s: ReachState, x_goal) -> ReachState:
        q = _onto_data(self, model, s.q)  # onto the data first: the Gauss-Newton step then fixes the task residual
        v = self.direction(model, q, x_goal)
        v = self.direction(model, q + 0.5 * v, x_goal)  # midpoint: frame taken halfway along the step
        q = q + v
        return ReachState(q, s.it + 1, safe_norm(self.residual(q, x_goal)))

    def terminate(self, model, s: ReachState, x_goal):
        return ~((s.it < self.max_iter) & (s.res > self.tol) & jnp.isfinite(s.res))

    def finish(self, model, s: ReachState, x_goal) -> ReachResult:
        sd = nearest_sample_distance(model, s.q)
        off = _off(self, model, s.q)
        status = jnp.where(s.res <= self.tol, Status.SUCCESS, Status.MAX_ITER)
        status = jnp.where(off > _tolerance(self), Status.OFF_MANIFOLD, status)
        status = jnp.where(sd > self.support, Status.OUTSIDE_SUPPORT, status)
        status = jnp.where(jnp.isfinite(s.res) & jnp.isfinite(off), status, Status.NON_FINITE)
        return ReachResult(s.q, self.fk(s.q), s.res, s.it, status.astype(jnp.int32), sd, off)


def reach_pose(model: TangentModel, q_start: jax.Array, x_goal: jax.Array, solver: Reach) -> ReachResult:
    """One reach q_start [D] -> fk(q) = x_goal [T] (un-jitted kernel; see `reach`)."""
    solver = _anchored(solver, model)
    return solver.finish(model, solve(solver, model, q_start, x_goal), x_goal)


@jit
def _reach_jit(model, q_start, x_goal, solver):
    if x_goal.ndim == 2:
        qs_axis = 0 if q_start.ndim == 2 else None
        return jax.vmap(reach_pose, in_axes=(None, qs_axis, 0, None))(model, q_start, x_goal, solver)
    return reach_pose(model, q_start, x_goal, solver)


def reach(
    model: TangentModel,
    q_start,
    fk: Callable[[jax.Array], jax.Array],
    x_goal,
    *,
    max_iter: int = 100,
    tol: float = 1e-6,
    damping: float = 1e-6,
    max_step: float | None = None,
    support: float | None = None,
) -> ReachResult:
    """Move along the manifold from q_start [D] to a pose whose fk(q) matches x_goal [T].

    Args:
      model: a fitted `TangentModel`.
      q_start: [D] on-manifold start (or [B, D]).
      fk: a JAX function q [D] -> x [T] (hashable: a module-level function or a
        `functools.partial` of one; it is a static argument of the jit).
      x_goal: [T] task-space goal, or [B, T] for a batch.
      max_iter, tol: stop when ||fk(q) - x_goal|| <= tol.
      damping: Levenberg-Marquardt damping mu.
      max_step: largest move per iteration (default: the median training-edge length).
      support: distance to the nearest training sample beyond which the result is
        flagged `Status.OUTSIDE_SUPPORT` (default: `model.support`).
    """
    D = model.ambient_dim
    qs = _point_array(q_start, "q_start")
    if qs.ndim not in (1, 2) or qs.shape[-1] != D:
        raise ValueError(f"q_start: expected shape [{D}] or [B, {D}], got {qs.shape}")
    xg = _point_array(x_goal, "x_goal")
    if xg.ndim not in (1, 2):
        raise ValueError(f"x_goal: expected shape [T] or [B, T], got {xg.shape}")
    if qs.ndim == 2 and (xg.ndim != 2 or xg.shape[0] != qs.shape[0]):
        raise ValueError(f"x_goal: expected [{qs.shape[0]}, T] to match q_start's batch, got {xg.shape}")
    if not callable(fk):
        raise ValueError(f"fk: expected a function q [D] -> x [T], got {type(fk).__name__}")
    check_number(tol, "tol")
    check_number(damping, "damping", low_open=False)
    for name, v in (("max_step", max_step), ("support", support)):
        if v is not None:
            check_number(v, name)
    dt = model.theta.dtype
    solver = Reach(fk, jnp.asarray(tol, dt), jnp.asarray(damping, dt),
                   jnp.asarray(default_max_step(model) if max_step is None else float(max_step), dt),
                   jnp.asarray(model.support if support is None else float(support), dt), check_count(max_iter, "max_iter"),
                   anchor=cached_anchor_field(model))
    return _reach_jit(model, jnp.asarray(qs, dt), jnp.asarray(xg, dt), solver)


def default_max_step(model: TangentModel) -> float:
    """The median training-edge length (host-side float): `reach`'s default largest move."""
    X, E = np.asarray(model.samples), np.asarray(model.edges)
    return float(np.median(np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1)))
