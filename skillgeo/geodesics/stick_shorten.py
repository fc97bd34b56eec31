"""The stick/shorten solver of geodesics on a learnt manifold (paper section II-B).

One iteration, interior points only (endpoints fixed), n points, spacing-free:

  stick:   q <- q - eta_M * N (2L)^{-1} N grad err_M(q)      (normal space: back onto the manifold)
  shorten: q <- q - eta_L * P (2L)^{-1} P grad err_length(q)   (tangent space: shorter path)

with err_M(q) = sum_i ||N(qbar_i)(q_{i+1} - q_i)||^2, err_length = sum ||q_i - q_{i-1}||^2,
P = Q Q^T the learnt tangent projector and N = I - P at each point, and (2L)^{-1} the inverse
Hessian of err_length (a Sobolev preconditioner: the paper's fixed points, reached in tens
instead of thousands of iterations).  Each point moves at most half the mean spacing.

Safeguard: an iteration that raises err_M above twice the lowest value accepted so far (plus a
floor 1e-6 L^2), or takes a point farther than `model.support` from every training sample, is
rejected and both step sizes halve; accepted iterations grow them back (x1.5, capped at the
requested ones).  This keeps the path from cutting through the ambient space where the model
extrapolates (e.g. between swiss-roll layers).

Converged: the largest point move of an accepted iteration is <= tol * max(L, 1e-6 support); the
floor keeps the rounding noise of a (near) zero-length path from counting as motion.  Cost per
iteration: 2 frame evaluations at 2n - 1 points (the loop carries the frames).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from skillgeo.geodesics.path import (
    clip_moves,
    err_manifold,
    frames,
    inv_laplacian,
    path_frames,
    path_length,
    safe_norm,
    stick_step,
    support_distance,
    tangential,
)
from skillgeo.manifold.model import TangentModel
from skillgeo.status import Status

__all__ = ["StickShorten", "GeodesicState", "GeodesicResult", "endpoints_outside", "path_status"]


class GeodesicState(NamedTuple):
    path: jax.Array  # [n, D]
    it: jax.Array  # []
    moved: jax.Array  # [] largest per-point move of the last iteration (inf if rejected)
    converged: jax.Array  # []
    err: jax.Array  # [] reference err_M of the safeguard (the lowest accepted so far)
    scale: jax.Array  # [] step-size factor of the safeguard
    Q: jax.Array  # [n, D, d] tangent bases at the path's points
    Qm: jax.Array  # [n-1, D, d] and at its midpoints (carried: 2 frame evaluations per iteration)


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["path", "length", "converged", "iterations", "status", "err_manifold"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class GeodesicResult:
    """path [n_points, D] (endpoints exactly q_start, q_end); length []; converged [];
    iterations []; status [] int32 (`skillgeo.Status`: SUCCESS only when the stopping test held
    with finite values and both endpoints inside the data's support; STALLED, MAX_ITER,
    OUTSIDE_SUPPORT, NON_FINITE); converged [] status == SUCCESS; err_manifold [] final err_M."""

    path: jax.Array
    length: jax.Array
    converged: jax.Array
    iterations: jax.Array
    status: jax.Array
    err_manifold: jax.Array


@partial(jax.tree_util.register_dataclass, data_fields=["tol", "eta_stick", "eta_length"], meta_fields=["max_iter"])
@dataclasses.dataclass(frozen=True)
class StickShorten:
    """Stick/shorten iterations (module docstring).  tol, eta_stick, eta_length: traced [];
    max_iter: static.  y0 of `init`: the initial path [n, D]; consts: unused (None)."""

    tol: jax.Array | float = 1e-6
    eta_stick: jax.Array | float = 0.5
    eta_length: jax.Array | float = 0.5
    max_iter: int = 300

    # hooks of a constrained variant (`skillgeo.geodesics.constrained.ClearStickShorten`)
    def limit(self, old: jax.Array, new: jax.Array, consts) -> jax.Array:
        """The trial path new [n, D] as adjusted before the acceptance tests (here: unchanged)."""
        return new

    def feasible(self, path: jax.Array, consts) -> jax.Array:
        """One more acceptance test of an iteration (here: always True)."""
        return jnp.asarray(True)

    def reference_err(self, err: jax.Array, old_ref: jax.Array) -> jax.Array:
        """The safeguard's next err_M reference: the lowest accepted so far."""
        return jnp.minimum(err, old_ref)

    def init(self, model: TangentModel, path0: jax.Array, consts=None) -> GeodesicState:
        dt = path0.dtype
        Q0, Qm0 = path_frames(model, path0)
        return GeodesicState(path0, jnp.asarray(0), jnp.asarray(jnp.inf, dt), jnp.asarray(False),
                             err_manifold(model, path0, Qm0), jnp.asarray(1.0, dt), Q0, Qm0)

    def trial(self, model: TangentModel, s: GeodesicState) -> jax.Array:
        """One stick step then one shorten step from s.path, at the safeguard's scale: [n, D]."""
        Linv = inv_laplacian(s.path.shape[0], model.theta.dtype)
        p = stick_step(model, s.path, s.Q, Linv, s.scale * self.eta_stick, Qm=s.Qm)
        Q = frames(model, p)
        g = 2.0 * (2.0 * p[1:-1] - p[:-2] - p[2:])  # grad err_length
        g = tangential(Q[1:-1], g)
        return p.at[1:-1].add(-clip_moves(s.scale * self.eta_length * tangential(Q[1:-1], Linv @ g), p))

    def step(self, model: TangentModel, s: GeodesicState, consts=None) -> GeodesicState:
        p = self.limit(s.path, self.trial(model, s), consts)
        Q, Qm = path_frames(model, p)
        e = err_manifold(model, p, Qm)
        L = path_length(p)
        L_ref = jnp.maximum(L, 1e-6 * model.support)  # length scale of the tests, floored
        inside = jnp.all(support_distance(model, p) <= model.support)
        ok = (e <= 2.0 * s.err + 1e-6 * L_ref * L_ref) & jnp.isfinite(e) & inside & self.feasible(p, consts)
        keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
        moved = jnp.where(ok, jnp.max(safe_norm(p - s.path)), jnp.inf)
        scale = jnp.where(ok, jnp.minimum(1.0, 1.5 * s.scale), 0.5 * s.scale)
        return GeodesicState(keep(p, s.path), s.it + 1, moved, moved <= self.tol * L_ref,
                             keep(self.reference_err(e, s.err), s.err), scale, keep(Q, s.Q), keep(Qm, s.Qm))

    def terminate(self, model: TangentModel, s: GeodesicState, consts=None) -> jax.Array:
        return s.converged | (s.it >= self.max_iter) | (s.scale < 1e-6)

    def finish(self, model: TangentModel, s: GeodesicState, consts=None) -> GeodesicResult:
        err = err_manifold(model, s.path, s.Qm)
        status = path_status(model, s.path, err, s.converged, s.scale < 1e-6)
        return GeodesicResult(
            path=s.path,
            length=path_length(s.path),
            converged=status == Status.SUCCESS,
            iterations=s.it,
            status=status,
            err_manifold=err,
        )


def endpoints_outside(model: TangentModel, path: jax.Array) -> jax.Array:
    """[] an endpoint of path [n, D] lies farther than `model.support` from every training sample."""
    return jnp.any(support_distance(model, jnp.stack([path[0], path[-1]])) > model.support)


def path_status(model: TangentModel, path, err, converged, stalled) -> jax.Array:
    """The `Status` [] int32 of a path [n, D] with final err_M err []: NON_FINITE (path or err_M),
    OUTSIDE_SUPPORT (an endpoint), SUCCESS (converged), STALLED (the safeguard's step shrank to
    nothing) or MAX_ITER."""
    finite = jnp.all(jnp.isfinite(path)) & jnp.isfinite(err)
    status = jnp.where(converged, Status.SUCCESS, jnp.where(stalled, Status.STALLED, Status.MAX_ITER))
    status = jnp.where(endpoints_outside(model, path), Status.OUTSIDE_SUPPORT, status)
    return jnp.where(finite, status, Status.NON_FINITE).astype(jnp.int32)
