"""Model selection (skillgeo.manifold.select): held-out residual, folds, cross-validation of (dim, n_rbf, width)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import sample_cap

import skillgeo as sg
from skillgeo.manifold import select


@pytest.fixture(scope="module")
def cap():
    X = sample_cap(np.random.default_rng(0), 60, 60.0)
    model = sg.fit(X, sg.neighborhood_graph(X), 2, 5, key=jax.random.key(0), restarts=1)
    return X, model


def test_heldout_residual_is_the_projector_residual(cap):
    """Same value as sum ||(I - P) Delta||^2 / sum ||Delta||^2 with the learnt projector P."""
    X, model = cap
    edges = sg.neighborhood_graph(X)
    e = select.heldout_residual(model, X, edges)
    a, b = X[edges[:, 0]], X[edges[:, 1]]
    P = np.asarray(jax.vmap(sg.projector, in_axes=(None, 0))(model, jnp.asarray(0.5 * (a + b))))
    d = b - a
    r = d - np.einsum("eij,ej->ei", P, d)
    assert e == pytest.approx(np.sum(r * r) / np.sum(d * d), rel=1e-10)
    assert 0 < e < 0.05  # a sphere cap: the neighbour differences are nearly tangent
    # a difference along the normal is not explained at all
    x0 = X[0] / np.linalg.norm(X[0])
    Xn = np.stack([0.999 * x0, 1.001 * x0])
    assert select.heldout_residual(model, Xn, [[0, 1]]) > 0.9
    with pytest.raises(ValueError, match="edges"):
        select.heldout_residual(model, X, np.zeros((0, 2), int))


def test_folds_and_temporal_edges():
    assert select.temporal_edges([0, 0, 1, 1, 1, 2]).tolist() == [[0, 1], [2, 3], [3, 4]]
    f = select.sample_folds(10, 3, jax.random.key(1))
    assert sorted(np.bincount(f).tolist()) == [3, 3, 4]
    traj = np.repeat(np.arange(5), 3)
    tf = select.trajectory_folds(traj, 2)
    assert all(len(set(tf[traj == t])) == 1 for t in range(5))  # whole trajectories
    assert sorted(np.bincount(tf).tolist()) == [6, 9]
    with pytest.raises(ValueError, match="n_folds"):
        select.trajectory_folds(traj, 6)
    with pytest.raises(ValueError, match="n_folds"):
        select.sample_folds(2, 3, jax.random.key(1))


def test_cross_validate_scores_each_setting_and_fold(cap):
    X, _ = cap
    folds = select.sample_folds(len(X), 2, jax.random.key(2))
    edges = sg.neighborhood_graph(X)
    calls = []

    def keys(k, s):
        calls.append((k, s))
        return jax.random.fold_in(jax.random.key(3), k)

    class Bar:
        n = 0

        def update(self, n=1):
            self.n += n

    bar = Bar()
    settings = [select.Setting(2, 4), select.Setting(2, 6, 1.0), select.Setting(2, 1000)]
    r = select.cross_validate(X, None, settings, folds, edges, keys=keys, restarts=1, progress=bar)
    assert r.heldout.shape == r.train_residual.shape == (3, 2)
    assert np.all(np.isfinite(r.heldout[:2])) and np.all(r.heldout[:2] > 0)
    assert np.all(np.isinf(r.heldout[2])) and np.all(np.isnan(r.train_residual[2]))  # more RBFs than samples
    assert calls == [(0, 0), (0, 1), (1, 0), (1, 1)] and bar.n == 4
    # a fold's score is the held-out residual of the model fitted on the other fold
    tr = np.nonzero(folds != 0)[0]
    m = sg.fit(X[tr], sg.neighborhood_graph(X[tr]), 2, 4, key=keys(0, 0), restarts=1, store_paths=False)
    held = edges[(folds[edges[:, 0]] == 0) | (folds[edges[:, 1]] == 0)]
    assert r.heldout[0, 0] == select.heldout_residual(m, X, held)


def test_cv_rbf_width_picks_the_lowest_mean(cap):
    X, _ = cap
    scores, best = select.cv_rbf_width(X, X, 2, (3, 6), (1.0, 2.0), 2, jax.random.key(4), restarts=1, max_iter=20)
    assert scores.shape == (2, 2) and np.all(np.isfinite(scores))
    a, b = np.unravel_index(np.argmin(scores), scores.shape)
    assert best == ((3, 6)[a], (1.0, 2.0)[b])
