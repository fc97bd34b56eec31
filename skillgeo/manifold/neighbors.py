"""Exact nearest neighbours and radius pairs of a point set, by k-d tree or by dense blocks in JAX.

Two back ends return the same answer:

* ``"kdtree"``: scipy's `cKDTree` (fast in a few dimensions; in D = 30 its cost grows towards n^2
  with a large constant: 113 s for the 100,000-sample graph on the 2-core CPU).
* ``"dense"``: squared distances ||a||^2 + ||b||^2 - 2 a.b of a block of rows against all points,
  in float64, one `lax.map` over row blocks inside one jitted program (matrix products: 3e11
  multiply-adds for the n = 100,000, D = 30 graph; on an H200 the whole graph, host-side checks
  included, takes 13.7-15.6 s against the k-d tree's 187 s, `benchmarks/results/fit_gpu_h200_100000.json`).
  The block candidates (the k + 8 smallest, or every pair
  under the radius plus a margin) are then re-measured exactly on the host and filtered, so the
  result is the k-d tree's: distances are re-measured in cKDTree's own arithmetic (`pair_distances`),
  and a candidate set is used only when a rounding bound proves that no
  point outside it can qualify; the few rows where it cannot are asked of the k-d tree.

The rounding bound: the dense squared distance differs from the exact one by at most
delta = 64 (D + 8) eps max_i (||p_i||^2 + ||p_i - c||^2) (c the centroid the blocks are measured
from), far above the usual (D + 3) eps (||a|| + ||b||)^2 error analysis of the expanded form.

``"auto"`` picks ``"dense"`` when JAX's default device is an accelerator, else ``"kdtree"``: on the
2-core CPU the tree stays faster (XLA:CPU's top_k dominates the dense k-NN), measured by
``python -m benchmarks.bench_fit_scaling --only graph --graph-n 20000 --graph-D 30
--graph-methods kdtree,dense``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from skillgeo._jit import jit

__all__ = ["METHODS", "knn", "radius_pairs", "resolve_method", "pair_distances"]

METHODS = ("auto", "kdtree", "dense")
_EXTRA = 8  # candidates beyond k measured exactly in the dense k-NN
_BLOCK_BYTES = 1 << 28  # one block's [B, n] float64 distance matrix: 256 MiB


def resolve_method(method: str) -> str:
    """``"auto"`` -> ``"dense"`` on an accelerator, ``"kdtree"`` on the CPU; others unchanged."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if method == "auto":
        return "kdtree" if jax.default_backend() == "cpu" else "dense"
    return method


def pair_distances(P: np.ndarray, i: np.ndarray, j: np.ndarray, *, squared: bool = False) -> np.ndarray:
    """Euclidean ||P[i] - P[j]|| for index arrays i, j of one shape, in cKDTree's arithmetic so that
    the two agree to the last bit: squared differences of the coordinates 4c..4c+3 summed in four
    accumulators, those added in order, then the remaining coordinates one by one."""
    D = P.shape[1]
    acc = [np.zeros(np.shape(i), dtype=np.float64) for _ in range(4)]
    c = 0
    while c + 4 <= D:
        for lane in range(4):
            d = P[i, c + lane] - P[j, c + lane]
            acc[lane] += d * d
        c += 4
    s = ((acc[0] + acc[1]) + acc[2]) + acc[3]
    for c in range(c, D):
        d = P[i, c] - P[j, c]
        s += d * d
    return s if squared else np.sqrt(s)


def _delta(P: np.ndarray) -> float:
    """Bound on |dense - exact| squared distance (module docstring)."""
    c = P.mean(0)
    m = float(np.max((P * P).sum(1) + ((P - c) ** 2).sum(1)))
    return 64.0 * (P.shape[1] + 8) * np.finfo(np.float64).eps * m + np.finfo(np.float64).tiny


def _block_rows(n: int) -> int:
    return int(max(1, min(n, _BLOCK_BYTES // (8 * max(n, 1)))))


def _blocks(P, block):
    """(centred points [n, D], row blocks [nb, B, D], their squared norms [nb, B], row ids [nb, B])."""
    n, D = P.shape
    nb = -(-n // block)
    pad = nb * block - n
    Pc = P - P.mean(0)
    sq = jnp.sum(Pc * Pc, axis=1)
    rows = jnp.pad(Pc, ((0, pad), (0, 0))).reshape(nb, block, D)
    rsq = jnp.pad(sq, (0, pad)).reshape(nb, block)
    ids = jnp.arange(nb * block).reshape(nb, block)
    return Pc, sq, rows, rsq, ids


def _block_sqdist(a, asq, Pc, sq):
    """[B, n] squared distances of block rows a [B, D] to every point (expanded form)."""
    return asq[:, None] + sq[None, :] - 2.0 * a @ Pc.T


@functools.partial(jit, static_argnames=("k", "block"))
def _dense_knn(P, k: int, block: int):
    Pc, sq, rows, rsq, _ = _blocks(P, block)

    def one(args):
        a, asq = args
        neg, idx = jax.lax.top_k(-_block_sqdist(a, asq, Pc, sq), k)
        return -neg, idx

    d2, idx = jax.lax.map(one, (rows, rsq))
    n = P.shape[0]
    return d2.reshape(-1, k)[:n], idx.reshape(-1, k)[:n]


def _pair_masks(P, thr, block: int, per_block):
    """per_block(mask) over the row blocks, mask [B, n]: pairs i < j with dense d2 <= thr."""
    Pc, sq, rows, rsq, ids = _blocks(P, block)
    cols = jnp.arange(P.shape[0])

    def one(args):
        a, asq, r = args
        return per_block((_block_sqdist(a, asq, Pc, sq) <= thr) & (cols[None, :] > r[:, None]))

    return jax.lax.map(one, (rows, rsq, ids))


@functools.partial(jit, static_argnames=("block",))
def _dense_pair_counts(P, thr, block: int):
    return _pair_masks(P, thr, block, lambda m: jnp.sum(m, dtype=jnp.int64))


@functools.partial(jit, static_argnames=("block", "cap"))
def _dense_pair_lists(P, thr, block: int, cap: int):
    return _pair_masks(P, thr, block, lambda m: jnp.nonzero(m.ravel(), size=cap, fill_value=-1)[0])


def knn(P, k: int, *, method: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """The k nearest points of every point (itself included), exactly.

    Args:
      P: [n, D] float points.
      k: neighbours per point, 1 <= k <= n.
      method: ``"auto" | "kdtree" | "dense"`` (module docstring).

    Returns:
      (dist [n, k] float64 ascending, idx [n, k] int64), as `cKDTree.query(P, k)` gives them.
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    n = len(P)
    if not 1 <= k <= n:
        raise ValueError(f"k: expected 1 <= k <= n = {n}, got {k}")
    if resolve_method(method) == "kdtree":
        dist, idx = cKDTree(P).query(P, k=k, workers=-1)
        return np.asarray(dist).reshape(n, k), np.asarray(idx, dtype=np.int64).reshape(n, k)
    m = min(n, k + _EXTRA)
    with jax.enable_x64(True):
        d2a, cand = (np.asarray(v) for v in _dense_knn(jnp.asarray(P), m, _block_rows(n)))
    cand = cand.astype(np.int64)
    d2 = pair_distances(P, np.broadcast_to(np.arange(n)[:, None], cand.shape), cand, squared=True)
    order = np.lexsort((cand, d2), axis=1)[:, :k]  # by exact distance, then index
    idx = np.take_along_axis(cand, order, 1)
    d2k = np.take_along_axis(d2, order, 1)
    dist = np.sqrt(d2k)
    if m < n:  # a point outside the candidates has dense d2 >= d2a[:, -1], exact >= that - delta
        bad = np.nonzero(~(d2a[:, -1] - _delta(P) > d2k[:, -1]))[0]
        if len(bad):
            dist_b, idx_b = cKDTree(P).query(P[bad], k=k, workers=-1)
            dist[bad] = np.asarray(dist_b).reshape(len(bad), k)
            idx[bad] = np.asarray(idx_b).reshape(len(bad), k)
    return dist, idx


def radius_pairs(P, r: float, *, method: str = "auto") -> np.ndarray:
    """Every pair i < j with ||P[i] - P[j]|| <= r, as `cKDTree.query_pairs(r)` finds them.

    Args:
      P: [n, D] float points.
      r: radius, finite and >= 0.
      method: ``"auto" | "kdtree" | "dense"``.

    Returns:
      [m, 2] int64 pairs, i < j, in no particular order.
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    n = len(P)
    if resolve_method(method) == "kdtree":
        return cKDTree(P).query_pairs(r, output_type="ndarray").reshape(-1, 2).astype(np.int64)
    block = _block_rows(n)
    thr = r * r + _delta(P)
    with jax.enable_x64(True):
        Pj = jnp.asarray(P)
        counts = np.asarray(_dense_pair_counts(Pj, thr, block))
        cap = int(1 << max(int(counts.max()), 1).bit_length()) if counts.max() > 0 else 1
        flat = np.asarray(_dense_pair_lists(Pj, thr, block, cap))
    blk = np.repeat(np.arange(flat.shape[0]) * block, flat.shape[1]).reshape(flat.shape)
    keep = flat >= 0
    i = blk[keep] + flat[keep] // n
    j = flat[keep] % n
    ok = pair_distances(P, i, j, squared=True) <= r * r
    return np.stack([i[ok], j[ok]], axis=1).astype(np.int64)
