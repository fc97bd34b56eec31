"""The alternation's data, from samples, RBF centres and a neighbourhood graph (LSML, Dollar et
al. 2007; the paper's section II-A): per-edge features and differences, the initial frames of the
restarts and the regulariser, each a pure kernel with a jitted form that `skillgeo.manifold.lsml.fit`
calls (run op by op, their small operations were compiled one by one for every graph size)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from skillgeo._jit import jit
from skillgeo.manifold.alternation import local_scatter
from skillgeo.manifold.chart import chart_frames
from skillgeo.manifold.features import rbf_features
from skillgeo.manifold.synchronize import polar, synchronized_frames

__all__ = ["alternation_problem", "chunked_features", "edge_terms", "initial_theta", "pad_rows"]


def edge_terms(X, centres, width, edges, normalized: bool = True, chunk: int = 4096):
    """The fit's per-edge data from samples X [n, D], RBF centres [f, D], width [] and edges [E, 2]:
    (Delta [E, D] = x_j - x_i, Phi [E, f] the features at the edge midpoints, dPhi [E, f] =
    phi(x_i) - phi(x_j), s2 [] the mean squared edge length, Phi_centres [f, f] the features of the
    centres (the "tangent" stopping rule)).  The features are evaluated `chunk` points at a time
    (no [m, f, D] temporary) in one `lax.map` loop over the points padded to whole chunks, so the
    compiled program does not grow with E (a Python loop over the chunks unrolled one copy per
    chunk: on an H200 at n = 10^4 XLA flagged that compile as very slow and the fit did not
    finish in 300 s).  At most one chunk: one vectorised call.  Jitted (`edge_terms_jit`): traced
    eagerly, its ~20 small operations were compiled one by one for every graph size."""
    def feat(x):
        return chunked_features(x, centres, width, normalized, chunk)

    i, j = edges[:, 0], edges[:, 1]
    Delta = X[j] - X[i]
    Phi = feat(0.5 * (X[i] + X[j]))
    dPhi = feat(X[i]) - feat(X[j])
    return Delta, Phi, dPhi, jnp.mean(jnp.sum(Delta**2, axis=1)), feat(centres)


def chunked_features(x, centres, width, normalized: bool = True, chunk: int = 4096):
    """[m, f] RBF features (`rbf_features`) of the points x [m, D], `chunk` points at a time: one
    vectorised call for at most one chunk, else one `lax.map` loop over x padded to whole chunks."""
    one = jax.vmap(lambda p: rbf_features(p, centres, width, normalized))
    m = x.shape[0]
    if m <= chunk:
        return one(x)
    xp = jnp.pad(x, ((0, -m % chunk), (0, 0))).reshape(-1, chunk, x.shape[1])
    return jax.lax.map(one, xp).reshape(-1, centres.shape[0] + (not normalized))[:m]


edge_terms_jit = jit(edge_terms, static_argnums=(4, 5))


def initial_theta(B, Phi, Delta, dim, chunk, init="projected", dY=None):
    """[restarts, f, D, d] projected-frame initialisations from unit frames B [restarts, D, d];
    init "chart": restart 0 from the chart frames of the coordinate differences dY [E, d] of the
    edges (`skillgeo.manifold.chart`); "synchronized": restart 0 from the synchronized frames,
    turned to B_0 as a whole."""
    D = Delta.shape[1]
    chart = init == "chart" and dY is not None
    C = local_scatter(Phi, jnp.concatenate([Delta, dY], axis=1) if chart else Delta, chunk)
    _, U = jnp.linalg.eigh(C[:, :D, :D])
    U = U[:, :, -dim:]  # [f, D, d] top-d local principal directions
    P = jnp.einsum("kDd,kFd->kDF", U, U)
    theta = jnp.einsum("kDF,rFd->rkDd", P, B)
    if chart:
        theta = theta.at[0].set(chart_frames(C, D))
    if init == "synchronized":
        F = synchronized_frames(U, Phi.T @ Phi)  # overlap of the centres' features over the edges
        theta = theta.at[0].set(F @ polar(jnp.einsum("kDa,Db->ab", F, B[0])))
    return theta


initial_theta_jit = jit(initial_theta, static_argnums=(3, 4, 5))


def pad_rows(arrays, pad: int):
    """arrays [E, *] each padded with pad zero rows."""
    return tuple(jnp.pad(a, ((0, pad), (0, 0))) for a in arrays)


def alternation_problem(Phi, dPhi, Phi_centres, theta0, s2, lam_align, lam_theta, dim: int, W):
    """(Phi, dPhi, Phi_centres, theta0, reg [f d, f d]) of the alternation: reg = s2 (lam_align
    kron(dPhi^T dPhi, I_d) + lam_theta I), or with W = (T, T^{-1}) (the fit's whitening, `skillgeo.manifold.lsml`) the same problem in
    the coordinates Psi = T^{-1} Theta (Phi T, dPhi T, the regulariser transformed with T)."""
    eye = jnp.eye(dim, dtype=Phi.dtype)
    if W is None:
        f = Phi.shape[1]
        reg = s2 * (lam_align * jnp.kron(dPhi.T @ dPhi, eye) + lam_theta * jnp.eye(f * dim, dtype=Phi.dtype))
        return Phi, dPhi, Phi_centres, theta0, reg
    T, Tinv = W
    Phi, dPhi, Phi_centres = Phi @ T, dPhi @ T, Phi_centres @ T
    theta0 = jnp.einsum("jk,rkDd->rjDd", Tinv, theta0)
    M = lam_align * (dPhi.T @ dPhi) + lam_theta * (T.T @ T)
    return Phi, dPhi, Phi_centres, theta0, s2 * jnp.kron(M, eye)


pad_rows_jit = jit(pad_rows, static_argnums=(1,))
alternation_problem_jit = jit(alternation_problem, static_argnums=(7,))
