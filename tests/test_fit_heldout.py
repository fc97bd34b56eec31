"""The held-out stopping rule of `fit` (FitOptions(stop="heldout")): its residual against an
independent ridge least-squares evaluation, its stopping condition replayed from the history, the
split of the edges, and its option checks."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skillgeo as sg
from skillgeo.manifold.heldout import heldout_split
from skillgeo.manifold.lsml import FitOptions

# one xdist worker runs this file: its module fixtures are built once
pytestmark = pytest.mark.xdist_group("fit_heldout")

HELDOUT = FitOptions(stop="heldout")


@pytest.fixture(scope="module")
def roll(roll_data):
    (X, _, _), _ = roll_data
    return X, np.asarray(sg.neighborhood_graph(X))


@pytest.fixture(scope="module")
def roll_heldout(roll):
    X, E = roll
    return sg.fit(X, E, 2, 40, key=jax.random.key(0), options=HELDOUT)


def test_heldout_residual_matches_ridge_least_squares(roll, roll_heldout):
    """The last held-out residual is sum_h min_eps (||H(xbar_h) eps - Delta_h||^2 + lam_eps ||eps||^2)
    residual part over the held-out edges / sum_h ||Delta_h||^2, evaluated here with numpy's solve
    on the returned model's tangents (float64)."""
    X, E = roll
    m = roll_heldout
    _, held, _ = heldout_split(E, len(X), HELDOUT, jax.random.key(0))
    mid = 0.5 * (X[held[:, 0]] + X[held[:, 1]])
    delta = X[held[:, 1]] - X[held[:, 0]]
    H = np.asarray(jax.vmap(sg.tangent, in_axes=(None, 0))(m, jnp.asarray(mid)))
    A = np.einsum("hDa,hDb->hab", H, H) + HELDOUT.lam_eps * np.eye(2)
    e = np.linalg.solve(A, np.einsum("hDa,hD->ha", H, delta)[..., None])[..., 0]
    r = np.einsum("hDa,ha->hD", H, e) - delta
    want = np.sum(r**2) / np.sum(delta**2)
    k = int(m.diagnostics.n_iter)
    got = float(m.diagnostics.heldout_history[k - 1])
    assert got == pytest.approx(want, rel=1e-8)
    assert np.all(np.isfinite(np.asarray(m.diagnostics.heldout_history[:k])))
    assert np.all(np.isnan(np.asarray(m.diagnostics.heldout_history[k:])))


def _replay_stop(history, patience, tol):
    """The alternation after which the rule stops, replayed from the held-out history."""
    best, since = np.inf, 0
    for i, h in enumerate(history):
        if h < (1 - tol) * best:
            best, since = h, 0
        else:
            since += 1
        if i + 1 >= 2 and since >= patience:
            return i + 1
    return len(history)


def test_heldout_rule_stops_where_the_residual_stops_improving(roll_heldout):
    """On the swiss roll the held-out residual levels off (measured: ~0.0016 from alternation ~15) and
    the rule stops there, long before max_iter; the stopping point is the one the rule's definition
    gives on the recorded history (patience alternations without a relative improvement of tol)."""
    m = roll_heldout
    k = int(m.diagnostics.n_iter)
    hist = np.asarray(m.diagnostics.heldout_history)[:k]
    assert k < HELDOUT.max_iter // 2
    assert _replay_stop(hist, HELDOUT.patience, HELDOUT.tol_heldout) == k
    # stopped on a plateau: the last patience alternations gained less than tol on the best before them
    assert hist[-HELDOUT.patience:].min() >= (1 - HELDOUT.tol_heldout) * hist[:-HELDOUT.patience].min()


def test_heldout_fit_learns_from_the_training_edges_only(roll, roll_heldout):
    """With one restart the held-out fit is the fit of the training edges alone, run for the same
    number of alternations (the held-out edges only decide when to stop)."""
    X, E = roll
    one = dataclasses.replace(HELDOUT, patience=3)
    m = sg.fit(X, E, 2, 40, key=jax.random.key(0), restarts=1, options=one)
    train, held, _ = heldout_split(E, len(X), one, jax.random.key(0))
    assert len(train) + len(held) == len(E) and len(held) > 0
    k = int(m.diagnostics.n_iter)
    ref = sg.fit(X, train, 2, 40, key=jax.random.key(0), restarts=1,
                 options=FitOptions(stop="tangent", tol_tangent=0.0, max_iter=k))
    assert int(ref.diagnostics.n_iter) == k
    np.testing.assert_allclose(np.asarray(m.theta), np.asarray(ref.theta), rtol=1e-9, atol=1e-12)
    # the model keeps the whole graph (geodesic starts use it)
    np.testing.assert_array_equal(np.asarray(m.edges), E)


def test_held_out_edges_are_those_touching_the_held_out_samples(roll):
    X, E = roll
    train, held, out = heldout_split(E, len(X), HELDOUT, jax.random.key(0))
    assert len(out) == round(HELDOUT.holdout * len(X)) == len(np.unique(out))
    touches = np.isin(E, out).any(1)
    np.testing.assert_array_equal(held, E[touches])
    np.testing.assert_array_equal(train, E[~touches])
    assert heldout_split(E, len(X), FitOptions(), jax.random.key(0))[1:] == (None, None)


def test_default_rule_has_no_heldout_history(cap_model):
    assert np.all(np.isnan(np.asarray(cap_model.diagnostics.heldout_history)))


@pytest.mark.parametrize("field,value,match", [
    ("holdout", 0.0, "options.holdout"), ("holdout", 0.6, "options.holdout"), ("holdout", float("nan"), "options.holdout"),
    ("patience", 0, "options.patience"), ("patience", 2.5, "options.patience"),
    ("tol_heldout", -1e-3, "options.tol_heldout"), ("stop", "held-out", "options.stop"),
])
def test_heldout_options_are_checked(cap_data, field, value, match):
    X, _ = cap_data
    with pytest.raises(ValueError, match=match):
        sg.fit(X, sg.neighborhood_graph(X), 2, 5, key=jax.random.key(0),
               options=dataclasses.replace(HELDOUT, **{field: value}))


def test_holdout_that_leaves_no_training_edge_is_refused():
    X = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.1]])
    E = np.array([[0, 1], [0, 2], [0, 3]])  # every edge touches sample 0
    opts = dataclasses.replace(HELDOUT, holdout=0.25)
    for key in range(8):  # some key holds out sample 0
        try:
            heldout_split(E, 4, opts, jax.random.key(key))
        except ValueError:
            break
    else:  # pragma: no cover - 8 keys, each holds out 1 of 4 samples
        pytest.skip("no key of 8 held out sample 0")
    with pytest.raises(ValueError, match="no training edge"):
        sg.fit(X, E, 2, 2, key=jax.random.key(key), options=opts)
