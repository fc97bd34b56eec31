"""Gauge-consistent tangent frames at the RBF centres: the synchronized initialisation of `fit`.

Local PCA gives each centre k an orthonormal basis U_k [D, d] of its tangent plane, in an arbitrary
gauge (any U_k R_k, R_k in O(d), spans the same plane).  The projected initialisation
(Theta_k = P_k B, one global frame B projected on every plane) fixes the gauge globally, but P_k B
is singular wherever a tangent plane is orthogonal to a combination of B's columns: on a surface
whose tangent planes turn by more than 180 degrees (a cylinder wrapped 3/4 of a turn) that happens
somewhere for *every* B, and the alternation cannot remove the defect (the blended H(x) keeps a
near-zero singular value there, so its span is wrong by tens of degrees).

Synchronization (angular synchronization over O(d), Singer 2011; the connection Laplacian of
vector diffusion maps, Singer & Wu 2012) chooses the gauges R_k together: with the relative
rotations O_kl = polar(U_k^T U_l) between overlapping centres and weights W_kl, the top-d
eigenvectors V [f d, d] of the normalised block matrix D^{-1/2} [W_kl O_kl] D^{-1/2} maximise
sum_kl W_kl tr(R_k^T O_kl R_l) over the relaxation; R_k = polar(V_k) rounds block k back to O(d).
Frames F_k = U_k R_k then agree between neighbours wherever a consistent gauge exists.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["polar", "synchronized_frames"]


def polar(M: jax.Array) -> jax.Array:
    """[..., a, b] the orthogonal polar factor of M [..., a, b] (the nearest matrix with orthonormal
    columns, a >= b): A B^T from M = A S B^T."""
    A, _, Bt = jnp.linalg.svd(M, full_matrices=False)
    return A @ Bt


def synchronized_frames(U: jax.Array, W: jax.Array) -> jax.Array:
    """F [f, D, d]: the orthonormal bases U [f, D, d] of the centres' tangent planes, each turned
    within its plane (F_k = U_k R_k, R_k in O(d)) so that overlapping centres agree (module
    docstring).  W [f, f]: symmetric non-negative overlap weights (the diagonal is ignored); every
    centre needs a positive weight to some other centre."""
    f, _, d = U.shape
    W = W * (1.0 - jnp.eye(f, dtype=W.dtype))
    O = polar(jnp.einsum("kDa,lDb->klab", U, U))  # [f, f, d, d]
    S = (W[:, :, None, None] * O).transpose(0, 2, 1, 3).reshape(f * d, f * d)
    s = jnp.repeat(jax.lax.rsqrt(jnp.maximum(jnp.sum(W, axis=1), jnp.finfo(W.dtype).tiny)), d)
    _, V = jnp.linalg.eigh(s[:, None] * S * s[None, :])  # S is symmetric: O_lk = O_kl^T
    V = (s[:, None] * V[:, -d:]).reshape(f, d, d)
    return jnp.einsum("kDa,kab->kDb", U, polar(V))
