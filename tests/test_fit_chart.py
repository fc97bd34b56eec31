"""Chart frames (`skillgeo.manifold.chart`, `FitOptions(init="chart")`), issue 16's worst-case
tangent bar.

References: a rigid motion fitted by scipy's Procrustes for the Isomap coordinates of a flat patch;
numpy's weighted least squares for the frames; the analytic tangent planes of a torus patch, a
cylinder wrapped 3/4 of a turn and a swiss roll for the fits (largest principal angle at held-out
points at least one sample spacing inside, in the surface's own metric)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import orthogonal_procrustes
from scipy.spatial import cKDTree

import skillgeo as sg
from analytic_manifolds import Cylinder, TorusPatch
from conftest import sample_swiss_roll
from skillgeo.manifold.alternation import local_scatter
from skillgeo.manifold.chart import chart_frames, isomap_chart


CHART = sg.FitOptions(init="chart")


def _principal_angles_deg(Q, T):
    s = np.linalg.svd(np.einsum("nDa,nDb->nab", Q, T), compute_uv=False)
    return np.degrees(np.arccos(np.clip(s.min(1), -1.0, 1.0)))


def _spacing(X):
    return float(np.median(cKDTree(X).query(X, k=2)[0][:, 1]))


def test_isomap_chart_of_a_flat_patch_is_a_near_rigid_immersion():
    """A flat sheet bent isometrically into R^3 (a quarter cylinder, coordinates u in
    [0, pi/2] x [0, 1]): after a similarity fitted by scipy's Procrustes the chart matches u to a
    median of 3% of the patch (graph distances zig-zag, landmark MDS distorts near the boundary),
    and, what the frames need, its local Jacobian dy/du (least squares over 12 neighbours) is
    conditioned with one orientation everywhere: no fold, no collapse (s_min / s_max: median 0.82,
    smallest 0.19 when written; graph distances and 12-neighbour fits are noisy, not a fold)."""
    rng = np.random.default_rng(0)
    u = rng.uniform([0.0, 0.0], [np.pi / 2, 1.0], (600, 2))
    X = np.stack([np.cos(u[:, 0]), np.sin(u[:, 0]), u[:, 1]], 1)
    y = isomap_chart(X, np.asarray(sg.neighborhood_graph(X)), 2, np.random.default_rng(1))
    a, b = y - y.mean(0), u - u.mean(0)
    R, sv = orthogonal_procrustes(a, b)
    err = np.linalg.norm(sv / np.sum(a * a) * a @ R - b, axis=1)
    assert np.median(err) <= 0.03 * np.ptp(u, axis=0).max()
    _, nb = cKDTree(u).query(u, k=13)
    J = np.stack([np.linalg.lstsq(u[k[1:]] - u[k[0]], y[k[1:]] - y[k[0]], rcond=None)[0] for k in nb])
    s = np.linalg.svd(J, compute_uv=False)
    ratio = s[:, -1] / s[:, 0]
    assert ratio.min() >= 0.1 and np.median(ratio) >= 0.7, (ratio.min(), np.median(ratio))
    assert np.all(np.sign(np.linalg.det(J)) == np.sign(np.linalg.det(J[0])))


def test_isomap_chart_refuses_a_disconnected_graph():
    X = np.random.default_rng(0).normal(size=(20, 3))
    edges = np.array([[i, i + 1] for i in range(9)] + [[i, i + 1] for i in range(10, 19)])
    assert isomap_chart(X, edges, 2, np.random.default_rng(0)) is None


def test_samples_outside_the_edges_are_ignored():
    """The held-out rule's training graph leaves samples in no edge: they do not break the chart."""
    X = np.random.default_rng(0).normal(size=(12, 3))
    edges = np.array([[i, i + 1] for i in range(10)])  # sample 11 in no edge
    y = isomap_chart(X, edges, 1, np.random.default_rng(0))
    assert y is not None and y[11, 0] == 0.0 and np.all(np.isfinite(y))


def test_chart_frames_are_the_weighted_least_squares_jacobians():
    rng = np.random.default_rng(3)
    E, f, D, d = 300, 5, 4, 2
    Phi, Delta, dY = rng.uniform(size=(E, f)), rng.normal(size=(E, D)), rng.normal(size=(E, d))
    with jax.enable_x64(True):
        S = local_scatter(jnp.asarray(Phi), jnp.asarray(np.concatenate([Delta, dY], 1)), E)
        F = np.asarray(chart_frames(S, D))
    for k in range(f):
        w = np.sqrt(Phi[:, k])[:, None]
        ref = np.linalg.lstsq(w * dY, w * Delta, rcond=None)[0].T
        np.testing.assert_allclose(F[k], ref, rtol=1e-6, atol=1e-9)


def _roll_case():
    class Roll:
        d = 2

        def sample(self, rng, n, margin=0.0):
            t0, t1 = 1.5 * np.pi, 4.5 * np.pi
            if not margin:
                X, t, h = sample_swiss_roll(rng, n)
                return X, np.stack([t, h], 1)
            # the spiral's arc length is >= t0 per radian, so margin / t0 radians are >= margin inside
            t = rng.uniform(t0 + margin / t0, t1 - margin / t0, n)
            h = rng.uniform(margin, 10.0 - margin, n)
            return np.stack([t * np.cos(t), h, t * np.sin(t)], 1), np.stack([t, h], 1)

        def tangent(self, u):
            t = u[:, 0]
            e1 = np.stack([np.cos(t) - t * np.sin(t), 0 * t, np.sin(t) + t * np.cos(t)], 1)
            return np.stack([e1 / np.linalg.norm(e1, axis=1, keepdims=True), np.tile([0.0, 1.0, 0.0], (len(t), 1))], 2)

    return Roll()


# (manifold, samples, RBFs, how many coordinate units one unit of length is at least): the margin of
# the held-out points in the manifold's coordinates is spacing * that factor
CASES = {
    "torus": (TorusPatch(), 800, 40, 1.0 / 0.45),  # theta: ds = r dtheta, r = 0.45; phi: ds >= R dphi
    "cylinder": (Cylinder(0.75), 600, 20, 1.0),
    "roll": (None, 1000, 40, None),
}


@pytest.mark.parametrize("name", [pytest.param(k, marks=() if k == "cylinder" else pytest.mark.slow) for k in CASES])
def test_chart_start_has_no_interior_tangent_defect(name):
    """Issue 16's bar: the largest held-out tangent error at least one sample spacing inside is
    <= 5 deg with the chart start, float64 (projected frames left 87.5, 21.3 and 34.8 deg on
    these samples when written); the chart restart is the one kept."""
    M, n, n_rbf, per_unit = CASES[name]
    M = _roll_case() if M is None else M
    X, _ = M.sample(np.random.default_rng(0), n)
    h = _spacing(X)
    with jax.enable_x64(True):
        m = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=n_rbf, key=jax.random.key(0), options=CHART)
        Xh, Uh = M.sample(np.random.default_rng(5), 3000, margin=h if per_unit is None else h * per_unit)
        Q = np.asarray(jax.vmap(sg.tangent_basis, in_axes=(None, 0))(m, jnp.asarray(Xh)))
    err = _principal_angles_deg(Q, M.tangent(Uh))
    print(f"{name}: worst {err.max():.2f} deg, p99 {np.percentile(err, 99):.2f}, median {np.median(err):.2f}")
    assert err.max() <= 5.0, err.max()
    assert np.argmin(np.asarray(m.diagnostics.restart_errors)) == 0


@pytest.mark.parametrize("options", [CHART, sg.FitOptions()], ids=["chart", "default"])
def test_float32_fit_of_the_cylinder_matches_the_bar(options):
    """float32 (what users run by default), the same samples as the float64 case above; the default
    options find every projected restart's vortex in float32 too and keep the chart restart."""
    M = Cylinder(0.75)
    X, _ = M.sample(np.random.default_rng(0), 600)
    Xh, Uh = M.sample(np.random.default_rng(5), 3000, margin=_spacing(X))
    with jax.enable_x64(False):
        m = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=20, key=jax.random.key(0), options=options)
        assert m.theta.dtype == jnp.float32
        Q = np.asarray(jax.vmap(sg.tangent_basis, in_axes=(None, 0))(m, jnp.asarray(Xh, jnp.float32)), np.float64)
    Q, _ = np.linalg.qr(Q)
    assert _principal_angles_deg(Q, M.tangent(Uh)).max() <= 5.0
    assert _kept(m) == 0 and np.asarray(m.diagnostics.restart_frame_condition)[0] >= options.min_frame_condition


def _cylinder_fit(options, x64=True):
    M = Cylinder(0.75)
    X, _ = M.sample(np.random.default_rng(0), 600)
    with jax.enable_x64(x64):
        m = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=20, key=jax.random.key(0), options=options)
        Xh, Uh = M.sample(np.random.default_rng(5), 3000, margin=_spacing(X))
        Q = np.asarray(jax.vmap(sg.tangent_basis, in_axes=(None, 0))(m, jnp.asarray(Xh)))
    return m, _principal_angles_deg(Q, M.tangent(Uh))


def _kept(m):
    return m.diagnostics.kept_restart


def test_projected_frames_alone_leave_a_defect_here_and_say_so():
    """The bar needs the chart: on the same cylinder projected frames alone (the fit without the
    vortex rule) leave a defect (the test can fail if the chart were not what fixes it), and every
    restart's frame condition is below the default threshold, which is what runs the chart."""
    m, err = _cylinder_fit(sg.FitOptions(min_frame_condition=0.0))
    assert err.max() > 10.0
    assert np.all(np.asarray(m.diagnostics.restart_frame_condition) < sg.FitOptions().min_frame_condition)


def test_the_default_fit_runs_the_chart_where_every_projected_restart_has_a_vortex():
    """Issue 16's bar with the default options, float64: restart 0 is the chart restart, the only
    one above the threshold, and it is kept."""
    m, err = _cylinder_fit(sg.FitOptions())
    fc = np.asarray(m.diagnostics.restart_frame_condition)
    tau = sg.FitOptions().min_frame_condition
    assert fc[0] >= tau and np.all(fc[1:] < tau), fc
    assert _kept(m) == 0
    assert err.max() <= 5.0, err.max()


def test_a_restart_without_a_vortex_beats_a_lower_objective_with_one():
    """A threshold between the restarts' frame conditions keeps the lowest objective among those
    above it, not the lowest objective overall (no chart restart runs: some restart stays above)."""
    m0, _ = _cylinder_fit(sg.FitOptions(min_frame_condition=0.0))
    fc, obj = np.asarray(m0.diagnostics.restart_frame_condition), np.asarray(m0.diagnostics.restart_errors)
    order = np.sort(fc)
    tau = 0.5 * (order[-1] + order[-2]) if order[-1] > order[-2] else 0.5 * (order[-1] + order[-3])
    above = fc >= tau
    assert above.any() and not above[np.argmin(obj)], (fc, obj)  # the case the rule is for
    m, _ = _cylinder_fit(sg.FitOptions(min_frame_condition=float(tau)))
    np.testing.assert_array_equal(np.asarray(m.diagnostics.restart_errors), obj)  # the same restarts
    assert _kept(m) == int(np.flatnonzero(above)[np.argmin(obj[above])])
    assert _kept(m0) == int(np.argmin(obj))


def test_a_chart_restart_below_the_threshold_is_not_kept():
    """No restart, the chart's included (0.63 here), reaches a threshold of 0.99: the chart restart runs
    and is dropped, and the fit is the fit without the rule, bit for bit."""
    m, _ = _cylinder_fit(sg.FitOptions(min_frame_condition=0.99))
    m0, _ = _cylinder_fit(sg.FitOptions(min_frame_condition=0.0))
    np.testing.assert_array_equal(np.asarray(m.theta), np.asarray(m0.theta))
    np.testing.assert_array_equal(np.asarray(m.diagnostics.restart_errors), np.asarray(m0.diagnostics.restart_errors))


def test_restart_frame_conditions_are_numpys_singular_value_ratios():
    from skillgeo.manifold.alternation import restart_frame_conditions

    rng = np.random.default_rng(1)
    R, m, f, D, d = 3, 1024, 6, 5, 2
    theta, Phi = rng.normal(size=(R, f, D, d)), rng.uniform(size=(m, f))
    valid = np.arange(m) < 1000
    theta[1, :, :, 1] = theta[1, :, :, 0] + 1e-3 * theta[1, :, :, 1]  # nearly parallel columns
    with jax.enable_x64(True):
        got = np.asarray(restart_frame_conditions(jnp.asarray(theta), jnp.asarray(Phi), jnp.asarray(valid), 256))
    s = np.linalg.svd(np.einsum("mf,rfDd->rmDd", Phi[:1000], theta), compute_uv=False)
    np.testing.assert_allclose(got, (s[..., -1] / s[..., 0]).min(axis=1), rtol=1e-9)
    assert got[1] < 1e-2 < got[0]


def test_min_frame_condition_is_checked():
    X = np.random.default_rng(0).normal(size=(30, 3))
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="options.min_frame_condition"):
            sg.fit(X, sg.neighborhood_graph(X), 2, 4, key=jax.random.key(0),
                   options=sg.FitOptions(min_frame_condition=bad))


def test_unknown_init_is_refused():
    X = np.random.default_rng(0).normal(size=(30, 3))
    with pytest.raises(ValueError, match="options.init: expected 'chart', 'projected' or 'synchronized'"):
        sg.fit(X, sg.neighborhood_graph(X), 2, 4, key=jax.random.key(0), options=sg.FitOptions(init="pca"))
