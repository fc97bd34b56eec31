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
certificate every path result carries; `default_manifold_tol` is the default threshold.  Where a path
runs beyond the data (past its boundary, not between sparse samples) r extrapolates too;
`extrapolation`, the tangential part of the same kernel mean shift, reports that (geodesic and
constrained results).
Cost per point (N samples, D ambient): a row of the [m, N] squared distances (shared with the
support test), N exponentials and one row of the product of the weights with the field's table,
N (2 D + D (D + 1) / 2) multiply-adds (D = 12, N = 500: 51 k; measured ~36 us for 18 points on one
2-core CPU, of a stick/shorten iteration of ~75 us).  The field itself (N frame evaluations, an
[N, N] distance matrix, N D^2 for the table) is derived once per model object by the API functions
(`cached_anchor_field`), or once per call by the kernels when they are not given it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.path import frames, normal, safe_norm
from skillgeo.manifold.model import TangentModel

__all__ = ["ANCHOR_WIDTH", "MANIFOLD_TOL_FRAC", "EXTRAPOLATION_TOL", "AnchorField", "sample_sq_distances",
           "anchor_field", "cached_anchor_field", "kernel_weights", "anchor_residual", "anchor_step", "off_manifold",
           "extrapolation", "default_manifold_tol", "manifold_tolerance"]

# the anchor's kernel width: this many median sample spacings (about 10 samples carry the weight of
# a point in 2-D data; a sample 5 widths farther than the nearest one weighs e^-25 of it)
ANCHOR_WIDTH = 1.5
_HIGHEST = jax.lax.Precision.HIGHEST  # full float32 products under a user's jit too (XLA:GPU's default is TF32)
# default manifold_tol: this fraction of the samples' median nearest-neighbour spacing
MANIFOLD_TOL_FRAC = 0.25
# `extrapolation` above this many kernel widths: the path has left the data along the surface, where the
# anchor's certificate extrapolates too.  Measured (float64, `tests/test_anchored_geodesics.py`'s models and pairs):
# paths whose true geodesic the data covers at most 1.24 (4-torus in R^12), 1.87 (torus patch) and 2.65 (cylinder:
# an endpoint in a sparsely sampled corner of the patch); the torus patch's successes whose true geodesic leaves
# the data, (extrapolation, largest distance to the true surface): (1.52, 0.002), (2.41, 0.006), (2.66, 0.009),
# (2.90, 0.009), (3.30, 0.014).  A report, not a status: it ranks well but separates with little margin
EXTRAPOLATION_TOL = 3.0


class AnchorField(NamedTuple):
    """What the anchor needs of a model, computed once per model (`cached_anchor_field`) or call
    (`anchor_field`): frames [N, D, d] the learnt tangent frames at the training samples; table
    [2 D + D (D + 1) / 2, N] per sample the columns [x_i - x0, P_i (x_i - x0), upper triangle of P_i
    (row-major)] with P_i = Q_i Q_i^T and x0 = centre (transposed: the layout XLA:CPU multiplies
    fastest); centre [D] the samples' mean (offsets from it keep the float32 sums exact to a few
    ulps of the data's extent, not of its distance from the origin); spacing [] the samples' median
    nearest-neighbour distance; width [] the kernel width h."""

    frames: jax.Array
    table: jax.Array
    centre: jax.Array
    spacing: jax.Array
    width: jax.Array


def sample_sq_distances(model: TangentModel, points: jax.Array) -> jax.Array:
    """[m, N] squared distances from points [m, D] to the training samples (a matrix product,
    clamped at 0)."""
    X = model.samples
    d2 = jnp.sum(points**2, axis=1)[:, None] - 2.0 * points @ X.T + jnp.sum(X**2, axis=1)[None, :]
    return jnp.maximum(d2, 0.0)


def _symmetric_index(D: int) -> np.ndarray:
    """[D D] for each entry (i, j) of a symmetric D x D matrix (row-major) its index in the
    row-major upper triangle (`np.triu_indices`): a gather unpacks the triangle."""
    idx = np.zeros((D, D), np.int32)
    for k, (i, j) in enumerate(zip(*np.triu_indices(D))):
        idx[i, j] = idx[j, i] = k
    return idx.reshape(-1)


def anchor_field(model: TangentModel) -> AnchorField:
    """The `AnchorField` of a model (N frame evaluations, an [N, N] distance matrix, N D^2 for the
    table)."""
    X = model.samples
    D = X.shape[1]
    d2 = sample_sq_distances(model, X) + jnp.where(jnp.eye(X.shape[0], dtype=bool), jnp.inf, 0.0)
    spacing = jnp.median(jnp.sqrt(jnp.min(d2, axis=1)))
    F = frames(model, X)
    centre = jnp.mean(X, axis=0)
    Y = X - centre
    P = jnp.einsum("nDd,nEd->nDE", F, F, precision=_HIGHEST)
    iu = np.triu_indices(D)
    table = jnp.concatenate([Y, jnp.einsum("nDE,nE->nD", P, Y, precision=_HIGHEST), P[:, iu[0], iu[1]]], axis=1)
    return AnchorField(F, table.T, centre, spacing, ANCHOR_WIDTH * spacing)


_anchor_field_jit = jit(anchor_field)


def cached_anchor_field(model: TangentModel) -> AnchorField:
    """`anchor_field(model)` once per model object (`TangentModel.derived`: one small program on the
    first call, then kept with the model), so that the API functions pass it to their programs
    instead of deriving it in every call; a traced model (under a user's jit or grad) computes it
    in place, so the field follows its theta and samples."""
    return model.derived("anchor_field", _anchor_field_jit, anchor_field)


def kernel_weights(model: TangentModel, field: AnchorField, points: jax.Array, d2: jax.Array | None = None) -> jax.Array:
    """[m, N] the anchor's normalised Gaussian weights w_i(p) of the training samples at points [m, D]
    (d2 [m, N]: `sample_sq_distances` when at hand), relative to the nearest sample, so that a point far
    from all data still has weights."""
    if d2 is None:
        d2 = sample_sq_distances(model, points)
    z = (d2 - jax.lax.stop_gradient(jnp.min(d2, axis=1, keepdims=True))) / (field.width * field.width)
    w = jnp.exp(-z)
    return w / jnp.sum(w, axis=1, keepdims=True)


def anchor_residual(model: TangentModel, field: AnchorField, points: jax.Array, Q: jax.Array | None = None,
                    d2: jax.Array | None = None) -> jax.Array:
    """r(p) [m, D] at points [m, D] (module docstring); field: `anchor_field(model)`; Q [m, D, d]:
    the learnt frames at the points and d2 [m, N]: `sample_sq_distances`, when already at hand.

    Every sum over the samples is one product of the weights [m, N] with the field's table (no
    [m, N, D] tensor): with y = p - x0, S = sum_i w_i P_i and the weighted centroid c,
    sum_i w_i N_i (p - x_i) = (p - c) - S y + sum_i w_i P_i (x_i - x0)."""
    D = points.shape[-1]
    w = kernel_weights(model, field, points, d2)
    agg = jnp.einsum("mn,cn->cm", w, field.table, precision=_HIGHEST).T  # [m, 2 D + D (D + 1) / 2]
    y = points - field.centre
    to_centroid = y - agg[:, :D]  # p - c
    S = jnp.take(agg[:, 2 * D:], _symmetric_index(D), axis=1).reshape(-1, D, D)
    at_samples = to_centroid - jnp.sum(S * y[:, None, :], axis=2) + agg[:, D:2 * D]  # sum_i w_i N_i (p - x_i)
    if Q is None:
        Q = frames(model, points)
    return 0.5 * (at_samples + normal(Q, to_centroid))  # + N(p) (p - c) = sum_i w_i N(p) (p - x_i)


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


def extrapolation(model: TangentModel, field: AnchorField, points: jax.Array, Q: jax.Array | None = None,
                  d2: jax.Array | None = None) -> jax.Array:
    """[] max over points [m, D] of |Q(p)^T (p - c(p))| / h, c(p) = sum_i w_i(p) x_i the anchor's weighted
    centroid (frames Q [m, D, d] at the points when at hand): the tangential part of the mean shift
    towards the data, in kernel widths.  The anchor's normal part, r, says how far p is off the data's
    surface; this one says whether p has data around it along the surface or only on one side.  For
    uniform data ending at a straight boundary it is the mean shift of a truncated normal, sigma
    phi(a) / Phi(a) / h with sigma = h / sqrt(2) and a = -s / sigma at a point s outside (s < 0: inside):
    ~0 well inside, 0.56 on the boundary, 1.32 one width out, about s / h far out
    (`tests/test_anchor_extrapolation.py`); the learnt models' own samples measure 0.2 median, 0.56 at
    most.  Between two sparse demonstrations the shift is symmetric (small) where the distance to the
    nearest sample is not, which is why that distance was not used.  `EXTRAPOLATION_TOL` is where the
    anchor's certificate stops being trustworthy (measured there)."""
    D = points.shape[-1]
    w = kernel_weights(model, field, points, d2)
    to_centroid = points - field.centre - jnp.einsum("mn,cn->mc", w, field.table[:D], precision=_HIGHEST)
    if Q is None:
        Q = frames(model, points)
    t = jnp.einsum("mDd,mD->md", Q, to_centroid, precision=_HIGHEST)
    return jnp.max(safe_norm(t)) / field.width


def manifold_tolerance(manifold_tol, field: AnchorField) -> jax.Array:
    """[] manifold_tol when positive, else `default_manifold_tol(field)`."""
    return jnp.where(manifold_tol > 0, manifold_tol, default_manifold_tol(field))


def default_manifold_tol(field: AnchorField) -> jax.Array:
    """[] `MANIFOLD_TOL_FRAC` x the samples' median nearest-neighbour spacing: the default largest
    `off_manifold` of a converged path (0.011 on the 600-sample unit cylinder, spacing 0.045).
    Below about a quarter of the spacing the data cannot place the surface: the anchor's own
    curvature bias is of that order where the samples are sparse."""
    return MANIFOLD_TOL_FRAC * field.spacing
