"""LSML fit against analytic tangent spaces (plane, cylinder, spherical cap, swiss roll)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import subspace_angles

import skillgeo as sg
from skillgeo.manifold import lsml
from skillgeo.manifold.lsml import FitOptions, eps_step, theta_step


def _angles_deg(model, X, T_true):
    """Largest principal angle (deg) between learnt and true tangent planes at each point."""
    Q = np.asarray(jax.vmap(sg.tangent_basis, in_axes=(None, 0))(model, jnp.asarray(X)))
    return np.array([np.degrees(subspace_angles(q, t).max()) for q, t in zip(Q, T_true)])


def test_plane_exact():
    rng = np.random.default_rng(0)
    A = np.linalg.qr(rng.normal(size=(3, 2)))[0]
    X = rng.uniform(-1, 1, (200, 2)) @ A.T + np.array([0.3, -0.2, 0.5])
    m = sg.fit(X, sg.neighborhood_graph(X), 2, 5, key=jax.random.key(0))
    Xt = rng.uniform(-1, 1, (50, 2)) @ A.T
    ang = _angles_deg(m, Xt, [A] * 50)
    assert ang.max() < 1e-4  # degrees
    assert float(m.diagnostics.residual) < 1e-4  # only the eps ridge shrinkage remains


def test_cylinder():
    rng = np.random.default_rng(2)
    a = rng.uniform(0, np.pi, 400)
    z = rng.uniform(0, 2, 400)
    X = np.stack([np.cos(a), np.sin(a), z], 1)
    m = sg.fit(X, sg.neighborhood_graph(X), 2, 20, key=jax.random.key(1))
    at = rng.uniform(0.1, np.pi - 0.1, 100)
    Xt = np.stack([np.cos(at), np.sin(at), rng.uniform(0.1, 1.9, 100)], 1)
    T = [np.array([[-np.sin(t), 0], [np.cos(t), 0], [0, 1]]) for t in at]
    ang = _angles_deg(m, Xt, T)
    assert np.median(ang) <= 1.0 and np.percentile(ang, 95) <= 3.0


def test_spherical_cap(cap_model, cap_data):
    _, Xt = cap_data
    T = [np.linalg.svd(np.eye(3) - np.outer(x, x))[0][:, :2] for x in Xt]
    ang = _angles_deg(cap_model, Xt, T)
    print(f"cap tangent error: median {np.median(ang):.3f} deg, p95 {np.percentile(ang, 95):.3f} deg")
    assert np.median(ang) <= 1.0
    assert np.percentile(ang, 95) <= 3.0


def test_swiss_roll(roll_model, roll_data):
    _, (Xt, tt, _) = roll_data
    a = np.stack([np.cos(tt) - tt * np.sin(tt), 0 * tt, np.sin(tt) + tt * np.cos(tt)], 1)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    T = [np.stack([ai, [0.0, 1.0, 0.0]], 1) for ai in a]
    ang = _angles_deg(roll_model, Xt, T)
    assert np.median(ang) <= 1.0 and np.percentile(ang, 95) <= 3.0


def test_eps_step_matches_scipy_lstsq(cap_model, cap_data):
    """The eps-step is a ridge least-squares problem: compare with scipy.linalg.lstsq."""
    from scipy.linalg import lstsq

    X, _ = cap_data
    rng = np.random.default_rng(3)
    i, j = rng.integers(0, len(X), (2, 30))
    mid = 0.5 * (X[i] + X[j])
    Phi = jax.vmap(lambda x: sg.manifold.model.features(cap_model, x))(jnp.asarray(mid))
    Delta = jnp.asarray(X[j] - X[i])
    lam = 1e-3
    eps = np.asarray(eps_step(cap_model.theta, Phi, Delta, lam))
    for k in range(30):
        H = np.asarray(sg.tangent(cap_model, jnp.asarray(mid[k])))
        A = np.vstack([H, np.sqrt(lam) * np.eye(2)])
        b = np.concatenate([X[j[k]] - X[i[k]], np.zeros(2)])
        np.testing.assert_allclose(eps[k], lstsq(A, b)[0], rtol=1e-8, atol=1e-10)


def test_theta_step_matches_scipy_lstsq():
    """The theta-step normal equations against a dense scipy least-squares solve."""
    from scipy.linalg import lstsq

    rng = np.random.default_rng(4)
    E, f, d, D = 40, 5, 2, 3
    Phi, eps, Delta = rng.normal(size=(E, f)), rng.normal(size=(E, d)), rng.normal(size=(E, D))
    R = rng.normal(size=(f * d, f * d))
    reg = R @ R.T * 0.1
    theta = np.asarray(theta_step(jnp.asarray(eps), jnp.asarray(Phi), jnp.asarray(Delta), jnp.asarray(reg)))
    Z = (Phi[:, :, None] * eps[:, None, :]).reshape(E, f * d)
    L = np.linalg.cholesky(reg)
    A = np.vstack([Z, L.T])
    for r in range(D):
        sol = lstsq(A, np.concatenate([Delta[:, r], np.zeros(f * d)]))[0]
        np.testing.assert_allclose(theta[:, r, :].ravel(), sol, rtol=1e-7, atol=1e-9)


def _lsml_objective_np(model, opts):
    """The LSML objective of lsml's docstring at the fitted Theta, in numpy (an independent
    implementation: the alignment term summed edge by edge, not through the Kronecker form),
    with eps at its exact minimiser for that Theta (the last half-step of every alternation)."""
    X, E = np.asarray(model.samples), np.asarray(model.edges)
    c, w, th = np.asarray(model.centres), float(model.width), np.asarray(model.theta)

    def H(x):  # [n, D] -> [n, D, d], normalised RBFs
        lg = -0.5 * np.sum((x[:, None, :] - c[None]) ** 2, axis=-1) / w**2
        phi = np.exp(lg - lg.max(axis=1, keepdims=True))
        return np.einsum("nk,kDd->nDd", phi / phi.sum(axis=1, keepdims=True), th)

    xi, xj = X[E[:, 0]], X[E[:, 1]]
    Delta = xj - xi
    s2 = np.mean(np.sum(Delta**2, axis=1))
    Hm = H(0.5 * (xi + xj))
    d = th.shape[2]
    eps = np.stack([np.linalg.solve(h.T @ h + opts.lam_eps * np.eye(d), h.T @ b) for h, b in zip(Hm, Delta)])
    data = np.sum((np.einsum("eDd,ed->eD", Hm, eps) - Delta) ** 2)
    return (data + opts.lam_eps * np.sum(eps**2) + opts.lam_align * s2 * np.sum((H(xi) - H(xj)) ** 2)
            + opts.lam_theta * s2 * np.sum(th**2)), data, np.sum(Delta**2)


def test_alternation_decreases_objective(cap_data):
    """objective_history is the full LSML objective (data + all three regularisers) and every
    alternation (two exact block minimisations) does not raise it.  Regularisers 100x the
    defaults so that they carry weight in L (about a third of it here)."""
    X, _ = cap_data
    opts = FitOptions(lam_eps=0.1, lam_align=0.1, lam_theta=1e-3, tol=0.0, max_iter=30)
    m = sg.fit(X[:200], sg.neighborhood_graph(X[:200]), 2, 10, key=jax.random.key(5), restarts=2, options=opts)
    dg = m.diagnostics
    L, rel = np.asarray(dg.objective_history), np.asarray(dg.err_history)
    assert int(dg.n_iter) == 30 and L.shape == (30,) and np.all(np.isfinite(L)) and np.all(np.isfinite(rel))
    assert dg.restart_errors.shape == (2,)
    # non-increasing up to float64 rounding of L: a rise of more than 1e-12 relative fails
    rises = np.diff(L) / L[1:]
    assert np.all(rises <= 1e-12), f"objective rose by {rises.max():.3g} (relative) at alternation {rises.argmax() + 1}"
    assert L[-1] < 0.9 * L[0]  # and it did move
    # the kept restart is the one of lowest final objective, and its history ends at that value
    assert L[-1] == float(np.min(dg.restart_errors))
    # it is the documented objective, recomputed independently at the fitted model
    L_np, data_np, total = _lsml_objective_np(m, opts)
    np.testing.assert_allclose(L[-1], L_np, rtol=1e-9)
    np.testing.assert_allclose(rel[-1], data_np / total, rtol=1e-9)
    assert L_np > 1.2 * data_np  # the regularisers are a real part of what is checked


def test_same_key_same_model(cap_data):
    X, _ = cap_data
    E = sg.neighborhood_graph(X[:150])
    a = sg.fit(X[:150], E, 2, 8, key=jax.random.key(7), restarts=2)
    b = sg.fit(X[:150], E, 2, 8, key=jax.random.key(7), restarts=2)
    np.testing.assert_array_equal(np.asarray(a.theta), np.asarray(b.theta))
    np.testing.assert_array_equal(np.asarray(a.centres), np.asarray(b.centres))


def test_tangent_no_recompile_and_vmap(cap_model):
    """The kernels are un-jitted; under the caller's jit a new point or a new model of the same
    shapes reuses the compiled program (the model's arrays are traced data, only `normalized`
    and `max_hops` are static)."""
    traces = []

    @jax.jit
    def H(model, x):
        traces.append(1)  # runs once per trace, i.e. once per compiled program
        return sg.tangent(model, x)

    x = jnp.array([0.1, 0.2, 0.97])
    H0 = H(cap_model, x)
    H(cap_model, x + 0.01)
    other = dataclasses.replace(cap_model, theta=2.0 * cap_model.theta, centres=cap_model.centres + 0.01)
    H1 = H(other, x)
    assert len(traces) == 1
    assert not np.allclose(np.asarray(H1), np.asarray(H0))  # the new model's values were used
    H(dataclasses.replace(cap_model, max_hops=cap_model.max_hops + 1), x)
    assert len(traces) == 2  # same shapes, but a static field is part of the program
    Hs = jax.vmap(sg.tangent, in_axes=(None, 0))(cap_model, jnp.stack([x, x]))
    assert Hs.shape == (2, 3, 2)
    P = sg.projector(cap_model, x)
    np.testing.assert_allclose(P @ P, P, atol=1e-10)
    np.testing.assert_allclose(P, P.T, atol=1e-12)


def test_similar_graphs_share_one_fit_program(cap_data, monkeypatch):
    """fit pads the edge arrays to a multiple of 512: two graphs with different edge counts hand
    `als_restarts` (the jitted program) identical shapes, so the second fit compiles nothing."""
    X, _ = cap_data
    seen = []
    original = lsml.als_restarts

    def spy(*args):
        seen.append(tuple((np.shape(a), getattr(a, "dtype", type(a))) for a in args))
        return original(*args)

    monkeypatch.setattr(lsml, "als_restarts", spy)
    n_edges = []
    for n in (150, 170):
        E = sg.neighborhood_graph(X[:n])
        n_edges.append(len(E))
        sg.fit(X[:n], E, 2, 6, key=jax.random.key(0), restarts=2, options=FitOptions(max_iter=3))
    padded = -(-n_edges[0] // 512) * 512
    assert n_edges[0] != n_edges[1] and -(-n_edges[1] // 512) * 512 == padded  # (801, 841 edges)
    assert len(seen) == 2 and seen[0] == seen[1]
    assert seen[0][1][0] == (padded, 6)  # Phi [E padded, f]


def test_tangent_gradient_matches_finite_differences(cap_model):
    x = jnp.array([0.2, -0.1, 0.9])
    v = jnp.array([0.3, 0.5, -0.2])
    for fn in (sg.tangent, sg.projector):
        jvp = jax.jvp(lambda y: fn(cap_model, y), (x,), (v,))[1]
        h = 1e-6
        fd = (fn(cap_model, x + h * v) - fn(cap_model, x - h * v)) / (2 * h)
        np.testing.assert_allclose(np.asarray(jvp), np.asarray(fd), rtol=1e-5, atol=1e-7)
    g = jax.grad(lambda y: jnp.sum(sg.tangent(cap_model, y) ** 2))(x)
    assert np.all(np.isfinite(np.asarray(g)))
    # NaN-safe at an RBF centre
    g0 = jax.grad(lambda y: jnp.sum(sg.tangent(cap_model, y)))(cap_model.centres[0])
    assert np.all(np.isfinite(np.asarray(g0)))


def test_bad_input_errors():
    X = np.random.default_rng(0).normal(size=(20, 3))
    E = sg.neighborhood_graph(X)
    k = jax.random.key(0)
    with pytest.raises(ValueError, match="dim"):
        sg.fit(X, E, 3, 5, key=k)
    with pytest.raises(ValueError, match="n_rbf"):
        sg.fit(X, E, 2, 21, key=k)
    with pytest.raises(ValueError, match="X"):
        sg.fit(np.where(np.eye(20, 3) > 0, np.nan, X), E, 2, 5, key=k)
    with pytest.raises(ValueError, match="X"):
        sg.fit(X[0], E, 2, 5, key=k)
    with pytest.raises(ValueError, match="edges"):
        sg.fit(X, E[:, :1], 2, 5, key=k)
    with pytest.raises(ValueError, match="edges"):
        sg.fit(X, E + 100, 2, 5, key=k)


def test_save_load_roundtrip(tmp_path, cap_model):
    p = sg.save(tmp_path / "m.npz", cap_model)
    m2 = sg.load(p)
    x = jnp.array([0.1, 0.2, 0.97])
    np.testing.assert_array_equal(np.asarray(sg.tangent(m2, x)), np.asarray(sg.tangent(cap_model, x)))
    np.testing.assert_array_equal(np.asarray(m2.pred), np.asarray(cap_model.pred))
    assert m2.max_hops == cap_model.max_hops
    np.testing.assert_array_equal(np.asarray(m2.diagnostics.objective_history),
                                  np.asarray(cap_model.diagnostics.objective_history))
    np.testing.assert_array_equal(np.asarray(m2.diagnostics.restart_frame_condition),
                                  np.asarray(cap_model.diagnostics.restart_frame_condition))
    # a version-1 file written before objective_history was recorded still loads (NaN history)
    np.testing.assert_array_equal(np.asarray(m2.diagnostics.centre_residuals),
                                  np.asarray(cap_model.diagnostics.centre_residuals))
    # a version-1 file written before objective_history / centre_residuals were recorded still loads (NaN)
    data = dict(np.load(p))
    del data["diag_objective_history"], data["diag_centre_residuals"], data["diag_heldout_history"]
    del data["diag_frame_condition"], data["diag_restart_frame_condition"]
    older = tmp_path / "older.npz"
    np.savez(older, **data)
    m3 = sg.load(older)
    assert np.all(np.isnan(np.asarray(m3.diagnostics.objective_history)))
    assert m3.diagnostics.objective_history.shape == cap_model.diagnostics.err_history.shape
    assert np.all(np.isnan(np.asarray(m3.diagnostics.centre_residuals)))
    assert m3.diagnostics.centre_residuals.shape == cap_model.theta.shape[:1]
    assert np.all(np.isnan(np.asarray(m3.diagnostics.heldout_history)))
    assert m3.diagnostics.heldout_history.shape == cap_model.diagnostics.err_history.shape
    assert np.all(np.isnan(np.asarray(m3.diagnostics.frame_condition)))
    assert m3.diagnostics.frame_condition.shape == cap_model.theta.shape[:1]
    assert np.all(np.isnan(np.asarray(m3.diagnostics.restart_frame_condition)))
    assert m3.diagnostics.restart_frame_condition.shape == cap_model.diagnostics.restart_errors.shape
    assert m3.diagnostics.kept_restart == -1 and 0 <= m2.diagnostics.kept_restart < len(m2.diagnostics.restart_errors)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="not a readable"):
        sg.load(bad)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a skillgeo model"):
        sg.load(foreign)
    data = dict(np.load(p))
    data["version"] = np.asarray(99)
    newer = tmp_path / "newer.npz"
    np.savez(newer, **data)
    with pytest.raises(ValueError, match="version 99"):
        sg.load(newer)
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(p.read_bytes()[:200])
    with pytest.raises(ValueError):
        sg.load(trunc)
