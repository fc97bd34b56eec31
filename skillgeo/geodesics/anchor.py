"""The data anchor: how far a point is from the learnt manifold *where the data is* (issue 16).

The learnt tangent field alone defines a foliation, not one surface: on a cylinder the tangent
planes at radius 0.89 equal those at radius 1, so err_M (section II-B) is small on every concentric
cylinder and a stick step cannot tell them apart.  The anchor ties a point p to the samples x_i:

    r(p) = sum_i w_i (N(x_i) + N(p)) (p - x_i) / (2 sum_i w_i),    w_i = (1 - ||p - x_i||^2 / R^2)^2,

over the k samples nearest p, N = I - Q Q^T the learnt normal projector (at the sample and at p)
and R the distance to the (k+1)-th nearest sample (each weight falls to zero before its sample
leaves the neighbour set, so r is continuous in p).  With N(x_i) alone, r is the weighted offset of
p from the samples' tangent planes, the moving-least-squares construction of point-set surfaces
(Alexa et al., "Computing and rendering point set surfaces", IEEE TVCG 2003; Kolluri, "Provably
good moving least squares", ACM TALG 2008, whose implicit function is the codimension-1 case), but
a tangent plane leaves a surface of curvature kappa at second order, so its zero set sits
kappa rho^2 / 2 off the surface (rho the neighbours' distance; measured on the arm: paths 25%
farther from the true manifold).  Averaging the normal projectors at both ends of each chord
(the trapezoid rule, as err_M's midpoint frames) cancels that term: on a circle the residual of an
on-surface point is O(rho^3).  The normal spaces come from the learnt model, so r works in any
codimension, and it blends k samples, so one poorly fitted frame does not decide it.

`off_manifold` = max |r| over a path's points and segment midpoints, in the data's units, is the
certificate every path result carries; `default_manifold_tol` is the default threshold.
Cost per point: a row of the [n, N] distance matrix (shared with the support test), a top-k of
k + 1, and k projections with the samples' frames (computed once per call, `anchor_field`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from skillgeo.geodesics.path import frames, normal, safe_norm
from skillgeo.manifold.model import TangentModel

__all__ = ["ANCHOR_K", "MANIFOLD_TOL_FRAC", "AnchorField", "sample_sq_distances", "anchor_field", "anchor_residual", "off_manifold",
           "default_manifold_tol"]

ANCHOR_K = 8  # samples blended into each point's residual
# default manifold_tol: this fraction of the samples' median nearest-neighbour spacing
MANIFOLD_TOL_FRAC = 0.25


class AnchorField(NamedTuple):
    """What the anchor needs of a model, computed once per call (`anchor_field`): frames [N, D, d]
    the learnt tangent frames at the training samples; spacing [] their median nearest-neighbour distance."""

    frames: jax.Array
    spacing: jax.Array


def sample_sq_distances(model: TangentModel, points: jax.Array) -> jax.Array:
    """[m, N] squared distances from points [m, D] to the training samples (a matrix product,
    clamped at 0)."""
    X = model.samples
    d2 = jnp.sum(points**2, axis=1)[:, None] - 2.0 * points @ X.T + jnp.sum(X**2, axis=1)[None, :]
    return jnp.maximum(d2, 0.0)


def anchor_field(model: TangentModel) -> AnchorField:
    """The `AnchorField` of a model (N frame evaluations and an [N, N] distance matrix)."""
    X = model.samples
    d2 = sample_sq_distances(model, X) + jnp.where(jnp.eye(X.shape[0], dtype=bool), jnp.inf, 0.0)
    return AnchorField(frames(model, X), jnp.median(jnp.sqrt(jnp.min(d2, axis=1))))


def anchor_residual(model: TangentModel, field: AnchorField, points: jax.Array, Q: jax.Array | None = None,
                    d2: jax.Array | None = None, k: int = ANCHOR_K) -> jax.Array:
    """r(p) [m, D] at points [m, D] (module docstring); field: `anchor_field(model)`; Q [m, D, d]:
    the learnt frames at the points and d2 [m, N]: `sample_sq_distances`, when already at hand."""
    X = model.samples
    k = min(k, X.shape[0] - 1)
    if d2 is None:
        d2 = sample_sq_distances(model, points)
    neg, idx = jax.lax.top_k(-jax.lax.stop_gradient(d2), k + 1)  # nearest first
    near = jnp.take_along_axis(d2, idx[:, :k], axis=1)  # [m, k], differentiable in p
    R2 = jnp.maximum(-neg[:, k:], jnp.finfo(d2.dtype).tiny)  # [m, 1] (k+1)-th nearest
    w = jnp.square(jnp.maximum(1.0 - near / R2, 0.0)) + jnp.finfo(d2.dtype).eps  # ties at R: equal weights
    w = w / jnp.sum(w, axis=1, keepdims=True)
    off = points[:, None, :] - X[idx[:, :k]]  # [m, k, D]
    Qk = field.frames[idx[:, :k]]  # [m, k, D, d]
    at_samples = off - jnp.sum(Qk * jnp.sum(Qk * off[..., None], axis=2)[:, :, None, :], axis=3)  # N(x_i) (p - x_i)
    if Q is None:
        Q = frames(model, points)
    at_point = normal(Q, jnp.sum(w[..., None] * off, axis=1))  # N(p) (p - c(p))
    return 0.5 * (jnp.sum(w[..., None] * at_samples, axis=1) + at_point)


def off_manifold(model: TangentModel, field: AnchorField, points: jax.Array, Q: jax.Array | None = None,
                 d2: jax.Array | None = None, k: int = ANCHOR_K) -> jax.Array:
    """[] max |r(p)| over points [m, D] (frames Q [m, D, d] there when at hand)."""
    return jnp.max(safe_norm(anchor_residual(model, field, points, Q, d2, k)))


def default_manifold_tol(field: AnchorField) -> jax.Array:
    """[] `MANIFOLD_TOL_FRAC` x the samples' median nearest-neighbour spacing: the default largest
    `off_manifold` of a converged path (0.011 on the 600-sample unit cylinder, spacing 0.045).
    Below about a quarter of the spacing the data cannot place the surface: the anchor's own
    curvature bias is of that order where the samples are sparse."""
    return MANIFOLD_TOL_FRAC * field.spacing
