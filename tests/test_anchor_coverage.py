"""The certificate's coverage term (`anchor.data_excess`): a point outside the region the
neighbourhood graph covers is not vouched for by a small anchor residual.

References: a brute-force numpy evaluation of the distance to the union of balls B(x_i, rho_i)
(rho_i the longest graph edge at sample i, from the model's own edge list); the torus patch's
analytic surface for what an uncertified path really does."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from analytic_manifolds import TorusPatch
from scipy.spatial import cKDTree

import skillgeo as sg
from skillgeo import Status
from skillgeo.geodesics.anchor import anchor_field, anchor_residual, data_excess, off_manifold


def _reference_excess(X, edges, P):
    length = np.linalg.norm(X[edges[:, 0]] - X[edges[:, 1]], axis=1)
    rho = np.zeros(len(X))
    np.maximum.at(rho, edges[:, 0], length)
    np.maximum.at(rho, edges[:, 1], length)
    dist = np.linalg.norm(P[:, None, :] - X[None, :, :], axis=-1)
    return np.maximum((dist - rho[None]).min(axis=1), 0.0)


def test_excess_is_the_distance_to_the_union_of_edge_balls(cap_model):
    X, E = np.asarray(cap_model.samples), np.asarray(cap_model.edges)
    rng = np.random.default_rng(0)
    P = np.concatenate([X[:20], X[:20] + 0.05 * rng.normal(size=(20, 3)), 1.6 * X[:20], [[0.0, 0.0, -1.0]]])
    field = anchor_field(cap_model)
    got = np.asarray(data_excess(cap_model, field, jnp.asarray(P)))
    np.testing.assert_allclose(got, _reference_excess(X, E, P), rtol=1e-10, atol=1e-12)
    assert np.all(got[:20] == 0.0) and np.all(got[40:] > 0.0)  # at the samples / far beyond them


def test_off_manifold_is_the_larger_of_residual_and_excess(cap_model):
    field = anchor_field(cap_model)
    P = jnp.asarray(np.asarray(cap_model.samples[:5]) * np.array([[1.0], [1.02], [1.3], [1.6], [0.9]]))
    r = np.linalg.norm(np.asarray(anchor_residual(cap_model, field, P)), axis=1)
    e = np.asarray(data_excess(cap_model, field, P))
    for k in range(5):
        assert float(off_manifold(cap_model, field, P[k:k + 1])) == pytest.approx(max(r[k], e[k]), rel=1e-12, abs=1e-15)


def test_certificate_gradient_is_finite_at_a_sample(cap_model):
    field = anchor_field(cap_model)
    g = jax.grad(lambda p: off_manifold(cap_model, field, p[None]))(cap_model.samples[3])
    assert np.all(np.isfinite(np.asarray(g)))


@pytest.mark.slow
def test_paths_beyond_the_patch_are_not_certified():
    """The torus patch of the anchored-geodesic tests (its default fit): some geodesics between
    patch points cut beyond the patch's edge, 5 sample spacings from the data, where the residual
    stays small (<= 0.004) but the path is up to 0.013 off the true surface.  Every such path is
    OFF_MANIFOLD, and every SUCCESS lies inside the covered region and within 0.01 of the surface."""
    M = TorusPatch()
    X, _ = M.sample(np.random.default_rng(0), 800)
    model = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=40, key=jax.random.key(0))
    rng = np.random.default_rng(2)
    (A, _), (B, _) = M.sample(rng, 25), M.sample(rng, 25)
    g = sg.geodesic(model, A, B, n_points=30)
    st, path = np.asarray(g.status), np.asarray(g.path)
    excess = np.array([_reference_excess(X, np.asarray(model.edges), p).max() for p in path])
    off = M.distance_to_surface(path).max(axis=1)
    beyond = excess > 0.25 * np.median(cKDTree(X).query(X, k=2)[0][:, 1])  # the default manifold_tol
    assert beyond.any()  # the case this term is for
    assert np.all(st[beyond] == Status.OFF_MANIFOLD)
    ok = st == Status.SUCCESS
    assert np.all(excess[ok] == 0.0) and np.all(off[ok] <= 0.01)
