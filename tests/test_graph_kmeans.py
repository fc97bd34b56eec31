"""The k-means and neighbourhood graph of issue 20's faster versions equal the previous code's
(k-means bit for bit: the centres decide every fit; the graph pair for pair)."""

from __future__ import annotations

import numpy as np
import pytest

import skillgeo as sg
from skillgeo.manifold.features import kmeans, nearest_centre


def _kmeans_reference(X, k, rng, iters=100):
    """The k-means of commit a74a71c (an [n, k, D] distance array per Lloyd iteration)."""
    n = X.shape[0]
    centres = np.empty((k, X.shape[1]))
    centres[0] = X[rng.integers(n)]
    d2 = np.sum((X - centres[0]) ** 2, axis=1)
    for i in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(n, 1.0 / n)
        centres[i] = X[rng.choice(n, p=p)]
        d2 = np.minimum(d2, np.sum((X - centres[i]) ** 2, axis=1))
    for _ in range(iters):
        dist = np.sum((X[:, None, :] - centres[None]) ** 2, axis=-1)
        lab = np.argmin(dist, axis=1)
        new = centres.copy()
        for j in range(k):
            m = lab == j
            if m.any():
                new[j] = X[m].mean(axis=0)
            else:
                far = np.argmax(dist[np.arange(n), lab])
                new[j] = X[far]
                lab[far] = j
        if np.allclose(new, centres):
            centres = new
            break
        centres = new
    return centres


@pytest.mark.parametrize("case", ["normal", "grid_ties", "duplicates", "far_offset"])
def test_kmeans_equals_the_reference_bit_for_bit(case):
    rng = np.random.default_rng(5)
    if case == "normal":
        X = rng.normal(size=(700, 12))
    elif case == "grid_ties":  # exact ties between centres are common on a grid
        X = np.stack(np.meshgrid(np.arange(12.0), np.arange(10.0)), -1).reshape(-1, 2)
    elif case == "duplicates":  # fewer distinct samples than centres: empty clusters get re-seeded
        X = np.repeat(rng.normal(size=(15, 3)), 4, axis=0)
    else:  # large offset: the expansion ||x||^2 - 2 x.c + ||c||^2 cancels
        X = 1e4 + rng.normal(size=(400, 5)) * 1e-2
    for k in (1, 7, 20):
        ref = _kmeans_reference(X, k, np.random.default_rng(k))
        np.testing.assert_array_equal(kmeans(X, k, np.random.default_rng(k)), ref)
    C = X[rng.choice(len(X), 9, replace=False)]
    exact = np.argmin(np.sum((X[:, None, :] - C[None]) ** 2, axis=-1), axis=1)
    np.testing.assert_array_equal(nearest_centre(X, C), exact)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_graph_equals_the_reference_graph(seed):
    """neighborhood_graph (one k-d tree, the k-NN query reused for the start radius, a sort-based
    de-duplication) gives the graph of the previous code: the pairs within the radius plus the
    temporal pairs, de-duplicated and sorted by (i, j) as np.unique(axis=0) did; with duplicate
    samples, task-space distances and trajectory chains."""
    from scipy.spatial.distance import pdist, squareform

    rng = np.random.default_rng(seed)
    X = rng.normal(size=(150, 4))
    X[100:110] = X[:10]  # duplicate samples (zero-length pairs)
    task = X[:, :2] + 0.01 * rng.normal(size=(150, 2))
    traj = np.repeat(np.arange(15), 10)
    for kw in (dict(), dict(task=task, traj=traj)):
        E, info = sg.neighborhood_graph(X, return_info=True, **kw)
        P = task if "task" in kw else X
        Dm = squareform(pdist(P))
        pairs = np.argwhere(np.triu(Dm <= info.radius * (1 + 1e-12), 1))
        if "traj" in kw:
            k = np.nonzero(traj[1:] == traj[:-1])[0]
            pairs = np.concatenate([pairs, np.stack([k, k + 1], 1)])
        ref = np.unique(np.sort(pairs, axis=1), axis=0)
        np.testing.assert_array_equal(E, ref)
        assert E.dtype == np.int64
        # the start radius is the largest nearest-neighbour distance, as a separate k=2 query gave
        d_nn = np.sort(Dm + np.diag(np.full(150, np.inf)), axis=1)[:, 0]
        assert info.radius >= d_nn.max() * (1 - 1e-12) or "traj" in kw
