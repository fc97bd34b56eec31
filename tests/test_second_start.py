"""Bad graph starts (issue 16): a second start rescues the paths the first one leaves short.

The case: the 3/4-turn unit cylinder (`analytic_manifolds.Cylinder`, true lengths by unrolling)
sampled densely (500 samples) except a band theta in [1.8, 3.0] with 50 (about 3x sparser), and 40
pairs that cross the band.  The graph path through the band's few samples zig-zags (its length a
median 1.13x the geodesic's), and from it the solver stalls or leaves the data: with one start 19 of
40 succeed and 10 end > 3% long (all flagged).  Started from the true geodesic the solver succeeds on
32.  With the second start (the walk, for the paths that fail short of first-order optimality,
`skillgeo.geodesics.unconstrained.needs_second`) 33 succeed, every one within 3%."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from analytic_manifolds import Cylinder

import skillgeo as sg
from skillgeo import Status

BAND = (1.8, 3.0)


def _embed(u):
    return np.stack([np.cos(u[..., 0]), np.sin(u[..., 0]), u[..., 1]], -1)


@pytest.fixture(scope="module")
def sparse_band():
    M = Cylinder()
    rng = np.random.default_rng(0)
    th = rng.uniform(0, M.tmax, 2000)
    th = np.concatenate([th[(th < BAND[0]) | (th > BAND[1])][:500], rng.uniform(*BAND, 50)])
    X = _embed(np.stack([th, rng.uniform(0, 1, len(th))], 1))
    model = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=20, key=jax.random.key(0))
    rng = np.random.default_rng(2)
    n = 40
    UA = np.stack([rng.uniform(BAND[0] - 0.8, BAND[0] - 0.1, n), rng.uniform(0.05, 0.95, n)], 1)
    UB = np.stack([rng.uniform(BAND[1] + 0.1, BAND[1] + 0.8, n), rng.uniform(0.05, 0.95, n)], 1)
    return M, model, _embed(UA), _embed(UB), M.geodesic_length(UA, UB)


def _summary(M, g, true):
    st = np.asarray(g.status)
    rel = np.abs(np.asarray(g.length) - true) / true
    off = M.distance_to_surface(np.asarray(g.path)).max(axis=-1)
    return st, st == Status.SUCCESS, rel, off


def test_the_graph_start_alone_is_poor(sparse_band):
    """The case is a bad start: with one start fewer than 60% succeed and several end > 3% long."""
    M, model, A, B, true = sparse_band
    st, ok, rel, off = _summary(M, sg.geodesic(model, A, B, n_points=30, second_start=False), true)
    print(f"one start: statuses {np.bincount(st, minlength=len(Status)).tolist()} >3%: {(rel > 0.03).sum()}")
    assert ok.mean() < 0.6 and (rel > 0.03).sum() >= 5
    assert not np.any(ok & (rel > 0.03))  # flagged, not silent


def test_second_start_reaches_the_geodesic(sparse_band):
    M, model, A, B, true = sparse_band
    g = sg.geodesic(model, A, B, n_points=30, second_start=True)
    st, ok, rel, off = _summary(M, g, true)
    print(f"two starts: statuses {np.bincount(st, minlength=len(Status)).tolist()} |rel| median {np.median(rel):.2e} "
          f"max {rel.max():.2e} (successes {rel[ok].max():.2e}); >3%: {(rel > 0.03).sum()}")
    np.testing.assert_array_equal(np.asarray(g.converged), ok)
    assert np.all(rel[ok] <= 0.03) and np.all(off[ok] <= 0.02), "a result claims success it does not have"
    assert ok.mean() >= 0.75
    assert np.median(rel) <= 0.01 and (rel > 0.03).sum() <= 6
    assert np.all(np.isin(st[~ok], [Status.STALLED, Status.OFF_MANIFOLD, Status.MAX_ITER]))


@pytest.mark.slow  # a second pair of two-start compiles (about 30 s on 2 cores)
def test_single_and_batched_choose_alike(sparse_band):
    """The single-path kernel (lax.cond) and the batch (gathered chunks) take the same start per path."""
    M, model, A, B, true = sparse_band
    g1 = sg.geodesic(model, A, B, n_points=30, second_start=False)
    g2 = sg.geodesic(model, A, B, n_points=30, second_start=True)
    rescued = np.flatnonzero((np.asarray(g1.status) != Status.SUCCESS) & (np.asarray(g2.status) == Status.SUCCESS))
    kept = np.flatnonzero(np.asarray(g1.status) == Status.SUCCESS)
    still = np.flatnonzero(np.asarray(g2.status) != Status.SUCCESS)
    assert len(rescued) >= 5
    for i in [*rescued[:3], kept[0], *still[:1]]:
        s = sg.geodesic(model, A[i], B[i], n_points=30, second_start=True)
        assert int(s.status) == int(g2.status[i]) and int(s.iterations) == int(g2.iterations[i])
        np.testing.assert_allclose(float(s.length), float(g2.length[i]), rtol=1e-9)
    # a path that succeeds first is untouched: same iterations as with one start
    np.testing.assert_array_equal(np.asarray(g2.iterations)[kept], np.asarray(g1.iterations)[kept])


def test_differentiable_keeps_one_start(sparse_band):
    M, model, A, B, true = sparse_band
    g = jax.grad(lambda b: sg.geodesic(model, A[0], b, n_points=30, differentiable=True).length)(B[0])
    assert np.all(np.isfinite(np.asarray(g)))
