"""`frame_condition` and `FitDiagnostics.frame_condition`: where the learnt frame degenerates.

References: numpy's SVD of H for the kernel; the analytic tangent planes of a torus patch
(`analytic_manifolds.TorusPatch`) for where the model is really wrong."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import subspace_angles

import skillgeo as sg
from analytic_manifolds import TorusPatch
from skillgeo.manifold.model import centre_frame_conditions, frame_condition


def test_frame_condition_is_the_singular_value_ratio(cap_model, cap_data):
    _, Xt = cap_data
    H = np.asarray(jax.vmap(sg.tangent, in_axes=(None, 0))(cap_model, jnp.asarray(Xt)))
    s = np.linalg.svd(H, compute_uv=False)
    got = np.asarray(jax.vmap(frame_condition, in_axes=(None, 0))(cap_model, jnp.asarray(Xt)))
    np.testing.assert_allclose(got, s[:, -1] / s[:, 0], rtol=1e-9)


def test_fit_records_the_per_centre_minimum(cap_model):
    fc = np.asarray(cap_model.diagnostics.frame_condition)
    assert fc.shape == cap_model.theta.shape[:1] and np.all((fc > 0) & (fc <= 1))
    X, c = np.asarray(cap_model.samples), np.asarray(cap_model.centres)
    cell = np.argmin(np.linalg.norm(X[:, None] - c[None], axis=-1), axis=1)
    at = np.asarray(jax.vmap(frame_condition, in_axes=(None, 0))(cap_model, jnp.asarray(X)))
    want = np.array([at[cell == k].min() if np.any(cell == k) else np.nan for k in range(len(c))])
    has = np.isfinite(want)
    np.testing.assert_allclose(fc[has], want[has], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(centre_frame_conditions(cap_model)), fc, rtol=1e-12)


@pytest.fixture(scope="module")
def torus():
    M = TorusPatch()
    X, _ = M.sample(np.random.default_rng(0), 800)
    # projected frames alone (the chart restart the default adds here has no defect: tests/test_fit_chart.py)
    m = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=40, key=jax.random.key(0),
               options=sg.FitOptions(init="projected", min_frame_condition=0.0))
    Xh, Uh = M.sample(np.random.default_rng(5), 3000)
    Q = np.asarray(jax.vmap(sg.tangent_basis, in_axes=(None, 0))(m, jnp.asarray(Xh)))
    err = np.array([np.degrees(subspace_angles(q, t).max()) for q, t in zip(Q, M.tangent(Uh))])
    return m, Xh, err


def test_frame_condition_flags_the_torus_defect_the_residuals_miss(torus):
    """The projected-start fit of this torus patch has a tangent defect inside the patch (tens of degrees);
    the frame condition is low wherever the error is large, and the centre next to the worst point
    is among the weakest by frame condition, not by residual."""
    m, Xh, err = torus
    fc = np.asarray(jax.vmap(frame_condition, in_axes=(None, 0))(m, jnp.asarray(Xh)))
    bad = err > 10.0
    assert bad.any() and err.max() > 45.0, err.max()  # the defect this diagnostic is for
    assert fc[bad].max() <= 0.15 < 0.25 <= np.median(fc)
    near = np.argmin(np.linalg.norm(np.asarray(m.centres) - Xh[np.argmax(err)], axis=1))
    dg, cr = np.asarray(m.diagnostics.frame_condition), np.asarray(m.diagnostics.centre_residuals)
    assert dg[near] <= 0.3 * np.median(dg)
    assert cr[near] <= 3.0 * np.median(cr)  # the residual alone does not single it out
