"""Discrete-path utilities shared by geodesics, constrained geodesics and reaching.

A path is [n, D] via points q_1..q_n with fixed endpoints.  All functions act on
one path; vmap outside.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from skillgeo.manifold.model import TangentModel, tangent_basis

__all__ = [
    "with_midpoints",
    "stall_count",
    "frames",
    "path_frames",
    "tangential",
    "normal",
    "path_length",
    "resample",
    "safe_norm",
    "inv_laplacian",
    "err_manifold",
    "stick_step",
    "support_distance",
    "clip_moves",
]


def stall_count(length: jax.Array, previous: jax.Array, count: jax.Array, tol) -> jax.Array:
    """[] consecutive steps whose path length changed by <= tol (relative): count + 1 when
    |length - previous| <= tol * length, else 0 (the length-stall rest rules of Algorithm 1 and
    `TaskSpaceConstrained`)."""
    return jnp.where(jnp.abs(length - previous) <= tol * length, count + 1, 0)


def safe_norm(v: jax.Array, axis: int = -1) -> jax.Array:
    """||v|| with a zero (not NaN) gradient at v = 0; NaN where v holds a NaN (never a silent 0)."""
    s = jnp.sum(v * v, axis=axis)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), jnp.where(jnp.isnan(s), s, 0.0))


def frames(model: TangentModel, points: jax.Array) -> jax.Array:
    """Orthonormal tangent bases Q [n, D, d] at points [n, D]."""
    return jax.vmap(tangent_basis, in_axes=(None, 0))(model, points)


def path_frames(model: TangentModel, path: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Tangent bases at the points and at the midpoints of path [n, D] in one evaluation:
    (Q [n, D, d], Qm [n-1, D, d]).  The loops carry both between iterations: the
    midpoint frames serve err_M and the next stick step, the point frames its projection."""
    n = path.shape[0]
    Q = frames(model, jnp.concatenate([path, 0.5 * (path[1:] + path[:-1])]))
    return Q[:n], Q[n:]


def tangential(Q: jax.Array, v: jax.Array) -> jax.Array:
    """Per-point tangent component Q Q^T v of v [n, D] (Q [n, D, d]).

    Written as products and sums, not batched matrix products: XLA fuses them into one loop
    kernel, where [n] tiny dot products would each be a library call (measured on CPU: a
    stick/shorten iteration 20% faster)."""
    c = jnp.sum(Q * v[:, :, None], axis=1)  # [n, d] = Q^T v
    return jnp.sum(Q * c[:, None, :], axis=2)


def normal(Q: jax.Array, v: jax.Array) -> jax.Array:
    """Per-point normal component (I - Q Q^T) v."""
    return v - tangential(Q, v)


def with_midpoints(path: jax.Array) -> jax.Array:
    """[2n - 1, D] the points of path [n, D] and its segment midpoints."""
    return jnp.concatenate([path, 0.5 * (path[1:] + path[:-1])])


def path_length(path: jax.Array) -> jax.Array:
    """Polyline length sum ||q_{i+1} - q_i||."""
    return jnp.sum(safe_norm(jnp.diff(path, axis=0)))


def resample(points: jax.Array, n: int) -> jax.Array:
    """[n, D] points equally spaced in arc length along the polyline points [m, D].

    Zero-length segments (repeated points, e.g. masked padding) are skipped.
    """
    seg = safe_norm(jnp.diff(points, axis=0))
    cum = jnp.concatenate([jnp.zeros((1,), seg.dtype), jnp.cumsum(seg)])
    s = jnp.linspace(0.0, 1.0, n, dtype=seg.dtype) * cum[-1]
    idx = jnp.clip(jnp.searchsorted(cum, s, side="right") - 1, 0, points.shape[0] - 2)
    t = (s - cum[idx]) / jnp.maximum(seg[idx], jnp.finfo(seg.dtype).tiny)
    t = jnp.clip(t, 0.0, 1.0)
    out = points[idx] + t[:, None] * (points[idx + 1] - points[idx])
    return out.at[0].set(points[0]).at[-1].set(points[-1])


def inv_laplacian(n: int, dtype) -> jax.Array:
    """[(n-2), (n-2)] inverse of the Hessian 2L of err_length over interior points.

    L = tridiag(-1, 2, -1) is the discrete Laplacian with fixed endpoints; using
    (2L)^{-1} as a preconditioner turns a gradient step into a Sobolev (H^1)
    gradient step, so the slowest (longest-wavelength) modes of the path no
    longer need O(n^2) iterations.  In closed form (the discrete Green's function,
    1-based i, j, m = n - 2):  (L^{-1})_ij = min(i, j) (m + 1 - max(i, j)) / (m + 1),
    so no LU factorisation enters the compiled programs.
    """
    m = n - 2
    i = jnp.arange(1, m + 1, dtype=dtype)
    lo = jnp.minimum(i[:, None], i[None, :])
    hi = jnp.maximum(i[:, None], i[None, :])
    return lo * (m + 1 - hi) / (2.0 * (m + 1))


def err_manifold(model: TangentModel, path: jax.Array, Qm: jax.Array | None = None) -> jax.Array:
    """err_M(q) = sum_i ||(I - P(qbar_i)) (q_{i+1} - q_i)||^2 (paper section II-B).

    The part of each consecutive difference that the tangent space at its midpoint
    cannot explain (the eps-minimisation of the paper's err_M in closed form).
    Qm [n-1, D, d]: the midpoint frames when already at hand.
    """
    if Qm is None:
        Qm = frames(model, 0.5 * (path[1:] + path[:-1]))
    return jnp.sum(normal(Qm, jnp.diff(path, axis=0)) ** 2)


def stick_step(model: TangentModel, path: jax.Array, Q: jax.Array, Linv: jax.Array, eta,
               Qm: jax.Array | None = None) -> jax.Array:
    """One preconditioned descent step on err_M along the normal space (interior points).

    q <- q - eta * N (2L)^{-1} N g, N = I - Q Q^T per point, with g the gradient of
    err_M for frozen midpoint frames (Gauss-Newton: g_i = 2 (N_{i-1/2} d_{i-1} - N_{i+1/2} d_i),
    d_i = q_{i+1} - q_i); differentiating the frames too makes the step unstable
    on strongly curved models.  Each point moves at most half the mean spacing.
    Q [n, D, d]: frames at the points; Qm [n-1, D, d]: at the midpoints (computed when None).
    """
    d = jnp.diff(path, axis=0)
    if Qm is None:
        Qm = frames(model, 0.5 * (path[1:] + path[:-1]))
    r = normal(Qm, d)  # [n-1, D]
    g = 2.0 * (r[:-1] - r[1:])
    step = normal(Q[1:-1], Linv @ normal(Q[1:-1], g))
    return path.at[1:-1].add(-clip_moves(eta * step, path))


def support_distance(model: TangentModel, points: jax.Array) -> jax.Array:
    """[n] distance from each point [n, D] to its nearest training sample."""
    X = model.samples
    # ||p||^2 - 2 p.x + ||x||^2: a matrix product instead of an [n, N, D] difference tensor
    d2 = jnp.sum(points**2, axis=1)[:, None] - 2.0 * points @ X.T + jnp.sum(X**2, axis=1)[None, :]
    return jnp.sqrt(jnp.maximum(jnp.min(d2, axis=1), 0.0))


def clip_moves(step: jax.Array, path: jax.Array, frac: float = 0.5) -> jax.Array:
    """Scale each row of step [k, D] down to at most frac * mean spacing of path (a trust region)."""
    ell = path_length(path) / (path.shape[0] - 1)
    n = safe_norm(step)
    return step * jnp.minimum(1.0, frac * ell / jnp.maximum(n, 1e-30))[:, None]
