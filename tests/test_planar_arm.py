"""Tests for the skillgeo.robots.planar_arm package (paper section III, three-link arm).

References used here are independent of the solver's own parameterisation:
brute force scans the feasible curve by the *first joint angle* q1 (the solver
scans by the approach angle phi), and scipy SLSQP is run from many starts.
"""

import jax
import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings, strategies as st

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

from skillgeo.robots import planar_arm as pa  # noqa: E402
from skillgeo.robots.planar_arm import (  # noqa: E402
    PlanarArm, cost, fk, joint_positions, manifold_error, optimality_gap,
    reference_surface, sample_task_points, solve_redundancy, true_geodesic_length,
    true_geodesic_lengths,
)

ARM = PlanarArm()
L = np.array(ARM.lengths)


def _wrap(a):
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def brute_force_cost(x, M=400_001):
    """Min cost over a dense q1 grid of the feasible set (both q3 branches)."""
    l1, l2, l3 = ARM.lengths
    q1 = np.linspace(-np.pi, np.pi, M)
    d = np.asarray(x) - l1 * np.stack([np.cos(q1), np.sin(q1)], -1)
    c3 = ((d**2).sum(-1) - l2**2 - l3**2) / (2 * l2 * l3)
    ok = np.abs(c3) <= 1
    best = np.inf
    for sg in (1.0, -1.0):
        q3 = sg * np.arccos(np.clip(c3, -1, 1))
        q2 = _wrap(np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(l3 * np.sin(q3), l2 + l3 * np.cos(q3)) - q1)
        c = np.where(ok, cost(ARM, np.stack([q1, q2, q3], -1)), np.inf)
        best = min(best, c.min())
    return best


def slsqp_best_cost(x, n_starts=24, seed=0):
    rng = np.random.default_rng(seed)
    w = np.array(ARM.w)
    best = np.inf
    for s0 in rng.uniform(-np.pi, np.pi, (n_starts, 3)):
        r = scipy.optimize.minimize(
            lambda q: np.sum((w * q) ** 2), s0, method="SLSQP",
            constraints=[{"type": "eq", "fun": lambda q: np.asarray(fk(ARM, q)) - x}],
            options={"ftol": 1e-13, "maxiter": 300})
        if np.linalg.norm(np.asarray(fk(ARM, r.x)) - x) < 1e-8:
            best = min(best, float(cost(ARM, _wrap(r.x))))
    return best


# ----------------------------------------------------------------- kinematics
def test_fk_hand_checked():
    q = np.array([np.pi / 2, -np.pi / 2, 0.0])
    P = np.asarray(joint_positions(ARM, q))
    np.testing.assert_allclose(P, [[0, 0], [0, 1 / 3], [1 / 3, 1 / 3], [2 / 3, 1 / 3]], atol=1e-15)
    np.testing.assert_allclose(np.asarray(fk(ARM, q)), [2 / 3, 1 / 3], atol=1e-15)
    np.testing.assert_allclose(np.asarray(fk(ARM, np.zeros(3))), [1, 0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(fk(ARM, [np.pi, 0, 0])), [-1, 0], atol=1e-15)


def test_fk_grad_fd_jit_vmap():
    q = jnp.array([0.3, -0.7, 1.1])
    J = jax.jacfwd(lambda q: fk(ARM, q))(q)
    eps = 1e-6
    J_fd = np.stack([(np.asarray(fk(ARM, q + eps * e)) - np.asarray(fk(ARM, q - eps * e))) / (2 * eps)
                     for e in np.eye(3)], -1)
    np.testing.assert_allclose(np.asarray(J), J_fd, atol=1e-9)
    # analytic numpy Jacobian used by the solver agrees
    np.testing.assert_allclose(pa.kinematics_np(L, np.asarray(q)[None])[1][0], J_fd, atol=1e-9)
    qs = jnp.asarray(np.random.default_rng(0).uniform(-3, 3, (7, 3)))
    np.testing.assert_allclose(jax.jit(jax.vmap(lambda q: fk(ARM, q)))(qs), fk(ARM, qs), atol=1e-14)
    P = joint_positions(ARM, qs)
    assert P.shape == (7, 4, 2)
    np.testing.assert_allclose(P[:, -1], fk(ARM, qs), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=-1), np.broadcast_to(L, (7, 3)), atol=1e-14)
    assert jax.grad(lambda q: cost(ARM, q))(q).shape == (3,)


def test_bad_input():
    with pytest.raises(ValueError, match="q"):
        fk(ARM, np.zeros(4))
    with pytest.raises(ValueError, match="x"):
        solve_redundancy(ARM, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="reach"):
        solve_redundancy(ARM, np.array([[1.2, 0.0]]))
    with pytest.raises(ValueError, match="w"):
        PlanarArm(w=(1.0, 2.0))
    with pytest.raises(ValueError, match="lengths"):
        PlanarArm(lengths=(1.0, -1.0))


# ----------------------------------------------------------------- solver
def test_residual_and_brute_force_batch():
    rng = np.random.default_rng(1)
    r = np.concatenate([rng.uniform(0, 1, 300) ** 0.5, [0.0, 1e-9, 1e-4, 1 / 3, 0.999, 0.99999, 1.0]])
    th = np.concatenate([rng.uniform(0, np.pi, 300), [0.0, 0.3, 2.0, 0.0, 1.0, 3.1, 0.7]])
    x = np.stack([r * np.cos(th), r * np.sin(th)], -1)
    q = solve_redundancy(ARM, x)
    assert q.shape == (len(x), 3)
    assert np.all(q > -np.pi) and np.all(q <= np.pi)
    assert np.linalg.norm(np.asarray(fk(ARM, q)) - x, axis=-1).max() <= 1e-10
    c = cost(ARM, q)
    for i in list(range(0, 300, 30)) + list(range(300, len(x))):
        cb = brute_force_cost(x[i])
        assert c[i] <= cb + 1e-10, (x[i], c[i], cb)
        if r[i] < 0.999:  # near full stretch the q1 grid is too coarse to be close
            assert cb - c[i] < 1e-4  # grid reference is close, i.e. both find the same minimum


@settings(max_examples=6, deadline=None)
@given(r=st.floats(0.0, 0.995), th=st.floats(0.0, np.pi))
def test_global_vs_brute_force_and_slsqp(r, th):
    x = np.array([r * np.cos(th), r * np.sin(th)])
    q = solve_redundancy(ARM, x)
    assert np.linalg.norm(np.asarray(fk(ARM, q)) - x) <= 1e-10
    c = float(cost(ARM, q))
    assert c <= brute_force_cost(x, M=100_001) + 1e-10
    assert c <= slsqp_best_cost(x, n_starts=12) + 1e-9


def test_manifold_continuity():
    """q* is continuous on the closed half disc (|x| <= 0.98): bounded difference quotients."""
    g = pa.task_grid(ARM, 1.0 / 64, 0.98)  # also the geodesic cache
    G = g.graph.tocoo()
    ratio = G.data / np.linalg.norm(g.x[G.row] - g.x[G.col], axis=-1)
    assert ratio.max() < 30.0  # measured ~21, attained near (1/3, 0) where link 3 folds back
    # steepest spot, finer: quotient does not grow with resolution (no jump)
    xs = np.stack([np.linspace(0.32, 0.35, 601), np.zeros(601)], -1)
    for y in (0.0, 1e-3):
        xs[:, 1] = y
        q = solve_redundancy(ARM, xs)
        assert (np.linalg.norm(np.diff(q, axis=0), axis=-1) / 5e-5).max() < 30.0
    # x axis: tie-break by continuity from y > 0 (mirror symmetry q -> -q)
    xa = np.array([[0.5, 0.0], [-0.5, 0.0], [0.2, 0.0]])
    qa, qu = solve_redundancy(ARM, xa), solve_redundancy(ARM, xa + [0, 1e-6])
    assert np.abs(qa - qu).max() < 1e-4


def test_other_link_counts_fallback():
    arm = PlanarArm(lengths=(0.5, 0.3, 0.1, 0.1))
    x = np.array([[0.4, 0.3], [-0.2, 0.5]])
    q = solve_redundancy(arm, x, n_starts=6)
    assert q.shape == (2, 4)
    assert np.linalg.norm(np.asarray(fk(arm, q)) - x, axis=-1).max() < 1e-10
    arm3 = PlanarArm(lengths=(0.5, 0.3, 0.2))  # unequal 3-link: global path with inner hole
    q3 = solve_redundancy(arm3, x)
    assert np.linalg.norm(np.asarray(fk(arm3, q3)) - x, axis=-1).max() < 1e-10


# ----------------------------------------------------------------- data + metrics
def test_sampling_surface_metrics():
    x, q = sample_task_points(0, 100)
    assert x.shape == (100, 2) and q.shape == (100, 3)
    assert np.all(x[:, 1] >= 0) and np.all(np.linalg.norm(x, axis=-1) <= 0.98 + 1e-12)
    x2, _ = sample_task_points(jax.random.PRNGKey(0), 5)
    assert x2.shape == (5, 2)
    np.testing.assert_allclose(manifold_error(ARM, q), 0.0, atol=1e-8)
    np.testing.assert_allclose(optimality_gap(ARM, q), 0.0, atol=1e-8)
    qp = q + np.array([0.05, -0.05, 0.05])
    assert np.all(manifold_error(ARM, qp) > 0)
    assert np.all(optimality_gap(ARM, qp) > -1e-9)
    s = reference_surface(ARM, n_dense=400, seed=1)
    assert s.x.shape == (500, 2) and s.q.shape == (500, 3) and s.is_data.sum() == 100
    assert s.triangles.ndim == 2 and s.triangles.shape[1] == 3 and len(s.triangles) > 700
    e = np.linalg.norm(s.x[s.triangles] - s.x[np.roll(s.triangles, 1, 1)], axis=-1)
    assert e.max() < 0.2


# ----------------------------------------------------------------- geodesics
def _segment_image_length(xa, xb, n=4001):
    t = np.linspace(0, 1, n)[:, None]
    q = solve_redundancy(ARM, (1 - t) * xa + t * xb)
    return np.linalg.norm(np.diff(q, axis=0), axis=-1).sum()


def test_true_geodesic():
    x, q = sample_task_points(7, 12)
    qa, qb = q[:6], q[6:]
    L64, _ = true_geodesic_lengths(ARM, qa, qb, n_points=64)
    L128, res = true_geodesic_lengths(ARM, qa, qb, n_points=128)
    assert np.max(np.abs(L64 - L128) / L128) < 1e-4
    for i, r in enumerate(res):
        chord = np.linalg.norm(qa[i] - qb[i])
        assert chord - 1e-12 <= r.length <= _segment_image_length(x[i], x[6 + i]) + 1e-9
        np.testing.assert_allclose(r.q_path, solve_redundancy(ARM, r.x_path), atol=1e-9)  # on q*
        assert np.all(r.x_path[:, 1] >= 0) and r.x_path.shape == (128, 2)
    # very fine reference from a different initialisation (straight task segment)
    ref = true_geodesic_length(ARM, qa[0], qb[0], n_points=512, init="straight")
    assert abs(res[0].length - ref.length) / ref.length < 5e-5


def test_true_geodesic_rim_and_axis():
    """Paths that ride the |x| = R rim (rotation about the base is cheap) and the x axis."""
    for a, b in [((-0.97, 0.1), (0.97, 0.1)), ((0.6, 0.0), (0.1, 0.0))]:
        qa, qb = solve_redundancy(ARM, np.array([a, b]))
        r1 = true_geodesic_length(ARM, qa, qb, n_points=128)
        r2 = true_geodesic_length(ARM, qa, qb, n_points=128, init="straight")
        r4 = true_geodesic_length(ARM, qa, qb, n_points=256)
        assert abs(r1.length - r2.length) < 1e-6
        assert abs(r1.length - r4.length) / r4.length < 2e-5
        assert r1.length <= _segment_image_length(np.array(a), np.array(b))
    with pytest.raises(ValueError, match="manifold"):
        true_geodesic_length(ARM, qa + 0.1, qb)
