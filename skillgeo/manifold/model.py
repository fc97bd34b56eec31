"""The learnt tangent-space model H_theta(x) in R^{D x d} (paper section II-A).

    H_theta(x) = sum_k phi_k(x) Theta_k,   Theta in R^{f x D x d},

with phi the radial basis features of `skillgeo.manifold.features`.  The model
also keeps its training samples and neighbourhood graph (with all-pairs
shortest-path predecessors) so that geodesics can be initialised through the
data (`skillgeo.geodesics`).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.manifold.features import rbf_features

__all__ = [
    "TangentModel",
    "FitDiagnostics",
    "tangent",
    "tangent_basis",
    "orthonormal_basis",
    "projector",
    "features",
    "frame_condition",
    "frames_condition",
    "centre_frame_conditions",
]

# the kernels run inside skillgeo's programs (traced at full precision, `skillgeo._jit`) and inside a
# user's own jit: their products ask for full float32 precision themselves (XLA:GPU's default is TF32)
_HIGHEST = jax.lax.Precision.HIGHEST


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["err_history", "restart_errors", "n_iter", "residual", "objective_history", "centre_residuals",
                 "heldout_history", "frame_condition", "restart_frame_condition"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class FitDiagnostics:
    """How the fit went.

    err_history: [max_iter] relative residual sum||H eps - Delta||^2 / sum||Delta||^2
      of the kept restart after each alternation (NaN after it stopped).
    restart_errors: [restarts] final objective of every restart.
    n_iter: iterations run by the kept restart.
    residual: final relative residual of the kept restart.
    objective_history: [max_iter] full LSML objective L (data + regularisers,
      `skillgeo.manifold.lsml`) of the kept restart after each alternation (NaN after it
      stopped; objective_history[n_iter - 1] == restart_errors[kept]).  All NaN in a model
      loaded from a file written before it was recorded.
    centre_residuals: [f] where the model is weak: the relative data residual around each feature,
      sum_e w_ek ||H(xbar_e) eps_e - Delta_e||^2 / sum_e w_ek ||Delta_e||^2 over the edges, w_ek =
      |phi_k(xbar_e)| (`skillgeo.manifold.lsml.centre_residuals`); a centre far above `residual` has
      tangents that fit its data poorly.  NaN in a model loaded from a file written before it was
      recorded.
    heldout_history: [max_iter] relative residual of the kept restart on the held-out edges after each
      alternation (`FitOptions(stop="heldout")`); NaN throughout under the other stopping rules.
    frame_condition: [f] where the learnt frame degenerates: per centre, the smallest
      `frame_condition` (sigma_min / sigma_max of H) over the samples nearest to it
      (`centre_frame_conditions`).  Residuals can miss such a spot: on a torus patch (800
      samples, 40 RBFs, float64, the projected start) an 81.6 deg tangent error six sample
      spacings inside the patch sits by a centre whose residual is 1.8x the median (6th highest
      of 40) but whose frame condition is 0.055 (3rd lowest; median 0.27), and every held-out
      point with an error above 10 deg has a frame condition <= 0.11 (median 0.34;
      `tests/test_frame_condition.py`).  NaN in a model
      loaded from a file written before it was recorded.
    restart_frame_condition: [restarts] per restart, the smallest frame condition over the samples:
      below `FitOptions.min_frame_condition` its frame field has a vortex, and a restart without one
      is kept first (`skillgeo.manifold.lsml.fit`).  NaN in a model loaded from a file written before
      it was recorded.
    """

    err_history: jax.Array
    restart_errors: jax.Array
    n_iter: jax.Array
    residual: jax.Array
    objective_history: jax.Array
    centre_residuals: jax.Array
    heldout_history: jax.Array
    frame_condition: jax.Array
    restart_frame_condition: jax.Array

    @property
    def kept_restart(self) -> int:
        """The index of the restart the fit kept: the one whose final objective is the kept history's
        last (-1 in a model loaded from a file written before the history was recorded)."""
        last = np.asarray(self.objective_history)[int(self.n_iter) - 1]
        if not np.isfinite(last):
            return -1
        return int(np.argmin(np.abs(np.asarray(self.restart_errors) - last)))


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["theta", "centres", "width", "samples", "edges", "pred", "support", "diagnostics"],
    meta_fields=["normalized", "max_hops"],
)
@dataclasses.dataclass(frozen=True)
class TangentModel:
    """A learnt skill manifold.

    theta: [f, D, d] one D x d basis per feature (f = n_rbf, +1 constant if not normalised).
    centres: [n_rbf, D] RBF centres; width: [] RBF width.
    samples: [n, D] training samples; edges: [E, 2] their neighbourhood graph.
    pred: [n, n] int32 shortest-path predecessors on that graph (joint-space edge
      lengths; pred[s, t] is the vertex before t on the path from s; -1 none),
      or None when not stored.
    support: [] twice the largest nearest-neighbour distance among the samples; a
      point farther than this from every sample is outside the data's support.
    diagnostics: `FitDiagnostics`.
    normalized: static, normalised RBFs.  max_hops: static, the most edges on any
      stored shortest path (0 when pred is None).
    """

    theta: jax.Array
    centres: jax.Array
    width: jax.Array
    samples: jax.Array
    edges: jax.Array
    pred: jax.Array | None
    support: jax.Array
    diagnostics: FitDiagnostics
    normalized: bool = True
    max_hops: int = 0

    @property
    def ambient_dim(self) -> int:
        """D."""
        return self.theta.shape[1]

    @property
    def dim(self) -> int:
        """d, the manifold dimension."""
        return self.theta.shape[2]

    @property
    def n_rbf(self) -> int:
        return self.centres.shape[0]

    def derived(self, name: str, compute, traced=None):
        """compute(self) once per model object: kept in the object (a memo, not a pytree field, so a
        model rebuilt by `dataclasses.replace`, a tree map or `load` derives its own, and it can never
        go stale: the fields are frozen).  A model with traced leaves (inside a jit or grad) is never
        memoised: it returns (traced or compute)(self), computed in place.  For quantities of the
        samples and theta that every call would otherwise derive again (the geodesics' data anchor).
        A concrete model's first call inside a user's trace (the model closed over by their jit)
        gets traced values from compute: they are returned, not kept (kept, they would leak the
        trace into every later call)."""
        if _traced(self):
            return (traced or compute)(self)
        memo = self.__dict__.setdefault("_derived", {})  # frozen dataclass: its __dict__ is still writable
        if name in memo:
            return memo[name]
        value = compute(self)
        if not _traced(value):
            memo[name] = value
        return value


def _traced(tree) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def features(model: TangentModel, x: jax.Array) -> jax.Array:
    """[f] radial basis features of one point x [D]."""
    return rbf_features(x, model.centres, model.width, model.normalized)


def tangent(model: TangentModel, x: jax.Array) -> jax.Array:
    """H_theta(x) [D, d] at one point x [D] (not orthonormal); a kernel: jit/vmap/grad-able.

    Batch with `jax.vmap(skillgeo.tangent, in_axes=(None, 0))(model, xs)`."""
    return jnp.einsum("k,kDd->Dd", features(model, x), model.theta, precision=_HIGHEST)


_GRAM_SCHMIDT_MAX_DIM = 16  # unrolled Gram-Schmidt up to this d, Cholesky beyond


def tangent_basis(model: TangentModel, x: jax.Array) -> jax.Array:
    """Orthonormal basis Q [D, d] of span H_theta(x) (`orthonormal_basis` of `tangent`).  Smooth in x
    wherever H has full column rank (unlike a QR or SVD with sign and ordering ambiguities), so it is
    safe to differentiate."""
    return orthonormal_basis(tangent(model, x))


def orthonormal_basis(H: jax.Array) -> jax.Array:
    """Orthonormal basis Q [D, d] of the columns of H [D, d]: Q = H L^{-T}, H^T H = L L^T.

    Q is the Q factor of H = Q R with positive diag(R) (R = L^T), computed for
    small d by an unrolled modified Gram-Schmidt (d^2 fused vector operations,
    ~4x faster than a batched Cholesky + triangular solve on CPU, and no LAPACK
    call) and by the Cholesky route for large d.  Batch with `jax.vmap`.
    """
    d = H.shape[1]
    if d > _GRAM_SCHMIDT_MAX_DIM:
        L = jnp.linalg.cholesky(jnp.matmul(H.T, H, precision=_HIGHEST))
        return jax.scipy.linalg.solve_triangular(L, H.T, lower=True).T
    cols = []
    for k in range(d):
        v = H[:, k]
        for q in cols:
            v = v - jnp.dot(q, v, precision=_HIGHEST) * q
        cols.append(v * jax.lax.rsqrt(jnp.dot(v, v, precision=_HIGHEST)))
    return jnp.stack(cols, axis=1)


def projector(model: TangentModel, x: jax.Array) -> jax.Array:
    """Orthogonal projector P [D, D] onto the tangent space at x [D]: P = Q Q^T."""
    Q = tangent_basis(model, x)
    return jnp.matmul(Q, Q.T, precision=_HIGHEST)


def frame_condition(model: TangentModel, x: jax.Array) -> jax.Array:
    """[] sigma_min / sigma_max of H_theta(x) [D, d] at one point x [D], from the eigenvalues of the
    d x d Gram matrix H^T H: 1 for orthogonal columns of equal length, -> 0 where the learnt frame
    degenerates (its columns turn parallel, or one vanishes) and the tangent plane there is
    ill-determined whatever the fit residual says.  A kernel (jit/vmap-able)."""
    return frames_condition(tangent(model, x))


def frames_condition(H: jax.Array) -> jax.Array:
    """[...] sigma_min / sigma_max of frames H [..., D, d] (`frame_condition`), from the eigenvalues
    of their d x d Gram matrices."""
    ev = jnp.linalg.eigvalsh(jnp.einsum("...Da,...Db->...ab", H, H, precision=_HIGHEST))
    return jnp.sqrt(jnp.maximum(ev[..., 0], 0.0) / jnp.maximum(ev[..., -1], jnp.finfo(ev.dtype).tiny))


def centre_frame_conditions(model: TangentModel, X: jax.Array | None = None,
                            valid: jax.Array | None = None) -> jax.Array:
    """[f] per RBF centre, the smallest `frame_condition` over the points X [m, D] (default the
    model's samples; valid [m] bool: the rows that count) whose nearest centre it is, and at the
    centre itself where no point is: `FitDiagnostics.frame_condition`."""
    X = model.samples if X is None else X
    c = model.centres
    # the points and the centres in one batched eigenvalue call: two batched LAPACK calls that XLA:CPU
    # runs concurrently can deadlock jaxlib's thread pool (`skillgeo.manifold.alternation`)
    both = jax.vmap(frame_condition, in_axes=(None, 0))(model, jnp.concatenate([X, c]))
    fc, at_centres = both[:X.shape[0]], both[X.shape[0]:]
    if valid is not None:
        fc = jnp.where(valid, fc, jnp.inf)
    d2 = jnp.sum(X**2, 1)[:, None] - 2 * jnp.matmul(X, c.T, precision=_HIGHEST) + jnp.sum(c**2, 1)[None]
    cell = jax.ops.segment_min(fc, jnp.argmin(d2, axis=1), num_segments=c.shape[0])
    return jnp.where(jnp.isfinite(cell), cell, at_centres)
