"""`kkt_optimality`: first-order (KKT) optimality of a discrete path under h(q) >= 0, and the
constrained solvers' use of it (SUCCESS only at approximate optimality, STALLED otherwise).

References: on the plane z = 0 of R^3 (frames e1, e2) the shortest path from (-2, 0) to (2, 0) around
the disc of radius 1 about the origin is tangent line - arc - tangent line (tangent points at polar
angles 120 and 60 degrees, length 2 sqrt(3) + pi / 3); the multipliers of the reference measure come
from scipy's NNLS, the preconditioning from the closed-form Green's function written out below.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import nnls

import skillgeo as sg
from skillgeo.geodesics.optimality import first_order_optimality, kkt_optimality

N = 41
Q_PLANE = np.broadcast_to(np.eye(3)[:, :2], (N, 3, 2))  # tangent frames of the plane z = 0


def disc_detour(R, n=N):
    """n points equally spaced in arc length on tangent - arc - tangent around the disc of radius R
    about the origin from (-2, 0, 0) to (2, 0, 0) (R < 2)."""
    th = np.arccos(R / 2.0)  # the tangent points at polar angles pi - th and th
    t1 = R * np.array([np.cos(np.pi - th), np.sin(np.pi - th)])
    a, b = np.array([-2.0, 0.0]), np.array([2.0, 0.0])
    lt = np.linalg.norm(t1 - a)
    arc = R * (np.pi - 2 * th)
    s = np.linspace(0.0, 2 * lt + arc, n)
    out = np.empty((n, 3))
    for k, sk in enumerate(s):
        if sk <= lt:
            p = a + (t1 - a) * sk / lt
        elif sk <= lt + arc:
            phi = np.pi - th - (sk - lt) / R
            p = R * np.array([np.cos(phi), np.sin(phi)])
        else:
            t2 = np.array([R * np.cos(th), R * np.sin(th)])
            p = t2 + (b - t2) * (sk - lt - arc) / lt
        out[k] = [p[0], p[1], 0.0]
    return out, 2 * lt + arc


def disc_rows(path, R):
    """(h [n-2, 1], A [n-2, 1, 2]): h = ||q|| - R at the interior points, its gradient in the plane."""
    q = path[1:-1]
    r = np.linalg.norm(q, axis=1)
    return (r - R)[:, None], (q[:, :2] / r[:, None])[:, None, :]


def reference(path, Q, h, A, band):
    """The measure with NNLS multipliers (float64 numpy): the chord gradient 2 s P (u_{i-1} - u_i),
    its residual over the rows with h < band, the Sobolev inverse, max point norm / length."""
    d = np.diff(path, axis=0)
    seg = np.linalg.norm(d, axis=1)
    u = d / seg[:, None]
    L = seg.sum()
    s = L / (len(path) - 1)
    Qi = Q[1:-1]
    t = np.einsum("kDd,kD->kd", Qi, 2 * s * (u[:-1] - u[1:]))
    res = []
    for ti, hi, Ai in zip(t, h, A):
        act = hi < band
        if act.any():
            lam, _ = nnls(Ai[act].T, ti)
            res.append(ti - Ai[act].T @ lam)
        else:
            res.append(ti)
    v = np.einsum("kDd,kd->kD", Qi, np.array(res))
    m = len(path) - 2
    i = np.arange(1, m + 1)
    Linv = np.minimum(i[:, None], i[None]) * (m + 1 - np.maximum(i[:, None], i[None])) / (2.0 * (m + 1))
    w = np.einsum("kDd,kd->kD", Qi, np.einsum("kDd,kD->kd", Qi, Linv @ v))
    return np.max(np.linalg.norm(w, axis=1)) / L


def measure(path, h, A, band, Q=Q_PLANE):
    return float(kkt_optimality(jnp.asarray(path), jnp.asarray(Q), jnp.asarray(h), jnp.asarray(A), band))


def test_straight_and_bent_paths_on_a_plane():
    s = np.linspace(0.0, 1.0, N)
    straight = np.stack([4 * s - 2, 0 * s, 0 * s], axis=1)
    bent = straight + np.stack([0 * s, 0.3 * np.sin(np.pi * s), 0 * s], axis=1)
    none_h, none_A = np.full((N - 2, 1), np.inf), np.zeros((N - 2, 1, 2))
    assert measure(straight, none_h, none_A, 0.1) < 1e-12
    mb = measure(bent, none_h, none_A, 0.1)
    assert mb > 0.05
    np.testing.assert_allclose(mb, reference(bent, Q_PLANE, none_h, none_A, 0.1), rtol=1e-6)
    # with no row in the band it is the unconstrained measure up to the spacing (the chord gradient)
    np.testing.assert_allclose(mb, float(first_order_optimality(jnp.asarray(bent), jnp.asarray(Q_PLANE))), rtol=1e-2)
    # an out-of-plane component of the gradient does not count (frames e1, e2)
    lifted = bent + np.stack([0 * s, 0 * s, 0.2 * np.sin(2 * np.pi * s)], axis=1)
    assert abs(measure(lifted, none_h, none_A, 0.1) - mb) < 0.2 * mb


def test_tight_wrap_around_a_disc_is_kkt_and_a_held_off_one_is_not():
    R = 1.0
    tight, L = disc_detour(R)
    np.testing.assert_allclose(np.sum(np.linalg.norm(np.diff(tight, axis=0), axis=1)), 2 * np.sqrt(3) + np.pi / 3,
                               rtol=2e-3)  # the chords of the analytic path
    h, A = disc_rows(tight, R)
    m_tight = measure(tight, h, A, 0.05)
    np.testing.assert_allclose(m_tight, reference(tight, Q_PLANE, h, A, 0.05), rtol=1e-4, atol=1e-7)
    assert m_tight < 5e-3
    # without the constraint the same path is far from stationary: the multipliers carry the wrap
    assert measure(tight, np.full_like(h, np.inf), A, 0.05) > 10 * m_tight
    # wrapped around a disc of radius 1.2: feasible for the unit disc but held 0.2 off it, outside the band
    held, _ = disc_detour(1.2)
    h2, A2 = disc_rows(held, R)
    m_held = measure(held, h2, A2, 0.05)
    assert m_held > 0.05 and m_held > 20 * m_tight
    np.testing.assert_allclose(m_held, reference(held, Q_PLANE, h2, A2, 0.05), rtol=1e-4)
    # a band that reaches it makes it an epsilon-KKT point of the larger disc's problem
    assert measure(held, h2, A2, 0.3) < 5e-3


def test_many_rows_match_the_nnls_reference():
    """A cluster of obstacle points (nearly collinear rows, more rows than tangent dimensions): the
    measure is close to the one at the NNLS multipliers.  (Pointwise the residual is never below the
    NNLS one, but the Sobolev inverse mixes the points, so the measure itself may be a little lower.)"""
    rng = np.random.default_rng(3)
    R = 1.0
    obs = np.concatenate([0.05 * rng.normal(size=(7, 2)), np.zeros((7, 1))], axis=1)
    for k, p in enumerate([disc_detour(R)[0], disc_detour(1.1)[0]]):
        p = p + np.concatenate([0.01 * rng.normal(size=(N, 2)), np.zeros((N, 1))], axis=1) * (k == 1)
        p[0], p[-1] = [-2, 0, 0], [2, 0, 0]
        diff = p[1:-1, None, :] - obs[None]
        dist = np.linalg.norm(diff, axis=-1)
        h = dist - R
        A = (diff / dist[..., None])[..., :2]
        got, ref = measure(p, h, A, 0.15), reference(p, Q_PLANE, h, A, 0.15)
        np.testing.assert_allclose(got, ref, rtol=2e-2, atol=1e-4)  # the solve: a few projected-gradient steps


def test_non_finite_and_degenerate_inputs():
    tight, _ = disc_detour(1.0)
    h, A = disc_rows(tight, 1.0)
    dup = tight.copy()
    dup[5] = dup[4]  # a zero-length segment
    assert np.isfinite(measure(dup, h, A, 0.05))
    hn, An = h.copy(), A.copy()
    hn[3], An[7] = np.nan, np.nan  # a NaN row is no row
    assert np.isfinite(measure(tight, hn, An, 0.05))
    bad = tight.copy()
    bad[4, 0] = np.nan
    assert not np.isfinite(measure(bad, h, A, 0.05))


# --- the solvers --------------------------------------------------------------------------------

def ball(q, c):
    return jnp.atleast_1d(jnp.sqrt(jnp.sum((q - c[:3]) ** 2)) - c[3])


@pytest.fixture(scope="module")
def cap_start(cap_model):
    from test_task_space import A as QA, B as QB, bent

    g = sg.geodesic(cap_model, QA, QB, n_points=30)
    return jnp.stack([bent(g.path, 0.1), bent(g.path, -0.1)])


def test_task_space_success_is_optimal_and_a_forced_stall_is_stalled(cap_model, cap_start):
    from skillgeo.geodesics.task_space import TaskSpaceConstrained, task_space_path

    data = jnp.array([0.0, 0.0, 1.0, 0.5])
    f = jax.jit(task_space_path)
    good = f(cap_model, cap_start[0], TaskSpaceConstrained(ball), data)
    assert int(good.status) == sg.Status.SUCCESS and bool(good.converged)
    assert float(good.optimality) <= TaskSpaceConstrained(ball).optimality_tol
    # tiny steps and a loose rest test, one round, from feasible detours far wider than the shortest:
    # at rest after one iteration, far from optimal
    from test_task_space import bent

    wide = jnp.stack([bent(cap_start[0], 0.8), bent(cap_start[1], -0.8)])
    stall = TaskSpaceConstrained(ball, eta_length=1e-4, tol=0.5, respace=0)
    one = f(cap_model, wide[0], stall, data)
    assert int(one.status) == sg.Status.STALLED and not bool(one.converged)
    assert float(one.optimality) > stall.optimality_tol
    batch = jax.jit(jax.vmap(task_space_path, in_axes=(None, 0, None, None)))(cap_model, wide, stall, data)
    assert np.all(np.asarray(batch.status) == sg.Status.STALLED) and not np.any(np.asarray(batch.converged))
    np.testing.assert_allclose(float(batch.optimality[0]), float(one.optimality), rtol=1e-5)


# the polish variant compiles the staged batch with phase 4 as well (about 30 s on 2 cores): slow
@pytest.mark.parametrize("polish", [0, pytest.param(100, marks=pytest.mark.slow)])
def test_algorithm1_rest_without_optimality_is_stalled(cap_model, polish):
    """Algorithm 1 with its step sizes near 0 rests (the length stall rule) where its start put it: the
    graph detour, held at the force range.  Without the polish phase that is STALLED, single and
    batched; with it, the result is certified by the same measure (SUCCESS only at optimality)."""
    from conftest import sample_cap
    from skillgeo.geodesics import Algorithm1, ConstrainedGeodesic, constrained_path, constrained_paths

    rng = np.random.default_rng(20)
    qs = np.array([np.sin(0.8), 0.0, np.cos(0.8)])
    qe = np.array([-np.sin(0.8), 0.0, np.cos(0.8)])
    dense = sample_cap(rng, 20000)
    c = np.array([0.05, 0.04, 1.0]) / np.linalg.norm([0.05, 0.04, 1.0])
    obs = jnp.asarray(dense[np.linalg.norm(dense - c, axis=1) < 0.15][:300])
    mask = jnp.ones(len(obs), bool)
    frozen = Algorithm1(gamma=1e-6, gamma_smooth=1e-6, eta_stick=1e-6, eta_anchor=1e-6)
    method = ConstrainedGeodesic(algorithm1=frozen, n_points=24, polish_iter=polish)
    one = jax.jit(lambda mod, *a: constrained_path(mod, *a, method))(cap_model, jnp.asarray(qs), jnp.asarray(qe), obs, mask)
    batch = jax.jit(lambda mod, *a: constrained_paths(mod, *a, method))(
        cap_model, jnp.asarray([qs, qe]), jnp.asarray([qe, qs]), jnp.stack([obs, obs]), jnp.stack([mask, mask]))
    for st, opt, conv in [(one.status, one.optimality, one.converged), *zip(batch.status, batch.optimality,
                                                                            batch.converged)]:
        assert bool(conv) == (int(st) == sg.Status.SUCCESS)
        assert int(st) in (sg.Status.SUCCESS, sg.Status.STALLED)
        assert (int(st) == sg.Status.SUCCESS) == (float(opt) <= float(frozen.optimality_tol))
    if polish == 0:
        assert int(one.status) == sg.Status.STALLED and bool(one.detour) and bool(one.constraint_ok)
        assert np.all(np.asarray(batch.status) == sg.Status.STALLED)
    else:
        np.testing.assert_array_equal(np.asarray(batch.status[0]), np.asarray(one.status))
