"""Neighbourhood graph over demonstration samples (paper sections II-A, III-B, IV-B).

Distances are measured in a task space (end-effector or foot positions) when one
is given, otherwise on the samples themselves.  Consecutive samples of one
demonstrated trajectory are always neighbours (as in ST-Isomap), and the radius
is grown until the graph forms a single connected component.  All-pairs shortest
paths on the graph (`shortest_path_predecessors`) initialise geodesics through the data.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree, shortest_path

from skillgeo._checks import as_finite_array
from skillgeo.manifold.neighbors import knn, radius_pairs, resolve_method

__all__ = ["GraphInfo", "neighborhood_graph", "edge_lengths", "shortest_path_predecessors"]


class GraphInfo(NamedTuple):
    """What `neighborhood_graph` decided.

    radius: the neighbourhood radius used (in the task-space units).
    n_temporal: number of undirected edges added because samples are consecutive.
    n_components: connected components (1 when the graph is connected).
    """

    radius: float
    n_temporal: int
    n_components: int


def _temporal_pairs(traj: np.ndarray) -> np.ndarray:
    """[k, 2] pairs (i, i+1) of consecutive samples that share a trajectory id."""
    same = traj[1:] == traj[:-1]
    i = np.nonzero(same)[0]
    return np.stack([i, i + 1], axis=1)


def _bottleneck_radius(points: np.ndarray, forced: np.ndarray, method: str) -> tuple[float, np.ndarray]:
    """(r, d_nn): the smallest radius r for which {||p_i - p_j|| <= r} plus `forced` is connected,
    and every point's nearest-neighbour distance d_nn [n] (the second column of the k-NN query).

    r is the largest edge of a minimum spanning tree in which the forced edges cost nothing; a
    growing-radius search converges to exactly this value.  The MST is taken over the k-NN graph
    (k = 16, doubled until connected), whose MST is the full graph's when it is connected.
    """
    n = len(points)
    k = min(n, 16)
    while True:
        dist, idx = knn(points, k, method=method)
        rows = np.repeat(np.arange(n), k - 1)
        cols = idx[:, 1:].ravel()
        w = dist[:, 1:].ravel()
        # A tiny positive weight keeps zero-length (duplicate) pairs in the sparse MST.
        w = np.maximum(w, 1e-300)
        if len(forced):
            rows = np.concatenate([rows, forced[:, 0]])
            cols = np.concatenate([cols, forced[:, 1]])
            w = np.concatenate([w, np.full(len(forced), 1e-300)])
        g = coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
        g = g.maximum(g.T)
        n_comp, _ = connected_components(g, directed=False)
        if n_comp == 1 or k >= n:
            break
        k = min(n, 2 * k)
    if n_comp > 1:  # only possible when k == n: the k-NN graph is complete
        raise AssertionError("complete graph is disconnected")  # pragma: no cover
    mst = minimum_spanning_tree(g)
    return (float(mst.data.max()) if mst.nnz else 0.0), dist[:, 1]


def neighborhood_graph(
    X,
    *,
    task=None,
    traj=None,
    radius: float | None = None,
    start_radius: float | None = None,
    growth: float = 1.05,
    return_info: bool = False,
    method: str = "auto",
):
    """Symmetric neighbourhood graph of the samples, as undirected edges.

    Args:
      X: [n, D] samples (joint space).
      task: optional [n, T] task-space coordinates of the samples; distances are
        measured there when given, else on `X`.
      traj: optional [n] trajectory ids, samples of each trajectory stored in
        temporal order; consecutive samples with the same id become neighbours.
      radius: fixed neighbourhood radius. The graph must then be connected, or a
        `ValueError` is raised.
      start_radius: with no `radius`, the search starts here (default: the
        largest nearest-neighbour distance, the smallest radius that leaves no
        sample isolated) and grows geometrically by `growth` until the graph is
        connected. The search is evaluated exactly: the chosen radius is the first
        value of the schedule start_radius * growth**k that reaches the minimum
        spanning tree's longest edge (with temporal edges free).
      return_info: also return a `GraphInfo` with the radius used.
      method: how neighbours are found, ``"kdtree"`` (scipy), ``"dense"`` (blocked distance
        matrices in JAX, for an accelerator) or ``"auto"`` (dense on a GPU, the k-d tree on the
        CPU). Both give the same graph to the last bit (`skillgeo.manifold.neighbors`).

    Returns:
      edges: int array [E, 2] with i < j, sorted, no self loops (each undirected
      edge once; use `np.concatenate([edges, edges[:, ::-1]])` for both directions).
      With `return_info`, `(edges, info)`.
    """
    X = as_finite_array(X, "X", ndim=2)
    n = X.shape[0]
    if n < 2:
        raise ValueError(f"X: need at least 2 samples, got shape {X.shape}")
    if task is None:
        P = X
    else:
        P = as_finite_array(task, "task", ndim=2)
        if P.shape[0] != n:
            raise ValueError(
                f"task: expected {n} rows (one per sample of X), got shape {P.shape}"
            )
    if traj is None:
        forced = np.zeros((0, 2), dtype=np.int64)
    else:
        traj = np.asarray(traj)
        if traj.shape != (n,):
            raise ValueError(f"traj: expected shape ({n},), got {traj.shape}")
        forced = _temporal_pairs(traj)
    if growth <= 1.0:
        raise ValueError(f"growth: must be > 1, got {growth}")

    method = resolve_method(method)
    if radius is None:
        r_star, d_nn = _bottleneck_radius(P, forced, method)
        if start_radius is None:
            start_radius = float(d_nn.max())
            if len(forced):
                # Samples with a temporal neighbour are never isolated.
                start_radius = min(start_radius, r_star)
        r = max(float(start_radius), np.finfo(float).tiny)
        if r < r_star:
            k = int(np.ceil(np.log(r_star / r) / np.log(growth) - 1e-12))
            r = r * growth**k
            if r < r_star:  # guard against rounding
                r *= growth
        radius = r
    else:
        radius = float(radius)
        if not np.isfinite(radius) or radius <= 0:
            raise ValueError(f"radius: must be a positive finite number, got {radius}")

    pairs = radius_pairs(P, radius * (1 + 1e-12), method=method)
    allp = np.concatenate([pairs, forced]).astype(np.int64)
    allp = np.sort(allp, axis=1)
    allp = allp[allp[:, 0] != allp[:, 1]]
    # unique rows sorted by (i, j), as np.unique(axis=0) gave them: a sort of the int64 codes
    # i n + j and a mask of repeats (several times faster than a row-wise unique at 1e6 edges)
    codes = np.sort(allp[:, 0] * n + allp[:, 1])
    codes = codes[np.concatenate([[True], codes[1:] != codes[:-1]])] if len(codes) else codes
    edges = np.stack([codes // n, codes % n], axis=1)

    g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    n_comp, _ = connected_components(g, directed=False)
    if n_comp != 1:
        raise ValueError(
            f"radius: the graph with radius {radius:.6g} has {n_comp} connected components; "
            "pass a larger radius or leave radius=None to grow it until connected"
        )
    info = GraphInfo(radius=float(radius), n_temporal=int(len(forced)), n_components=int(n_comp))
    return (edges, info) if return_info else edges


def edge_lengths(X, edges) -> np.ndarray:
    """[E] Euclidean lengths ||X[j] - X[i]|| of the edges [E, 2]."""
    X = np.asarray(X)
    edges = np.asarray(edges)
    return np.linalg.norm(X[edges[:, 1]] - X[edges[:, 0]], axis=1)


def shortest_path_predecessors(X: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, int]:
    """All-pairs shortest paths on the graph X [n, D], edges [E, 2] with joint-space edge lengths.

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
