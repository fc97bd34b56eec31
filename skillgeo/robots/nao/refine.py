"""Task-space constraints on a Nao swing, pulled back through the FK (:class:`TaskSpaceRefine`).

Constraints ``h(q) >= 0`` on the swing sole ``p_sw^S(q)`` (frame S): a :class:`Ball` to keep away
from and a :class:`FloorProfile` (the sole's clearance above the floor along the swing).  Used by
step generation (:func:`lift_swing`, the floor only) and by the task-space ball avoidance
(:func:`skillgeo.robots.nao.obstacles.avoid_task_space`).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from skillgeo.geodesics.algorithm1 import curvature, mean_curvature
from skillgeo.geodesics.driver import solve
from skillgeo.geodesics.path import clip_moves, frames, inv_laplacian, path_length, safe_norm, stick_step, tangential
from skillgeo.robots.nao import skills as sk

__all__ = ["Ball", "FloorProfile", "SoleConstraints", "TaskSpaceRefine", "REFINE_TOL", "refine_path", "lift_swing"]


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


def lift_swing(model, path, leg: int, min_apex: float, max_iter: int):
    """The generated swing [n, 11] lifted to the floor clearance profile of min_apex (m; no ball)."""
    dt = path.dtype
    solver = TaskSpaceRefine(*(jnp.asarray(v, dt) for v in (0.002, 0.5, 0.2, 0.05, 0.5)), leg=leg, max_iter=max_iter)
    c = SoleConstraints(Ball(jnp.zeros(3, dt), jnp.asarray(-1.0, dt), jnp.asarray(0.01, dt)),
                        FloorProfile(jnp.asarray(min_apex, dt)))
    return refine_path(model, path, solver, c)[0]
