"""First-order optimality of a discrete path on the learnt manifold, with and without constraints.

A path [n, D] with fixed endpoints is a stationary point of the discrete energy
E = sum_i ||q_{i+1} - q_i||^2 (err_length, paper section II-B) on the manifold when the tangential
gradient g_i = P_i 2 (2 q_i - q_{i-1} - q_{i+1}) vanishes at every interior point
(`first_order_optimality`, the unconstrained certificate).  Under inequality constraints h(q) >= 0
`kkt_optimality` asks the KKT conditions of the *polyline length* instead,

    c_i = A_i^T lambda_i,   lambda_i >= 0,   lambda_ik = 0 unless h_ik < band,
    c_i = 2 s P_i (u_{i-1} - u_i),  u_i = (q_{i+1} - q_i) / ||q_{i+1} - q_i||,  s = L / (n - 1),

with A_i [R, d] the gradients of the constraint rows answering for point i in the point's tangent
coordinates (rows J_h(q_i) Q_i) and the rows with h < band epsilon-active.  c_i is the length
gradient scaled to equal g_i at equal spacing, so the two measures share their scale and tolerances,
but it ignores how the points are spread along the path: held points cannot re-space along a
constraint (their rows pin them), and the constrained solvers rest with uneven spacing on paths of
the right shape (measured on the sphere around a cap, `TaskSpaceConstrained`'s default rest points:
the energy version 2.9e-2 to 1.2e-1, this one 1.3e-2 to 2.1e-2, at lengths within the analytic
references at r and r + 2 skin).  The measure is the residual r_i = c_i - A_i^T lambda_i,
preconditioned and scaled as `first_order_optimality`: the largest point move of a full Sobolev
step on it, max_i ||P_i ((2L)^{-1} Q r)_i|| / L.  With no row in the band and equal spacing it is
`first_order_optimality`.

The multipliers: any lambda_i >= 0 gives a residual ||r_i|| at least the smallest one (the
non-negative least squares min_{lambda >= 0} ||g_i - A_i^T lambda||): an inexact solve errs on the
side of "not optimal" at every point.  Ours are a damped least-squares solve clipped at 0, then
`KKT_ITERS` projected-gradient steps on ||g - A^T lambda||^2 / 2 (rows normalised to unit length,
step 1 / (number of active rows), a bound of the Lipschitz constant), keeping whichever residual is
smaller.  (The Sobolev inverse mixes the points, so the final measure is not strictly monotone in
the pointwise residuals: against scipy's NNLS multipliers it agrees to ~1e-5 absolute, within 1% on
the tests' clusters of nearly parallel rows, and may come out either side of it.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from skillgeo.geodesics.path import inv_laplacian, path_length, safe_norm, tangential

__all__ = ["first_order_optimality", "kkt_optimality", "KKT_ITERS"]

KKT_ITERS = 32  # projected-gradient steps of the multiplier solve (after the clipped least squares)


def _sobolev_measure(path: jax.Array, Q: jax.Array, v: jax.Array) -> jax.Array:
    """[] max_i ||P_i ((2L)^{-1} v)_i|| / L for v [n-2, D] at the interior points of path [n, D]."""
    n = path.shape[0]
    L = jnp.maximum(path_length(path), jnp.finfo(path.dtype).tiny)
    return jnp.max(safe_norm(tangential(Q[1:-1], inv_laplacian(n, path.dtype) @ v))) / L


def _length_gradient(path: jax.Array, Q: jax.Array) -> jax.Array:
    """[n-2, D] g_i = P_i 2 (2 q_i - q_{i-1} - q_{i+1}), the tangential gradient of err_length."""
    return tangential(Q[1:-1], 2.0 * (2.0 * path[1:-1] - path[:-2] - path[2:]))


def first_order_optimality(path: jax.Array, Q: jax.Array) -> jax.Array:
    """[] first-order optimality of path [n, D] (frames Q [n, D, d]): the largest point move of a full
    Sobolev length step, max_i ||P_i ((2L)^{-1} P g)_i|| / L with g_i = 2 (2 q_i - q_{i-1} - q_{i+1})
    the gradient of err_length: the distance to the discrete geodesic in the H^1 sense, relative to
    the path length (its length excess is of order its square).  Zero at a discrete geodesic; unlike a
    per-point turning angle it weighs a slow bend of the whole path, which costs length, above a
    sub-spacing zig-zag, which hardly does."""
    return _sobolev_measure(path, Q, _length_gradient(path, Q))


def _chord_gradient(path: jax.Array, Q: jax.Array) -> jax.Array:
    """[n-2, D] 2 s P_i (u_{i-1} - u_i), u_i = (q_{i+1} - q_i) / ||q_{i+1} - q_i||, s = L / (n - 1): the
    tangential gradient of the polyline length, scaled to equal g of `_length_gradient` at equal
    spacing (zero-length segments count as no direction)."""
    d = path[1:] - path[:-1]
    nd = safe_norm(d)
    u = jnp.where((nd > 0)[:, None], d / jnp.where(nd > 0, nd, 1.0)[:, None], 0.0)
    s = path_length(path) / (path.shape[0] - 1)
    return tangential(Q[1:-1], 2.0 * s * (u[:-1] - u[1:]))


def _residual(t: jax.Array, A: jax.Array, active: jax.Array, iters: int) -> jax.Array:
    """[d] t - A^T lambda for t [d], rows A [R, d] (those with active [R]), lambda >= 0 (module docstring)."""
    nrm = safe_norm(A)
    use = active & (nrm > 0)
    U = jnp.where(use[:, None], A / jnp.where(use, nrm, 1.0)[:, None], 0.0)  # unit rows, inactive ones 0
    d = U.shape[1]
    lam0 = U @ jnp.linalg.solve(U.T @ U + 1e-6 * jnp.eye(d, dtype=t.dtype), t)  # damped LS: U (U^T U + mu)^{-1} t
    lam0 = jnp.maximum(jnp.where(use, lam0, 0.0), 0.0)
    step = 1.0 / jnp.maximum(jnp.sum(use), 1).astype(t.dtype)

    def pg(_, lam):
        return jnp.maximum(lam - step * (U @ (U.T @ lam - t)), 0.0)

    lam = jax.lax.fori_loop(0, iters, pg, lam0)
    r0, r1 = t - U.T @ lam0, t - U.T @ lam
    rz = jnp.where(safe_norm(r1) <= safe_norm(r0), r1, r0)
    return jnp.where(jnp.sum(use) > 0, rz, t)


def kkt_optimality(path: jax.Array, Q: jax.Array, h: jax.Array, A: jax.Array, band, iters: int = KKT_ITERS) -> jax.Array:
    """[] first-order (KKT) optimality of path [n, D] under constraints h >= 0 (module docstring).

    Q [n, D, d]: tangent frames at the points; h [n-2, R]: the values of the R constraint rows that
    answer for each interior point (non-finite or +inf: not a row); A [n-2, R, d]: their gradients
    with respect to that point, in its tangent coordinates (J_h Q_i); band []: the epsilon-active set,
    rows with h < band carry a multiplier (the solver's own band: 2 skin for `TaskSpaceConstrained`,
    the force range r_inf - clearance for `Algorithm1`).  The residual g_i - A_i^T lambda_i
    (lambda_i >= 0 from `_residual`, pointwise at least the NNLS one) is preconditioned and scaled as in
    `first_order_optimality`, so the same kind of tolerance applies (~0 at a KKT point; 0 with every
    row inactive at a discrete geodesic).  A non-finite path gives a non-finite value."""
    g = _chord_gradient(path, Q)
    Qi = Q[1:-1]
    t = jnp.einsum("kDd,kD->kd", Qi, g)
    active = jnp.isfinite(h) & (h < band)
    A = jnp.where(active[..., None] & jnp.isfinite(A), A, 0.0)
    r = jax.vmap(lambda ti, Ai, ai: _residual(ti, Ai, ai, iters))(t, A, active)
    return _sobolev_measure(path, Q, jnp.einsum("kDd,kd->kD", Qi, r))
