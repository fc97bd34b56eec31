"""Neighbourhood graph: symmetry, temporal neighbours, connectivity, growth, errors."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist, squareform

import skillgeo as sg


def _n_components(n, edges):
    g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[0]


def test_fixed_radius_matches_brute_force():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 3))
    D = squareform(pdist(X))
    r = 1.5
    edges = sg.neighborhood_graph(X, radius=r)
    ref = {(i, j) for i in range(60) for j in range(i + 1, 60) if D[i, j] <= r}
    assert set(map(tuple, edges.tolist())) == ref
    assert np.all(edges[:, 0] < edges[:, 1])


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 80), dim=st.integers(1, 4))
def test_grown_radius_is_smallest_connected(seed, n, dim):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, dim)) * rng.uniform(0.01, 100)
    edges, info = sg.neighborhood_graph(X, return_info=True)
    assert _n_components(n, edges) == 1
    # one growth step smaller would be disconnected (the schedule is geometric, factor 1.05)
    smaller = info.radius / 1.05
    pairs = np.argwhere(np.triu(squareform(pdist(X)) <= smaller, 1))
    assert _n_components(n, pairs) > 1 or info.radius <= np.max(
        np.partition(squareform(pdist(X)) + np.eye(n) * 1e300, 1, axis=1)[:, 1]
    ) * (1 + 1e-9)


def test_task_space_distances_and_temporal_neighbours():
    rng = np.random.default_rng(1)
    # two trajectories, far apart in X, close in task space
    t = np.linspace(0, 1, 20)
    task = np.concatenate([np.stack([t, 0 * t], 1), np.stack([t, 0 * t + 0.01], 1)])
    X = np.concatenate([np.stack([t, t, t], 1), np.stack([t, t, t], 1) + 100.0])
    traj = np.repeat([0, 1], 20)
    edges, info = sg.neighborhood_graph(X, task=task, traj=traj, return_info=True)
    es = set(map(tuple, edges.tolist()))
    for k in range(19):
        assert (k, k + 1) in es and (20 + k, 21 + k) in es
    assert (19, 20) not in es or np.linalg.norm(task[19] - task[20]) <= info.radius
    assert info.radius < 0.1  # task-space scale, not joint-space scale
    # with a temporal chain the radius only needs to join the two chains
    assert info.n_temporal == 38


def test_errors():
    with pytest.raises(ValueError, match="X"):
        sg.neighborhood_graph(np.array([[0.0, np.nan], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="at least 2"):
        sg.neighborhood_graph(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="task"):
        sg.neighborhood_graph(np.zeros((5, 3)), task=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="traj"):
        sg.neighborhood_graph(np.zeros((5, 3)), traj=np.zeros(3))
    X = np.array([[0.0], [1.0], [10.0]])
    with pytest.raises(ValueError, match="connected components"):
        sg.neighborhood_graph(X, radius=2.0)
