"""The stick/shorten solver of geodesics on a learnt manifold (paper section II-B), anchored to the data.

One iteration, interior points only (endpoints fixed):

  stick:   q <- q - eta_M * N (2L)^{-1} N grad err_M(q)      (normal space: chords tangent to the model)
  anchor:  q <- q - eta_A * N r(q)                           (normal space: onto the data, `skillgeo.geodesics.anchor`)
  shorten: q <- q - eta_L * P (2L)^{-1} P grad err_length(q)   (tangent space: shorter path)

with err_M(q) = sum_i ||N(qbar_i)(q_{i+1} - q_i)||^2, err_length = sum ||q_i - q_{i-1}||^2,
P = Q Q^T the learnt tangent projector and N = I - P at each point, and (2L)^{-1} the inverse
Hessian of err_length (a Sobolev preconditioner: the paper's fixed points, reached in tens
instead of thousands of iterations).  Each point moves at most half the mean spacing.  err_M keeps
the path consistent with the tangent field; the anchor residual r removes the ambiguity between
the field's leaves (concentric cylinders share their tangent planes) by tying the path to where
the samples are.

Safeguard: an iteration is rejected, and all step sizes halve, when it raises err_M above twice
the lowest value accepted so far plus a floor ((n - 1) manifold_tol^2 + 1e-6 L^2: chords whose
normal parts stay within the manifold tolerance are acceptable), takes a point farther than
`model.support` from every sample, or takes the path farther from the data (max |r| over its
points) than both its current distance and manifold_tol.  Accepted iterations grow the steps back
(x1.5, capped at the requested ones).

Stopping and status.  A path is *converged* at first-order optimality on the manifold: the
tangential part of the length gradient, as the largest move of a full (unit, unclipped)
preconditioned shorten step relative to the length (`first_order_optimality`), is <= optimality_tol (default
1e-2: a length excess of order 1e-4; measured at the optimum 1e-4 to 7e-3 on the cylinder and
the 4-D product of circles, 0.05 on a stalled cylinder path 1.5% too long), off_manifold (max |r|
over the points) is <= manifold_tol (default `anchor.default_manifold_tol`), and the path is at
rest: no point moved farther than tol * max(L, 1e-6 support), or `REST_ITERS` accepted iterations
in a row did not shorten it by more than that.  The loop stops there, when it rests without optimality (STALLED), when the safeguard has shrunk the
steps below 1e-6 (STALLED), or at max_iter; `finish` checks off_manifold again over the points
and the segment midpoints (OFF_MANIFOLD).  Converged is never true for a stalled or off-manifold path.

The anchor step is taken from the residual the state carries (evaluated at the accepted path, see
`trial`): one evaluation of r per iteration, at the n - 2 interior points of the candidate (the
endpoints' from `init`), which also serves the safeguard and the convergence test; `finish`
evaluates only the segment midpoints.

Cost per iteration: 2 frame evaluations at 2n - 1 points (the loop carries the frames), one
[n, N] distance matrix to the samples (support test and anchor weights) and one anchor evaluation
at n - 2 points: N (2 D + D (D + 1) / 2) multiply-adds per point (`skillgeo.geodesics.anchor`).
Measured on bench_core's CPU setting (n = 20, D = 12, d = 4, N = 500, float32, 2 shared cores): an
iteration ~75 us against ~31 us of the unanchored loop (the anchor ~40 us), at 17 median iterations
against 28 (`shorten_clip`): per path 1.2-1.9x the unanchored loop's CPU time (single and batched).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from skillgeo.geodesics.anchor import (
    AnchorField, anchor_field, anchor_residual, extrapolation, manifold_tolerance, off_manifold, sample_sq_distances,
)
from skillgeo.geodesics.optimality import first_order_optimality
from skillgeo.geodesics.path import (
    with_midpoints,
    clip_moves,
    err_manifold,
    frames,
    inv_laplacian,
    normal,
    path_frames,
    path_length,
    safe_norm,
    stick_step,
    support_distance,
    tangential,
)
from skillgeo.manifold.model import TangentModel
from skillgeo.status import Status

__all__ = ["StickShorten", "GeodesicState", "GeodesicResult", "endpoints_outside", "path_status", "path_certificates",
           "first_order_optimality", "STICK_SHORTEN_FIELDS"]


class GeodesicState(NamedTuple):
    path: jax.Array  # [n, D]
    it: jax.Array  # []
    moved: jax.Array  # [] largest per-point move of the last iteration (inf if rejected)
    rest: jax.Array  # [] that move was <= tol * length: the path stopped moving
    converged: jax.Array  # [] at rest, first-order optimal and on the manifold
    best: jax.Array  # [] the shortest accepted length so far
    since: jax.Array  # [] accepted iterations since it last fell by more than tol * length
    err: jax.Array  # [] reference err_M of the safeguard (the lowest accepted so far)
    off: jax.Array  # [] max |r| over the path's points
    scale: jax.Array  # [] step-size factor of the safeguard
    Q: jax.Array  # [n, D, d] tangent bases at the path's points
    Qm: jax.Array  # [n-1, D, d] and at its midpoints (carried: 2 frame evaluations per iteration)
    r: jax.Array  # [n, D] the anchor residual at the points (carried: 1 evaluation per iteration)


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["path", "length", "converged", "iterations", "status", "err_manifold", "off_manifold", "optimality",
                 "extrapolation"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class GeodesicResult:
    """path [n_points, D] (endpoints exactly q_start, q_end); length []; converged [] (status == SUCCESS);
    iterations []; status [] int32 (`skillgeo.Status`: SUCCESS only at first-order optimality with
    off_manifold <= manifold_tol, finite values and both endpoints inside the data's support;
    STALLED, OFF_MANIFOLD, MAX_ITER, OUTSIDE_SUPPORT, NON_FINITE); err_manifold [] final err_M;
    off_manifold [] max |r| over the points and segment midpoints (the data anchor, in the data's
    units); optimality [] the first-order optimality measure (`first_order_optimality`: the largest move of a full
    preconditioned shorten step, relative to the length); extrapolation [] how far the points and midpoints
    have left the data along the surface, in anchor kernel widths (`anchor.extrapolation`; above
    `anchor.EXTRAPOLATION_TOL` the path runs where there is no data and off_manifold extrapolates too)."""

    path: jax.Array
    length: jax.Array
    converged: jax.Array
    iterations: jax.Array
    status: jax.Array
    err_manifold: jax.Array
    off_manifold: jax.Array
    optimality: jax.Array
    extrapolation: jax.Array


REST_ITERS = 5  # accepted iterations without a length gain > tol * L: the path is at rest
# the default `StickShorten.shorten_clip`: the shorten step moves each point at most this many mean
# spacings (the stick and anchor steps half of one).  From a graph start the first iterations run at
# this limit: on bench_core's 256 pairs a whole spacing against half of one takes the median
# iterations 21 -> 17 at the same lengths (median 1e-7, max 1.6e-4 relative)
SHORTEN_CLIP = 1.0

#: (data, meta) fields of `StickShorten` (and of subclasses that add none)
STICK_SHORTEN_FIELDS = (["tol", "eta_stick", "eta_length", "eta_anchor", "manifold_tol", "optimality_tol", "anchor",
                         "shorten_clip"],
                        ["max_iter"])


@partial(jax.tree_util.register_dataclass, data_fields=STICK_SHORTEN_FIELDS[0], meta_fields=STICK_SHORTEN_FIELDS[1])
@dataclasses.dataclass(frozen=True)
class StickShorten:
    """Stick/anchor/shorten iterations (module docstring).  Traced: tol (moves <= tol * length
    stop the loop), the step sizes eta_stick, eta_length, eta_anchor (0: the paper's loop without
    the anchor step), manifold_tol (<= 0: `anchor.default_manifold_tol`), optimality_tol (`first_order_optimality`);
    static: max_iter; anchor: the model's `AnchorField` (`anchored`).  y0 of `init`: the initial
    path [n, D]; consts: unused (None)."""

    tol: jax.Array | float = 1e-6
    eta_stick: jax.Array | float = 0.5
    eta_length: jax.Array | float = 0.5
    max_iter: int = 300
    eta_anchor: jax.Array | float = 1.0
    manifold_tol: jax.Array | float = 0.0
    optimality_tol: jax.Array | float = 1e-2
    anchor: AnchorField | None = None  # `anchor.anchor_field(model)` (set by `anchored`)
    shorten_clip: jax.Array | float = SHORTEN_CLIP  # the shorten step's trust region, in mean spacings

    def anchored(self, model: TangentModel, field: AnchorField | None = None) -> "StickShorten":
        """This solver with the model's `AnchorField` (computed unless given or already set): call it
        inside the jit, once per call, before `solve`."""
        if self.anchor is not None:
            return self
        return dataclasses.replace(self, anchor=anchor_field(model) if field is None else field)

    def manifold_tolerance(self, model: TangentModel) -> jax.Array:
        """[] the largest off_manifold of a converged path."""
        return manifold_tolerance(self.manifold_tol, self.anchor)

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
        r0 = anchor_residual(model, self.anchor, path0, Q0)
        return GeodesicState(path0, jnp.asarray(0), jnp.asarray(jnp.inf, dt), jnp.asarray(False), jnp.asarray(False),
                             path_length(path0), jnp.asarray(0), err_manifold(model, path0, Qm0),
                             jnp.max(safe_norm(r0)), jnp.asarray(1.0, dt), Q0, Qm0, r0)

    def trial(self, model: TangentModel, s: GeodesicState) -> jax.Array:
        """One stick, one anchor and one shorten step from s.path, at the safeguard's scale: [n, D].

        The normal steps come from what the state carries at s.path (frames, residual r): with
        a = scale * eta_anchor, q <- q + (1 - a) stick_move - a N r(q).  That is the sequence "stick
        step, then the anchor step at the moved point" to first order (r's derivative along the
        normal space is N there, so the anchor undoes a normal stick move and a fraction a of it
        stays undone), at one anchor evaluation per iteration instead of two."""
        Linv = inv_laplacian(s.path.shape[0], model.theta.dtype)
        a = s.scale * self.eta_anchor
        p = stick_step(model, s.path, s.Q, Linv, jnp.maximum(1.0 - a, 0.0) * s.scale * self.eta_stick, Qm=s.Qm)
        p = p.at[1:-1].add(-clip_moves(a * normal(s.Q[1:-1], s.r[1:-1]), p))
        Q = frames(model, p)
        g = 2.0 * (2.0 * p[1:-1] - p[:-2] - p[2:])  # grad err_length
        g = tangential(Q[1:-1], g)
        return p.at[1:-1].add(-clip_moves(s.scale * self.eta_length * tangential(Q[1:-1], Linv @ g), p, self.shorten_clip))

    def step(self, model: TangentModel, s: GeodesicState, consts=None) -> GeodesicState:
        p = self.limit(s.path, self.trial(model, s), consts)
        Q, Qm = path_frames(model, p)
        e = err_manifold(model, p, Qm)
        L = path_length(p)
        L_ref = jnp.maximum(L, 1e-6 * model.support)  # length scale of the tests, floored
        d2 = sample_sq_distances(model, p)
        inside = jnp.all(jnp.min(d2, axis=1) <= model.support**2)
        # the endpoints are fixed: their residual is the one found by init
        r = s.r.at[1:-1].set(anchor_residual(model, self.anchor, p[1:-1], Q[1:-1], d2[1:-1]))
        off = jnp.max(safe_norm(r))
        tol_m = self.manifold_tolerance(model)
        floor = 1e-6 * L_ref * L_ref + (p.shape[0] - 1) * tol_m * tol_m
        ok = ((e <= 2.0 * s.err + floor) & jnp.isfinite(e) & inside & (off <= jnp.maximum(s.off, tol_m))
              & self.feasible(p, consts))
        keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
        moved = jnp.where(ok, jnp.max(safe_norm(p - s.path)), jnp.inf)
        scale = jnp.where(ok, jnp.minimum(1.0, 1.5 * s.scale), 0.5 * s.scale)
        # at rest: no point moves, or the length has not fallen by more than tol * L in REST_ITERS
        # accepted iterations (a limit cycle of the anchor's neighbour switches can keep points
        # moving by ~1e-3 of the spacing at a constant length)
        improved = L < s.best - self.tol * L_ref
        since = jnp.where(ok, jnp.where(improved, 0, s.since + 1), s.since)
        rest = (moved <= self.tol * L_ref) | (since >= REST_ITERS)
        optimal = (first_order_optimality(p, Q) <= self.optimality_tol) & (off <= tol_m)
        return GeodesicState(keep(p, s.path), s.it + 1, moved, rest, rest & optimal,
                             jnp.where(ok, jnp.minimum(L, s.best), s.best), since,
                             keep(self.reference_err(e, s.err), s.err), keep(off, s.off), scale, keep(Q, s.Q),
                             keep(Qm, s.Qm), keep(r, s.r))

    def terminate(self, model: TangentModel, s: GeodesicState, consts=None) -> jax.Array:
        return s.rest | (s.it >= self.max_iter) | (s.scale < 1e-6)

    def finish(self, model: TangentModel, s: GeodesicState, consts=None) -> GeodesicResult:
        # the points' residuals are in the state (init, then every accepted iteration): the midpoints remain
        err, off, opt = path_certificates(model, self.anchor, s.path, s.Q, s.Qm, r=s.r)
        status = path_status(model, s.path, err, s.converged & (off <= self.manifold_tolerance(model)),
                             s.rest | (s.scale < 1e-6), off > self.manifold_tolerance(model))
        return GeodesicResult(
            path=s.path,
            length=path_length(s.path),
            converged=status == Status.SUCCESS,
            iterations=s.it,
            status=status,
            err_manifold=err,
            off_manifold=off,
            optimality=opt,
            extrapolation=extrapolation(model, self.anchor, with_midpoints(s.path), jnp.concatenate([s.Q, s.Qm])),
        )


def path_certificates(model: TangentModel, field: AnchorField, path, Q=None, Qm=None, r=None):
    """(err_M [], off_manifold [] over points and midpoints, first-order optimality []) of path [n, D]
    (field: `anchor.anchor_field(model)`; frames Q [n, D, d], Qm [n-1, D, d] computed when None;
    r [n, D]: the anchor residual at the points when at hand, then only the midpoints are evaluated)."""
    if Q is None or Qm is None:
        Q, Qm = path_frames(model, path)
    mids = 0.5 * (path[1:] + path[:-1])
    if r is None:
        off = off_manifold(model, field, jnp.concatenate([path, mids]), jnp.concatenate([Q, Qm]))
    else:
        off = jnp.maximum(jnp.max(safe_norm(r)), off_manifold(model, field, mids, Qm))
    return err_manifold(model, path, Qm), off, first_order_optimality(path, Q)


def endpoints_outside(model: TangentModel, path: jax.Array) -> jax.Array:
    """[] an endpoint of path [n, D] lies farther than `model.support` from every training sample."""
    return jnp.any(support_distance(model, jnp.stack([path[0], path[-1]])) > model.support)


def path_status(model: TangentModel, path, err, converged, stalled, off=None) -> jax.Array:
    """The `Status` [] int32 of a path [n, D] with final err_M err []: NON_FINITE (path or err_M),
    OUTSIDE_SUPPORT (an endpoint), SUCCESS (converged), OFF_MANIFOLD (off: beyond manifold_tol),
    STALLED (stopped moving, or the safeguard's step shrank to nothing) or MAX_ITER."""
    finite = jnp.all(jnp.isfinite(path)) & jnp.isfinite(err)
    status = jnp.where(stalled, Status.STALLED, Status.MAX_ITER)
    if off is not None:
        status = jnp.where(off, Status.OFF_MANIFOLD, status)
    status = jnp.where(converged, Status.SUCCESS, status)
    status = jnp.where(endpoints_outside(model, path), Status.OUTSIDE_SUPPORT, status)
    return jnp.where(finite, status, Status.NON_FINITE).astype(jnp.int32)
