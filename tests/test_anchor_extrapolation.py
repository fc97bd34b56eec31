"""`anchor.extrapolation` against the analytic mean shift of a half plane, and its one-sidedness.

Reference (not ours): uniform data on the half plane x <= 0 of the plane z = 0 in R^3, Gaussian weights
exp(-|p - x|^2 / h^2), i.e. a normal kernel of sigma = h / sqrt(2).  At p = (s, 0, 0) the weighted mean of the
data is the mean of a normal N(s, sigma^2) truncated to x <= 0, so the shift towards it is
sigma phi(a) / Phi(a) with a = -s / sigma (scipy.stats.norm), 0.564 h on the boundary; along y it is 0.
The data are a grid of spacing h / 10 (each row standing for a cell, so the half plane ends half a
spacing beyond the last row)."""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import norm

from skillgeo.geodesics.anchor import AnchorField, extrapolation


def _half_plane(spacing=0.01, h=0.1):
    x, y = np.meshgrid(np.arange(-1.0, spacing / 2, spacing), np.arange(-0.5, 0.5 + spacing / 2, spacing))
    X = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    centre = X.mean(axis=0)
    field = AnchorField(frames=None, table=jnp.asarray((X - centre).T), centre=jnp.asarray(centre),
                        spacing=jnp.asarray(spacing), width=jnp.asarray(h))
    return SimpleNamespace(samples=jnp.asarray(X)), field


def test_extrapolation_is_the_half_planes_mean_shift():
    with jax.enable_x64(True):
        model, field = _half_plane()
        h = float(field.width)
        sigma = h / np.sqrt(2.0)
        Q = jnp.asarray(np.eye(3)[:, :2])[None]  # the plane's exact frame
        for s in (-0.3, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3):
            got = float(extrapolation(model, field, jnp.asarray([[s, 0.1, 0.0]]), Q))
            a = -(s - 0.005) / sigma  # the grid's rows stand for cells: its half plane ends half a spacing out
            want = sigma * norm.pdf(a) / norm.cdf(a) / h
            assert abs(got - want) <= 2e-3 * (1 + want), (s, got, want)
        # far inside: no shift; on the boundary 0.564; one width out 1.32; far out ~ s / h
        assert float(extrapolation(model, field, jnp.asarray([[-0.5, 0.0, 0.0]]), Q)) < 0.01
        # off the plane (normal offset) the tangential shift is unchanged: it measures coverage, not distance
        on = float(extrapolation(model, field, jnp.asarray([[0.05, 0.0, 0.0]]), Q))
        off = float(extrapolation(model, field, jnp.asarray([[0.05, 0.0, 0.04]]), Q))
        np.testing.assert_allclose(off, on, rtol=1e-6)
        # the largest over several points
        many = float(extrapolation(model, field, jnp.asarray([[-0.5, 0, 0], [0.2, 0, 0], [0.0, 0, 0]]),
                                   jnp.repeat(Q, 3, axis=0)))
        np.testing.assert_allclose(many, float(extrapolation(model, field, jnp.asarray([[0.2, 0.0, 0.0]]), Q)))


def test_extrapolation_is_small_between_two_sparse_rows():
    """Between two demonstrations (two parallel rows of samples 4 widths apart) the nearest sample is
    2 widths away, yet the data lies on both sides: the shift is ~0, so interpolation is not flagged."""
    with jax.enable_x64(True):
        h = 0.1
        t = np.arange(-1.0, 1.0 + 1e-9, 0.01)
        X = np.concatenate([np.stack([t, np.full_like(t, y), 0 * t], axis=1) for y in (-0.2, 0.2)])
        centre = X.mean(axis=0)
        field = AnchorField(None, jnp.asarray((X - centre).T), jnp.asarray(centre), jnp.asarray(0.01), jnp.asarray(h))
        Q = jnp.asarray(np.eye(3)[:, :2])[None]
        mid = float(extrapolation(SimpleNamespace(samples=jnp.asarray(X)), field, jnp.asarray([[0.0, 0.0, 0.0]]), Q))
        out = float(extrapolation(SimpleNamespace(samples=jnp.asarray(X)), field, jnp.asarray([[0.0, 0.4, 0.0]]), Q))
        assert mid < 1e-6 and out > 1.5
