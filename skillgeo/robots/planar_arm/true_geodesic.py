"""Geodesics on the TRUE manifold ``{q*(x)}`` of the planar arm (independent of any learnt model).

The manifold is the graph of ``x -> q*(x)`` over the task half disc; a geodesic is found by Dijkstra
on a cached task grid, then Levenberg-Marquardt on the discrete path energy with the exact
``dq*/dx`` (see :func:`true_geodesic_length`).  The result type is :class:`TrueGeodesic` (not
skillgeo's learnt-model ``GeodesicResult``).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.csgraph
import scipy.spatial

from skillgeo.robots.planar_arm.arm import PlanarArm, fk_np, wrap_angles
from skillgeo.robots.planar_arm.redundancy import ift_jacobian, kkt_newton, manifold_error, solve_redundancy

__all__ = ["TrueGeodesic", "TaskGrid", "task_grid", "true_geodesic_length", "true_geodesic_lengths"]


# --------------------------------------------------------------------------- #
# True geodesics
# --------------------------------------------------------------------------- #
class TrueGeodesic(NamedTuple):
    """length: converged joint-space length; x_path ``[N, 2]``; q_path ``[N, n_links]``;
    graph_length: Dijkstra length on the task grid (initialisation)."""

    length: float
    x_path: np.ndarray
    q_path: np.ndarray
    graph_length: float


class TaskGrid(NamedTuple):
    """Task grid of the half disc: nodes ``x [g, 2]``, their ``q [g, n_links]``, the chord-weighted
    ``graph`` (csr ``[g, g]``), a KD ``tree`` of ``x`` and the patch ``radius``."""

    x: np.ndarray
    q: np.ndarray
    graph: scipy.sparse.csr_matrix
    tree: scipy.spatial.cKDTree
    radius: float


@functools.lru_cache(maxsize=8)
def task_grid(arm: PlanarArm, h: float, max_radius_frac: float) -> TaskGrid:
    """Cached task-space grid of the half disc, its ``q*`` and a 16-connected graph.

    Edge weights are joint-space chords ``||q*(x_u) - q*(x_v)||``.
    """
    R = max_radius_frac * arm.reach
    k = int(np.ceil(R / h))
    ii, jj = np.meshgrid(np.arange(-k, k + 1), np.arange(0, k + 1), indexing="ij")
    xy = np.stack([ii, jj], -1).reshape(-1, 2) * h
    inside = np.linalg.norm(xy, axis=-1) <= R + 1e-12
    ij = np.stack([ii, jj], -1).reshape(-1, 2)[inside]
    xy = xy[inside]
    q = solve_redundancy(arm, xy)
    index = -np.ones((2 * k + 1, k + 1), int)
    index[ij[:, 0] + k, ij[:, 1]] = np.arange(len(ij))
    offs = [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]
    rows, cols, vals = [], [], []
    for di, dj in offs:
        a = ij[:, 0] + k + di
        b = ij[:, 1] + dj
        ok = (a >= 0) & (a <= 2 * k) & (b >= 0) & (b <= k)
        nb = np.full(len(ij), -1)
        nb[ok] = index[a[ok], b[ok]]
        src = np.nonzero(nb >= 0)[0]
        dst = nb[src]
        rows.append(src)
        cols.append(dst)
        vals.append(np.linalg.norm(q[src] - q[dst], axis=-1) + 1e-15)
    rows, cols, vals = map(np.concatenate, (rows, cols, vals))
    G = scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(len(xy), len(xy))).tocsr()
    return TaskGrid(xy, q, G, scipy.spatial.cKDTree(xy), R)


def _local_qstar(arm: PlanarArm, grid: TaskGrid, x: np.ndarray):
    """``q*(x)`` and ``dq*/dx`` ``[m,n,2]`` by KKT Newton warm-started at the nearest grid node.

    Exact (to the Newton tolerance) and consistent with the global solver inside
    the half disc, where ``q*`` is smooth and the grid is fine.
    """
    _, nn = grid.tree.query(x)
    q, lam, ok = kkt_newton(arm, x, grid.q[nn])
    if not ok.all():  # fall back to the global solver
        bad = ~ok
        q[bad] = solve_redundancy(arm, x[bad])
        q[bad], lam[bad], _ = kkt_newton(arm, x[bad], q[bad])
    # continuity guard: Newton must stay on the branch of the grid node
    far = np.linalg.norm(wrap_angles(q - grid.q[nn]), axis=-1) > 0.5
    if far.any():
        q[far] = solve_redundancy(arm, x[far])
        q[far], lam[far], _ = kkt_newton(arm, x[far], q[far])
    return q, ift_jacobian(arm, q, lam)


def _clamp(x, R):
    r = np.linalg.norm(x, axis=-1, keepdims=True)
    s = np.minimum(1.0, R / np.maximum(r, 1e-300))
    return x * s


def _refine(arm, grid, x_path, tol=1e-10, max_iter=300):
    """Minimise the discrete energy ``E = sum_i ||q*(x_{i+1}) - q*(x_i)||^2`` over interior ``x_i``.

    Levenberg-Marquardt on the residuals ``r_i = q*(x_{i+1}) - q*(x_i)`` with the
    exact ``dq*/dx`` (IFT). The Gauss-Newton matrix is block tridiagonal (2x2
    blocks), solved as a banded SPD system. The path is kept on the half-disc
    patch: ``y >= 0`` by an active set (variables on the bound whose gradient
    points outwards are frozen) plus clipping, ``|x| <= R`` by radial projection
    (the induced metric blows up towards full stretch, so this rarely binds).
    """
    R = grid.radius
    xa, xb = x_path[0], x_path[-1]
    qa = _local_qstar(arm, grid, xa[None])[0][0]
    qb = _local_qstar(arm, grid, xb[None])[0][0]
    m = len(x_path) - 2

    def project(xi):
        xi = xi.copy()
        xi[:, 1] = np.maximum(xi[:, 1], 0.0)
        return _clamp(xi, R)

    def energy(xi):
        q, Jq = _local_qstar(arm, grid, xi)
        d = np.diff(np.concatenate([qa[None], q, qb[None]]), axis=0)
        return float(np.sum(d * d)), q, Jq, d

    xi = project(x_path[1:-1])
    E, q, Jq, d = energy(xi)
    mu = 1e-6
    for _ in range(max_iter):
        # local frames: on the rim |x| = R use (radial, tangential) coordinates
        rad = np.linalg.norm(xi, axis=-1)
        u = xi / np.maximum(rad, 1e-300)[:, None]
        B = np.broadcast_to(np.eye(2), (m, 2, 2)).copy()
        g0 = np.einsum("mnk,mn->mk", Jq, d[:-1] - d[1:])
        rim = (rad >= R * (1 - 1e-9)) & (np.einsum("mk,mk->m", g0, u) < 0)  # descent points outwards
        B[rim] = np.stack([u[rim], np.stack([-u[rim, 1], u[rim, 0]], -1)], -1)
        Jt = Jq @ B
        g = np.einsum("mnk,mn->mk", Jt, d[:-1] - d[1:]).reshape(-1)  # (1/2) dE/dz
        Dg = np.einsum("mnk,mnj->mkj", Jt, Jt)  # J_i^T J_i
        Off = -np.einsum("mnk,mnj->mkj", Jt[:-1], Jt[1:])  # block (i, i+1)
        # dense-in-band assembly: upper banded form with bandwidth 3
        nv = 2 * m
        ab = np.zeros((4, nv))
        diag = 2 * Dg
        scale = np.maximum(np.einsum("mkk->mk", diag).reshape(-1), 1e-12)
        ab[3] = np.einsum("mkk->mk", diag).reshape(-1) + mu * scale
        ab[2, 1::2] = diag[:, 0, 1]  # (2i, 2i+1)
        ab[2, 2::2] = Off[:, 1, 0]  # (2i+1, 2i+2)
        ab[1, 2::2] = Off[:, 0, 0]  # (2i, 2i+2)
        ab[1, 3::2] = Off[:, 1, 1]  # (2i+1, 2i+3)
        ab[0, 3::2] = Off[:, 0, 1]  # (2i, 2i+3)
        # active set for y >= 0
        act = np.zeros(nv, bool)
        act[0::2] = rim
        act[1::2] = ~rim & (xi[:, 1] <= 0.0) & (g.reshape(m, 2)[:, 1] > 0)
        rhs = -g.copy()
        if act.any():
            for k in range(1, 4):  # zero couplings of frozen variables
                ab[3 - k, k:][act[:-k] | act[k:]] = 0.0
            ab[3, act] = 1.0
            rhs[act] = 0.0
        try:
            dx = scipy.linalg.solveh_banded(ab, rhs)
        except np.linalg.LinAlgError:
            mu *= 10
            continue
        xn = project(xi + np.einsum("mkj,mj->mk", B, dx.reshape(m, 2)))
        En, qn, Jqn, dn = energy(xn)
        if En <= E:
            step = np.max(np.abs(xn - xi))
            dE = E - En
            xi, E, q, Jq, d = xn, En, qn, Jqn, dn
            mu = max(mu / 4, 1e-12)
            if step < tol or dE <= 1e-16 * E:
                break
        else:
            mu *= 8
            if mu > 1e8:
                break
    x_full = np.concatenate([xa[None], xi, xb[None]])
    q_full = np.concatenate([qa[None], q, qb[None]])
    return x_full, q_full


def _resample(x_poly: np.ndarray, q_poly: np.ndarray, N: int) -> np.ndarray:
    """Resample a task polyline to ``N`` points, uniformly in joint-space arc length."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q_poly, axis=0), axis=-1))])
    if s[-1] <= 0:
        return np.repeat(x_poly[:1], N, 0)
    t = np.linspace(0, s[-1], N)
    return np.stack([np.interp(t, s, x_poly[:, k]) for k in range(2)], -1)


def _geodesic_task(arm, x_a, x_b, n_points, grid_h, max_radius_frac, init="dijkstra"):
    grid = task_grid(arm, float(grid_h), float(max_radius_frac))
    R = grid.radius
    for nm, xx in (("x_start", x_a), ("x_end", x_b)):
        if xx[1] < -1e-9 or np.linalg.norm(xx) > R * (1 + 1e-9):
            raise ValueError(f"{nm}={xx} (fk of the joint point) is outside the half-disc domain "
                             f"(y >= 0, |x| <= {R:.6g}); shape {np.shape(xx)}")
    x_a = np.array([x_a[0], max(x_a[1], 0.0)])
    x_b = np.array([x_b[0], max(x_b[1], 0.0)])
    _, (ia, ib) = grid.tree.query(np.stack([x_a, x_b]))
    if init == "dijkstra":
        _, pred = scipy.sparse.csgraph.dijkstra(grid.graph, directed=False, indices=ia, return_predecessors=True)
        path = [ib]
        while path[-1] != ia:
            path.append(pred[path[-1]])
            if path[-1] < 0:  # pragma: no cover
                raise RuntimeError("task grid graph is disconnected")
        path = path[::-1]
        xp = np.concatenate([x_a[None], grid.x[path[1:-1]], x_b[None]]) if len(path) > 2 else np.stack([x_a, x_b])
        qp = np.concatenate([_local_qstar(arm, grid, x_a[None])[0], grid.q[path[1:-1]],
                             _local_qstar(arm, grid, x_b[None])[0]]) if len(path) > 2 else \
            _local_qstar(arm, grid, np.stack([x_a, x_b]))[0]
        graph_len = float(np.sum(np.linalg.norm(np.diff(qp, axis=0), axis=-1)))
    else:  # straight task-space segment
        t = np.linspace(0, 1, 4 * n_points)[:, None]
        xp = (1 - t) * x_a + t * x_b
        qp = _local_qstar(arm, grid, xp)[0]
        graph_len = float("nan")
    x0 = _resample(xp, qp, n_points)
    xf, qf = _refine(arm, grid, x0)
    length = float(np.sum(np.linalg.norm(np.diff(qf, axis=0), axis=-1)))
    return TrueGeodesic(length, xf, qf, graph_len)


def true_geodesic_length(arm: PlanarArm, q_start, q_end, *, n_points: int = 128, grid_h: float = 1.0 / 64,
                         max_radius_frac: float = 0.98, atol: float | None = 1e-6,
                         init: str = "dijkstra") -> TrueGeodesic:
    r"""Geodesic between two manifold points on the true manifold ``{q*(x)}`` (half-disc patch).

    The manifold is the graph of ``x -> q*(x)`` over the task half disc, with
    induced metric ``g(x) = Jq*(x)^T Jq*(x)``, ``Jq* = dq*/dx`` (implicit
    function theorem). Steps: (1) Dijkstra on a cached 16-connected task grid
    (spacing ``grid_h``) with joint-space chord edge weights; (2) resample the
    path to ``n_points`` (uniform joint arc length); (3) minimise the discrete
    energy ``sum_i ||q*(x_{i+1}) - q*(x_i)||^2`` over the interior task points
    (L-BFGS-B, path kept inside ``y >= 0, |x| <= max_radius_frac * reach``).
    The reported length is ``sum_i ||q_{i+1} - q_i||`` of the optimised path
    (a polyline inscribed in the manifold; error O(n_points^-2)).

    Args:
      q_start, q_end: joint points ``[n_links]`` on the manifold (``||q - q*(f(q))|| <= atol``
        unless ``atol`` is None; the path endpoints are ``q*(f(q))``).
    Returns:
      :class:`TrueGeodesic` (``x_path [n_points, 2]``, ``q_path [n_points, n_links]``).
    """
    if arm.n_links != 3:
        raise ValueError(f"true_geodesic_length needs a 3-link arm (global q*), got n_links={arm.n_links}")
    qs = np.asarray(q_start, np.float64)
    qe = np.asarray(q_end, np.float64)
    for nm, qq in (("q_start", qs), ("q_end", qe)):
        if qq.shape != (arm.n_links,):
            raise ValueError(f"{nm} must have shape [{arm.n_links}], got shape {qq.shape}")
    if n_points < 3:
        raise ValueError(f"n_points must be >= 3, got {n_points}")
    if atol is not None:
        err = manifold_error(arm, np.stack([qs, qe]))
        if np.any(err > atol):
            raise ValueError(f"q_start/q_end are not on the manifold: ||q - q*(f(q))|| = {err} > atol={atol}")
    l = np.asarray(arm.lengths)
    return _geodesic_task(arm, fk_np(l, qs), fk_np(l, qe), n_points, grid_h, max_radius_frac, init)


def true_geodesic_lengths(arm: PlanarArm, q_starts, q_ends, **kw) -> tuple[np.ndarray, list[TrueGeodesic]]:
    """Batch of :func:`true_geodesic_length`: ``q_starts, q_ends [m, n_links]`` -> ``(lengths [m], results)``."""
    qa = np.asarray(q_starts, np.float64)
    qb = np.asarray(q_ends, np.float64)
    if qa.ndim != 2 or qa.shape != qb.shape or qa.shape[1] != arm.n_links:
        raise ValueError(f"q_starts and q_ends must both have shape [m, {arm.n_links}], got {qa.shape} and {qb.shape}")
    res = [true_geodesic_length(arm, a, b, **kw) for a, b in zip(qa, qb)]
    return np.array([r.length for r in res]), res
