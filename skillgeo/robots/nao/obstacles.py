"""Obstacles for Nao steps: a ball in the support-sole frame S, and the floor.

Obstacles (a ball, centre ``c`` and radius ``r`` in frame ``S``; the swing sole point ``p_sw^S``
must keep ``||p_sw^S - c|| >= r + margin``, the paper's foot-midpoint-vs-circle test of Fig. 6):

* :func:`avoid_joint_space` (the paper's way, section II-C): joint-space obstacle points are
  manifold points (training samples, a pool of generated geodesic points, and the unconstrained
  path resampled densely) whose swing sole lies inside the inflated ball; then
  ``skillgeo.constrained_geodesic`` (Algorithm 1) keeps the path away from them.
* :func:`avoid_task_space` (task-space pull-back, :class:`TaskSpaceRefine`): constraints
  ``h(q) >= 0`` (:class:`Ball`, :class:`FloorProfile`) on the swing sole; every interior point
  with ``h < skin`` is moved by the Gauss-Newton step ``dq = (skin - h) P g / ||P g||^2``
  (``g = grad h``, ``P`` the learnt tangent projector), then curvature smoothing and a length
  (Sobolev) step in the tangent space and a stick step on err_M, until at rest with every
  constraint met.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.algorithm1 import curvature, mean_curvature
from skillgeo.geodesics.driver import solve
from skillgeo.geodesics.path import (
    clip_moves, frames, inv_laplacian, path_length, resample, safe_norm, stick_step, tangential,
)
from skillgeo.robots.nao import skills as sk
from skillgeo.robots.nao.generate import StepBatch, StepOptions, generate_steps, random_step_goals, sole_paths

__all__ = ["Ball", "FloorProfile", "TaskSpaceRefine", "ball_distance", "obstacle_pool", "floor_points",
           "FLOOR_DEPTHS", "avoid_joint_space", "avoid_task_space", "lift_swing", "refine_path"]


def ball_distance(sole, centre, radius):
    """Signed distance ``[..., P]`` from sole points ``[..., P, 3]`` to the ball surface."""
    return jnp.linalg.norm(sole - centre[..., None, :], axis=-1) - radius[..., None]


def obstacle_pool(skills: sk.SkillSet, leg: int, rng: np.random.Generator, n_geodesics: int = 64,
                  opts: StepOptions = StepOptions()) -> np.ndarray:
    """Dense on-manifold points ``[m, 11]`` of the swing manifold: training samples + the via points
    of ``n_geodesics`` generated swings (random targets)."""
    s, g, _, _ = random_step_goals(n_geodesics, leg, rng)
    st = generate_steps(skills, leg, s, g, opts=opts)
    ok = np.asarray(st.status) == 0  # Status.SUCCESS
    pts = np.asarray(st.leg[:, :opts.n_swing])[ok].reshape(-1, sk.D)
    return np.concatenate([np.asarray(skills.swing(leg).samples), pts])


#: Depths (m) below the floor of the joint-space floor no-go points (:func:`floor_points`).
FLOOR_DEPTHS = (0.004, 0.012)


def floor_points(skills: sk.SkillSet, leg: int, swing, *, depths=FLOOR_DEPTHS, n: int = 32, tol: float = 1e-3):
    """Joint-space floor no-go points: on-manifold poses whose swing sole is below the floor.

    For every point of each swing ``[B, P, 11]`` resampled to ``n`` points and every depth ``h`` of
    ``depths``, ``skillgeo.reach`` on the swing manifold (started at that point) moves the sole to
    the point's x-y at height ``-h``.  Returns ``(points [B, n * len(depths), 11], ok [B, ...])``,
    ok where the reach residual is below ``tol`` (m).  Points beyond the data's support are kept:
    they only need to be manifold points that a path must not visit.
    """
    import skillgeo as sg

    model = skills.swing(leg)
    dt = model.theta.dtype
    dense = jax.vmap(lambda p: resample(p, n))(jnp.asarray(swing, dt)) if swing.shape[1] != n else jnp.asarray(swing, dt)
    B, k = dense.shape[0], len(depths)
    sole = np.asarray(sole_paths(dense, leg))
    tgt = np.repeat(sole[:, :, None], k, axis=2)
    tgt[..., 2] = -np.asarray(depths, float)
    q0 = np.repeat(np.asarray(dense)[:, :, None], k, axis=2)
    fk = sk.swing_task_left if leg == 0 else sk.swing_task_right
    r = sg.reach(model, q0.reshape(-1, sk.D), fk, tgt.reshape(-1, 3), tol=0.1 * tol, max_iter=40)
    ok = np.asarray(r.residual) < tol
    return np.asarray(r.q).reshape(B, n * k, sk.D), ok.reshape(B, n * k)


def avoid_joint_space(skills: sk.SkillSet, leg: int, steps: StepBatch, centre, radius, pool, *,
                      margin: float = 0.01, opts: StepOptions = StepOptions(), dense: int = 64,
                      max_iter: int = 1500, floor_depths=FLOOR_DEPTHS):
    """Constrained swings around a ball, the paper's way (module docstring, (a)).

    centre [B, 3], radius [B] (frame S).  Obstacle points: every point of ``pool [m, 11]`` and of the
    unconstrained swing resampled to ``dense`` points whose swing sole is within ``radius +
    margin`` of the centre, plus the floor: the points of :func:`floor_points` (``floor_depths``;
    ``()`` leaves them out) and every candidate whose sole is deeper than the shallowest depth,
    except those within the force range (2.2 segment lengths of the swing) of an endpoint, which
    would make the endpoints themselves infeasible (padded + masked).  Without the floor the ball
    points alone let the path escape under the ball, through the floor.
    Returns ``(ConstrainedResult, obstacles [B, M, 11], mask [B, M])``.
    """
    import skillgeo as sg

    model = skills.swing(leg)
    swing = np.asarray(steps.leg[:, :opts.n_swing])
    dense_pts = np.asarray(jax.vmap(lambda p: resample(p, dense))(jnp.asarray(swing)))
    B = swing.shape[0]
    cand = np.concatenate([np.broadcast_to(pool, (B,) + pool.shape), dense_pts], 1)  # [B, M, 11]
    sole = np.asarray(sole_paths(jnp.asarray(cand), leg))
    d = np.linalg.norm(sole - np.asarray(centre)[:, None], axis=-1)
    mask = d < (np.asarray(radius) + margin)[:, None]
    if len(floor_depths):
        geo = np.asarray(sg.geodesic(model, swing[:, 0], swing[:, -1], n_points=opts.n_swing).path)
        fp, fok = floor_points(skills, leg, np.concatenate([swing, geo], 1), depths=floor_depths)
        below = np.concatenate([sole[..., 2] < -min(floor_depths), fok], 1)
        cand = np.concatenate([cand, fp], 1)
        seg = np.linalg.norm(np.diff(geo, axis=1), axis=-1).sum(1) / (opts.n_swing - 1)
        end_d = np.minimum(np.linalg.norm(cand - swing[:, :1], axis=-1), np.linalg.norm(cand - swing[:, -1:], axis=-1))
        mask = np.concatenate([mask, np.zeros_like(fok)], 1) | (below & (end_d > 2.05 * seg[:, None]))
    mask[:, 0] |= ~mask.any(1)  # constrained_geodesic needs a valid point; flagged below
    res = sg.constrained_geodesic(model, swing[:, 0], swing[:, -1], cand, mask=mask, n_points=opts.n_swing,
                                  max_iter=max_iter)
    return res, cand, mask


class Ball(NamedTuple):
    """A ball obstacle in frame S: centre [3], radius [] (<= 0: no ball), margin []; the sole point p
    [3] must keep h(p) = ||p - c|| - (r + margin) >= 0."""

    centre: jax.Array
    radius: jax.Array
    margin: jax.Array

    def h(self, p: jax.Array) -> jax.Array:
        return jnp.where(self.radius > 0, safe_norm(p - self.centre) - (self.radius + self.margin), 1.0)


class FloorProfile(NamedTuple):
    """The swing's floor clearance: via point i of n (s_i = i / (n - 1)) keeps its sole height
    h_i(p) = p_z - min_apex sin(pi s_i) >= 0."""

    min_apex: jax.Array

    def heights(self, n: int, dtype) -> jax.Array:
        """[n - 2] required sole heights of the interior via points."""
        return (self.min_apex * jnp.sin(jnp.pi * jnp.arange(n, dtype=dtype) / (n - 1)))[1:-1]

    def h(self, p: jax.Array, z_min: jax.Array) -> jax.Array:
        return p[2] - z_min


class SoleConstraints(NamedTuple):
    """The per-path constants of :class:`TaskSpaceRefine`: a :class:`Ball` and a :class:`FloorProfile`."""

    ball: Ball
    floor: FloorProfile


#: TaskSpaceRefine stops when an iteration changes the path length by less than this (relative)
REFINE_TOL = 1e-3


@partial(jax.tree_util.register_dataclass, data_fields=["skin", "gamma", "gamma_smooth", "eta_length", "eta_stick"],
         meta_fields=["leg", "max_iter"])
@dataclasses.dataclass(frozen=True)
class TaskSpaceRefine:
    """Task-space constraints pulled back through the FK onto the learnt tangent spaces.

    Constraints h >= 0 on the interior via points q_i (consts: :class:`SoleConstraints`) of the
    swing sole p_sw^S(q).  Per iteration: a Gauss-Newton push dq_i = sum_h (skin - h)_+ P g_h / ||P g_h||^2
    (g_h = grad h), trust-region clipped (gamma); curvature smoothing gamma_smooth s^2 P (C_i - Cbar);
    a Sobolev length step (eta_length) on the points where no constraint is active; a stick step
    on err_M (eta_stick).  It stops once every constraint holds (within skin / 2) and an iteration
    changes the path length by less than `REFINE_TOL` (relative), or after max_iter iterations.
    Traced: skin ... eta_stick; static: leg, max_iter.  y0 of `init`: the path [n, 11]."""

    skin: jax.Array | float = 0.002
    gamma: jax.Array | float = 0.5
    gamma_smooth: jax.Array | float = 0.2
    eta_length: jax.Array | float = 0.05
    eta_stick: jax.Array | float = 0.5
    leg: int = 0
    max_iter: int = 300

    def constraints(self, q, z_min, c: SoleConstraints):
        """[2] (ball, floor) constraint values h at the pose q [11]."""
        p = sk.swing_sole_rel(q, self.leg)
        return jnp.stack([c.ball.h(p), c.floor.h(p, z_min)])

    def pushes(self, p, Q, z_min, c: SoleConstraints):
        hv, g = jax.vmap(lambda q, zm: (self.constraints(q, zm, c), jax.jacfwd(self.constraints)(q, zm, c)))(p[1:-1], z_min)
        pg = jnp.einsum("kDd,kcd->kcD", Q[1:-1], jnp.einsum("kDd,kcD->kcd", Q[1:-1], g))
        viol = jnp.maximum(self.skin - hv, 0.0)
        dq = jnp.sum((viol / jnp.maximum(jnp.sum(pg * pg, -1), 1e-12))[..., None] * pg, axis=1)
        return dq, jnp.any(hv <= self.skin, axis=1)

    def init(self, model, path0, c: SoleConstraints):
        return path0, jnp.asarray(0), jnp.asarray(jnp.inf, path0.dtype)

    def step(self, model, s, c: SoleConstraints):
        p0, it, _ = s
        n = p0.shape[0]
        Linv = inv_laplacian(n, p0.dtype)
        z_min = c.floor.heights(n, p0.dtype)
        p = p0
        Q = frames(model, p)
        dq, _ = self.pushes(p, Q, z_min, c)
        p = p.at[1:-1].add(clip_moves(self.gamma * dq, p))
        Q = frames(model, p)
        ell = path_length(p) / (n - 1)
        smooth = tangential(Q[1:-1], (curvature(p, ell) - mean_curvature(p, ell)) * ell * ell)
        p = p.at[1:-1].add(self.gamma_smooth * smooth)
        Q = frames(model, p)
        _, active = self.pushes(p, Q, z_min, c)
        glen = 2.0 * (2.0 * p[1:-1] - p[:-2] - p[2:])
        sl = tangential(Q[1:-1], Linv @ tangential(Q[1:-1], glen))
        p = p.at[1:-1].add(-clip_moves(jnp.where(active[:, None], 0.0, self.eta_length * sl), p))
        p = stick_step(model, p, frames(model, p), Linv, self.eta_stick)
        L0, L1 = path_length(p0), path_length(p)
        return p, it + 1, jnp.abs(L1 - L0) / jnp.maximum(L1, 1e-30)

    def terminate(self, model, s, c: SoleConstraints):
        p, it, change = s
        hv = jax.vmap(lambda q, zm: self.constraints(q, zm, c))(p[1:-1], c.floor.heights(p.shape[0], p.dtype))
        # stop early once every constraint holds (within half the skin) and the length is at rest:
        # after that the smoothing and length steps only creep (measured: 1e-4 relative per iteration)
        return ~((it < self.max_iter) & ((change > REFINE_TOL) | jnp.any(hv < -0.5 * self.skin)))

    def finish(self, model, s, c: SoleConstraints):
        """(path [n, 11], ball clearance [] = min_i ||p_sw^S(q_i) - c|| - r over the via points)."""
        p = s[0]
        sole = jax.vmap(lambda q: sk.swing_sole_rel(q, self.leg))(p)
        return p, jnp.min(safe_norm(sole - c.ball.centre)) - c.ball.radius


def refine_path(model, path0, solver: TaskSpaceRefine, c: SoleConstraints):
    """Run :class:`TaskSpaceRefine` on one path [n, 11] (un-jitted kernel): (path, ball clearance [])."""
    return solver.finish(model, solve(solver, model, path0, c), c)


def lift_swing(model, path, leg: int, opts: StepOptions):
    """The generated swing [n, 11] lifted to the floor clearance profile of opts (no ball)."""
    dt = path.dtype
    solver = TaskSpaceRefine(*(jnp.asarray(v, dt) for v in (0.002, 0.5, 0.2, 0.05, 0.5)), leg=leg,
                             max_iter=opts.lift_iter)
    c = SoleConstraints(Ball(jnp.zeros(3, dt), jnp.asarray(-1.0, dt), jnp.asarray(0.01, dt)),
                        FloorProfile(jnp.asarray(opts.min_apex, dt)))
    return refine_path(model, path, solver, c)[0]


@jit
def _avoid_task_jit(model, paths, centre, radius, margin, min_apex, solver):
    def one(p, ce, r):
        return refine_path(model, p, solver, SoleConstraints(Ball(ce, r, margin), FloorProfile(min_apex)))

    return jax.vmap(one)(paths, centre, radius)


def avoid_task_space(skills: sk.SkillSet, leg: int, steps: StepBatch, centre, radius, *, margin: float = 0.01,
                     skin: float = 0.002, gamma: float = 0.5, gamma_smooth: float = 0.2, eta_length: float = 0.05,
                     eta_stick: float = 0.5, n_iter: int = 300, opts: StepOptions = StepOptions()):
    """Constrained swings around a ball through the differentiable FK (module docstring).

    Starts from the generated swing of ``steps``; keeps the floor clearance profile of ``opts``.
    centre [B, 3], radius [B] in frame S.  Returns ``(paths [B, n_swing, 11], clearance [B])``
    with clearance = min_i ||p_sw^S(q_i) - c|| - r at the via points.
    """
    model = skills.swing(leg)
    dt = model.theta.dtype
    swing = jnp.asarray(steps.leg[:, :opts.n_swing], dt)
    solver = TaskSpaceRefine(*(jnp.asarray(v, dt) for v in (skin, gamma, gamma_smooth, eta_length, eta_stick)),
                             leg=int(leg), max_iter=int(n_iter))
    return _avoid_task_jit(model, swing, jnp.asarray(centre, dt), jnp.asarray(radius, dt), jnp.asarray(margin, dt),
                           jnp.asarray(opts.min_apex, dt), solver)
