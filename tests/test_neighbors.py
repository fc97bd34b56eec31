"""The dense (JAX, blocked distance matrices) neighbour search against scipy's cKDTree: the same
k-NN distances and indices and the same radius pairs to the last bit, including radii that sit
exactly on a pair's distance, duplicated points (the dense candidates cannot certify those rows and
the k-d tree answers them) and the neighbourhood graph built on either."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import cKDTree

import skillgeo as sg
from skillgeo.manifold import neighbors as nb


def _codes(pairs, n):
    pairs = np.asarray(pairs)
    return np.sort(pairs[:, 0] * n + pairs[:, 1])


@settings(max_examples=12, deadline=None)
@given(n=st.integers(20, 400), D=st.sampled_from([1, 2, 3, 5, 12, 30]), seed=st.integers(0, 2**16),
       scale=st.sampled_from([1e-3, 1.0, 50.0]), k=st.integers(1, 20))
def test_dense_knn_and_pairs_equal_kdtree(n, D, seed, scale, k):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, D)) * scale + 3.0 * scale
    k = min(k, n)
    tree = cKDTree(P)
    d0, i0 = tree.query(P, k=k)
    d1, i1 = nb.knn(P, k, method="dense")
    np.testing.assert_array_equal(np.reshape(d0, (n, k)), d1)
    np.testing.assert_array_equal(np.reshape(i0, (n, k)), i1)
    # a radius at the median k-th distance, and one exactly equal to a pair's distance
    for r in (float(np.median(d1[:, -1])), float(d1[n // 2, -1])):
        p0 = tree.query_pairs(r, output_type="ndarray").reshape(-1, 2)
        p1 = nb.radius_pairs(P, r, method="dense")
        assert (p1[:, 0] < p1[:, 1]).all()
        np.testing.assert_array_equal(_codes(p0, n), _codes(p1, n))


def test_duplicates_fall_back_to_the_tree():
    """40 copies of one point: the k + 8 dense candidates of those rows are all at distance 0, so
    no bound can exclude the other copies; the rows are asked of the k-d tree and still agree."""
    rng = np.random.default_rng(1)
    P = np.concatenate([np.repeat(rng.normal(size=(1, 4)), 40, 0), rng.normal(size=(200, 4))])
    d0, i0 = cKDTree(P).query(P, k=10)
    d1, i1 = nb.knn(P, 10, method="dense")
    np.testing.assert_array_equal(d0, d1)
    assert (d1[:40] == 0).all()
    np.testing.assert_array_equal(i0[40:], i1[40:])
    r = 0.3
    np.testing.assert_array_equal(_codes(cKDTree(P).query_pairs(r, output_type="ndarray"), len(P)),
                                  _codes(nb.radius_pairs(P, r, method="dense"), len(P)))


@pytest.mark.parametrize("with_traj", [False, True])
def test_graph_same_with_either_method(with_traj):
    rng = np.random.default_rng(2)
    t = np.linspace(0, 4 * np.pi, 600)
    X = np.stack([np.cos(t), np.sin(t), 0.1 * t, 0.3 * np.cos(3 * t)], 1) + 0.01 * rng.normal(size=(600, 4))
    traj = np.repeat(np.arange(20), 30) if with_traj else None
    ea, ia = sg.neighborhood_graph(X, traj=traj, return_info=True, method="kdtree")
    eb, ib = sg.neighborhood_graph(X, traj=traj, return_info=True, method="dense")
    np.testing.assert_array_equal(ea, eb)
    assert ia == ib


def test_method_is_checked():
    with pytest.raises(ValueError, match="method"):
        sg.neighborhood_graph(np.eye(3), method="brute")
    with pytest.raises(ValueError, match="k:"):
        nb.knn(np.eye(3), 4)
