"""`TaskSpaceConstrained`: constraints h(q) >= 0 on a path, on the learnt manifold.

Reference: on the unit sphere, the shortest path between two points around a forbidden spherical
cap of angular radius alpha (a ball of chord radius r about a point c0 of the sphere, alpha =
2 asin(r / 2)) is tangent arc - small-circle arc - tangent arc; with rho the angular distances of
the endpoints from c0 and phi their azimuth difference about c0, its length is
2 t + sin(alpha) (phi - 2 beta),  cos t = cos rho / cos alpha,  cos beta = tan alpha / tan rho.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skillgeo as sg
from skillgeo.geodesics.task_space import TaskSpaceConstrained, halving_sum, task_space_path
from skillgeo.status import Status


def ball(q, c):
    """[1] h = ||q - c[:3]|| - c[3]: outside the ball."""
    return jnp.atleast_1d(jnp.sqrt(jnp.sum((q - c[:3]) ** 2)) - c[3])


def cap_detour_length(rho, phi, r):
    alpha = 2 * np.arcsin(r / 2)
    t = np.arccos(np.cos(rho) / np.cos(alpha))
    beta = np.arccos(np.tan(alpha) / np.tan(rho))
    return 2 * t + np.sin(alpha) * (phi - 2 * beta)


RHO = 0.8
A = np.array([np.sin(RHO), 0.0, np.cos(RHO)])
B = np.array([-np.sin(RHO), 0.0, np.cos(RHO)])


@pytest.fixture(scope="module")
def run(cap_model):
    g = sg.geodesic(cap_model, A, B, n_points=30)
    assert int(g.status) == Status.SUCCESS
    return g, jax.jit(task_space_path)


def bent(path, amount=0.1):
    """The start bent sideways (+y) by amount * sin(pi s) and put back on the sphere: the geodesic runs
    through the ball's centre, a saddle of the detour problem from which a local solver may end at
    any stationary point (skillgeo.skill.plan starts from such bent paths for this reason)."""
    p = np.asarray(path)
    s = np.linspace(0.0, 1.0, len(p))
    q = p + amount * np.sin(np.pi * s)[:, None] * np.array([0.0, 1.0, 0.0])
    return jnp.asarray(q / np.linalg.norm(q, axis=1, keepdims=True))


@pytest.mark.parametrize("r", [0.3, 0.5])
@pytest.mark.parametrize("amount", [0.1, 0.0])  # 0: the geodesic through the ball's centre, a saddle
def test_detour_around_a_cap_matches_the_analytic_shortest_path(cap_model, run, r, amount):
    g, f = run
    solver = TaskSpaceConstrained(ball)
    res = f(cap_model, bent(g.path, amount) if amount else g.path, solver, jnp.array([0.0, 0.0, 1.0, r]))
    assert int(res.status) == Status.SUCCESS, sg.explain(res.status)
    # a KKT point, reached in a bounded number of SQP iterations (measured 7-14 over the three rounds;
    # optimality 2e-5 to 5e-5, where the first-order solver this replaced rested at 1.3e-2 to 2.1e-2)
    assert float(res.optimality) <= 1e-3 and int(res.iterations) <= 60, (float(res.optimality), int(res.iterations))
    p = np.asarray(res.path)
    dist = np.linalg.norm(p - [0, 0, 1], axis=1)
    assert dist.min() >= r - 1e-9 and float(res.min_constraint) >= 0
    assert np.abs(np.linalg.norm(p, axis=1) - 1).max() < 0.01  # on the sphere
    # the QP holds the rows at h = skin: the shortest path around the cap of chord radius r + skin
    # (measured within 2.2e-4 relative, the learnt sphere's own error; truth from geometry)
    ref = cap_detour_length(RHO, np.pi, r + solver.skin)
    L = float(res.length)
    assert abs(L - ref) <= 1e-3 * ref, (L, ref)
    assert float(res.off_manifold) <= 0.01


def test_a_constraint_violated_at_an_endpoint_is_reported(cap_model, run):
    g, f = run
    res = f(cap_model, g.path, TaskSpaceConstrained(ball), jnp.array([*A, 0.2]))
    assert int(res.status) == Status.CONSTRAINT_VIOLATED and not bool(res.converged)
    assert float(res.min_constraint) < 0


def test_a_nan_constraint_is_non_finite(cap_model, run):
    g, f = run
    res = f(cap_model, g.path, TaskSpaceConstrained(ball), jnp.array([0.0, 0.0, 1.0, jnp.nan]))
    assert int(res.status) == Status.NON_FINITE and not bool(res.converged)


def test_batched_equals_single(cap_model, run):
    g, f = run
    cs = jnp.array([[0.0, 0.0, 1.0, 0.3], [0.0, 0.1, 0.995, 0.25]])
    batched = jax.jit(jax.vmap(task_space_path, in_axes=(None, None, None, 0)))(cap_model, g.path, TaskSpaceConstrained(ball), cs)
    for k in range(2):
        one = f(cap_model, g.path, TaskSpaceConstrained(ball), cs[k])
        np.testing.assert_allclose(np.asarray(batched.path[k]), np.asarray(one.path), atol=1e-10)
        assert int(batched.status[k]) == int(one.status)


def test_a_stalled_length_is_rest_and_success_still_needs_optimality(cap_model, run):
    """The length-stall rule (`STALL_TOL` for `STALL_ITERS` steps, on a feasible path) stops the solver
    but certifies nothing by itself: `finish` gives SUCCESS to the converged detour and STALLED to the
    bent start (not first-order optimal), both marked as stalled with a QP step far above tol."""
    from skillgeo.geodesics.task_space import STALL_ITERS

    g, f = run
    c = jnp.array([0.0, 0.0, 1.0, 0.3])
    ts = TaskSpaceConstrained(ball).anchored(cap_model)
    done = f(cap_model, bent(g.path), ts, c)
    assert int(done.status) == Status.SUCCESS
    init, finish = jax.jit(ts.init), jax.jit(ts.finish)  # one program each instead of eager ops
    for path, want in ((done.path, Status.SUCCESS), (bent(g.path, 0.4), Status.STALLED)):
        s = init(cap_model, path, c)
        assert float(s.worst) >= 0
        s = s._replace(change=jnp.asarray(1.0), stall=jnp.asarray(STALL_ITERS))
        assert bool(ts.at_rest(s)) and bool(ts.terminate(cap_model, s._replace(it=jnp.asarray(1)), c))
        assert not bool(ts.at_rest(s._replace(stall=jnp.asarray(STALL_ITERS - 1))))
        assert not bool(ts.at_rest(s._replace(worst=jnp.asarray(-ts.skin))))  # infeasible: never at rest by the stall
        assert int(finish(cap_model, s, c).status) == want


def _dense_qp_reference(p, Q, rows, lam0, mu, rho, rounds, newton):
    """The QP step of the module docstring written densely in numpy: K and g of the discrete energy,
    U from the documented row layout, `rounds` multiplier updates of `newton` semi-smooth Newton
    steps each (the fixed schedule, no early exit)."""
    p, Q = np.asarray(p), np.asarray(Q)
    n, D = p.shape
    d, m = Q.shape[-1], n - 2
    Qi = Q[1:-1]
    g = np.concatenate([2.0 * Qi[i].T @ (2 * p[i + 1] - p[i] - p[i + 2]) for i in range(m)])
    K = np.zeros((m * d, m * d))
    for i in range(m):
        K[i * d:(i + 1) * d, i * d:(i + 1) * d] = (4.0 + mu) * np.eye(d)
        if i + 1 < m:
            K[i * d:(i + 1) * d, (i + 1) * d:(i + 2) * d] = -2.0 * Qi[i].T @ Qi[i + 1]
            K[(i + 1) * d:(i + 2) * d, i * d:(i + 1) * d] = -2.0 * Qi[i + 1].T @ Qi[i]
    UL, UR, c, use = (np.asarray(a) for a in (rows.UL, rows.UR, rows.c, rows.use))
    R, Kc = c.shape
    U = np.zeros((R, Kc, m * d))
    for r in range(R):
        if r < m:  # interior point r's own rows
            U[r, :, r * d:(r + 1) * d] = UL[r]
        else:  # the midpoint of segment j: left end interior point j - 1, right end interior point j
            j = r - m
            if j >= 1:
                U[r, :, (j - 1) * d:j * d] = UL[r]
            if j <= m - 1:
                U[r, :, j * d:(j + 1) * d] = UR[r]
    U, c, use = U.reshape(R * Kc, m * d), c.reshape(-1), use.reshape(-1)
    lam, t = np.where(use, np.asarray(lam0).reshape(-1), 0.0), np.zeros(m * d)
    for _ in range(rounds):
        for _ in range(newton):
            act = use & (lam - rho * (c + U @ t) > 0)
            Ua = U[act]
            t = np.linalg.solve(K + rho * Ua.T @ Ua, -g + Ua.T @ (lam[act] - rho * c[act]))
        lam = np.where(use, np.maximum(lam - rho * (c + U @ t), 0.0), 0.0)
    return t.reshape(m, d), lam.reshape(R, Kc)


@pytest.mark.parametrize("r", [0.3, 0.5])
def test_qp_step_equals_the_dense_fixed_schedule(cap_model, run, r):
    """`qp_step` (which skips Newton steps that would repeat the last one and stops at a fixed point)
    gives the dense numpy QP of the documented schedule, QP_ROUNDS x QP_NEWTON steps, at a path
    through a ball (active rows) and with multipliers warm-started or not."""
    from skillgeo.geodesics.path import frames
    from skillgeo.geodesics import task_space as ts_mod

    g, _ = run
    solver = TaskSpaceConstrained(ball).anchored(cap_model)
    data = jnp.asarray([0.0, 0.0, 1.0, r])
    p = bent(g.path, 0.05)
    Q = frames(cap_model, p)
    rows = solver.linearise(p, Q, data)
    assert int(jnp.sum(rows.c < 0)) > 0  # rows violated: the QP has active constraints
    rho = ts_mod.RHO * 4.0
    for lam0 in (jnp.zeros_like(rows.c), jnp.full_like(rows.c, 0.5)):
        t, lam = jax.jit(solver.qp_step)(p, Q, rows, lam0, 1e-3)
        t_ref, lam_ref = _dense_qp_reference(p, Q, rows, lam0, 1e-3, rho, ts_mod.QP_ROUNDS, ts_mod.QP_NEWTON)
        np.testing.assert_allclose(np.asarray(t), t_ref, rtol=0, atol=1e-10 * max(1.0, np.abs(t_ref).max()))
        np.testing.assert_allclose(np.asarray(lam), lam_ref, rtol=0, atol=1e-9 * max(1.0, np.abs(lam_ref).max()))
        assert np.abs(t_ref).max() > 1e-3  # a real step, not zeros on both sides


@pytest.mark.parametrize("shape,axis", [((1, 3), 0), ((7, 4, 3), 1), ((5, 8, 4, 4), 1), ((3, 2, 12, 4), 2), ((6, 33), 1)])
def test_halving_sum_is_the_sum_over_the_axis(shape, axis):
    x = np.random.default_rng(sum(shape)).standard_normal(shape)
    np.testing.assert_allclose(np.asarray(halving_sum(jnp.asarray(x), axis)), x.sum(axis), rtol=1e-12, atol=1e-12)
