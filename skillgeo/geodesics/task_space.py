"""Geodesics under general inequality constraints h(q) >= 0 pulled back onto the learnt manifold.

Algorithm 1 (section II-C) bends a path away from obstacle *points in joint space*.  A robot user
states constraints in the world instead: the clearance of the robot's own collision geometry to a
sphere or a box, its self-clearance, joint limits.  All of these are functions h(q) [K] of one pose
(through the differentiable forward kinematics), feasible where h >= 0.  `TaskSpaceConstrained`
keeps every interior point of a path, and every segment midpoint, feasible while the path stays a
geodesic of the learnt manifold between fixed endpoints.  It is a sequential quadratic programme
(SQP) in the interior points' tangent coordinates.  One iteration, interior points q_i, i = 1..n-2:

1. Retraction onto the learnt manifold (the last accepted step is tangential, so it left the manifold
   to second order): one preconditioned err_M step along the normal space (`path.stick_step`) and
   one step onto the data (`skillgeo.geodesics.anchor`).
2. The QP.  With moves q_i + Q_i t_i (frames Q_i [D, d]) the discrete energy
   E = sum_j ||q_{j+1} - q_j||^2 is exactly the quadratic E + g^T t + 1/2 t^T K t with
   g_i = 2 Q_i^T (2 q_i - q_{i-1} - q_{i+1}) and K block tridiagonal, 4 I on the diagonal and
   -2 Q_i^T Q_{i+1} beside it (SPD: the endpoints are fixed).  Every constraint row at every
   interior point and every segment midpoint (the midpoints keep a chord from cutting a thin
   obstacle) is linearised and normalised to unit gradient (`linearise`, `PathRows`):
   c_r + u_r^T t >= 0, c_r = (h_r - skin) / |grad h_r| (a midpoint row moves with each of its ends
   at half the rate).  The step solves
       min_t 1/2 t^T (K + mu I) t + g^T t   s.t.  c + U t >= 0
   by the method of multipliers (`qp_step`): `QP_ROUNDS` multiplier updates
   lam <- (lam - rho (c + U t))_+, each after `QP_NEWTON` semi-smooth Newton steps on the augmented
   Lagrangian, (K + mu I + rho U_W^T U_W) t = -g + U_W^T (lam_W - rho c_W) over its active rows
   W = {lam - rho (c + U t) > 0}; rho = `RHO` x 4, the multipliers warm-started from the last
   iteration.  The system is dense, (n-2) d square, assembled from d x d blocks in O(n K d^2);
   one Cholesky factorisation per Newton step.  A Newton step whose active rows and right-hand side
   are those of the last one repeats it exactly: it and the rest of its round are skipped, and the
   QP ends once a multiplier update changes nothing (at most QP_ROUNDS x QP_NEWTON factorisations;
   the result bit for bit that of all of them).  Jittable, vmappable.
3. Globalisation: mu = damping + 4 (1 / scale - 1) is a Levenberg-Marquardt trust region.  The step
   q + Q t is accepted when it does not increase the augmented-Lagrangian merit
   phi = E + sum_r psi(c_r, lam_r),  psi = -lam c + rho c^2 / 2 where rho c < lam, else -lam^2 / (2 rho),
   with the QP's new multipliers and the normalisation at the step's start (`merit`); an exact QP step
   is a descent direction of phi (its derivative is at most -t^T (K + mu I) t).  An accepted step
   doubles scale (at most 1), a rejected one halves it and keeps the path.  (An l1 merit
   E + nu sum (skin - h)_+ rejected the full steps near the solution on the cup plan, the Maratos
   effect of the clearances' curvature: one start took 333 iterations, 28 with this merit.)

At a fixed point t = 0, so g = U^T lam with lam >= 0 on the rows held at skin: the KKT conditions
of the discrete energy, whose minimisers are equally spaced along the path and therefore KKT points
of the polyline length too (`kkt_optimality`'s measure).  The Gauss-Newton Hessian K ignores the
manifold's curvature (of order spacing^2 x curvature^2 against 4): near the solution the
iteration converges like Newton's method once the held rows are found (measured on the sphere
around a cap, r 0.3 and 0.5, four starts: 7-14 iterations over the three rounds of
`task_space_path`, optimality 2e-5 to 5e-5, lengths within 0.03% of the analytic reference at
r + skin).  The first-order heuristic this replaced (a slid Sobolev step, a damped push out of the
constraints and a halving step size) crept: it rested at optimality 0.1-0.3 on the 7-DoF cup plan,
and a restart from its own result shortened the path by 5-20%.

It stops once every row holds (h >= -skin / 2) and the QP step moves no point by more than `tol`
x the length (relative), or the trust region has shrunk below `MIN_SCALE`, or the length has stalled
(`STALL_TOL`, `STALL_ITERS`: the QP step and the retraction balance), or at max_iter.
`finish` certifies the result: SUCCESS only at rest with first-order optimality (`optimality`:
`kkt_optimality` over the rows of `rows`, those within 3 skin epsilon-active, <= optimality_tol),
min h >= 0 at every point and segment midpoint (`min_constraint`), off_manifold <= manifold_tol and
finite values; else STALLED (at rest, not optimal), CONSTRAINT_VIOLATED, OFF_MANIFOLD, MAX_ITER
(feasible but still moving) or NON_FINITE.

Cost per iteration: 2n - 3 constraint Jacobians (jacfwd, K x D) and as many constraint values (the
trial point), 4 frame evaluations at n points (stick with its n - 1 midpoints, anchor, QP),
at most QP_ROUNDS x QP_NEWTON Cholesky factorisations of size (n-2) d (skipping the repeats made
bench_core's constrained batch of 64 1.5x faster on the CPU, float32, bit-identical), the anchor's [n, N] distances.
The per-row products (row gradients in tangent coordinates, A t, w U^T U, U^T y) are written as
multiply-and-sum, not einsums: XLA:CPU runs a batched product with d-sized outputs as many tiny matrix
products (bench_core's single constrained path 34 -> 27 ms, batch of 64 1.2x faster); their sums over a
non-minor axis (the Newton blocks' K rows, the frames' D) by `halving_sum` (the constrained batch of 64 1.6x
faster again, `benchmarks/results/core_cpu_ab_halving.json`; the same statuses, lengths within float32 rounding).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.geodesics.anchor import AnchorField, anchor_field, anchor_step, manifold_tolerance
from skillgeo.geodesics.driver import solve
from skillgeo.geodesics.optimality import kkt_optimality
from skillgeo.geodesics.path import (
    clip_moves, frames, inv_laplacian, path_frames, path_length, resample, safe_norm, stall_count, stick_step,
    with_midpoints,
)
from skillgeo.geodesics.stick_shorten import path_certificates
from skillgeo.manifold.model import TangentModel
from skillgeo.status import Status

__all__ = ["TaskSpaceConstrained", "TaskPathResult", "task_space_path", "constraint_values", "with_midpoints", "MIN_SCALE"]

MIN_SCALE = 1e-3  # the tangential steps shrunk below this factor: the feasible path is at rest
QP_ROUNDS = 4  # augmented-Lagrangian multiplier updates of one QP solve
QP_NEWTON = 3  # Newton steps on the augmented Lagrangian per multiplier update
RHO = 1e2  # the QP's penalty, relative to the energy Hessian's diagonal 4
# at rest also when a feasible path's length changed by <= STALL_TOL (relative) in STALL_ITERS steps in a row:
# the learnt tangent planes are not exactly tangent to the data's surface, so the QP's tangential step and
# the retraction onto the data can balance with a step of a fixed small size (bench_core's constrained batch,
# float32: 31 of 35 polished paths kept a QP step of ~5e-4 x the length, the length fixed to 1e-6, until
# the iteration cap)
STALL_TOL = 1e-5
STALL_ITERS = 3
OPTIMALITY_TOL = 5e-2  # the largest `kkt_optimality` of a SUCCESS (TaskSpaceConstrained.optimality_tol)


class TaskPathState(NamedTuple):
    path: jax.Array  # [n, D]
    it: jax.Array  # []
    change: jax.Array  # [] the last QP step's largest point move relative to the length, / scale
    worst: jax.Array  # [] min h over the interior points and the segment midpoints
    scale: jax.Array  # [] trust-region factor (halved by a rejected step, doubled by an accepted one)
    lam: jax.Array  # [2n-3, K] multipliers of the normalised rows (`linearise`), the QP's warm start
    length: jax.Array  # [] path length after the last step
    stall: jax.Array  # [] consecutive steps that changed the length by <= STALL_TOL (relative)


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


def halving_sum(x: jax.Array, axis: int) -> jax.Array:
    """x summed over one axis by pairwise halving (log2 of its size in slice-and-add steps that fuse into one
    loop).  XLA:CPU reduces a non-minor axis with a scalar loop: the QP's Newton blocks (K rows of d x d outer
    products summed per path row) took 3.8 ms for bench_core's constrained batch of 64 as `jnp.sum`, 0.3 ms so."""
    x = jnp.moveaxis(x, axis, 0)
    while x.shape[0] > 1:
        h = x.shape[0] // 2
        x = jnp.concatenate([x[:h] + x[h:2 * h], x[2 * h:]]) if x.shape[0] % 2 else x[:h] + x[h:]
    return x[0]


def constraint_values(constraint: Callable, path: jax.Array, data: Any) -> jax.Array:
    """[n, K] h(q_i) at every point of path [n, D]."""
    return jax.vmap(lambda q: constraint(q, data))(path)


class PathRows(NamedTuple):
    """The constraint rows of a path [n, D] linearised for the QP (`TaskSpaceConstrained.linearise`):
    rows r over the n - 2 interior points then the n - 1 segment midpoints, K constraints each.
    h [2n-3, K] values; c [2n-3, K] (h - skin) / |grad h| (0 where not used); use [2n-3, K] bool
    (finite, non-zero gradient, c below a spacing); UL, UR [2n-3, K, d] the unit gradient with
    respect to the row's left / right point in its tangent coordinates (a point row: UR = 0);
    inv [2n-3, K] 1 / |grad h| (0: not a row)."""

    h: jax.Array
    c: jax.Array
    use: jax.Array
    UL: jax.Array
    UR: jax.Array
    inv: jax.Array


def _row_points(n: int) -> tuple[np.ndarray, np.ndarray]:
    """([2n-3], [2n-3]) the path points whose tangent moves a row of `PathRows` follows (left, right):
    interior point i: (i, i); midpoint j: (j, j + 1)."""
    pts = np.arange(1, n - 1)
    return np.concatenate([pts, np.arange(n - 1)]), np.concatenate([pts, np.arange(1, n)])


@partial(jax.tree_util.register_dataclass,
         data_fields=["skin", "eta_length", "eta_stick", "eta_anchor", "damping", "tol", "manifold_tol",
                      "optimality_tol", "anchor"],
         meta_fields=["constraint", "max_iter", "respace"])
@dataclasses.dataclass(frozen=True)
class TaskSpaceConstrained:
    """Constraints h(q) >= 0 on a path's interior points and segment midpoints, on the learnt manifold
    (the SQP of the module docstring).

    constraint: static, a hashable JAX function h(q [D], data) -> [K] (e.g. a module-level function);
    consts of `init` / `step`: its data (obstacles, margins, the robot's kinematics), a pytree.
    Traced: skin (the QP's target margin: rows are held at h = skin), eta_length (fraction of the QP
    step taken, (0, 1]), eta_stick, eta_anchor (the retraction's steps), damping (the smallest
    Levenberg-Marquardt mu of the QP), tol (at rest: the QP step moves no point by more than tol x
    the length), manifold_tol (<= 0: the default), optimality_tol (the largest `optimality` of a
    SUCCESS), anchor (`anchored`).  y0 of `init`: the initial path [n, D] (endpoints kept).  Static:
    max_iter (per round), respace (`task_space_path`'s re-spacing rounds)."""

    constraint: Callable
    skin: jax.Array | float = 0.005
    eta_length: jax.Array | float = 1.0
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

    def linearise(self, p: jax.Array, Q: jax.Array, data) -> PathRows:
        """`PathRows` of path p [n, D] (frames Q [n, D, d]): every constraint row at the interior points
        and at all segment midpoints, linearised in the interior points' tangent coordinates and
        normalised to unit gradient (module docstring, the QP)."""
        n = p.shape[0]
        pts = jnp.concatenate([p[1:-1], 0.5 * (p[1:] + p[:-1])])
        h, J = jax.vmap(lambda q: (self.constraint(q, data), jax.jacfwd(self.constraint)(q, data)))(pts)
        il, ir = _row_points(n)  # [2n-3] the path points each row's left / right gradient belongs to
        # a point row moves with its point; a midpoint row with each of its two ends at half the rate
        # (an endpoint is fixed: its part is 0)
        wl = np.concatenate([np.ones(n - 2), 0.5 * (np.arange(n - 1) > 0)])
        wr = np.concatenate([np.zeros(n - 2), 0.5 * (np.arange(1, n) < n - 1)])
        GL = halving_sum(J[..., None] * Q[il][:, None], axis=2) * jnp.asarray(wl, p.dtype)[:, None, None]
        GR = halving_sum(J[..., None] * Q[ir][:, None], axis=2) * jnp.asarray(wr, p.dtype)[:, None, None]
        nrm = jnp.sqrt(jnp.sum(GL * GL, -1) + jnp.sum(GR * GR, -1))  # [2n-3, K]
        use = jnp.isfinite(h) & jnp.isfinite(nrm) & (nrm > 0)
        inv = jnp.where(use, 1.0 / jnp.where(use, nrm, 1.0), 0.0)
        c = jnp.where(use, (h - self.skin) * inv, 0.0)
        return PathRows(h, c, use, GL * inv[..., None], GR * inv[..., None], inv)

    def qp_step(self, p: jax.Array, Q: jax.Array, rows: PathRows, lam0: jax.Array, mu) -> tuple[jax.Array, jax.Array]:
        """(t [n-2, d], lam [2n-3, K]): the QP step of the interior points in their tangent coordinates
        and the multipliers of the normalised rows, by `QP_ROUNDS` x `QP_NEWTON` augmented-Lagrangian Newton
        steps from the multipliers lam0 [2n-3, K], with Levenberg-Marquardt damping mu [] (module docstring)."""
        n, d = p.shape[0], Q.shape[-1]
        m = n - 2
        dt = p.dtype
        il, ir = _row_points(n)
        Qi = Q[1:-1]
        # energy sum_j ||d_j + Q_{j+1} t_{j+1} - Q_j t_j||^2: gradient 2 Q_i^T (2 q_i - q_{i-1} - q_{i+1}),
        # Hessian blocks 4 I (+ damping) on the diagonal, -2 Q_i^T Q_{i+1} beside it
        g = 2.0 * halving_sum(Qi * (2.0 * p[1:-1] - p[:-2] - p[2:])[..., None], axis=1).reshape(-1)
        off = -2.0 * halving_sum(Qi[:-1, :, :, None] * Qi[1:, :, None, :], axis=1)  # [m-1, d, d]
        UL, UR, c, use = rows.UL, rows.UR, rows.c, rows.use
        rho = RHO * 4.0
        # rows r < m are interior point r's own (UR = 0); row m + j is segment j's midpoint, whose left
        # end is interior point j - 1 (j >= 1; UL = 0 at j = 0) and right end interior point j (j <= m - 1;
        # UR = 0 at j = m).  The QP's matrices are block tridiagonal in the interior points: a block
        # collects at most three rows, placed directly (no products with one-hot selectors).

        def gather(t):  # [m, d] -> ([2n-3, d], [2n-3, d]): each row's left / right point's move (0: an endpoint)
            tp = jnp.concatenate([jnp.zeros((1, d), dt), t, jnp.zeros((1, d), dt)])
            return tp[il], tp[ir]

        def apply(t):  # [m*d] -> [2n-3, K] A t
            TL, TR = gather(t.reshape(m, d))
            return jnp.sum(UL * TL[:, None] + UR * TR[:, None], axis=-1)

        def scatter(vl, vr):  # rows' left / right parts [2n-3, d] -> per interior point [m, d]
            return vl[:m] + vl[m + 1:] + vr[m:-1]

        def active(t, lam):  # the AL's active rows at t, and the multiplier part of its right-hand side
            act = use & (lam - rho * (c + apply(t)) > 0)
            return act, jnp.where(act, lam - rho * c, 0.0)

        def newton(act, y):  # the AL's minimiser in t for fixed multipliers (piecewise quadratic) on active rows act
            w = jnp.where(act, rho, 0.0)  # [2n-3, K]
            wUL, wUR = w[..., None] * UL, w[..., None] * UR
            BLL = halving_sum(wUL[..., :, None] * UL[..., None, :], axis=1)
            BRR = halving_sum(wUR[..., :, None] * UR[..., None, :], axis=1)
            BLR = halving_sum(wUL[..., :, None] * UR[..., None, :], axis=1)
            diag = (BLL[:m] + BLL[m + 1:]) + BRR[m:-1] + (4.0 + mu) * jnp.eye(d, dtype=dt)  # [m, d, d]
            upper = off + BLR[m + 1:-1]  # [m-1, d, d] block (i, i + 1)
            H = jnp.zeros((m, m, d, d), dt)
            ii = np.arange(m)
            H = H.at[ii, ii].set(diag).at[ii[:-1], ii[1:]].set(upper)
            H = H.at[ii[1:], ii[:-1]].set(jnp.swapaxes(upper, 1, 2))
            rhs = -g + scatter(jnp.sum(y[..., None] * UL, axis=1), jnp.sum(y[..., None] * UR, axis=1)).reshape(-1)
            H = H.transpose(0, 2, 1, 3).reshape(m * d, m * d)
            return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(H), rhs)

        def update(t, lam):  # the multiplier update that ends a round
            return jnp.where(use, jnp.maximum(lam - rho * (c + apply(t)), 0.0), 0.0)

        # QP_ROUNDS rounds of QP_NEWTON Newton steps and a multiplier update, one Newton step a trip.  t is the
        # solve of the (active rows, right-hand side) it was computed from: a step whose pair is the same
        # again repeats t exactly, and so does the rest of its round, which is skipped to the multiplier update
        # (and the whole solve ends when that leaves the multipliers as they are).  The result is that of the
        # fixed QP_ROUNDS x QP_NEWTON steps, bit for bit, in fewer factorisations.
        def trip(s):
            t, lam, act, y, r, k = s
            t = newton(act, y)
            act_t, y_t = act, y
            k = k + 1
            end = k == QP_NEWTON
            lam = jnp.where(end, update(t, lam), lam)
            r, k = jnp.where(end, r + 1, r), jnp.where(end, 0, k)
            act, y = active(t, lam)
            same = (r < QP_ROUNDS) & jnp.all(act == act_t) & jnp.all(y == y_t)
            lam_next = update(t, lam)
            fixed = same & jnp.all(lam_next == lam)
            lam = jnp.where(same, lam_next, lam)
            r = jnp.where(fixed, QP_ROUNDS, jnp.where(same, r + 1, r))
            k = jnp.where(same, 0, k)
            act, y = jax.tree.map(lambda a, b: jnp.where(same, a, b), active(t, lam), (act, y))
            return t, lam, act, y, r, k

        lam = jnp.where(use, lam0, 0.0)
        t = jnp.zeros(m * d, dt)
        act, y = active(t, lam)
        zero = jnp.asarray(0)
        t, lam = jax.lax.while_loop(lambda s: s[4] < QP_ROUNDS, trip, (t, lam, act, y, zero, zero))[:2]
        return t.reshape(m, d), lam

    def merit(self, p: jax.Array, h: jax.Array, rows: PathRows, lam: jax.Array) -> jax.Array:
        """[] the augmented-Lagrangian merit E + sum_r psi(c_r, lam_r) of path p [n, D] with row values
        h [2n-3, K] (`linearise`'s order), c_r = (h_r - skin) / |grad h_r| normalised as in `rows`
        (frozen at the step's start), multipliers lam [2n-3, K] (module docstring)."""
        rho = RHO * 4.0
        c = jnp.where(rows.use, (h - self.skin) * rows.inv, 0.0)
        psi = jnp.where(rho * c < lam, -lam * c + 0.5 * rho * c * c, -0.5 * lam * lam / rho)
        psi = jnp.where(jnp.isnan(h), jnp.inf, jnp.where(rows.use, psi, 0.0))
        return jnp.sum(jnp.diff(p, axis=0) ** 2) + jnp.sum(psi)

    def optimality(self, p: jax.Array, Q: jax.Array, data) -> jax.Array:
        """[] `kkt_optimality` of path p [n, D] (frames Q [n, D, d]) over its `rows`, the rows within
        3 skin epsilon-active (the QP holds rows at skin)."""
        H, A = self.rows(p, Q, data)
        return kkt_optimality(p, Q, H, A, 3.0 * self.skin)

    def init(self, model, path0, data) -> TaskPathState:
        h = constraint_values(self.constraint, with_midpoints(path0)[1:], data)
        n = path0.shape[0]
        return TaskPathState(path0, jnp.asarray(0), jnp.asarray(jnp.inf, path0.dtype), jnp.min(h), jnp.asarray(1.0, path0.dtype),
                             jnp.zeros((2 * n - 3, h.shape[-1]), path0.dtype), path_length(path0), jnp.asarray(0))

    def step(self, model, s: TaskPathState, data) -> TaskPathState:
        n = s.path.shape[0]
        # retraction onto the learnt manifold first (the last accepted QP step left it to second order):
        # a stick step along the normal space, then the anchor step onto the data
        p = stick_step(model, s.path, frames(model, s.path), inv_laplacian(n, s.path.dtype), self.eta_stick)
        Q = frames(model, p)
        p = p.at[1:-1].add(clip_moves(self.eta_anchor * anchor_step(model, self.anchor, p[1:-1], Q[1:-1]), p))
        Q = frames(model, p)
        rows = self.linearise(p, Q, data)
        # the trust region: Levenberg-Marquardt damping of the QP's Hessian, 4 (1 / scale - 1)
        t, lam = self.qp_step(p, Q, rows, s.lam, self.damping + 4.0 * (1.0 / s.scale - 1.0))
        L = jnp.maximum(path_length(p), jnp.finfo(p.dtype).tiny)
        big = jnp.max(safe_norm(t))
        q = p.at[1:-1].add(self.eta_length * jnp.sum(Q[1:-1] * t[:, None], axis=-1))
        hq = constraint_values(self.constraint, jnp.concatenate([q[1:-1], 0.5 * (q[1:] + q[:-1])]), data)
        accept = self.merit(q, hq, rows, lam) <= self.merit(p, rows.h, rows, lam)
        path = jnp.where(accept, q, p)
        worst = jnp.min(jnp.where(accept, hq, rows.h))
        scale = jnp.where(accept, jnp.minimum(1.0, 2.0 * s.scale), 0.5 * s.scale)
        change = self.eta_length * big / (s.scale * L)  # ~ the undamped step (mu ~ 4 / scale)
        length = path_length(path)
        stall = stall_count(length, s.length, s.stall, STALL_TOL)
        return TaskPathState(path, s.it + 1, change, worst, scale, lam, length, stall)

    def at_rest(self, s: TaskPathState) -> jax.Array:
        """[] the QP step is below tol, the trust region has shrunk below `MIN_SCALE`, or the length has
        stalled (`STALL_TOL`) on a feasible path (min h >= -skin / 2)."""
        stalled = (s.stall >= STALL_ITERS) & (s.worst >= -0.5 * self.skin)
        return (s.change <= self.tol) | (s.scale <= MIN_SCALE) | stalled

    def terminate(self, model, s: TaskPathState, data):
        moving = ~self.at_rest(s) | (s.worst < -0.5 * self.skin)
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
        rest = self.at_rest(s)
        status = jnp.where(rest, jnp.where(opt <= self.optimality_tol, Status.SUCCESS, Status.STALLED), Status.MAX_ITER)
        status = jnp.where(off > tol_m, Status.OFF_MANIFOLD, status)
        status = jnp.where(worst < 0, Status.CONSTRAINT_VIOLATED, status)
        finite = jnp.all(jnp.isfinite(p)) & jnp.isfinite(worst) & jnp.isfinite(off)
        status = jnp.where(finite, status, Status.NON_FINITE).astype(jnp.int32)
        return TaskPathResult(p, path_length(p), status == Status.SUCCESS, s.it, status, worst, per, err, off, opt)


def task_space_path(model: TangentModel, path0: jax.Array, solver: TaskSpaceConstrained, data) -> TaskPathResult:
    """Run `TaskSpaceConstrained` from path0 [n, D] with constraint data `data` (un-jitted kernel), then
    `solver.respace` more rounds, each from the last round's path resampled to equal arc length.

    Why the rounds: the first-order solver that preceded the SQP kept the spacing a start gave it and,
    from a start through a saddle (a straight path through an obstacle's centre), stopped at a
    stationary point of the *discrete* problem 4-9% longer than the shortest detour; re-spaced rounds
    reached it from every start.  The SQP's energy spaces the points by itself (on the cap it reaches
    the same KKT point from the saddle and from bent starts); the rounds stay as a safeguard and cost
    a few iterations each once the first has converged.  The rounds are one
    `lax.fori_loop` around one compiled solve; iterations add up over the rounds."""
    solver = solver.anchored(model)
    n = path0.shape[0]

    def round_(k, s):
        start = jnp.where(k == 0, path0, resample(s.path, n))
        out = solve(solver, model, start, data)
        return out._replace(it=out.it + jnp.where(k == 0, 0, s.it))

    s0 = solver.init(model, path0, data)
    return solver.finish(model, jax.lax.fori_loop(0, 1 + solver.respace, round_, s0), data)
