"""The LSML alternation over all restarts at once, with the edge sums streamed in chunks.

`skillgeo.manifold.lsml` states the objective and the two block updates.  This module evaluates them
for R restarts together (a leading restart axis instead of a vmap, so the products over the edges
are single large matrix products shared by every restart) and streams the E edges through in
chunks of C (a `lax.fori_loop` over E / C chunks): no array of the fit grows like E times anything
but the inputs Phi [E, f], Delta [E, D] and the alignment factors eps [R, E, d].

Per alternation and chunk (shapes with the restart axis R):

  theta-step sums   Z^T Z = sum_e (Phi_e Phi_e^T) (x) (eps_e eps_e^T)            [R, f d, f d]
                    Z^T Delta[(k, c), :] = sum_e Phi_ek eps_ec Delta_e             [R, f d, D]
      Z^T Z is symmetric in (k, l) and in (c, c') separately, so only the packed products
      P2_e = (Phi_ek Phi_el)_{k<=l} [C, f(f+1)/2] and W_e = (eps_ec eps_ec')_{c<=c'} [R, C, d(d+1)/2]
      are multiplied (one product P2^T W for all restarts: ~4x fewer flops than Z^T Z) and unpacked.
  eps-step          H_e = sum_k Phi_ek Theta_k, laid out [R, C, d, D] (one product Phi_c Theta),
                    eps_e = (H_e^T H_e + lam_eps I)^{-1} H_e^T Delta_e (d x d Cholesky, `spd_solve`;
                    the per-edge products fused over D, `edge_gram`),
  objective data    sum_e ||H_e eps_e - Delta_e||^2 from the same H (no second pass).

The (f d) x (f d) system of the theta-step is shared by the D output rows (lsml.theta_step), so its
factorisation costs (f d)^3 / 3 and the solve (f d)^2 D: nothing in it is of size D f d squared.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.manifold.model import frames_condition, orthonormal_basis

__all__ = [
    "ALSState",
    "HeldOut",
    "LAYOUTS",
    "resolve_layout",
    "als_batched",
    "edge_gram",
    "centre_sums",
    "eps_and_data",
    "local_scatter",
    "restart_frame_conditions",
    "normal_equations",
    "spd_solve",
    "tangent_change",
]


class ALSState(NamedTuple):
    """State of R LSML restarts run together (`als_batched`); the leading axis is the restart.

    theta: [R, f, D, d] current Theta.  eps: [R, E, d] current alignment factors.
    loss: [R] full objective L(theta, eps) after the last alternation (inf before the first).
    prev_loss: [R] L after the alternation before.  it: [R] alternations run.
    history: [R, max_iter] relative residual sum||H eps - Delta||^2 / sum||Delta||^2 after each
      alternation (NaN after it stopped).
    objective: [R, max_iter] full objective L after each alternation (NaN after it stopped).
    tangent_change: [R] largest tangent-plane move at the centres in the last alternation
      (`tangent_change`; inf before the first).
    heldout: [R] relative residual on the held-out edges after the last alternation (`HeldOut`;
      inf without them).  best_heldout: [R] the held-out residual of the last alternation that
      improved on the best before it by a factor (1 - tol).  since_best: [R] alternations since then.
    heldout_history: [R, max_iter] the held-out residual after each alternation (NaN after it
      stopped, and throughout without held-out edges).
    """

    theta: jax.Array
    eps: jax.Array
    loss: jax.Array
    prev_loss: jax.Array
    it: jax.Array
    history: jax.Array
    objective: jax.Array
    tangent_change: jax.Array
    heldout: jax.Array
    best_heldout: jax.Array
    since_best: jax.Array
    heldout_history: jax.Array


class HeldOut(NamedTuple):
    """The held-out edges of the "heldout" stopping rule (`als_batched`): Phi [H, f] (in the
    alternation's coordinates) and Delta [H, D] of edges the fit does not see (zero rows pad), the
    number of alternations without improvement that stops a restart (patience), and the relative
    improvement of the held-out residual that counts as one (tol)."""

    Phi: jax.Array
    Delta: jax.Array
    patience: jax.Array
    tol: jax.Array


# the edge passes' layouts: "restart" puts the restart axis first ([R, C, ...], one product per restart), "edge"
# puts the chunk's edges first with the restarts side by side in the columns of one product ([C, R, ...]);
# FitOptions.layout "auto" picks LAYOUTS[backend]
LAYOUTS = {"cpu": "restart", "gpu": "edge"}


def resolve_layout(layout: str = "auto") -> str:
    """layout when it names one of `LAYOUTS`' values, else ("auto") the one for this backend (any
    accelerator counts as "gpu")."""
    if layout == "auto":
        return LAYOUTS["cpu" if jax.default_backend() == "cpu" else "gpu"]
    if layout not in LAYOUTS.values():
        raise ValueError(f"layout: expected 'auto', 'restart' or 'edge', got {layout!r}")
    return layout


def spd_solve(A: jax.Array, b: jax.Array) -> jax.Array:
    """x [..., d] with A x = b for symmetric positive definite A [..., d, d], b [..., d].

    An unrolled Cholesky A = L L^T then L y = b, L^T x = y, vectorised over the leading axes (for
    d <= 8; beyond, jax's batched Cholesky): the per-edge d x d systems of the eps-step are far
    too small for one LAPACK call each.  Same solution as an LU solve up to rounding.
    """
    d = A.shape[-1]
    if d > 8:
        L = jnp.linalg.cholesky(A)
        y = jax.lax.linalg.triangular_solve(L, b[..., None], left_side=True, lower=True)
        return jax.lax.linalg.triangular_solve(L, y, left_side=True, lower=True, transpose_a=True)[..., 0]
    L = [[None] * d for _ in range(d)]
    for j in range(d):
        s = A[..., j, j] - sum((L[j][k] ** 2 for k in range(j)), jnp.zeros_like(A[..., 0, 0]))
        L[j][j] = jnp.sqrt(s)
        for i in range(j + 1, d):
            t = A[..., i, j] - sum((L[i][k] * L[j][k] for k in range(j)), jnp.zeros_like(s))
            L[i][j] = t / L[j][j]
    y = []
    for i in range(d):
        y.append((b[..., i] - sum((L[i][k] * y[k] for k in range(i)), jnp.zeros_like(b[..., 0]))) / L[i][i])
    x = [None] * d
    for i in reversed(range(d)):
        x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, d)), jnp.zeros_like(y[i]))) / L[i][i]
    return jnp.stack(x, axis=-1)


def edge_gram(Ht: jax.Array) -> jax.Array:
    """[..., d, d] H_e^T H_e of per-edge Ht [..., d, D] (H_e transposed: D minor), as one fused
    multiply-and-sum over D.  XLA:CPU runs the same as a batched einsum (d x d matrix products per
    edge) 1.4-2.5x slower; a product of the packed feature products Phi_ek Phi_el with the packed
    Theta_k^T Theta_l, f^2 d^2 / 4 per edge, was as fast at 20 RBFs but 2000x slower at 80 RBFs and d = 1
    (its [C, f(f+1)/2] gather)."""
    return jnp.sum(Ht[..., :, None, :] * Ht[..., None, :, :], axis=-1)


def _chunks(E: int, chunk: int) -> tuple[int, int]:
    """(chunk size, number of chunks): E must be a multiple of the chunk size or smaller than it."""
    if E <= chunk:
        return E, 1
    if E % chunk:
        raise ValueError(f"chunk: the padded edge count {E} is not a multiple of chunk={chunk}")
    return chunk, E // chunk


def _slice(x, s, C, axis=0):
    return jax.lax.dynamic_slice_in_dim(x, s * C, C, axis=axis)


def _packed_index(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, full [n, n]): the upper triangle k <= l of an n x n symmetric array and, for
    every (k, l), the position of (min, max) in that packed list."""
    r, c = np.triu_indices(n)
    full = np.zeros((n, n), dtype=np.int32)
    full[r, c] = np.arange(len(r))
    full[c, r] = np.arange(len(r))
    return r, c, full


def normal_equations(eps: jax.Array, Phi: jax.Array, Delta: jax.Array, chunk: int,
                     layout: str = "restart") -> tuple[jax.Array, jax.Array]:
    """(Z^T Z [R, f d, f d], Z^T Delta [R, f d, D]) of the theta-step, summed over edge chunks.

    eps [R, E, d], Phi [E, f], Delta [E, D]; Z_e = vec(Phi_e eps_e^T) (index k d + c) per restart.
    Z^T Z from the packed products sum_e P2_e W_e^T [R, f(f+1)/2, d(d+1)/2] (module docstring).
    layout (`LAYOUTS`): "restart", one product per restart (batched over R); "edge", the restarts side by
    side in the columns of one product per chunk (Z^T Delta as (Phi_e (x) Delta_e)^T eps_e, [f D, R d]).
    """
    R, E, d = eps.shape
    f, D = Phi.shape[1], Delta.shape[1]
    C, n = _chunks(E, chunk)
    fr, fc, ff = _packed_index(f)
    dr, dc, fd_ = _packed_index(d)
    f2, d2 = len(fr), len(dr)

    def body(s, acc):
        S, B = acc
        ph, de, ep = _slice(Phi, s, C), _slice(Delta, s, C), _slice(eps, s, C, axis=1)
        P2 = ph[:, fr] * ph[:, fc]  # [C, f2]
        if layout == "edge":
            epc = jnp.transpose(ep, (1, 0, 2))  # [C, R, d]
            W = (epc[:, :, dr] * epc[:, :, dc]).reshape(C, R * d2)
            Y = (ph[:, :, None] * de[:, None, :]).reshape(C, f * D)
            return S + jnp.einsum("cp,cq->pq", P2, W), B + jnp.einsum("cp,cq->pq", Y, epc.reshape(C, R * d))
        W = ep[:, :, dr] * ep[:, :, dc]  # [R, C, d2]
        S = S + jnp.einsum("cp,rcq->rpq", P2, W)
        V = ep[:, :, :, None] * de[None, :, None, :]  # [R, C, d, D]
        B = B + jnp.einsum("ck,rcdD->rkdD", ph, V)
        return S, B

    z = jnp.zeros((), Phi.dtype)
    if layout == "edge":
        S, B = jax.lax.fori_loop(0, n, body, (jnp.zeros((f2, R * d2)) + z, jnp.zeros((f * D, R * d)) + z))
        S = S.reshape(f2, R, d2).transpose(1, 0, 2)
        B = B.reshape(f, D, R, d).transpose(2, 0, 3, 1)
    else:
        S, B = jax.lax.fori_loop(0, n, body, (jnp.zeros((R, f2, d2)) + z, jnp.zeros((R, f, d, D)) + z))
    ZtZ = S[:, ff[:, None, :, None], fd_[None, :, None, :]]  # [R, f, d, f, d]
    return ZtZ.reshape(R, f * d, f * d), B.reshape(R, f * d, D)


def eps_and_data(theta: jax.Array, Phi: jax.Array, Delta: jax.Array, lam_eps, chunk: int, layout: str = "restart"):
    """(eps [R, E, d], data [R], eps2 [R]) of the eps-step for theta [R, f, D, d], over edge chunks.

    eps_e = (H_e^T H_e + lam_eps I)^{-1} H_e^T Delta_e, H_e = sum_k Phi_ek Theta_k; data =
    sum_e ||H_e eps_e - Delta_e||^2 and eps2 = sum_e ||eps_e||^2 at those eps.  A zero row of Phi
    and Delta (padding) gives eps_e = 0 for lam_eps > 0.  H_e is laid out [R, C, d, D] ("restart") or
    [C, R, d, D] ("edge": one product Phi_c [C, f] Theta [f, R d D] per chunk) so that every per-edge
    product (`edge_gram`, H_e^T Delta_e, H_e eps_e) is a fused multiply-and-sum over D.
    """
    R, f, D, d = theta.shape
    E = Phi.shape[0]
    C, n = _chunks(E, chunk)
    eye = jnp.eye(d, dtype=theta.dtype)
    edge = layout == "edge"
    th2 = theta.transpose(1, 0, 3, 2).reshape(f, R * d * D) if edge else None  # [f, (R, d, D)]

    def body(s, acc):
        eps, data, e2 = acc
        ph, de = _slice(Phi, s, C), _slice(Delta, s, C)
        if edge:
            Ht = (ph @ th2).reshape(C, R, d, D)
            de_ = de[:, None, :]  # [C, 1, D]
        else:
            Ht = jnp.einsum("ck,rkDd->rcdD", ph, theta)  # [R, C, d, D]: D minor, the reductions over it fuse
            de_ = de[None]
        e = spd_solve(edge_gram(Ht) + lam_eps * eye, jnp.sum(Ht * de_[..., None, :], axis=-1))
        r = sum(Ht[..., a, :] * e[..., a, None] for a in range(d)) - de_  # H_e eps_e - Delta_e, unrolled over d
        ax = (0, 2) if edge else (1, 2)
        eps = jax.lax.dynamic_update_slice_in_dim(eps, jnp.transpose(e, (1, 0, 2)) if edge else e, s * C, axis=1)
        return eps, data + jnp.sum(r**2, axis=ax), e2 + jnp.sum(e**2, axis=ax)

    zR = jnp.zeros((R,), theta.dtype)
    return jax.lax.fori_loop(0, n, body, (jnp.zeros((R, E, d), theta.dtype), zR, zR))


def restart_frame_conditions(theta: jax.Array, Phi: jax.Array, valid: jax.Array, chunk: int) -> jax.Array:
    """[R] per restart, the smallest frame condition sigma_min / sigma_max of H(x) = sum_k phi_k(x)
    Theta_k over the points whose features are the rows of Phi [m, f] (m a multiple of chunk; valid
    [m] bool: the rows that count), for theta [R, f, D, d] in the same coordinates as Phi
    (`skillgeo.manifold.model.frames_condition` for R models at once; `FitOptions.min_frame_condition`),
    `chunk` points at a time: no [R, m, D, d]."""
    def one(args):
        phi, ok = args
        fc = frames_condition(jnp.einsum("cf,rfDd->rcDd", phi, theta, precision=jax.lax.Precision.HIGHEST))
        return jnp.min(jnp.where(ok[None], fc, jnp.inf), axis=1)

    m = Phi.shape[0]
    per_chunk = jax.lax.map(one, (Phi.reshape(m // chunk, chunk, -1), valid.reshape(m // chunk, chunk)))
    return jnp.min(per_chunk, axis=0)


def local_scatter(Phi: jax.Array, Delta: jax.Array, chunk: int) -> jax.Array:
    """[f, D, D] feature-weighted scatter sum_e Phi_ek Delta_e Delta_e^T, over edge chunks."""
    E, f = Phi.shape
    D = Delta.shape[1]
    C, n = _chunks(E, chunk)

    def body(s, acc):
        ph, de = _slice(Phi, s, C), _slice(Delta, s, C)
        return acc + jnp.einsum("ck,cDF->kDF", ph, de[:, :, None] * de[:, None, :])

    return jax.lax.fori_loop(0, n, body, jnp.zeros((f, D, D), Phi.dtype))


def centre_sums(theta: jax.Array, eps: jax.Array, Phi: jax.Array, Delta: jax.Array, chunk: int):
    """(num [f], den [f]) = (sum_e |Phi_ek| ||H_e eps_e - Delta_e||^2, sum_e |Phi_ek| ||Delta_e||^2)
    for one restart, theta [f, D, d], eps [E, d], over edge chunks (lsml.centre_residuals)."""
    E, f = Phi.shape
    C, n = _chunks(E, chunk)

    def body(s, acc):
        ph, de, ep = _slice(Phi, s, C), _slice(Delta, s, C), _slice(eps, s, C)
        H = jnp.einsum("ck,kDd->cDd", ph, theta)
        r2 = jnp.sum((jnp.sum(H * ep[:, None, :], axis=-1) - de) ** 2, axis=1)
        w = jnp.abs(ph)
        return acc[0] + w.T @ r2, acc[1] + w.T @ jnp.sum(de**2, axis=1)

    z = jnp.zeros((f,), Phi.dtype)
    return jax.lax.fori_loop(0, n, body, (z, z))


def _orthonormal(H):
    """[..., D, d] `model.orthonormal_basis` of each H [..., D, d]: for d <= 16 a Gram-Schmidt without a
    LAPACK call, beyond one batched Cholesky and one triangular solve.  Two batched LAPACK calls that
    XLA:CPU runs concurrently (they were Qn and Qo of `tangent_change`) can deadlock jaxlib's shared
    thread pool: both wait in its batch map for workers the other holds (FitOptions(stop="tangent") at
    n = 2000, D = 30, d = 6, 40 RBFs hung every time)."""
    return jnp.vectorize(orthonormal_basis, signature="(D,d)->(D,d)")(H)


def tangent_change(theta_new, theta_old, Phi_centres) -> jax.Array:
    """[R] largest tangent-plane move between two Theta [R, f, D, d] at the f centres.

    With Q, Q' orthonormal bases of H(c_k) = sum_l Phi_centres[k, l] Theta_l before and after,
    the move is ||Q' - Q Q^T Q'||_F (the root sum of squared sines of the principal angles),
    maximised over the centres.  Phi_centres [f, f]: the features (in the fit's coordinates) of
    the centres.
    """
    # one call for both (beyond d = 16 one LAPACK call, not two that could run concurrently: `_orthonormal`)
    Qn, Qo = _orthonormal(jnp.einsum("kl,xrlDd->xrkDd", Phi_centres, jnp.stack([theta_new, theta_old])))
    M = Qn - jnp.einsum("rkDa,rkFa,rkFb->rkDb", Qo, Qo, Qn)
    return jnp.sqrt(jnp.max(jnp.sum(M**2, axis=(2, 3)), axis=1))


def als_batched(theta0, Phi, Delta, reg, Phi_centres, lam_eps, tol, tol_tangent,
                max_iter: int, stop: str, chunk: int, heldout: HeldOut | None = None, layout: str = "restart") -> ALSState:
    """R restarts of alternating least squares from theta0 [R, f, D, d] (one lax.while_loop).

    Each alternation: theta_r = (Z^T Z + reg)^{-1} Z^T Delta (Cholesky), then the eps-step and L
    (`normal_equations`, `eps_and_data`; reg [f d, f d] as in lsml.theta_step).  A restart stops
    (its state frozen, as under a vmapped while_loop) after max_iter (static) alternations or, after
    at least 2, when stop == "objective": the relative decrease of L is <= tol; stop == "tangent":
    the tangent planes at the centres moved by <= tol_tangent (`tangent_change`) in the last
    alternation; stop == "heldout": the relative residual on the held-out edges (`HeldOut`: the
    eps-step's residual sum_h ||H_h eps_h - Delta_h||^2 / sum_h ||Delta_h||^2, one more eps pass
    over those edges per alternation) has not fallen below (1 - heldout.tol) times its last
    improvement for heldout.patience alternations.  The loop ends when every restart stopped.
    layout: the edge passes' array layout (`LAYOUTS`; the same sums up to rounding).
    """
    R = theta0.shape[0]
    d = theta0.shape[3]
    total = jnp.sum(Delta**2)
    eps0, _, _ = eps_and_data(theta0, Phi, Delta, lam_eps, chunk, layout)
    hist0 = jnp.full((R, max_iter), jnp.nan, dtype=Delta.dtype)
    inf = jnp.full((R,), jnp.inf, Delta.dtype)
    zero = jnp.zeros((R,), jnp.int32)
    s0 = ALSState(theta0, eps0, inf, inf, zero, hist0, hist0, inf, inf, inf, zero, hist0)
    if stop == "heldout" and heldout is None:
        raise ValueError('stop: "heldout" needs the held-out edges (heldout=HeldOut(...))')

    def heldout_residual(theta):
        _, data, _ = eps_and_data(theta, heldout.Phi, heldout.Delta, lam_eps, min(chunk, heldout.Phi.shape[0]), layout)
        return data / jnp.maximum(jnp.sum(heldout.Delta**2), jnp.finfo(Delta.dtype).tiny)

    def active(s):
        if stop == "objective":
            rel = (s.prev_loss - s.loss) / jnp.maximum(jnp.abs(s.prev_loss), 1e-300)
            going = rel > tol
        elif stop == "tangent":
            going = s.tangent_change > tol_tangent
        else:
            going = (s.since_best < heldout.patience) & jnp.isfinite(s.heldout)
        return (s.it < max_iter) & ((s.it < 2) | going)

    def body(s):
        on = active(s)
        ZtZ, ZtD = normal_equations(s.eps, Phi, Delta, chunk, layout)
        f = ZtZ.shape[1] // d
        L = jnp.linalg.cholesky(ZtZ + reg)  # [R, f d, f d]: (f d)^3 / 3 per restart
        y = jax.lax.linalg.triangular_solve(L, ZtD, left_side=True, lower=True)
        sol = jax.lax.linalg.triangular_solve(L, y, left_side=True, lower=True, transpose_a=True)  # [R, f d, D]
        theta = sol.reshape(R, f, d, -1).transpose(0, 1, 3, 2)
        eps, data, e2 = eps_and_data(theta, Phi, Delta, lam_eps, chunk, layout)
        th = theta.transpose(0, 1, 3, 2).reshape(R, f * d, -1)  # [R, (f d), D]
        loss = data + lam_eps * e2 + jnp.sum(th * jnp.einsum("pq,rqD->rpD", reg, th), axis=(1, 2))
        moved = tangent_change(theta, s.theta, Phi_centres) if stop == "tangent" else s.tangent_change
        rows = jnp.arange(R)
        hist = s.history.at[rows, s.it].set(jnp.where(on, data / total, s.history[rows, s.it]))
        obj = s.objective.at[rows, s.it].set(jnp.where(on, loss, s.objective[rows, s.it]))
        if heldout is None:
            ho, best, since, ho_hist = s.heldout, s.best_heldout, s.since_best, s.heldout_history
        else:
            ho = heldout_residual(theta)
            better = ho < (1 - heldout.tol) * s.best_heldout
            best = jnp.where(better, ho, s.best_heldout)
            since = jnp.where(better, 0, s.since_best + 1)
            ho_hist = s.heldout_history.at[rows, s.it].set(jnp.where(on, ho, s.heldout_history[rows, s.it]))
        new = ALSState(theta, eps, loss, s.loss, s.it + 1, hist, obj, moved, ho, best, since, ho_hist)

        def keep(a, b):
            m = on.reshape((R,) + (1,) * (a.ndim - 1))
            return jnp.where(m, a, b)

        return ALSState(*(keep(a, b) if k not in ("history", "objective", "heldout_history") else a
                          for k, a, b in zip(ALSState._fields, new, s)))

    return jax.lax.while_loop(lambda s: jnp.any(active(s)), body, s0)
