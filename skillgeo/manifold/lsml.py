"""Learning H_theta by alternating least squares (LSML, Dollar et al. 2007; paper section II-A).

For every graph edge (i, j) with midpoint xbar_ij and difference
Delta_ij = x_j - x_i, features Phi_ij = phi(xbar_ij) [f], the objective is

    L(Theta, eps) = sum_ij ||H(xbar_ij) eps_ij - Delta_ij||^2           (data)
                  + lam_eps   * sum_ij ||eps_ij||^2                      (eps stays small,
                                                                          so tangents cannot shrink)
                  + lam_align * s2 * sum_ij ||H(x_i) - H(x_j)||_F^2      (neighbouring bases align)
                  + lam_theta * s2 * ||Theta||^2                         (tangents cannot blow up)

with s2 = mean ||Delta||^2 making the regularisers scale-free.  Each
subproblem is a linear least-squares problem (`eps_step`, `theta_step`):

  eps-step (all edges at once, vmap):  eps_ij = (H^T H + lam_eps I)^{-1} H^T Delta_ij,  H = H(xbar_ij)
  theta-step (closed form): H(x) eps = (Phi(x) (x) eps)^T Theta_r for every output row r, so with
      Z_ij = vec(Phi_ij eps_ij^T) [f d] and G = sum_ij (phi(x_i) - phi(x_j))(phi(x_i) - phi(x_j))^T,
      (Z^T Z + lam_align s2 (G (x) I_d) + lam_theta s2 I) Theta_r = Z^T Delta_r   for r = 1..D,
      one (f d) x (f d) system shared by all D rows.

Every alternation lowers L (`FitDiagnostics.objective_history` records it).
Initialisation ("projected frames", the default): local PCA of the edge differences, weighted by
each feature, gives the tangent space T_k at every centre and Theta_k = P_{T_k} B_r projects a
random global frame B_r [D, d] on it, so bases are aligned between neighbouring centres (plain ALS
from unaligned random Theta crawls: the gauge between centres is a slow mode).  Such a frame is
singular somewhere on any surface whose tangent planes turn by more than 180 degrees, and that
defect (a vortex of the frame field) survives the alternation.  Where every projected restart ends
with one (its `frame_condition` falls under `FitOptions.min_frame_condition` at some sample), restart
0 runs again from the Jacobian frames of an Isomap chart (`skillgeo.manifold.chart`), which have
none; `FitOptions(init="chart")` always starts restart 0 there, "synchronized" from frames
synchronized between the centres (`skillgeo.manifold.synchronize`).
Restarts run in parallel (`als_restarts`) and the one with the lowest final L among those
without a vortex is kept; each stops when the relative improvement of L falls under `tol` or at
`max_iter` (or, with `FitOptions(stop="tangent")`, when its tangent planes stop moving; with `FitOptions(stop="heldout")`, early stopping: when the residual on the
edges of held-out samples, which the fit does not see, stops improving,
`skillgeo.manifold.heldout`).  All restarts run together with the edge sums streamed in chunks
(`skillgeo.manifold.alternation`, which also gives the cost of each step).

Numerics.  The theta-step's normal matrix squares the condition number of the feature
design Phi, which overlapping normalised RBFs make large (cond(Phi) ~ 1e4); float32 cannot
factor the result, so `fit` then runs the same alternation in whitened feature coordinates
(`_whitening`: an exact change of variables Theta = T Psi with Phi T orthonormal).  Centres and
initial frames are drawn in float64 whatever jax_enable_x64 says, so a key gives the same model
in float32 and float64 (tangent projectors agree to ~1e-5).  `fit` refuses degenerate settings
(identical samples, more RBFs than distinct samples, non-positive widths, a non-key `key`) and
never returns non-finite parameters: it raises a ValueError saying what to change.
"""

from __future__ import annotations

import dataclasses
import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._checks import as_finite_array
from skillgeo._jit import jit
from skillgeo.manifold.alternation import (ALSState, HeldOut, als_batched, centre_sums, resolve_layout,
                                           restart_frame_conditions)
from skillgeo.manifold.chart import isomap_chart
from skillgeo.manifold.features import choose_centres
from skillgeo.manifold.heldout import heldout_split, key_seed
from skillgeo.manifold.graph import shortest_path_predecessors
from skillgeo.manifold.problem import (alternation_problem_jit, chunked_features, edge_terms_jit, initial_theta_jit,
                                      pad_rows_jit)
from skillgeo.manifold.neighbors import knn
from skillgeo.manifold.model import FitDiagnostics, TangentModel, centre_frame_conditions
from skillgeo.manifold.options import FitOptions, is_int, validate_options

__all__ = [
    "fit",
    "FitOptions",
    "ALSState",
    "als_restarts",
    "centre_residuals",
    "eps_step",
    "objective",
    "theta_step",
]


def eps_step(theta: jax.Array, Phi: jax.Array, Delta: jax.Array, lam_eps) -> jax.Array:
    """eps-step of LSML (paper section II-A): the alignment factors [E, d] for a fixed Theta.

    Args: theta [f, D, d]; Phi [E, f] features of the edge midpoints; Delta [E, D] edge
    differences x_j - x_i; lam_eps [] the eps ridge weight.

    With Theta fixed, L separates over the edges into ridge least-squares problems
    min_eps ||H_e eps - Delta_e||^2 + lam_eps ||eps||^2 with H_e = H(xbar_e) = sum_k Phi_ek Theta_k
    [D, d], solved by their normal equations eps_e = (H_e^T H_e + lam_eps I_d)^{-1} H_e^T Delta_e
    (all edges at once, vmap).  A zero row of Phi and Delta (padding) gives eps_e = 0.
    """

    def one(phi, delta):
        H = jnp.einsum("k,kDd->Dd", phi, theta)
        A = H.T @ H + lam_eps * jnp.eye(H.shape[1], dtype=H.dtype)
        return jnp.linalg.solve(A, H.T @ delta)

    return jax.vmap(one)(Phi, Delta)


def theta_step(eps: jax.Array, Phi: jax.Array, Delta: jax.Array, reg: jax.Array) -> jax.Array:
    """theta-step of LSML (paper section II-A): the closed-form Theta [f, D, d] for fixed eps.

    Args: eps [E, d] alignment factors; Phi [E, f] midpoint features; Delta [E, D] edge
    differences; reg [f d, f d] the symmetric positive (semi)definite Theta regulariser,
    s2 (lam_align (G (x) I_d) + lam_theta I) in `fit`, G = sum_ij dphi_ij dphi_ij^T [f, f],
    dphi_ij = phi(x_i) - phi(x_j).

    Row r of H(xbar_e) eps_e is Z_e . t_r with Z_e = vec(Phi_e eps_e^T) [f d] and
    t_r = vec(Theta[:, r, :]) (index k d + c), and the regulariser is sum_r t_r^T reg t_r
    (||H(x_i) - H(x_j)||_F^2 = sum_r t_r^T (dphi dphi^T (x) I_d) t_r), so the D output rows
    decouple into least-squares problems sharing one (f d) x (f d) system:
    (Z^T Z + reg) t_r = Z^T Delta[:, r], solved for all r at once (Cholesky, `assume_a="pos"`).
    """
    f, d = Phi.shape[1], eps.shape[1]
    Z = (Phi[:, :, None] * eps[:, None, :]).reshape(Phi.shape[0], f * d)
    A = Z.T @ Z + reg
    sol = jax.scipy.linalg.solve(A, Z.T @ Delta, assume_a="pos")  # [f d, D]
    return sol.reshape(f, d, -1).transpose(0, 2, 1)


def objective(theta, eps, Phi, Delta, lam_eps, reg) -> tuple[jax.Array, jax.Array]:
    """The LSML objective: (L [], data term [] = sum_e ||H(xbar_e) eps_e - Delta_e||^2).

    L = data + lam_eps ||eps||^2 + sum_r t_r^T reg t_r (module docstring; shapes as in
    `theta_step`).  `eps_step` and `theta_step` each minimise L exactly over their block, so L
    is non-increasing over alternations (up to rounding).
    """
    H = jnp.einsum("ek,kDd->eDd", Phi, theta)
    r = jnp.einsum("eDd,ed->eD", H, eps) - Delta
    th = theta.transpose(0, 2, 1).reshape(-1, theta.shape[1])  # [(f d), D]
    data = jnp.sum(r**2)
    return data + lam_eps * jnp.sum(eps**2) + jnp.sum(th * (reg @ th)), data


def centre_residuals(theta, eps, Phi, Delta, chunk: int | None = None) -> jax.Array:
    """[f] the relative data residual around each feature (`FitDiagnostics.centre_residuals`).

    theta [f, D, d], eps [E, d], Phi [E, f] midpoint features, Delta [E, D] (zero padding rows add
    nothing).  With r_e = H(xbar_e) eps_e - Delta_e and weights w_ek = |Phi_ek|:
    sum_e w_ek ||r_e||^2 / sum_e w_ek ||Delta_e||^2.  For normalised RBFs (rows of Phi sum to 1) the
    numerators and denominators sum over k to the totals of the relative residual.  Summed over
    edge chunks of `chunk` (default: all at once; E a multiple of it), so no [E, D, d] array.
    """
    num, den = centre_sums(theta, eps, Phi, Delta, Phi.shape[0] if chunk is None else chunk)
    return num / jnp.maximum(den, jnp.finfo(den.dtype).tiny)


centre_residuals_jit = jit(centre_residuals, static_argnums=(4,))
centre_frame_conditions_jit = jit(centre_frame_conditions)
restart_frame_conditions_jit = jit(restart_frame_conditions, static_argnums=(3,))
chunked_features_jit = jit(chunked_features, static_argnums=(3, 4))


# the program `fit` runs: all restarts of theta0 [restarts, f, D, d] at once, edges streamed in chunks
als_restarts = jit(als_batched, static_argnums=(8, 9, 10, 12))


def _restart(st: ALSState, best, T):
    """(theta [f, D, d] back in the original coordinates, eps, err history, objective history,
    held-out history, n_iter) of restart best of st."""
    theta = st.theta[best] if T is None else jnp.einsum("kj,jDd->kDd", T, st.theta[best])
    return theta, st.eps[best], st.history[best], st.objective[best], st.heldout_history[best], st.it[best]


_restart_jit = jit(_restart)


def _chart_differences(X, edges, dim, seed, rows, dtype):
    """[rows, dim] the Isomap chart's coordinate differences y_j - y_i over the edges [E, 2] (zero rows
    pad them to rows), the chart start's dY (`skillgeo.manifold.problem.initial_theta`), or None where
    the graph has no chart."""
    y = isomap_chart(X, edges, dim, np.random.default_rng([seed, 2]))
    if y is None:
        return None
    return jnp.pad(jnp.asarray(y[edges[:, 1]] - y[edges[:, 0]], dtype), ((0, rows - len(edges)), (0, 0)))


def _random_frames(key, restarts, D, dim):
    """(numpy seed, [restarts, D, d] unit random frames) drawn from key in float64 whatever
    jax_enable_x64 says, so that float32 and float64 fits share centres and initialisations."""
    seed = key_seed(key)
    with jax.enable_x64(True):
        B = jax.random.normal(jax.random.fold_in(key, 1), (restarts, D, dim), jnp.float64)
        B = B / jnp.linalg.norm(B, axis=1, keepdims=True)
    return seed, np.asarray(B)


# `_whitening` engages when the theta-step's normal equations, whose condition number grows as
# cond(Phi)^2, would keep fewer than this many significant digits: cond(Phi)^2 eps > 10^-6.
_WHITEN_DIGITS = 6.0


def _whitening(Phi: jax.Array) -> tuple[jax.Array, jax.Array] | None:
    """(T, T^{-1}) [f, f], the feature transform of the stable theta-step, or None where not needed.

    The theta-step's normal matrix Z^T Z squares the condition number of the feature design
    Phi [E, f]: overlapping normalised RBFs give cond(Phi) ~ 1e4 (100 cap samples, 20 RBFs),
    cond(Z^T Z + reg) ~ 1e8, beyond float32's 1/eps ~ 1.7e7; Z^T Z rounded in float32 then has
    negative eigenvalues far larger than the lam_theta ridge and the Cholesky solve returns NaN.
    With Phi = U S V^T, T = V S~^{-1} (S~ = S floored at eps S_max) turns Phi T into (nearly)
    orthonormal columns; the fit runs in the coordinates Psi = T^{-1} Theta, which is an exact
    rewrite of the same objective (Theta = T Psi, the regulariser transformed with T), whose
    normal matrix has cond ~ 30..200 there instead of 2e7..2e8.  It is used when
    cond(Phi)^2 eps > 10^-_WHITEN_DIGITS: in float32 whenever cond(Phi) > 3 (always, in practice),
    in float64 only where cond(Phi) > 7e4 (extremely overlapping features); elsewhere float64
    runs the plain normal equations, bit for bit as before.
    """
    f = Phi.shape[1]
    A = Phi if Phi.shape[0] >= f else jnp.pad(Phi, ((0, f - Phi.shape[0]), (0, 0)))
    _, S, Vt = jnp.linalg.svd(A, full_matrices=False)
    eps = float(jnp.finfo(Phi.dtype).eps)
    smax = float(S[0])
    if not np.isfinite(smax) or smax <= 0:
        return None
    cond = smax / max(float(S[-1]), smax * eps)
    if cond**2 * eps <= 10.0 ** (-_WHITEN_DIGITS):
        return None
    St = jnp.maximum(S, smax * eps)
    return Vt.T / St[None, :], St[:, None] * Vt


def _padding(E: int, chunk: int) -> int:
    """Zero rows that pad E edges to a multiple of 512 (so that graphs of similar size share one
    compiled solver) and, beyond one chunk, to a multiple of the chunk (`FitOptions.chunk`)."""
    return (-E) % 512 if E <= chunk else (-E) % chunk


def _check_key(key):
    """key as a PRNG key (typed `jax.random.key` or a raw uint32 [2] `PRNGKey`), else a ValueError."""
    hint = "pass a PRNG key, e.g. key=jax.random.key(0)"
    if isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise ValueError(f"key: expected a single PRNG key, got an array of keys of shape {key.shape}; {hint}")
        return key
    raw = np.asarray(key) if isinstance(key, (jax.Array, np.ndarray)) else None
    if raw is not None and raw.dtype == np.uint32 and raw.shape == (2,):
        return key
    desc = f"{type(key).__name__} {key!r}" if np.ndim(key) == 0 else f"{type(key).__name__} of shape {np.shape(key)}"
    raise ValueError(f"key: expected a PRNG key, got {desc}; {hint}")


def _validate(X, edges, dim, n_rbf, restarts):
    X = as_finite_array(X, "X", ndim=2)
    n, D = X.shape
    if n < 2:
        raise ValueError(f"X: need at least 2 samples, got shape {X.shape}")
    edges = np.asarray(edges)
    if edges.ndim != 2 or edges.shape[1] != 2 or edges.shape[0] < 1:
        raise ValueError(f"edges: expected an int array [E, 2] with E >= 1, got shape {edges.shape}")
    if not np.issubdtype(edges.dtype, np.integer):
        raise ValueError(f"edges: expected integer indices, got dtype {edges.dtype}")
    if edges.min() < 0 or edges.max() >= n:
        raise ValueError(f"edges: indices must lie in [0, {n}), got range [{edges.min()}, {edges.max()}]")
    if np.any(edges[:, 0] == edges[:, 1]):
        raise ValueError("edges: self loops (i, i) are not allowed")
    if not is_int(dim) or not 1 <= dim < D:
        raise ValueError(f"dim: must be an integer with 1 <= dim < D = {D}, got {dim!r}")
    if not is_int(n_rbf) or not 1 <= n_rbf <= n:
        raise ValueError(f"n_rbf: must be an integer with 1 <= n_rbf <= n = {n}, got {n_rbf!r}")
    if not is_int(restarts) or restarts < 1:
        raise ValueError(f"restarts: must be a positive integer, got {restarts!r}")
    distinct = len(np.unique(X, axis=0))
    if distinct == 1:
        raise ValueError(f"X: all {n} samples are identical; a manifold needs distinct samples")
    if n_rbf > distinct:
        raise ValueError(f"n_rbf: {n_rbf} RBFs but X has only {distinct} distinct samples (of {n}); "
                         f"use n_rbf <= {distinct}")
    if not np.any(np.any(X[edges[:, 0]] != X[edges[:, 1]], axis=1)):
        raise ValueError("edges: every edge joins two identical samples (all edge lengths are 0)")
    return X, edges.astype(np.int64)


def fit(
    X,
    edges,
    dim: int,
    n_rbf: int,
    *,
    key: jax.Array,
    restarts: int = 8,
    centres=None,
    width: float | None = None,
    width_scale: float = 2.0,
    normalized: bool = True,
    options: FitOptions = FitOptions(),
    store_paths: bool | None = None,
) -> TangentModel:
    """Learn a tangent model H_theta: R^D -> R^{D x dim} from samples on a manifold.

    Args:
      X: [n, D] samples. edges: [E, 2] neighbourhood graph (`neighborhood_graph`).
      dim: manifold dimension d (1 <= d < D). n_rbf: number of RBFs (<= the number of
        distinct samples).
      key: a `jax.random.key`; the same key gives the same model (and, to rounding, the same
        model in float32 and float64: centres and initial frames are drawn in float64).
      restarts: random restarts run in parallel; the lowest objective among those without a vortex
        (`FitOptions.min_frame_condition`) is kept.
      centres: optional [n_rbf, D] RBF centres (default: k-means of X).
      width: optional RBF width > 0 (default: width_scale * median nearest-centre distance,
        width_scale > 0).
      normalized: normalised RBFs (partition of unity) or plain Gaussians + constant.
      options: `FitOptions` regularisers and stopping rule.
      store_paths: keep all-pairs shortest-path predecessors for graph-initialised
        geodesics (default: when n <= 3000; [n, n] int32 memory).

    Returns:
      A `TangentModel` (a frozen pytree) with `diagnostics`; its parameters are finite.

    Raises:
      ValueError naming the argument for invalid settings, and a ValueError saying what to
      change when no restart gave finite parameters.
    """
    X, edges = _validate(X, edges, dim, n_rbf, restarts)
    validate_options(options, width, width_scale, normalized, store_paths)
    key = _check_key(key)
    n, D = X.shape
    seed, B = _random_frames(key, restarts, D, dim)
    rng = np.random.default_rng(seed)
    train, held, _ = heldout_split(edges, n, options, key)
    if centres is None:
        c, w = choose_centres(X, n_rbf, rng, width_scale)
    else:
        c = as_finite_array(centres, "centres", shape=(n_rbf, D))
        _, w = choose_centres(c, n_rbf, rng, width_scale) if width is None else (None, width)
    if width is not None:
        w = float(width)

    dtype = jnp.asarray(0.0).dtype  # float64 under jax_enable_x64
    with jax.default_matmul_precision("highest"):  # full float32 products on GPUs too (skillgeo._jit)
        Xj = jnp.asarray(X, dtype)
        cj = jnp.asarray(c, dtype)
        wj = jnp.asarray(w, dtype)
        Delta, Phi, dPhi, s2, Phi_centres = edge_terms_jit(Xj, cj, wj, jnp.asarray(train), normalized, options.chunk)
        if not bool(jnp.all(jnp.isfinite(Phi)) & jnp.all(jnp.isfinite(dPhi))):
            raise ValueError(f"width: the RBF features are not finite at width {w:.3g} in "
                             f"{jnp.dtype(dtype).name}; use a larger width or width_scale")
        # zero rows pad the edge arrays (`_padding`): they add nothing to either subproblem
        chunk = options.chunk
        Phi, Delta, dPhi = pad_rows_jit((Phi, Delta, dPhi), _padding(len(train), chunk))
        Phi_features = Phi  # the padded features themselves (the whitened coordinates replace Phi below)
        dY = _chart_differences(X, train, dim, seed, Phi.shape[0], dtype) if options.init == "chart" else None
        theta0 = initial_theta_jit(jnp.asarray(B, dtype), Phi, Delta, dim, chunk, options.init, dY)
        W = _whitening(Phi)
        T = None if W is None else W[0]
        Phi, dPhi, Phi_centres, theta0, reg = alternation_problem_jit(Phi, dPhi, Phi_centres, theta0, s2, options.lam_align,
                                                           options.lam_theta, dim, W)
        heldout = None
        if held is not None:
            Delta_h, Phi_h, _, _, _ = edge_terms_jit(Xj, cj, wj, jnp.asarray(held), normalized, options.chunk)
            Phi_h, Delta_h = pad_rows_jit((Phi_h if T is None else Phi_h @ T, Delta_h), _padding(len(held), chunk))
            heldout = HeldOut(Phi_h, Delta_h, jnp.asarray(options.patience, jnp.int32),
                              jnp.asarray(options.tol_heldout, dtype))

    layout = resolve_layout(options.layout)
    st = als_restarts(theta0, Phi, Delta, reg, Phi_centres, options.lam_eps, options.tol, options.tol_tangent,
                      options.max_iter, options.stop, chunk, heldout, layout)
    finite = jnp.all(jnp.isfinite(st.theta.reshape(restarts, -1)), axis=1) & jnp.isfinite(st.loss)
    if not bool(jnp.any(finite)):
        raise ValueError(
            f"fit: no restart gave finite parameters (dim={dim}, n_rbf={n_rbf}, width={w:.3g}, "
            f"{jnp.dtype(dtype).name}); use fewer RBFs (n_rbf), a larger width_scale or width, larger "
            f"regularisers (options.lam_theta, options.lam_eps), or float64 "
            f"(jax.config.update('jax_enable_x64', True))")
    with jax.default_matmul_precision("highest"):
        Phi_s = chunked_features_jit(jnp.pad(Xj, ((0, _padding(n, chunk)), (0, 0))), cj, wj, normalized, chunk)
        Phi_s = Phi_s if T is None else Phi_s @ T

    def frame_conditions(state):  # [R] the smallest frame condition over the samples, per restart
        return restart_frame_conditions_jit(state.theta, Phi_s, jnp.arange(Phi_s.shape[0]) < n, min(chunk, Phi_s.shape[0]))

    fc = frame_conditions(st)
    tau = options.min_frame_condition
    if tau > 0 and options.init == "projected" and not bool(jnp.any(finite & (fc >= tau))):
        # every projected restart holds a vortex: restart 0 again, from the frames of a chart
        dY = _chart_differences(X, train, dim, seed, Delta.shape[0], dtype)
        if dY is not None:
            with jax.default_matmul_precision("highest"):
                theta_c = initial_theta_jit(jnp.asarray(B[:1], dtype), Phi_features, Delta, dim, chunk, "chart", dY)
                theta_c = theta_c if W is None else jnp.einsum("jk,rkDd->rjDd", W[1], theta_c)
            st_c = als_restarts(theta_c, Phi, Delta, reg, Phi_centres, options.lam_eps, options.tol,
                                options.tol_tangent, options.max_iter, options.stop, chunk, heldout, layout)
            fc_c = frame_conditions(st_c)[0]
            if bool(fc_c >= tau) and bool(jnp.all(jnp.isfinite(st_c.theta)) & jnp.isfinite(st_c.loss[0])):
                # kept in restart 0's place only without a vortex itself (else the fit is as without the rule)
                st = jax.tree.map(lambda a, b: a.at[0].set(b[0]), st, st_c)
                fc = fc.at[0].set(fc_c)
                finite = finite.at[0].set(True)
    rank = st.heldout if held is not None else st.loss  # the held-out rule keeps the best held-out restart
    if not bool(jnp.any(finite & jnp.isfinite(rank))):
        rank = st.loss
    usable = finite & jnp.isfinite(rank)
    if bool(jnp.any(usable & (fc >= tau))):  # a frame field without a vortex beats any with one
        usable = usable & (fc >= tau)
    best = int(jnp.nanargmin(jnp.where(usable, rank, jnp.nan)))
    theta, eps, history, objective_history, heldout_history, n_iter = _restart_jit(st, best, T)
    if not bool(jnp.all(jnp.isfinite(theta))):  # pragma: no cover - T is finite, Psi is finite
        raise ValueError("fit: the fitted parameters overflowed; use fewer RBFs (n_rbf) or float64")
    per_centre = centre_residuals_jit(theta, eps, Phi_features, Delta,
                                      min(chunk, Delta.shape[0]))

    if store_paths is None:
        store_paths = n <= 3000
    if store_paths:
        pred, max_hops = shortest_path_predecessors(X, edges)
        pred = jnp.asarray(pred)
    else:
        pred, max_hops = None, 0

    # twice the largest nearest-sample distance, exactly (`neighbors.knn`: the k-d tree on a CPU, dense blocks on
    # a GPU; a single-threaded k-d tree query took ~1 min of bench_fit_gpu's 100,000 samples in D = 30)
    support = 2.0 * float(knn(X, 2)[0][:, 1].max())
    diag = FitDiagnostics(
        err_history=history,
        objective_history=objective_history,
        restart_errors=st.loss,
        restart_frame_condition=fc,
        n_iter=n_iter,
        residual=history[n_iter - 1],
        centre_residuals=per_centre,
        heldout_history=heldout_history,
        frame_condition=jnp.full(per_centre.shape, jnp.nan, per_centre.dtype),  # from the model, below
    )
    model = TangentModel(
        theta=theta,
        centres=cj,
        width=wj,
        samples=Xj,
        edges=jnp.asarray(edges, jnp.int32),
        pred=pred,
        support=jnp.asarray(support, dtype),
        diagnostics=diag,
        normalized=normalized,
        max_hops=max_hops,
    )
    Xp = jnp.pad(Xj, ((0, _padding(n, 4096)), (0, 0)))  # one compile for similar sample counts
    frames = centre_frame_conditions_jit(model, Xp, jnp.arange(Xp.shape[0]) < n)
    return dataclasses.replace(model, diagnostics=dataclasses.replace(diag, frame_condition=frames))
