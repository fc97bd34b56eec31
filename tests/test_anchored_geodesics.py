"""Geodesics that stay on the data's manifold, and say so honestly when they cannot (issue 16).

References nobody here wrote: a cylinder wrapped 3/4 turn (unrolled distances), a flat 4-torus patch in
R^12 (product-metric distances), a torus patch (scipy L-BFGS energy minimisation in its own
coordinates), each in float64.  For every manifold: length error median <= 1%, no result claiming
success that is > 0.02 off the true surface or > 3% from the true length (no silent failures), and
every successful path within 0.01 of the surface where the data covers the true geodesic (at least 25
pairs each).  Some true geodesics of the torus patch leave it (the inner rim is cheaper to travel: theta down to -1.9 against the
patch's -pi/2); a learnt path between those endpoints extrapolates the model beyond the data (up to
0.014 off the surface when written), so for those only the no-silent-failure bar holds, and pairs are
drawn until 25 true geodesics lie inside.  The results' own certificate says the same without the oracle:
successes whose extrapolation (`anchor.extrapolation`, the one-sidedness of the data around the path)
stays below `anchor.EXTRAPOLATION_TOL` are within 0.01, and no covered pair is flagged."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from analytic_manifolds import CircleProduct, Cylinder, TorusPatch

import skillgeo as sg
from skillgeo import Status
from skillgeo.geodesics.anchor import EXTRAPOLATION_TOL

CASES = {
    "cylinder": (Cylinder(), 600, 20, 0.9),
    "circles4": (CircleProduct(), 800, 16, 0.9),
    "torus": (TorusPatch(), 800, 40, 0.6),
}


# the cylinder (the probe) runs by default; the 4-torus and the torus patch (fits in R^12 and
# with 40 RBFs, about 1.5 minutes of compiles on 2 cores) with the slow tests
PARAMS = [pytest.param(k, marks=() if k == "cylinder" else pytest.mark.slow) for k in sorted(CASES)]


@pytest.fixture(scope="module", params=PARAMS)
def case(request):
    M, n, n_rbf, min_success = CASES[request.param]
    X, _ = M.sample(np.random.default_rng(0), n)
    model = sg.fit(X, sg.neighborhood_graph(X), dim=M.d, n_rbf=n_rbf, key=jax.random.key(0))
    rng = np.random.default_rng(2)
    (A, UA), (B, UB) = M.sample(rng, 25), M.sample(rng, 25)
    if hasattr(M, "geodesics"):
        # the torus patch is not geodesically convex: some true geodesics leave it.  More pairs are drawn
        # (8 at a time) until 25 true geodesics lie inside the data, so every bar holds on 25 covered pairs
        true, U = M.geodesics(UA, UB)
        covered = M.inside(U, tol=1e-9).all(axis=1)
        while covered.sum() < 25:
            (a, ua), (b, ub) = M.sample(rng, 8), M.sample(rng, 8)
            t, u = M.geodesics(ua, ub)
            A, B, true = np.concatenate([A, a]), np.concatenate([B, b]), np.concatenate([true, t])
            covered = np.concatenate([covered, M.inside(u, tol=1e-9).all(axis=1)])
    else:  # the cylinder's and the 4-torus's patches are convex in their flat coordinates
        true, covered = M.geodesic_length(UA, UB), np.ones(len(A), bool)
    return request.param, M, model, A, B, true, min_success, covered


def test_no_silent_failures_and_accurate_successes(case):
    name, M, model, A, B, true, min_success, covered = case
    g = sg.geodesic(model, A, B, n_points=30)
    st = np.asarray(g.status)
    ok = st == Status.SUCCESS
    rel = np.abs(np.asarray(g.length) - true) / true
    off = M.distance_to_surface(np.asarray(g.path)).max(axis=1)
    print(f"{name}: statuses {np.bincount(st, minlength=len(Status)).tolist()} |rel| median {np.median(rel):.2e} "
          f"max {rel.max():.2e}; off max {off.max():.3f}; true geodesic inside the data {covered.sum()} of {len(covered)}")
    assert covered.sum() >= 25 and covered.mean() >= 0.7  # the torus: 19 of the first 25 when written
    np.testing.assert_array_equal(np.asarray(g.converged), ok)
    assert not np.any(ok & ((off > 0.02) | (rel > 0.03))), "a result claims success it does not have"
    assert np.all(rel[ok] <= 0.03) and np.all(off[ok & covered] <= 0.01)
    # the extrapolation certificate tells the user what `covered` tells the test: a success that stays in
    # the data (extrapolation <= EXTRAPOLATION_TOL) is within 0.01 of the surface, and no path whose true
    # geodesic the data covers is flagged
    ext = np.asarray(g.extrapolation)
    print(f"{name}: extrapolation, covered max {ext[covered].max():.2f}; not covered (extrapolation, off, success) "
          f"{[(round(float(e), 2), round(float(o), 4), bool(k)) for e, o, k in zip(ext[~covered], off[~covered], ok[~covered])]}")
    assert np.all(np.isfinite(ext)) and np.all(ext >= 0)
    assert np.all(off[ok & (ext <= EXTRAPOLATION_TOL)] <= 0.01)
    assert np.all(ext[ok & covered] <= EXTRAPOLATION_TOL)
    assert np.median(rel) <= 0.01
    assert ok.mean() >= min_success
    # the certificate says where a path stands: successful paths are within manifold_tol of the data
    assert np.all(np.asarray(g.off_manifold)[ok] <= 0.25 * _spacing(model) + 1e-12)
    assert np.all(np.isin(st[~ok], [Status.STALLED, Status.OFF_MANIFOLD, Status.MAX_ITER]))


def _spacing(model):
    X = np.asarray(model.samples)
    d = np.linalg.norm(X[:, None] - X[None], axis=-1) + np.diag(np.full(len(X), np.inf))
    return np.median(d.min(axis=1))


def test_cylinder_paths_do_not_sink(case):
    """The issue's probe: on the learnt tangent field the concentric cylinders are leaves too; the
    anchor keeps every path on the data's (radius 1) cylinder."""
    name, M, model, A, B, true, _, _ = case
    if name != "cylinder":
        pytest.skip("cylinder only")
    P = np.asarray(sg.geodesic(model, A, B, n_points=30).path)
    assert np.abs(np.hypot(P[..., 0], P[..., 1]) - 1).max() <= 0.015


def test_constrained_with_a_patch_keeps_to_the_surface(case):
    name, M, model, A, B, true, _, _ = case
    g = sg.geodesic(model, A[:8], B[:8], n_points=30)
    mid = np.asarray(g.path)[:, 15]
    obs = mid[:, None, :] + 0.02 * np.random.default_rng(4).normal(size=(8, 30, M.D))
    c = sg.constrained_geodesic(model, A[:8], B[:8], obs, n_points=30, max_iter=300)
    ok = np.asarray(c.status) == Status.SUCCESS
    off = M.distance_to_surface(np.asarray(c.path)).max(axis=1)
    assert np.all(np.asarray(c.constraint_ok)[ok]) and np.all(off[ok] <= 0.02)
    assert ok.mean() >= 0.5
    ext = np.asarray(c.extrapolation)
    assert np.all(np.isfinite(ext)) and np.all(off[ok & (ext <= EXTRAPOLATION_TOL)] <= 0.01)


def test_new_statuses_single_and_batched(case):
    """An endpoint off the surface (inside the support) is OFF_MANIFOLD; a loop stopped without
    first-order optimality is STALLED; both batched and single, never converged."""
    name, M, model, A, B, true, _, _ = case
    if name != "cylinder":
        pytest.skip("cylinder only")
    off_start = A[0] * np.array([0.93, 0.93, 1.0])  # 0.07 inside the unit cylinder
    single = sg.geodesic(model, off_start, B[0])
    batch = sg.geodesic(model, np.stack([off_start, A[3]]), np.stack([B[0], B[3]]))
    assert int(single.status) == Status.OFF_MANIFOLD and not bool(single.converged)
    assert int(batch.status[0]) == Status.OFF_MANIFOLD and int(batch.status[1]) == Status.SUCCESS
    assert float(single.off_manifold) > 0.05
    # first-order optimality out of reach: the loop rests (moves below tol) but is not optimal (one
    # start: the second, the walk, rests close enough to the geodesic to be certified)
    stalled = sg.geodesic(model, A[2], B[2], max_iter=300, tol=1e-1, second_start=False)
    stalled_b = sg.geodesic(model, A[2:4], B[2:4], tol=1e-1, second_start=False)
    assert int(stalled.status) == Status.STALLED and not bool(stalled.converged)
    assert np.all(np.asarray(stalled_b.status) == Status.STALLED)
    # (single and batched two-start choices agree: tests/test_second_start.py)
