"""`FitDiagnostics.centre_residuals`: where a fitted model is weak (issue 16: per-centre residuals in
the fit diagnostics).  References: the features and residuals recomputed in numpy from the model's
own arrays, and a plane whose data are corrupted in one known corner."""

from __future__ import annotations

import jax
import numpy as np

import skillgeo as sg
from skillgeo.manifold.features import rbf_features


def _plane(rng, n, noisy_corner: bool):
    U = rng.uniform(0, 1, (n, 2))
    z = np.where((U[:, 0] > 0.75) & (U[:, 1] > 0.75), rng.normal(0, 0.04, n), 0.0) if noisy_corner else np.zeros(n)
    return np.c_[U, z]


def test_centre_residuals_sum_to_the_relative_residual(cap_model):
    """With normalised RBFs the per-centre numerators and denominators add up to the totals: the
    den-weighted mean of centre_residuals is the fit's relative residual."""
    m = cap_model
    X, E = np.asarray(m.samples), np.asarray(m.edges)
    mid = 0.5 * (X[E[:, 0]] + X[E[:, 1]])
    W = np.abs(np.asarray(jax.vmap(lambda x: rbf_features(x, m.centres, m.width, m.normalized))(mid)))
    den = W.T @ np.sum((X[E[:, 1]] - X[E[:, 0]]) ** 2, axis=1)
    cr = np.asarray(m.diagnostics.centre_residuals)
    assert cr.shape == (m.theta.shape[0],) and np.all(np.isfinite(cr)) and np.all(cr >= 0)
    np.testing.assert_allclose(np.sum(cr * den) / np.sum(den), float(m.diagnostics.residual), rtol=1e-6)


def test_the_weak_centre_is_where_the_data_are_bad():
    rng = np.random.default_rng(0)
    X = _plane(rng, 500, noisy_corner=True)
    m = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=16, key=jax.random.key(0))
    cr = np.asarray(m.diagnostics.centre_residuals)
    C = np.asarray(m.centres)
    in_corner = (C[:, 0] > 0.7) & (C[:, 1] > 0.7)
    assert in_corner.any() and (~in_corner).any()
    worst = int(np.argmax(cr))
    assert in_corner[worst], (C[worst], cr.round(4))
    assert cr[in_corner].min() > 3 * np.median(cr[~in_corner])
    clean = sg.fit(_plane(np.random.default_rng(0), 500, noisy_corner=False), sg.neighborhood_graph(X), dim=2, n_rbf=16,
                   key=jax.random.key(0))
    assert np.asarray(clean.diagnostics.centre_residuals).max() < 1e-6
