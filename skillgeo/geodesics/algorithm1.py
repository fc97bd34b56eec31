"""Algorithm 1 of the paper (section II-C): bending a geodesic away from obstacle points.

Starting from a path q (n points, rest spacing ell), each iteration does, for the interior points:

1. Forces.  Consecutive points are springs of rest length ell,
     f^q_ij = (||q_j - q_i|| - ell) u_ij,   u_ij = (q_j - q_i) / ||q_j - q_i||,
   repulsive below ell and attractive above.  Each valid obstacle point o_k within the influence
   radius r_inf of q_i pushes it away, f^o_ik = (r_inf - ||q_i - o_k||) u_ki.  Inside a densely
   sampled patch these repulsions nearly cancel, so their sum keeps its direction but takes the
   summed magnitude sum_k (r_inf - ||q_i - o_k||).  The forces on a point are averaged; only
   points with an obstacle in range ("affected" points) move: q_i <- q_i + gamma P_i mean(f_i).
2. Curvature smoothing over all points: C_i = (q_{i+1} - 2 q_i + q_{i-1}) / s^2, Cbar = mean_i C_i,
   and q_i <- q_i + gamma_c s^2 P_i (C_i - Cbar): every local curvature moves toward the mean, a
   local bend spreads along the whole path.  (Algorithm 1 prints the vector as Cbar - C_i; with C
   the second difference that sign would *sharpen* the bend, so we use the smoothing direction,
   the text's stated intent.)  `precondition=True` applies the Sobolev preconditioner (2L)^{-1}
   to this step (faster, but with the same gamma_c it pulls long stretches through the patch:
   measured on the cap, not the default).
3. Stick: one preconditioned err_M step along the normal space (`skillgeo.geodesics.path.stick_step`),
   because tangent-space moves leave a curved manifold at second order, then one step onto the
   data, q_i <- q_i - r(q_i) (`skillgeo.geodesics.anchor`: err_M alone cannot tell the leaves of
   the tangent field apart).  Not in Algorithm 1; without them the path drifts off the manifold.

Feasibility safeguard (ours): once the path clears every obstacle point, an iteration that
re-enters the clearance is rejected and the step sizes halve (accepted iterations grow them back);
below a factor `MIN_SCALE` the path is at rest against the obstacles, as is a clear path whose length
changed by <= `STALL_TOL` (relative) in `STALL_ITERS` iterations in a row (near the obstacles the
forces and the safeguard can cycle forever).  At rest is not converged: `finish` claims SUCCESS only
when the rest point is first-order optimal for the length under the point clearances (`optimality`,
`kkt_optimality` <= optimality_tol), else STALLED.  The spring + repulsion + smoothing fixed points are
not length-optimal by construction (bench_core's 128 pairs: the 72 detours rest at 0.01-0.25, median
0.11), hence `skillgeo.geodesics.constrained.kkt_polish` before `finish`.  `OPTIMALITY_TOL` is
`TaskSpaceConstrained`'s (the polish's certificate; the same measure and scale); the geodesics kept
as they are (no obstacle in range) measure 0.002-0.037 there.

Cost per iteration: 3 frame evaluations at n points (+ n - 1 midpoints for the stick step), an
[n, m] point-obstacle distance matrix and one anchor evaluation at the n - 2 interior points
(`skillgeo.geodesics.anchor`: an [n, N] distance row to the samples and N (2 D + D (D + 1) / 2)
multiply-adds per point).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from skillgeo.geodesics.anchor import AnchorField, anchor_step, extrapolation, manifold_tolerance, off_manifold
from skillgeo.geodesics.detour import segment_clearances
from skillgeo.geodesics.optimality import kkt_optimality
from skillgeo.geodesics.path import (
    clip_moves, err_manifold, frames, inv_laplacian, path_frames, path_length, safe_norm, stall_count, stick_step, tangential,
)
from skillgeo.manifold.model import TangentModel
from skillgeo.status import Status

__all__ = ["Algorithm1", "Algorithm1State", "ConstrainedResult", "PathConstraints", "clearance_of", "clearance", "curvature", "mean_curvature", "forces",
           "MIN_SCALE", "STALL_TOL", "STALL_ITERS"]

MIN_SCALE = 1e-3  # the safeguard gives up shrinking the steps below this factor
# a clear path whose length changed by <= STALL_TOL (relative) for STALL_ITERS iterations
# in a row is at rest: the forces and the safeguard can cycle with moves above tol forever
STALL_TOL = 1e-4
STALL_ITERS = 3
OPTIMALITY_TOL = 5e-2  # the largest `kkt_optimality` of a SUCCESS (Algorithm1.optimality_tol)


class PathConstraints(NamedTuple):
    """Per-path constants of the constrained loops (batched along with the paths).

    obstacles [m, D]; mask [m] validity; ell [] rest length (the geodesic's point spacing);
    clear_r [] required clearance; r_inf [] force range (1 + skin) clear_r; infeasible [] an
    endpoint lies inside the clearance; detour [] the start is the graph detour;
    geodesic_length [] of the unconstrained geodesic; outside [] an endpoint lies outside the data's support."""

    obstacles: jax.Array
    mask: jax.Array
    ell: jax.Array
    clear_r: jax.Array
    r_inf: jax.Array
    infeasible: jax.Array
    detour: jax.Array
    geodesic_length: jax.Array
    outside: jax.Array


class Algorithm1State(NamedTuple):
    path: jax.Array  # [n, D]
    it: jax.Array
    moved: jax.Array  # largest per-point move of the last iteration (inf if rejected)
    min_clear: jax.Array  # clearance of the path's segments from the obstacles
    clear: jax.Array  # min_clear >= the required clearance
    scale: jax.Array  # step-size factor of the feasibility safeguard
    length: jax.Array  # path length
    stall: jax.Array  # consecutive iterations that changed the length by <= STALL_TOL
    converged: jax.Array


@partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "path", "length", "converged", "iterations", "status", "min_clearance",
        "constraint_ok", "clearance_radius", "geodesic_length", "max_curvature", "err_manifold", "detour",
        "off_manifold", "optimality", "extrapolation",
    ],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class ConstrainedResult:
    """path [n, D]; length []; converged [] (stopping rule met); iterations [];
    status [] int32 (`skillgeo.Status`: SUCCESS only when the stopping rule held with the path
    clear, first-order optimal (optimality <= optimality_tol), finite, within manifold_tol of the data
    and both endpoints inside the data's support; STALLED (at rest, not optimal), ENDPOINT_IN_CLEARANCE, OUTSIDE_SUPPORT, OFF_MANIFOLD, MAX_ITER, NON_FINITE); converged [] status == SUCCESS; min_clearance [] smallest distance from the path's
    segments to a valid obstacle point; constraint_ok [] min_clearance >= the
    clearance radius; clearance_radius []; geodesic_length [] of the
    unconstrained geodesic (to moves <= 1e-4 of its length; its length within ~1e-4 of the fully
    converged one); max_curvature [] max ||C_i||; err_manifold [];
    detour [] the start was the graph detour (the geodesic came within the force range);
    off_manifold [] max |r| over the points and segment midpoints (`skillgeo.geodesics.anchor`);
    optimality [] `kkt_optimality` under the point clearances (`Algorithm1.optimality`); extrapolation []
    `anchor.extrapolation` over the points and midpoints (as `GeodesicResult.extrapolation`)."""

    path: jax.Array
    length: jax.Array
    converged: jax.Array
    iterations: jax.Array
    status: jax.Array
    min_clearance: jax.Array
    constraint_ok: jax.Array
    clearance_radius: jax.Array
    geodesic_length: jax.Array
    max_curvature: jax.Array
    err_manifold: jax.Array
    detour: jax.Array
    off_manifold: jax.Array
    optimality: jax.Array
    extrapolation: jax.Array


def clearance(path, obstacles, mask) -> jax.Array:
    """Smallest distance [] from the segments of path [n, D] to valid obstacles [m, D] (mask [m])."""
    return jnp.min(segment_clearances(path[:-1], path[1:], obstacles, mask))


def clearance_of(path: jax.Array, c: PathConstraints) -> jax.Array:
    """`clearance` of path [n, D] from the obstacle set c."""
    return clearance(path, c.obstacles, c.mask)


def curvature(path, s):
    """Discrete curvature vectors C_i = (q_{i+1} - 2 q_i + q_{i-1}) / s^2, [n-2, D]."""
    return (path[2:] - 2.0 * path[1:-1] + path[:-2]) / (s * s)


def mean_curvature(path, s):
    """Mean curvature vector Cbar [D]."""
    return jnp.mean(curvature(path, s), axis=0)


def forces(path, obstacles, mask, ell, r_inf):
    """Mean spring + obstacle force per interior point [n-2, D] and the affected mask [n-2]."""
    q = path[1:-1]
    diff = q[:, None, :] - obstacles[None, :, :]  # [n-2, m, D]
    d = safe_norm(diff)
    active = mask[None, :] & (d < r_inf)
    u = diff / jnp.maximum(d, 1e-30)[..., None]
    pen = jnp.where(active, r_inf - d, 0.0)
    f_obs = jnp.sum(pen[..., None] * u, axis=1)
    # Inside a densely sampled patch the repulsions nearly cancel; keep their net
    # direction but give it the summed magnitude, so deep points still leave.
    f_obs = f_obs * (jnp.sum(pen, axis=1) / jnp.maximum(safe_norm(f_obs), 1e-30))[:, None]
    n_obs = jnp.sum(active, axis=1)

    def spring(a, b):  # force on a from its neighbour b
        v = b - a
        dist = safe_norm(v)
        return ((dist - ell) / jnp.maximum(dist, 1e-30))[:, None] * v

    f_spring = spring(q, path[2:]) + spring(q, path[:-2])
    f = (f_obs + f_spring) / (n_obs + 2)[:, None]
    return f, n_obs > 0


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["gamma", "gamma_smooth", "eta_stick", "tol", "eta_anchor", "manifold_tol", "optimality_tol", "anchor"],
    meta_fields=["max_iter", "smoothing", "stick", "precondition"],
)
@dataclasses.dataclass(frozen=True)
class Algorithm1:
    """Algorithm 1 iterations (module docstring).  gamma, gamma_smooth, eta_stick: step sizes of
    the force, curvature and stick updates; tol: at rest when clear and the largest point move
    <= tol * ell; eta_anchor: the step onto the data after the stick step (issue 16; 0: the
    paper's loop); manifold_tol; optimality_tol (the largest `optimality` of a SUCCESS); anchor (traced).  max_iter, smoothing, stick, precondition,
    static.
    y0 of `init`: the start path [n, D]; consts: an `PathConstraints`."""

    gamma: jax.Array | float = 0.5
    gamma_smooth: jax.Array | float = 0.2
    eta_stick: jax.Array | float = 0.5
    tol: jax.Array | float = 1e-6
    max_iter: int = 1000
    smoothing: bool = True
    stick: bool = True
    precondition: bool = False
    eta_anchor: jax.Array | float = 1.0
    manifold_tol: jax.Array | float = 0.0
    optimality_tol: jax.Array | float = OPTIMALITY_TOL
    anchor: AnchorField | None = None  # the model's `anchor_field` (set by ConstrainedGeodesic.anchored)

    def manifold_tolerance(self) -> jax.Array:
        """[] the largest off_manifold of a successful path (<= 0: `anchor.default_manifold_tol`)."""
        return manifold_tolerance(self.manifold_tol, self.anchor)

    def optimality(self, path: jax.Array, Q: jax.Array, c: PathConstraints) -> jax.Array:
        """[] `kkt_optimality` of path [n, D] (frames Q [n, D, d]) under the point clearances
        h_k(q_i) = ||q_i - o_k|| - clear_r of the valid obstacle points (gradient (q_i - o_k) / ||q_i - o_k||),
        epsilon-active within the force range (h < r_inf - clear_r: where the obstacles push)."""
        diff = path[1:-1, None, :] - c.obstacles[None, :, :]  # [n-2, m, D]
        d = safe_norm(diff)
        h = jnp.where(c.mask[None, :], d - c.clear_r, jnp.inf)
        u = diff / jnp.maximum(d, jnp.finfo(path.dtype).tiny)[..., None]
        return kkt_optimality(path, Q, h, jnp.einsum("kmD,kDd->kmd", u, Q[1:-1]), c.r_inf - c.clear_r)

    def init(self, model: TangentModel, path0: jax.Array, c: PathConstraints) -> Algorithm1State:
        dt = path0.dtype
        cl0 = clearance_of(path0, c)
        # a geodesic that already keeps r_inf from every obstacle feels no force: it is the answer
        return Algorithm1State(path0, jnp.asarray(0), jnp.asarray(jnp.inf, dt), cl0, cl0 >= c.clear_r,
                               jnp.asarray(1.0, dt), path_length(path0), jnp.asarray(0),
                               ~c.detour & (cl0 >= c.r_inf))

    def trial(self, model: TangentModel, p: jax.Array, scale, c: PathConstraints) -> jax.Array:
        """Steps 1-3 from p [n, D] at the safeguard's scale: [n, D]."""
        Linv = inv_laplacian(p.shape[0], model.theta.dtype)
        Q = frames(model, p)
        f, affected = forces(p, c.obstacles, c.mask, c.ell, c.r_inf)
        move = jnp.where(affected[:, None], tangential(Q[1:-1], f), 0.0)
        p = p.at[1:-1].add(scale * self.gamma * move)
        if self.smoothing:
            Q = frames(model, p)
            g = tangential(Q[1:-1], (curvature(p, c.ell) - mean_curvature(p, c.ell)) * c.ell * c.ell)
            if self.precondition:
                g = tangential(Q[1:-1], 2.0 * (Linv @ g))
            p = p.at[1:-1].add(scale * self.gamma_smooth * g)
        if self.stick:
            Q, Qm = path_frames(model, p)
            p = stick_step(model, p, Q, Linv, scale * self.eta_stick, Qm=Qm)
        step = anchor_step(model, self.anchor, p[1:-1], Q[1:-1])  # frames from before the stick step
        return p.at[1:-1].add(clip_moves(scale * self.eta_anchor * step, p))

    def step(self, model: TangentModel, s: Algorithm1State, c: PathConstraints) -> Algorithm1State:
        p = self.trial(model, s.path, s.scale, c)
        cl = clearance_of(p, c)
        # Feasibility safeguard: once clear, an iteration that re-enters the clearance is
        # rejected and the step sizes halve (accepted iterations grow them back to 1).
        ok = jnp.all(jnp.isfinite(p)) & ~(s.clear & (cl < c.clear_r))
        p = jnp.where(ok, p, s.path)
        cl = jnp.where(ok, cl, s.min_clear)
        scale = jnp.where(ok, jnp.minimum(1.0, 1.5 * s.scale), 0.5 * s.scale)
        moved = jnp.where(ok, jnp.max(safe_norm(p - s.path)), jnp.inf)
        clear = cl >= c.clear_r
        L = path_length(p)
        stall = stall_count(L, s.length, s.stall, STALL_TOL)
        conv = clear & ((moved <= self.tol * c.ell) | (scale < MIN_SCALE) | (stall >= STALL_ITERS))
        return Algorithm1State(p, s.it + 1, moved, cl, clear, scale, L, stall, conv)

    def terminate(self, model: TangentModel, s: Algorithm1State, c: PathConstraints) -> jax.Array:
        return s.converged | (s.it >= self.max_iter) | (s.scale < MIN_SCALE) | c.infeasible | c.outside

    def finish(self, model: TangentModel, s: Algorithm1State, c: PathConstraints) -> ConstrainedResult:
        cl = clearance_of(s.path, c)
        ok = cl >= c.clear_r * (1.0 - 1e-9)
        Q, Qm = path_frames(model, s.path)
        err = err_manifold(model, s.path, Qm)
        pts = jnp.concatenate([s.path, 0.5 * (s.path[1:] + s.path[:-1])])
        off = off_manifold(model, self.anchor, pts, jnp.concatenate([Q, Qm]))
        finite = jnp.all(jnp.isfinite(s.path)) & jnp.isfinite(err) & jnp.isfinite(cl)
        opt = self.optimality(s.path, Q, c)
        status = jnp.where(s.converged, jnp.where(opt <= self.optimality_tol, Status.SUCCESS, Status.STALLED),
                           Status.MAX_ITER)
        status = jnp.where(off > self.manifold_tolerance(), Status.OFF_MANIFOLD, status)
        status = jnp.where(c.infeasible, Status.ENDPOINT_IN_CLEARANCE, status)
        status = jnp.where(c.outside, Status.OUTSIDE_SUPPORT, status)
        status = jnp.where(finite, status, Status.NON_FINITE).astype(jnp.int32)
        return ConstrainedResult(
            path=s.path,
            length=path_length(s.path),
            converged=status == Status.SUCCESS,
            iterations=s.it,
            status=status,
            min_clearance=cl,
            constraint_ok=ok & finite,
            clearance_radius=c.clear_r,
            geodesic_length=c.geodesic_length,
            max_curvature=jnp.max(safe_norm(curvature(s.path, c.ell))),
            err_manifold=err,
            detour=c.detour,
            off_manifold=off,
            optimality=opt,
            extrapolation=extrapolation(model, self.anchor, pts, jnp.concatenate([Q, Qm])),
        )
