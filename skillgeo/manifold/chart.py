"""Chart frames: the vortex-free restart of `fit`: run where every projected restart has a vortex
(the default, `FitOptions.min_frame_condition`), or always with `FitOptions(init="chart")`.

Why.  A tangent model H(x) = sum_k phi_k(x) Theta_k is a field of d-frames, and a field of frames
can carry a *vortex*: a point around which the frames turn by a full circle, where their blend is
singular and the span of H(x) is wrong by up to 90 degrees.  The alternation cannot remove one
(that takes a global change of gauge), and the residual barely sees it (a few edges near one
point).  Both other starts make vortices on curved patches: a global frame projected on the
tangent planes is singular where a plane's normal lies in its span, and frames that are as
parallel as possible (`skillgeo.manifold.synchronize`) must twist by the patch's total curvature
around its boundary, which on the outer half of a torus is one full turn (Gauss-Bonnet: the
integral of K over it is 2 pi), so the relaxation leaves a vortex inside.

What.  The Jacobian of a chart never has one: with global coordinates y_i [d] of the samples,
the frame at centre k is the feature-weighted least-squares Jacobian dx/dy,

    F_k = argmin_F sum_e Phi_ek ||Delta_e - F dy_e||^2 = A_k C_k^{-1},
    A_k = sum_e Phi_ek Delta_e dy_e^T [D, d],  C_k = sum_e Phi_ek dy_e dy_e^T [d, d],

over the graph edges e (Delta_e = x_j - x_i, dy_e = y_j - y_i), which is non-singular wherever
the chart is an immersion.  The coordinates are Isomap's (Tenenbaum, de Silva & Langford 2000):
classical scaling of graph geodesic distances, from a few landmarks chosen by farthest-point
sampling and extended to every sample by landmark MDS (de Silva & Tenenbaum 2004), so the cost is
`n_landmarks` Dijkstra runs on the graph, O(L E log n), and an [L, L] eigenproblem.

Where it cannot help.  A closed manifold (a whole circle, a sphere) has no chart; there Isomap
folds, its Jacobian is singular along the fold, and `fit` keeps whichever restart has the lowest
objective (restart 0 from the chart, the others from projected frames).  Measured (float64, the
largest principal angle to the analytic tangent plane at 3000 held-out points at least one sample
spacing inside; `tests/test_fit_chart.py`), chart against projected and synchronized starts: the
torus patch of the anchored-geodesic tests (800 samples, 40 RBFs) 2.7 against 87.5 and 87.5 deg,
the cylinder wrapped 3/4 of a turn (600, 20 RBFs) 0.8 against 21.3 and 41.1, the swiss roll
(1000, 40) 1.2 against 34.8 and 48.7; the chart restart has the lowest objective of its fit on
each.  Not the first start: on the Nao swing skills (25 demonstrations per leg in 11-D) the chart
restart itself has a vortex (frame condition 0.010 and 0.006, projected restarts >= 0.37), and kept
there for its lower objective it certified 7 of 16 random nao_walk steps against 14.  Cost at
n = 100,000 (4.88 M edges, D = 30, one H100 host): the Isomap 15.6 s, the whole fit 107.2 s
against 94.4 s (`benchmarks/results/fit_gpu_h100_100000_chart.json`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["N_LANDMARKS", "chart_frames", "isomap_chart"]

N_LANDMARKS = 32  # Dijkstra runs per fit (8 folded the swiss roll; 16 and 32 did not)


def isomap_chart(X: np.ndarray, edges: np.ndarray, dim: int, rng: np.random.Generator,
                 n_landmarks: int = N_LANDMARKS) -> np.ndarray | None:
    """[n, dim] landmark-Isomap coordinates of the samples X [n, D] on the graph edges [E, 2]
    (edge lengths in the data's units), or None where the graph has no such chart: a sample of an
    edge that the landmarks cannot reach, or fewer than `dim` positive eigenvalues of the scaled distances.

    Landmarks: the first drawn from rng, each next the sample farthest (along the graph) from
    those chosen.  With squared landmark distances S [L, L] and the centring J = I - 1/L, the top
    eigenpairs (lam_a, v_a) of B = -J S J / 2 place landmark l at v_al sqrt(lam_a); a sample with
    squared distances s [L] to the landmarks goes to y_a = -(s - mean_rows(S)) . v_a / (2 sqrt(lam_a)).
    """
    n = len(X)
    w = np.maximum(np.linalg.norm(X[edges[:, 1]] - X[edges[:, 0]], axis=1), 1e-12)
    g = coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    used = np.zeros(n, bool)
    used[edges.ravel()] = True  # samples in no edge (held out of the fit) get y = 0
    L = min(int(used.sum()), max(n_landmarks, dim + 1))
    land = [int(rng.choice(np.flatnonzero(used)))]
    dist = np.zeros((L, n))
    for a in range(L):
        dist[a, used] = dijkstra(g, directed=False, indices=land[a])[used]
        if not np.all(np.isfinite(dist[a])):
            return None
        if a + 1 < L:
            land.append(int(np.argmax(np.where(used, dist[: a + 1].min(axis=0), -1.0))))
    S = dist[:, land] ** 2
    J = np.eye(L) - 1.0 / L
    lam, V = np.linalg.eigh(-0.5 * J @ S @ J)
    lam, V = lam[::-1][:dim], V[:, ::-1][:, :dim]
    if not lam[-1] > 1e-12 * lam[0]:
        return None
    y = -0.5 * (dist**2 - S.mean(axis=1, keepdims=True)).T @ (V / np.sqrt(lam))
    return np.where(used[:, None], y, 0.0)


def chart_frames(scatter: jax.Array, D: int) -> jax.Array:
    """[f, D, d] chart frames F_k = A_k C_k^{-1} (module docstring) from the joint scatter
    [f, D + d, D + d] = sum_e Phi_ek z_e z_e^T of z_e = (Delta_e, dy_e) (`local_scatter`), whose
    blocks are A_k (upper right) and C_k (lower right).  C_k gets a ridge of 1e-9 of its mean
    eigenvalue, so a centre that no edge reaches gives a zero frame, not NaN."""
    A, C = scatter[:, :D, D:], scatter[:, D:, D:]
    d = C.shape[-1]
    ridge = 1e-9 * jnp.trace(C, axis1=1, axis2=2)[:, None, None] / d + jnp.finfo(C.dtype).tiny
    return jnp.linalg.solve(C + ridge * jnp.eye(d, dtype=C.dtype), jnp.swapaxes(A, 1, 2)).swapaxes(1, 2)
