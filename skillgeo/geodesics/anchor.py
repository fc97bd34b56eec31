"""The data anchor: how far a point is from the learnt manifold *where the data is* (issue 16).

The learnt tangent field alone defines a foliation, not one surface: on a cylinder the tangent
planes at radius 0.89 equal those at radius 1, so err_M (section II-B) is small on every concentric
cylinder and a stick step cannot tell them apart.  The anchor ties a point p to the samples x_i:

    r(p) = sum_i w_i (N(x_i) + N(p)) (p - x_i) / (2 sum_i w_i),    w_i = exp(-||p - x_i||^2 / h^2),

over the training samples, N = I - Q Q^T the learnt normal projector (at the sample and at p) and
h = `ANCHOR_WIDTH` median sample spacings (r is smooth in p).  With N(x_i) alone, r is the weighted offset of
p from the samples' tangent planes, the moving-least-squares construction of point-set surfaces
(Alexa et al., "Computing and rendering point set surfaces", IEEE TVCG 2003; Kolluri, "Provably
good moving least squares", ACM TALG 2008, whose implicit function is the codimension-1 case), but
a tangent plane leaves a surface of curvature kappa at second order, so its zero set sits
kappa rho^2 / 2 off the surface (rho the neighbours' distance; measured on the arm: paths 25%
farther from the true manifold).  Averaging the normal projectors at both ends of each chord
(the trapezoid rule, as err_M's midpoint frames) cancels that term: on a circle the residual of an
on-surface point is O(rho^3).  The normal spaces come from the learnt model, so r works in any
codimension, and it blends the samples within a few spacings, so one poorly fitted frame does not
decide it.

`off_manifold` = max |r| over a path's points and segment midpoints, in the data's units, is the
certificate every path result carries; `default_manifold_tol` is the default threshold.
Cost per point: a row of the [n, N] distance matrix (shared with the support test) and two
[N d]-long matrix-vector products with the samples' frames (computed once per call, `anchor_field`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from skillgeo.geodesics.path import frames, normal, safe_norm
from skillgeo.manifold.model import TangentModel

__all__ = ["ANCHOR_WIDTH", "MANIFOLD_TOL_FRAC", "AnchorField", "sample_sq_distances", "anchor_field", "anchor_residual", "anchor_step", "off_manifold",
           "default_manifold_tol", "manifold_tolerance"]

# the anchor's kernel width: this many median sample spacings (about 10 samples carry the weight of
# a point in 2-D data; a sample 5 widths farther than the nearest one weighs e^-25 of it)
ANCHOR_WIDTH = 1.5
# default manifold_tol: this fraction of the samples' median nearest-neighbour spacing
MANIFOLD_TOL_FRAC = 0.25


class AnchorField(NamedTuple):
    """What the anchor needs of a model, computed once per call (`anchor_field`): frames [N, D, d]
    the learnt tangent frames at the training samples; coords [N, d] Q(x_i)^T x_i; spacing [] the
    samples' median nearest-neighbour distance; width [] the kernel width h."""

    frames: jax.Array
    coords: jax.Array
    spacing: jax.Array
    width: jax.Array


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
    spacing = jnp.median(jnp.sqrt(jnp.min(d2, axis=1)))
    F = frames(model, X)
    return AnchorField(F, jnp.sum(F * X[:, :, None], axis=1), spacing, ANCHOR_WIDTH * spacing)


def anchor_residual(model: TangentModel, field: AnchorField, points: jax.Array, Q: jax.Array | None = None,
                    d2: jax.Array | None = None) -> jax.Array:
    """r(p) [m, D] at points [m, D] (module docstring); field: `anchor_field(model)`; Q [m, D, d]:
    the learnt frames at the points and d2 [m, N]: `sample_sq_distances`, when already at hand.

    Every sum over the samples is a matrix product (no [m, N, D] tensor): with c_i(p) = Q_i^T p - Q_i^T x_i,
    sum_i w_i N_i (p - x_i) = (sum_i w_i) p - W X - sum_i w_i Q_i c_i(p)."""
    X, F = model.samples, field.frames
    N, D, d = F.shape
    if d2 is None:
        d2 = sample_sq_distances(model, points)
    # Gaussian weights relative to the nearest sample (a point far from all data still has weights)
    z = (d2 - jax.lax.stop_gradient(jnp.min(d2, axis=1, keepdims=True))) / (field.width * field.width)
    w = jnp.exp(-z)
    w = w / jnp.sum(w, axis=1, keepdims=True)  # [m, N]
    c = w @ X  # [m, D] weighted centroid
    Fm = F.transpose(1, 0, 2).reshape(D, N * d)  # [D, N d]
    coords = (points @ Fm).reshape(-1, N, d) - field.coords[None]  # [m, N, d] Q_i^T (p - x_i)
    at_samples = (points - c) - (w[..., None] * coords).reshape(-1, N * d) @ Fm.T  # sum_i w_i N_i (p - x_i)
    if Q is None:
        Q = frames(model, points)
    return 0.5 * (at_samples + normal(Q, points - c))  # + N(p) (p - c) = sum_i w_i N(p) (p - x_i)


def anchor_step(model: TangentModel, field: AnchorField, points: jax.Array, Q: jax.Array | None = None,
                d2: jax.Array | None = None) -> jax.Array:
    """[m, D] the move onto the data: -N(p) r(p), normal to the learnt tangent space at p (frames
    Q [m, D, d]), so it leaves the tangential position (a task-space residual, the path's spacing)
    to the other updates."""
    if Q is None:
        Q = frames(model, points)
    return -normal(Q, anchor_residual(model, field, points, Q, d2))


def off_manifold(model: TangentModel, field: AnchorField, points: jax.Array, Q: jax.Array | None = None,
                 d2: jax.Array | None = None) -> jax.Array:
    """[] max |r(p)| over points [m, D] (frames Q [m, D, d] there when at hand)."""
    return jnp.max(safe_norm(anchor_residual(model, field, points, Q, d2)))


def manifold_tolerance(manifold_tol, field: AnchorField) -> jax.Array:
    """[] manifold_tol when positive, else `default_manifold_tol(field)`."""
    return jnp.where(manifold_tol > 0, manifold_tol, default_manifold_tol(field))


def default_manifold_tol(field: AnchorField) -> jax.Array:
    """[] `MANIFOLD_TOL_FRAC` x the samples' median nearest-neighbour spacing: the default largest
    `off_manifold` of a converged path (0.011 on the 600-sample unit cylinder, spacing 0.045).
    Below about a quarter of the spacing the data cannot place the surface: the anchor's own
    curvature bias is of that order where the samples are sparse."""
    return MANIFOLD_TOL_FRAC * field.spacing
