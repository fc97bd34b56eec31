"""Synchronized initial frames (`skillgeo.manifold.synchronize`, `FitOptions(init="synchronized")`).

References: the cylinder's analytic tangent frame (e_theta, e_z), and held-out principal angles to
it; nothing here is computed by skillgeo's own tangent code except the model under test."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skillgeo as sg
from analytic_manifolds import Cylinder
from skillgeo.manifold.synchronize import polar, synchronized_frames


def _cylinder_frames(th):
    return np.stack([np.stack([-np.sin(th), np.cos(th), 0 * th], 1), np.tile([0.0, 0.0, 1.0], (len(th), 1))], 2)


def _principal_angles_deg(Q, T):
    s = np.linalg.svd(np.einsum("nDa,nDb->nab", Q, T), compute_uv=False)
    return np.degrees(np.arccos(np.clip(s.min(1), -1.0, 1.0)))


def test_scrambled_gauges_are_synchronized_up_to_one_global_turn():
    """Frames of a 3/4 cylinder turned and reflected at random within their planes come back as
    T_k G for one G in O(2), to 1e-6, whatever the scrambling."""
    rng = np.random.default_rng(0)
    th = np.linspace(0.0, 1.5 * np.pi, 40)
    T = _cylinder_frames(th)
    R = np.linalg.qr(rng.normal(size=(40, 2, 2)))[0] * np.where(rng.random(40) < 0.5, -1.0, 1.0)[:, None, None]
    W = np.exp(-((th[:, None] - th[None]) / 0.3) ** 2)
    with jax.enable_x64(True):
        F = np.asarray(synchronized_frames(jnp.asarray(np.einsum("kDa,kab->kDb", T, R)), jnp.asarray(W)))
    np.testing.assert_allclose(np.einsum("kDa,kDb->kab", F, F), np.broadcast_to(np.eye(2), (40, 2, 2)), atol=1e-10)
    G = np.asarray(polar(jnp.asarray(np.einsum("kDa,kDb->ab", T, F))))
    np.testing.assert_allclose(F, np.einsum("kDa,ab->kDb", T, G), atol=1e-6)


def test_a_projected_global_frame_is_singular_somewhere_on_the_cylinder():
    """The docstring's reason: for any B [3, 2], P_T B loses rank at some theta in [0, 3 pi / 2]."""
    rng = np.random.default_rng(1)
    th = np.linspace(0.0, 1.5 * np.pi, 4001)
    T = _cylinder_frames(th)
    for _ in range(20):
        B = rng.normal(size=(3, 2))
        smin = np.linalg.svd(np.einsum("nDa,nFa,Fb->nDb", T, T, B), compute_uv=False)[:, -1]
        assert smin.min() < 2e-3 * np.linalg.norm(B)


@pytest.fixture(scope="module")
def cylinder_fits():
    M = Cylinder(0.75)
    X, _ = M.sample(np.random.default_rng(0), 600)
    E = sg.neighborhood_graph(X)
    with jax.enable_x64(True):
        fits = {init: sg.fit(X, E, dim=2, n_rbf=40, key=jax.random.key(0),
                             options=sg.FitOptions(init=init, min_frame_condition=0.0))
                for init in ("projected", "synchronized")}
    return M, X, fits


def test_synchronized_start_removes_the_interior_defect(cylinder_fits):
    """Held-out points at least one sample spacing inside the boundary: the largest principal angle
    to the true tangent plane is <= 5 deg with the synchronized start (issue 16's bar); the
    projected start leaves a defect above it on this seed (27.6 deg when written); both without the
    vortex rule (`FitOptions.min_frame_condition`), whose chart restart would fix the projected fit."""
    M, X, fits = cylinder_fits
    spacing = np.median(np.sort(np.linalg.norm(X[:, None] - X[None], axis=-1), axis=1)[:, 1])
    Xh, Uh = M.sample(np.random.default_rng(5), 2000, margin=spacing)
    T = _cylinder_frames(Uh[:, 0])
    worst = {}
    with jax.enable_x64(True):
        for init, m in fits.items():
            Q = np.asarray(jax.vmap(lambda x: sg.tangent_basis(m, x))(jnp.asarray(Xh)))
            worst[init] = _principal_angles_deg(Q, T).max()
    assert worst["synchronized"] <= 5.0, worst
    assert worst["projected"] > 5.0, worst
    assert np.argmin(np.asarray(fits["synchronized"].diagnostics.restart_errors)) == 0


def test_init_is_validated():
    X = np.random.default_rng(0).normal(size=(50, 3))
    with pytest.raises(ValueError, match="options.init"):
        sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=5, key=jax.random.key(0), options=sg.FitOptions(init="pca"))
