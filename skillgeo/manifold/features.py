"""Radial basis features for the tangent model (paper section II-A, Dollar et al. 2007).

H_theta(x) is linear in f radial basis features phi(x) in R^f.  We use
*normalised* Gaussian RBFs (a partition of unity),

    phi_k(x) = exp(-||x - c_k||^2 / (2 s^2)) / sum_l exp(-||x - c_l||^2 / (2 s^2)),

so that H_theta(x) = sum_k phi_k(x) Theta_k is a smooth blend of one D x d basis
Theta_k per centre: Theta_k *is* the tangent basis at centre c_k (Fig. 2b), and
the model extrapolates to the nearest centre's basis instead of decaying to zero
away from the data.  The plain (unnormalised) Gaussians plus a constant feature
are available with `normalized=False`.

Centre and width choice (`choose_centres`): centres are k-means centroids of the
training samples (k-means++ seeding, Lloyd iterations), which spreads them over
the data's support in proportion to its density; the width is
s = width_scale * median over centres of the distance to the nearest other
centre, so neighbouring features overlap by a fixed fraction whatever the data
scale.  The default width_scale = 2 was measured on a spherical cap (500 samples,
20 RBFs): held-out tangent-plane error median 0.06 deg / p95 0.2 deg against
0.14 / 0.5 deg at width_scale = 1 and 4.7 / 18 deg at 0.5 (narrow features
leave gaps between centres); see tests/test_fit.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["rbf_features", "choose_centres", "kmeans", "nearest_centre"]


def rbf_features(x: jax.Array, centres: jax.Array, width: jax.Array, normalized: bool = True) -> jax.Array:
    """Features [f] of one point x [D] (f = n centres, +1 constant when not normalised).

    NaN-safe: the squared distance has a finite gradient at x == c_k, and the
    normalisation is a softmax (stable for far-away points).
    """
    d2 = jnp.sum((x[None, :] - centres) ** 2, axis=-1)
    logits = -0.5 * d2 / (width**2)
    if normalized:
        return jax.nn.softmax(logits)
    return jnp.concatenate([jnp.exp(logits), jnp.ones((1,), logits.dtype)])


def _exact_sq_dists(X: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """[m, k] squared distances sum_D (x - c)^2, summed as the reference k-means always summed them."""
    return np.sum((X[:, None, :] - centres[None]) ** 2, axis=-1)


def nearest_centre(X: np.ndarray, centres: np.ndarray, xx: np.ndarray | None = None) -> np.ndarray:
    """labels [n]: argmin_j ||x_i - c_j||^2 (first index on ties), exactly as `np.argmin` of
    `_exact_sq_dists`, at the cost of one matrix product.

    The expansion ||x||^2 - 2 x.c + ||c||^2 (a BLAS product, no [n, k, D] temporary) differs
    from the exactly summed distances by at most b = 8 (D + 4) eps (||x||^2 + max ||c||^2);
    where its two smallest values are more than 2 b apart both orders agree, and the few rows
    closer than that (near-ties) are recomputed the exact way.  So the labels, and hence the
    centroids, are the reference k-means' ones to the last bit.
    """
    xx = np.sum(X * X, axis=1) if xx is None else xx
    cc = np.sum(centres * centres, axis=1)
    approx = xx[:, None] - 2.0 * (X @ centres.T) + cc[None, :]
    lab = np.argmin(approx, axis=1)
    if centres.shape[0] > 1:
        two = np.partition(approx, 1, axis=1)[:, :2]
        bound = 8.0 * (X.shape[1] + 4) * np.finfo(X.dtype).eps * (xx + cc.max())
        near = np.nonzero(two[:, 1] - two[:, 0] <= 2.0 * bound)[0]
        for s in range(0, len(near), 4096):
            rows = near[s:s + 4096]
            lab[rows] = np.argmin(_exact_sq_dists(X[rows], centres), axis=1)
    return lab


def kmeans(X: np.ndarray, k: int, rng: np.random.Generator, iters: int = 100) -> np.ndarray:
    """k-means centroids [k, D] of X [n, D]: k-means++ seeding then Lloyd iterations.

    Empty clusters are re-seeded at the point farthest from its centroid.  The assignment step
    is `nearest_centre` (one matrix product per iteration, exact labels), so n = 1e5 samples
    cost ~n k D flops per iteration, not an [n, k, D] temporary.
    """
    X = np.asarray(X, dtype=float)
    n = X.shape[0]
    centres = np.empty((k, X.shape[1]))
    centres[0] = X[rng.integers(n)]
    d2 = np.sum((X - centres[0]) ** 2, axis=1)
    for i in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(n, 1.0 / n)
        centres[i] = X[rng.choice(n, p=p)]
        d2 = np.minimum(d2, np.sum((X - centres[i]) ** 2, axis=1))
    xx = np.sum(X * X, axis=1)
    for _ in range(iters):
        lab = nearest_centre(X, centres, xx)
        new = centres.copy()
        for j in range(k):
            m = lab == j
            if m.any():
                new[j] = X[m].mean(axis=0)
            else:
                # the farthest point from its assigned centroid (the reference's dist[arange(n), lab])
                far = np.argmax(np.sum((X[:, None, :] - centres[lab][:, None, :]) ** 2, axis=-1)[:, 0])
                new[j] = X[far]
                lab[far] = j
        if np.allclose(new, centres):
            centres = new
            break
        centres = new
    return centres


def choose_centres(
    X: np.ndarray, n_rbf: int, rng: np.random.Generator, width_scale: float = 2.0
) -> tuple[np.ndarray, float]:
    """RBF centres [n_rbf, D] (k-means of X) and width (see module docstring).

    Raises ValueError for a width_scale that is not a finite positive number, and when the
    width comes out 0 (the samples, or most centres, coincide) instead of clamping it."""
    ws = float(width_scale)
    if not (np.isfinite(ws) and ws > 0):
        raise ValueError(f"width_scale: must be a finite positive number, got {width_scale!r}")
    centres = kmeans(X, n_rbf, rng)
    if n_rbf == 1:
        width = ws * float(np.sqrt(np.mean(np.sum((X - centres[0]) ** 2, axis=1))))
    else:
        dc = np.sqrt(np.sum((centres[:, None] - centres[None]) ** 2, axis=-1))
        np.fill_diagonal(dc, np.inf)
        width = ws * float(np.median(dc.min(axis=1)))
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"n_rbf: the RBF width came out {width:g} (most of the {n_rbf} centres coincide); "
                         f"use fewer RBFs or pass width=")
    return centres, width
