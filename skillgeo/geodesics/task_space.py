"""Geodesics under general inequality constraints h(q) >= 0 pulled back onto the learnt manifold.

Algorithm 1 (section II-C) bends a path away from obstacle *points in joint space*.  A robot user
states constraints in the world instead: the clearance of the robot's own collision geometry to a
sphere or a box, its self-clearance, joint limits.  All of these are functions h(q) [K] of one pose
(through the differentiable forward kinematics), feasible where h >= 0.  `TaskSpaceConstrained`
keeps every interior point of a path feasible while the path stays a geodesic of the learnt
manifold between fixed endpoints.  One iteration, interior points q_i:

1. Curvature smoothing gamma_smooth s^2 P (C_i - Cbar) (as in Algorithm 1), spreading a local bend
   (slid like the shorten step below: smoothing must not pull a held point into its constraint).
2. Shorten: the Sobolev length step of section II-B, -eta_length P (2L)^{-1} P g_slid, where at a
   point within 2 skin of a constraint the gradient g of err_length first loses its part along that
   constraint's gradient (`slide`).  Its fixed points are the KKT points of the discrete energy under
   the constraints (a held point slides along the boundary; equally spaced points on the shortest
   feasible path); sliding the *preconditioned* step instead leaves non-optimal fixed points where
   the push cancels an inward step (measured on the sphere: a detour 10% too long).  The band of
   2 skin is a hysteresis: with the active set alone it flips and the path cycles with period 2.
3. Stick and anchor: one preconditioned err_M step along the normal space and one step onto the data
   (`skillgeo.geodesics.anchor`), so the path stays on the learnt manifold where the samples are.
4. Push (last, so the iterate the loop stops at has just been made feasible), of the points and the
   segment midpoints beside them (`push`).  With A_i = J_h(q_i) Q_i [K, d] (the constraint Jacobian
   in tangent coordinates) and the
   violations v_i = (skin - h(q_i))_+ on the active rows (h < skin), the damped Gauss-Newton move
   in the tangent space, q_i <- q_i + Q_i t_i,  t_i = (A^T W A + mu I)^{-1} A^T W v  (W = active rows),
   trust-region clipped to gamma x half the mean spacing (`path.clip_moves`).

It stops once every constraint holds at every point (h >= -skin / 2) and an iteration changes the
length by less than `tol` (relative) or the tangential steps have shrunk below `MIN_SCALE` (an
iteration that lengthens a feasible path halves them, an accepted one grows them by 1.2: near
active constraints the push and the tangential steps can otherwise cycle), or at max_iter.  `finish` certifies the result: SUCCESS only
at rest with first-order optimality (`optimality`: `kkt_optimality` over the rows of `rows`, those within 3 skin
epsilon-active, <= optimality_tol), min h >= 0 at every point and segment midpoint (`min_constraint`), off_manifold <=
manifold_tol and finite values; else STALLED (at rest, not optimal: e.g. the safeguard shrank the steps to nothing),
CONSTRAINT_VIOLATED, OFF_MANIFOLD, MAX_ITER (feasible but still moving) or NON_FINITE.

The band and the tolerance (`OPTIMALITY_TOL`), measured on the sphere around a cap (tests/test_task_space.py, radii
0.3 and 0.5, three bent starts): the push holds rows at skin and the slides act within 2 skin *before* the last push,
which leaves held points up to ~2.1 skin off their constraint (band 2 skin: 0.10 on one such rest point, 3 skin: 0.02).
The default rest points measure 1.3e-2 to 2.1e-2 at lengths within the analytic references at r and r + 2 skin;
paths left 1.6% too long by tiny shorten steps 8.8e-2, forced stalls of one round 0.27 to 0.65.

Cost per iteration: 2n - 3 constraint Jacobians (jacfwd, K x D, at the interior points and the
midpoints; the slides use the last push's) and 3 frame evaluations at n - 2 points,
three d x d solves per point, the anchor's [n, N] distances.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from skillgeo.geodesics.algorithm1 import curvature, mean_curvature
from skillgeo.geodesics.anchor import AnchorField, anchor_field, anchor_step, manifold_tolerance
from skillgeo.geodesics.driver import solve
from skillgeo.geodesics.optimality import kkt_optimality
from skillgeo.geodesics.path import (
    clip_moves, frames, inv_laplacian, path_frames, path_length, resample, stick_step, tangential,
)
from skillgeo.geodesics.stick_shorten import path_certificates
from skillgeo.manifold.model import TangentModel
from skillgeo.status import Status

__all__ = ["TaskSpaceConstrained", "TaskPathResult", "task_space_path", "constraint_values", "with_midpoints", "MIN_SCALE"]

MIN_SCALE = 1e-3  # the tangential steps shrunk below this factor: the feasible path is at rest
OPTIMALITY_TOL = 5e-2  # the largest `kkt_optimality` of a SUCCESS (TaskSpaceConstrained.optimality_tol)


class TaskPathState(NamedTuple):
    path: jax.Array  # [n, D]
    it: jax.Array  # []
    change: jax.Array  # [] relative length change of the last iteration
    worst: jax.Array  # [] min h over the interior points
    scale: jax.Array  # [] factor of the tangential step sizes (halved when an iteration lengthens the path)
    held: jax.Array  # [n-2, d, d] the held constraint directions of the last push (`push`'s G)


@partial(jax.tree_util.register_dataclass,
         data_fields=["path", "length", "converged", "iterations", "status", "min_constraint", "constraint_min",
                      "err_manifold", "off_manifold", "optimality"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class TaskPathResult:
    """path [n, D]; length []; converged [] (status == SUCCESS); iterations []; status [] int32
    (`skillgeo.Status`: SUCCESS, STALLED, CONSTRAINT_VIOLATED, OFF_MANIFOLD, MAX_ITER, NON_FINITE);
    min_constraint [] min over the points, the segment midpoints and the constraints of h (>= 0:
    feasible; the clearance certificate in the constraint's units); constraint_min [K] per
    constraint, min over points and midpoints;
    err_manifold []; off_manifold [] max |r| over points and midpoints (the data anchor);
    optimality [] `kkt_optimality` (`TaskSpaceConstrained.optimality`: SUCCESS needs <= optimality_tol)."""

    path: jax.Array
    length: jax.Array
    converged: jax.Array
    iterations: jax.Array
    status: jax.Array
    min_constraint: jax.Array
    constraint_min: jax.Array
    err_manifold: jax.Array
    off_manifold: jax.Array
    optimality: jax.Array


def constraint_values(constraint: Callable, path: jax.Array, data: Any) -> jax.Array:
    """[n, K] h(q_i) at every point of path [n, D]."""
    return jax.vmap(lambda q: constraint(q, data))(path)


def with_midpoints(path: jax.Array) -> jax.Array:
    """[2n - 1, D] the points of path [n, D] and its segment midpoints."""
    return jnp.concatenate([path, 0.5 * (path[1:] + path[:-1])])


@partial(jax.tree_util.register_dataclass,
         data_fields=["skin", "gamma", "gamma_smooth", "eta_length", "eta_stick", "eta_anchor", "damping", "tol",
                      "manifold_tol", "optimality_tol", "anchor"],
         meta_fields=["constraint", "max_iter", "respace"])
@dataclasses.dataclass(frozen=True)
class TaskSpaceConstrained:
    """Constraints h(q) >= 0 on a path's interior points, on the learnt manifold (module docstring).

    constraint: static, a hashable JAX function h(q [D], data) -> [K] (e.g. a module-level function);
    consts of `init` / `step`: its data (obstacles, margins, the robot's kinematics), a pytree.
    Traced: skin (target margin of the push), gamma, gamma_smooth, eta_length, eta_stick, eta_anchor,
    damping (mu of the push), tol (relative length change at rest), manifold_tol (<= 0: the default),
    optimality_tol (the largest `optimality` of a SUCCESS), anchor (`anchored`).  y0 of `init`: the initial path [n, D] (endpoints kept).  Static: max_iter
    (per round), respace (`task_space_path`'s re-spacing rounds)."""

    constraint: Callable
    skin: jax.Array | float = 0.005
    gamma: jax.Array | float = 0.5
    gamma_smooth: jax.Array | float = 0.2
    eta_length: jax.Array | float = 0.1
    eta_stick: jax.Array | float = 0.5
    eta_anchor: jax.Array | float = 1.0
    damping: jax.Array | float = 1e-6
    tol: jax.Array | float = 1e-4
    manifold_tol: jax.Array | float = 0.0
    optimality_tol: jax.Array | float = OPTIMALITY_TOL
    anchor: AnchorField | None = None
    max_iter: int = 400
    respace: int = 2

    def anchored(self, model: TangentModel) -> "TaskSpaceConstrained":
        return self if self.anchor is not None else dataclasses.replace(self, anchor=anchor_field(model))

    def rows(self, p: jax.Array, Q: jax.Array, data) -> tuple[jax.Array, jax.Array]:
        """(H [n-2, 3K], A [n-2, 3K, d]): the constraint rows that each interior point of p [n, D]
        answers for, its own and those of the two segment midpoints beside it (Jacobian halved:
        moving p_i alone moves a midpoint by half as much), and their gradients in the point's
        tangent coordinates (frames Q [n, D, d]).  With points alone, the discrete optimum
        straddles a thin obstacle with one long chord."""
        n = p.shape[0]
        pts = jnp.concatenate([p[1:-1], 0.5 * (p[1:] + p[:-1])])
        h, J = jax.vmap(lambda q: (self.constraint(q, data), jax.jacfwd(self.constraint)(q, data)))(pts)
        hp, hm, Jp, Jm = h[: n - 2], h[n - 2:], J[: n - 2], J[n - 2:]
        H = jnp.concatenate([hp, hm[:-1], hm[1:]], axis=1)  # [n-2, 3K] own, left and right midpoint rows
        JJ = jnp.concatenate([Jp, 0.5 * Jm[:-1], 0.5 * Jm[1:]], axis=1)  # [n-2, 3K, D]
        return H, JJ @ Q[1:-1]

    def push(self, p: jax.Array, Q: jax.Array, data) -> tuple[jax.Array, jax.Array]:
        """(moves [n-2, D] of the interior points toward h >= skin, G [n-2, d, d] = A^T W A over the
        rows within 2 skin: the held directions of each point, `slide` removes them from a move),
        over the point's `rows`."""
        H, AA = self.rows(p, Q, data)

        def one(hi, A, Qi):
            act = hi < self.skin
            eye = self.damping * jnp.eye(Qi.shape[1], dtype=Qi.dtype)
            Aa = A * act[:, None]
            t = jnp.linalg.solve(Aa.T @ Aa + eye, Aa.T @ jnp.where(act, self.skin - hi, 0.0))
            Ah = A * (hi < 2.0 * self.skin)[:, None]
            return Qi @ t, Ah.T @ Ah

        return jax.vmap(one)(H, AA, Q[1:-1])

    def slide(self, Q: jax.Array, G: jax.Array, v: jax.Array) -> jax.Array:
        """v [n-2, D] (gradients at the interior points, tangent) without its part along the held
        constraint gradients: t - (G + mu I)^{-1} G t in tangent coordinates t = Q^T v, so a point
        held by a constraint slides along it instead of into it."""
        def one(Qi, Gi, vi):
            t = Qi.T @ vi
            eye = jnp.eye(Gi.shape[0], dtype=vi.dtype) * (self.damping + 1e-9 * jnp.trace(Gi))
            return Qi @ (t - jnp.linalg.solve(Gi + eye, Gi @ t))

        return jax.vmap(one)(Q, G, v)

    def optimality(self, p: jax.Array, Q: jax.Array, data) -> jax.Array:
        """[] `kkt_optimality` of path p [n, D] (frames Q [n, D, d]) over its `rows`, the rows within
        3 skin epsilon-active (the shorten step slides within 2 skin as measured before the last push,
        which moves held points a little further out: module docstring)."""
        H, A = self.rows(p, Q, data)
        return kkt_optimality(p, Q, H, A, 3.0 * self.skin)

    def init(self, model, path0, data) -> TaskPathState:
        h = constraint_values(self.constraint, path0[1:-1], data)
        d = model.theta.shape[-1]
        return TaskPathState(path0, jnp.asarray(0), jnp.asarray(jnp.inf, path0.dtype), jnp.min(h), jnp.asarray(1.0, path0.dtype),
                             jnp.zeros((path0.shape[0] - 2, d, d), path0.dtype))

    def step(self, model, s: TaskPathState, data) -> TaskPathState:
        p0 = s.path
        n = p0.shape[0]
        Linv = inv_laplacian(n, p0.dtype)
        p = p0
        Q = frames(model, p)
        G = s.held  # the held directions (of the last push: one constraint Jacobian per iteration), for both tangential moves
        ell = path_length(p) / (n - 1)
        smooth = tangential(Q[1:-1], (curvature(p, ell) - mean_curvature(p, ell)) * ell * ell)
        p = p.at[1:-1].add(s.scale * self.gamma_smooth * self.slide(Q[1:-1], G, smooth))
        g = tangential(Q[1:-1], 2.0 * (2.0 * p[1:-1] - p[:-2] - p[2:]))
        sl = tangential(Q[1:-1], Linv @ self.slide(Q[1:-1], G, g))
        p = p.at[1:-1].add(-clip_moves(s.scale * self.eta_length * sl, p))
        p = stick_step(model, p, frames(model, p), Linv, self.eta_stick)
        Q = frames(model, p)
        p = p.at[1:-1].add(clip_moves(self.eta_anchor * anchor_step(model, self.anchor, p[1:-1], Q[1:-1]), p))
        # the push last: the iterate the loop stops at has just been made feasible
        dq, held = self.push(p, frames(model, p), data)
        p = p.at[1:-1].add(clip_moves(self.gamma * dq, p))
        L0, L1 = path_length(p0), path_length(p)
        h = constraint_values(self.constraint, with_midpoints(p)[1:], data)  # (the start is fixed)
        worst = jnp.min(h)
        # an iteration that lengthens a feasible path means the tangential steps and the push cycle
        scale = jnp.where((L1 > L0 * (1 + self.tol)) & (s.worst >= -0.5 * self.skin), 0.5 * s.scale,
                          jnp.minimum(1.0, 1.2 * s.scale))
        return TaskPathState(p, s.it + 1, jnp.abs(L1 - L0) / jnp.maximum(L1, 1e-30), worst, scale, held)

    def terminate(self, model, s: TaskPathState, data):
        moving = ((s.change > self.tol) & (s.scale > MIN_SCALE)) | (s.worst < -0.5 * self.skin)
        return ~((s.it < self.max_iter) & moving & jnp.isfinite(s.worst))

    def finish(self, model, s: TaskPathState, data) -> TaskPathResult:
        p = s.path
        h = constraint_values(self.constraint, with_midpoints(p), data)
        per = jnp.min(h, axis=0)
        worst = jnp.min(per)
        Q, Qm = path_frames(model, p)
        err, off, _ = path_certificates(model, self.anchor, p, Q, Qm)
        opt = self.optimality(p, Q, data)
        tol_m = manifold_tolerance(self.manifold_tol, self.anchor)
        rest = (s.change <= self.tol) | (s.scale <= MIN_SCALE)
        status = jnp.where(rest, jnp.where(opt <= self.optimality_tol, Status.SUCCESS, Status.STALLED), Status.MAX_ITER)
        status = jnp.where(off > tol_m, Status.OFF_MANIFOLD, status)
        status = jnp.where(worst < 0, Status.CONSTRAINT_VIOLATED, status)
        finite = jnp.all(jnp.isfinite(p)) & jnp.isfinite(worst) & jnp.isfinite(off)
        status = jnp.where(finite, status, Status.NON_FINITE).astype(jnp.int32)
        return TaskPathResult(p, path_length(p), status == Status.SUCCESS, s.it, status, worst, per, err, off, opt)


def task_space_path(model: TangentModel, path0: jax.Array, solver: TaskSpaceConstrained, data) -> TaskPathResult:
    """Run `TaskSpaceConstrained` from path0 [n, D] with constraint data `data` (un-jitted kernel), then
    `solver.respace` more rounds, each from the last round's path resampled to equal arc length.

    Why the rounds: the shorten step keeps the spacing that a start gives it, and a start through a
    saddle (a straight path through an obstacle's centre) bunches the points where the push first
    separated them (spacing 0.001-0.003 beside 0.12); the loop then stops at a stationary point of
    the *discrete* problem 4-9% longer than the shortest detour (measured on the sphere around a cap
    of radius 0.5, from six starts).  One or two re-spaced rounds reach it from every start (1.859
    against 1.849-1.855 for the analytic paths at r and r + 2 skin).  The rounds are one
    `lax.fori_loop` around one compiled solve; iterations add up over the rounds."""
    solver = solver.anchored(model)
    n = path0.shape[0]

    def round_(k, s):
        start = jnp.where(k == 0, path0, resample(s.path, n))
        out = solve(solver, model, start, data)
        return out._replace(it=out.it + jnp.where(k == 0, 0, s.it))

    s0 = solver.init(model, path0, data)
    return solver.finish(model, jax.lax.fori_loop(0, 1 + solver.respace, round_, s0), data)
