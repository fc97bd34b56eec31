"""Learning H_theta by alternating least squares (LSML, Dollar et al. 2007; paper section II-A).

For every graph edge (i, j) with midpoint xbar_ij and difference
Delta_ij = x_j - x_i, features Phi_ij = phi(xbar_ij) [f], the objective is

    L(Theta, eps) = sum_ij ||H(xbar_ij) eps_ij - Delta_ij||^2           (data)
                  + lam_eps   * sum_ij ||eps_ij||^2                      (eps stays small,
                                                                          so tangents cannot shrink)
                  + lam_align * s2 * sum_ij ||H(x_i) - H(x_j)||_F^2      (neighbouring bases align)
                  + lam_theta * s2 * ||Theta||^2                         (tangents cannot blow up)

with s2 = mean ||Delta||^2 making the regularisers scale-free.  Each
subproblem is a linear least-squares problem:

  eps-step (all edges at once, vmap):  eps_ij = (H^T H + lam_eps I)^{-1} H^T Delta_ij,  H = H(xbar_ij)
  theta-step (closed form): H(x) eps = (Phi(x) (x) eps)^T Theta_r for every output row r, so with
      Z_ij = vec(Phi_ij eps_ij^T) [f d] and G = sum_ij (phi(x_i) - phi(x_j))(phi(x_i) - phi(x_j))^T,
      (Z^T Z + lam_align s2 (G (x) I_d) + lam_theta s2 I) Theta_r = Z^T Delta_r   for r = 1..D,
      one (f d) x (f d) system shared by all D rows.

Every alternation lowers L.  Initialisation ("projected frames"): local PCA of
the edge differences, weighted by each feature, gives the tangent space T_k at
every centre; restart r starts from Theta_k = P_{T_k} B_r, a random global frame
B_r [D, d] projected on every local tangent space, so its bases are already
aligned between neighbouring centres (plain ALS from unaligned random Theta
crawls: the gauge between centres is a slow mode).  Restarts run in parallel
under vmap and the one with the lowest final L is kept; each stops when the
relative improvement of L falls under `tol` or at `max_iter`.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from skillgeo._checks import as_finite_array
from skillgeo._jit import jit
from skillgeo.manifold.features import choose_centres, rbf_features
from skillgeo.manifold.model import FitDiagnostics, TangentModel

__all__ = ["fit", "FitOptions", "shortest_path_predecessors"]


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Regularisers and stopping rule (see module docstring for the maths)."""

    lam_eps: float = 1e-3
    lam_align: float = 1e-3
    lam_theta: float = 1e-6
    tol: float = 1e-4
    max_iter: int = 100


class _ALSState(NamedTuple):
    theta: jax.Array  # [f, D, d]
    eps: jax.Array  # [E, d]
    loss: jax.Array  # []
    prev_loss: jax.Array  # []
    it: jax.Array  # []
    history: jax.Array  # [max_iter]


def _eps_step(theta, Phi, Delta, lam_eps):
    """All alignment factors at once: eps_e = (H_e^T H_e + lam I)^-1 H_e^T Delta_e."""

    def one(phi, delta):
        H = jnp.einsum("k,kDd->Dd", phi, theta)
        A = H.T @ H + lam_eps * jnp.eye(H.shape[1], dtype=H.dtype)
        return jnp.linalg.solve(A, H.T @ delta)

    return jax.vmap(one)(Phi, Delta)


def _theta_step(eps, Phi, Delta, reg):
    """Closed-form Theta for fixed eps; reg [f d, f d] holds both Theta regularisers."""
    f, d = Phi.shape[1], eps.shape[1]
    Z = (Phi[:, :, None] * eps[:, None, :]).reshape(Phi.shape[0], f * d)
    A = Z.T @ Z + reg
    sol = jax.scipy.linalg.solve(A, Z.T @ Delta, assume_a="pos")  # [f d, D]
    return sol.reshape(f, d, -1).transpose(0, 2, 1)


def _loss(theta, eps, Phi, Delta, lam_eps, reg):
    H = jnp.einsum("ek,kDd->eDd", Phi, theta)
    r = jnp.einsum("eDd,ed->eD", H, eps) - Delta
    th = theta.transpose(0, 2, 1).reshape(-1, theta.shape[1])  # [(f d), D]
    data = jnp.sum(r**2)
    return data + lam_eps * jnp.sum(eps**2) + jnp.sum(th * (reg @ th)), data


def _als(theta0, Phi, Delta, reg, lam_eps, tol, max_iter):
    """One restart of alternating least squares (a lax.while_loop)."""
    total = jnp.sum(Delta**2)
    eps0 = _eps_step(theta0, Phi, Delta, lam_eps)
    hist0 = jnp.full((max_iter,), jnp.nan, dtype=Delta.dtype)
    inf = jnp.asarray(jnp.inf, Delta.dtype)
    s0 = _ALSState(theta0, eps0, inf, inf, jnp.asarray(0), hist0)

    def cond(s):
        rel = (s.prev_loss - s.loss) / jnp.maximum(jnp.abs(s.prev_loss), 1e-300)
        not_done = (s.it < 2) | (rel > tol)
        return (s.it < max_iter) & not_done

    def body(s):
        theta = _theta_step(s.eps, Phi, Delta, reg)
        eps = _eps_step(theta, Phi, Delta, lam_eps)
        loss, data = _loss(theta, eps, Phi, Delta, lam_eps, reg)
        hist = s.history.at[s.it].set(data / total)
        return _ALSState(theta, eps, loss, s.loss, s.it + 1, hist)

    return jax.lax.while_loop(cond, body, s0)


_als_restarts = jit(
    jax.vmap(_als, in_axes=(0, None, None, None, None, None, None)),
    static_argnums=(6,),
)


def _initial_theta(key, Phi, Delta, dim, restarts):
    """[restarts, f, D, d] projected-frame initialisations (see module docstring)."""
    D = Delta.shape[1]
    C = jnp.einsum("ek,eD,eF->kDF", Phi, Delta, Delta)  # feature-weighted scatter per centre
    _, U = jnp.linalg.eigh(C)
    U = U[:, :, -dim:]  # [f, D, d] top-d local principal directions
    P = jnp.einsum("kDd,kFd->kDF", U, U)
    B = jax.random.normal(key, (restarts, D, dim), Delta.dtype)
    B = B / jnp.linalg.norm(B, axis=1, keepdims=True)
    return jnp.einsum("kDF,rFd->rkDd", P, B)


def shortest_path_predecessors(X: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, int]:
    """All-pairs shortest paths on the graph with joint-space edge lengths.

    Returns pred [n, n] int32 (pred[s, t] = vertex before t on the path s -> t,
    -1 on the diagonal) and the most edges on any of those paths.
    """
    n = len(X)
    w = np.linalg.norm(X[edges[:, 1]] - X[edges[:, 0]], axis=1)
    w = np.maximum(w, 1e-12)
    g = coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    _, pred = shortest_path(g, method="D", directed=False, return_predecessors=True)
    pred = pred.astype(np.int32)
    # hop count of every path: hops[s, t] = hops[s, pred[s, t]] + 1, by BFS order of distance.
    hops = np.zeros((n, n), dtype=np.int32)
    rows = np.arange(n)
    cur = pred.copy()
    k = 0
    alive = cur >= 0
    while alive.any():
        k += 1
        hops[alive] += 1
        nxt = np.where(alive, cur, 0)
        cur = np.where(alive, pred[rows[:, None], nxt], -1)
        alive = cur >= 0
        if k > n:  # pragma: no cover - would mean a cycle in pred
            raise AssertionError("predecessor matrix has a cycle")
    return pred, int(hops.max())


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
    if not isinstance(dim, (int, np.integer)) or not 1 <= dim < D:
        raise ValueError(f"dim: must be an integer with 1 <= dim < D = {D}, got {dim}")
    if not isinstance(n_rbf, (int, np.integer)) or not 1 <= n_rbf <= n:
        raise ValueError(f"n_rbf: must be an integer with 1 <= n_rbf <= n = {n}, got {n_rbf}")
    if not isinstance(restarts, (int, np.integer)) or restarts < 1:
        raise ValueError(f"restarts: must be a positive integer, got {restarts}")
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
      dim: manifold dimension d (1 <= d < D). n_rbf: number of RBFs (<= n).
      key: a `jax.random.key`; the same key gives the same model.
      restarts: random restarts run in parallel; the lowest objective is kept.
      centres: optional [n_rbf, D] RBF centres (default: k-means of X).
      width: optional RBF width (default: width_scale * median nearest-centre distance).
      normalized: normalised RBFs (partition of unity) or plain Gaussians + constant.
      options: `FitOptions` regularisers and stopping rule.
      store_paths: keep all-pairs shortest-path predecessors for graph-initialised
        geodesics (default: when n <= 3000; [n, n] int32 memory).

    Returns:
      A `TangentModel` (a frozen pytree) with `diagnostics`.
    """
    X, edges = _validate(X, edges, dim, n_rbf, restarts)
    n, D = X.shape
    seed = int(jax.random.randint(key, (), 0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    if centres is None:
        c, w = choose_centres(X, n_rbf, rng, width_scale)
    else:
        c = as_finite_array(centres, "centres", shape=(n_rbf, D))
        _, w = choose_centres(c, n_rbf, rng, width_scale) if width is None else (None, width)
    if width is not None:
        w = float(width)
        if not w > 0:
            raise ValueError(f"width: must be positive, got {width}")

    dtype = jnp.asarray(0.0).dtype  # float64 under jax_enable_x64
    Xj = jnp.asarray(X, dtype)
    cj = jnp.asarray(c, dtype)
    wj = jnp.asarray(w, dtype)
    feat = jax.vmap(lambda x: rbf_features(x, cj, wj, normalized))
    i, j = edges[:, 0], edges[:, 1]
    Delta = Xj[j] - Xj[i]
    Phi = feat(0.5 * (Xj[i] + Xj[j]))
    dPhi = feat(Xj[i]) - feat(Xj[j])
    s2 = jnp.mean(jnp.sum(Delta**2, axis=1))
    # Pad the edge arrays with zero rows (they add nothing to either subproblem) to a
    # multiple of 512, so that graphs of similar size share one compiled solver.
    pad = (-len(edges)) % 512
    Phi, Delta, dPhi = (jnp.pad(a, ((0, pad), (0, 0))) for a in (Phi, Delta, dPhi))
    f = Phi.shape[1]
    G = dPhi.T @ dPhi
    reg = s2 * (
        options.lam_align * jnp.kron(G, jnp.eye(dim, dtype=dtype))
        + options.lam_theta * jnp.eye(f * dim, dtype=dtype)
    )

    theta0 = _initial_theta(jax.random.fold_in(key, 1), Phi, Delta, dim, restarts)
    st = _als_restarts(theta0, Phi, Delta, reg, options.lam_eps, options.tol, options.max_iter)
    best = int(jnp.nanargmin(st.loss))

    if store_paths is None:
        store_paths = n <= 3000
    if store_paths:
        pred, max_hops = shortest_path_predecessors(X, edges)
        pred = jnp.asarray(pred)
    else:
        pred, max_hops = None, 0

    from scipy.spatial import cKDTree

    support = 2.0 * float(cKDTree(X).query(X, k=2)[0][:, 1].max())
    diag = FitDiagnostics(
        err_history=st.history[best],
        restart_errors=st.loss,
        n_iter=st.it[best],
        residual=st.history[best][st.it[best] - 1],
    )
    return TangentModel(
        theta=st.theta[best],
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
