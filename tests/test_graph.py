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
    """The grown radius is the first value of the schedule r0 * 1.05**k (r0: the largest
    nearest-neighbour distance) whose graph is connected, replayed here by brute force, and the
    edges are exactly the pairs within it."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, dim)) * rng.uniform(0.01, 100)
    edges, info = sg.neighborhood_graph(X, return_info=True)
    D = squareform(pdist(X))

    def within(r):  # [k, 2] pairs i < j with D_ij <= r (the tolerance neighborhood_graph uses)
        return np.argwhere(np.triu(D <= r * (1 + 1e-12), 1))

    r = np.max(np.min(D + np.diag(np.full(n, np.inf)), axis=1))
    k = 0
    while _n_components(n, within(r)) > 1:
        r, k = r * 1.05, k + 1
    np.testing.assert_allclose(info.radius, r, rtol=1e-9, err_msg=f"expected schedule step k = {k}")
    assert _n_components(n, edges) == 1
    assert set(map(tuple, edges.tolist())) == set(map(tuple, within(info.radius).tolist()))


def test_task_space_distances_and_temporal_neighbours():
    rng = np.random.default_rng(1)
    # two trajectories, far apart in X, close in task space
    t = np.linspace(0, 1, 20)
    task = np.concatenate([np.stack([t, 0 * t], 1), np.stack([t, 0 * t + 0.01], 1)])
    X = np.concatenate([np.stack([t, t, t], 1), np.stack([t, t, t], 1) + 100.0])
    traj = np.repeat([0, 1], 20)
    edges, info = sg.neighborhood_graph(X, task=task, traj=traj, return_info=True)
    es = set(map(tuple, edges.tolist()))
    assert info.radius < 0.1  # task-space scale, not joint-space scale (~100)
    assert info.n_temporal == 38
    # edges: exactly the task-space pairs within the radius plus the temporal chains
    Dt = squareform(pdist(task))
    ref = {(i, j) for i in range(40) for j in range(i + 1, 40) if Dt[i, j] <= info.radius * (1 + 1e-12)}
    ref |= {(k, k + 1) for k in range(39) if traj[k] == traj[k + 1]}
    assert es == ref
    assert (19, 20) not in es  # the chains' ends are far apart in task space, different trajectories


@pytest.mark.xfail(strict=True, reason=(
    "known, kept (a fix changes every graph built with traj, the Nao data's included): "
    "graph._bottleneck_radius does not make a temporal pair free when it is also a k-NN pair "
    "(coo_matrix sums the duplicate weights and g.maximum(g.T) keeps the k-NN length), so the "
    "radius here grows to the in-chain spacing 1/19 (0.0552 = 0.01 * 1.05**35), not 0.01"))
def test_temporal_edges_are_free_in_the_radius_search():
    """neighborhood_graph's docstring: the radius reaches the MST's longest edge with temporal
    edges free.  Two chains 0.01 apart in task space, each chained in time: 0.01 joins them."""
    t = np.linspace(0, 1, 20)
    task = np.concatenate([np.stack([t, 0 * t], 1), np.stack([t, 0 * t + 0.01], 1)])
    X = np.concatenate([np.stack([t, t, t], 1), np.stack([t, t, t], 1) + 100.0])
    _, info = sg.neighborhood_graph(X, task=task, traj=np.repeat([0, 1], 20), return_info=True)
    np.testing.assert_allclose(info.radius, 0.01, rtol=1e-9)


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
