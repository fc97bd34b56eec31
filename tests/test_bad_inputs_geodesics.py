"""No silent failures in the geodesic solvers (issue 18): bad inputs are ValueErrors naming the
argument, failures inside jit are statuses, and no result claims success unless its own
certificate holds (finite values, endpoints inside the data's support, clearance, residual)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import skillgeo as sg
from skillgeo import Status


def _xy(q):
    return q[:2]


def _nan_fk(q):
    return q[:2] * jnp.nan


def _inf_fk(q):
    return q[:2] + jnp.inf


@pytest.fixture(scope="module")
def nan_model(cap_model):
    return dataclasses.replace(cap_model, theta=jnp.full_like(cap_model.theta, jnp.nan))


@pytest.fixture(scope="module")
def ends(cap_data):
    X, _ = cap_data
    return X[3], X[40]


def test_nan_model_is_non_finite_everywhere(nan_model, ends):
    a, b = ends
    assert int(sg.geodesic(nan_model, a, b).status) == Status.NON_FINITE
    c = sg.constrained_geodesic(nan_model, a, b, np.array([[0.0, 0.0, -1.0]]))
    assert int(c.status) == Status.NON_FINITE and not bool(c.constraint_ok) and not bool(c.converged)
    r = sg.reach(nan_model, a, _xy, b[:2])
    assert int(r.status) == Status.NON_FINITE
    assert int(sg.project(nan_model, a * 1.01).status) == Status.NON_FINITE


def test_reach_with_a_nan_or_inf_fk_is_non_finite(cap_model, ends):
    a, b = ends
    for fk in (_nan_fk, _inf_fk):
        r = sg.reach(cap_model, a, fk, b[:2])
        assert int(r.status) == Status.NON_FINITE, fk.__name__
        assert not np.isfinite(float(r.residual)) or int(r.status) != Status.SUCCESS


def test_zero_length_constrained_path_with_an_obstacle_on_it(cap_model, ends):
    a, _ = ends
    r = sg.constrained_geodesic(cap_model, a, a, a[None])
    assert float(r.clearance_radius) > 0  # a positive default clearance, never 0
    assert int(r.status) == Status.ENDPOINT_IN_CLEARANCE and not bool(r.constraint_ok)


def test_off_support_endpoints_are_their_own_status(cap_model, ends):
    a, b = ends
    far = np.array([5.0, 5.0, 5.0])
    g = sg.geodesic(cap_model, a, far)
    assert int(g.status) == Status.OUTSIDE_SUPPORT and not bool(g.converged)
    gb = sg.geodesic(cap_model, np.stack([a, a]), np.stack([b, far]))
    np.testing.assert_array_equal(np.asarray(gb.status), [Status.SUCCESS, Status.OUTSIDE_SUPPORT])
    c = sg.constrained_geodesic(cap_model, a, far, b[None])  # not blamed on the obstacles
    assert int(c.status) == Status.OUTSIDE_SUPPORT and not bool(c.converged)
    p = sg.project(cap_model, far)
    assert int(p.status) == Status.OUTSIDE_SUPPORT and float(p.distance) > float(cap_model.support)


def test_stalled_safeguard_is_not_max_iter(cap_model, ends):
    """A path whose every trial is rejected (here: an endpoint just outside the support, so the
    support test fails at every iteration) stops after the safeguard's 20 halvings: that is a
    stall, reported as such (with the endpoint also flagged), never MAX_ITER or converged."""
    a, b = ends
    model = dataclasses.replace(cap_model, support=jnp.asarray(1e-9, cap_model.support.dtype))
    r = sg.geodesic(model, a, b)  # the same program as any single cap geodesic (the model is traced)
    assert int(r.iterations) < 30 and not bool(r.converged)
    assert int(r.status) in (Status.STALLED, Status.OUTSIDE_SUPPORT)
    # the stall itself, endpoints inside: the support test still fails at every interior point
    from skillgeo.geodesics.stick_shorten import path_status

    st_ = path_status(cap_model, jnp.stack([a, b]), jnp.asarray(0.0), jnp.asarray(False), jnp.asarray(True))
    assert int(st_) == Status.STALLED


@pytest.mark.parametrize("kw,name", [
    (dict(eta_stick=0.0), "eta_stick"), (dict(eta_length=1.5), "eta_length"), (dict(tol=-1.0), "tol"),
    (dict(tol=float("nan")), "tol"), (dict(max_iter=0), "max_iter"), (dict(max_iter=2.5), "max_iter"),
])
def test_geodesic_settings_are_validated(cap_model, ends, kw, name):
    a, b = ends
    with pytest.raises(ValueError, match=name):
        sg.geodesic(cap_model, a, b, **kw)


@pytest.mark.parametrize("kw,name", [
    (dict(gamma=0.0), "gamma"), (dict(tol=0.0), "tol"), (dict(max_iter=-3), "max_iter"),
    (dict(clearance=float("inf")), "clearance"), (dict(skin=-0.1), "skin"), (dict(polish_iter=-1), "polish_iter"),
    (dict(polish_iter=1.5), "polish_iter"),
])
def test_constrained_settings_are_validated(cap_model, ends, kw, name):
    a, b = ends
    with pytest.raises(ValueError, match=name):
        sg.constrained_geodesic(cap_model, a, b, b[None], **kw)


def test_complex_and_bool_inputs_are_refused(cap_model, ends):
    a, b = ends
    with pytest.raises(ValueError, match="q_start"):
        sg.geodesic(cap_model, a.astype(complex), b)
    with pytest.raises(ValueError, match="q_end"):
        sg.geodesic(cap_model, a, b > 0)
    with pytest.raises(ValueError, match="obstacles"):
        sg.constrained_geodesic(cap_model, a, b, np.ones((1, 3), complex))
    with pytest.raises(ValueError, match="x_goal"):
        sg.reach(cap_model, a, _xy, np.array([True, False]))


def test_project_and_reach_settings(cap_model, ends):
    a, b = ends
    with pytest.raises(ValueError, match="alpha"):
        sg.project(cap_model, a, alpha=float("nan"))
    with pytest.raises(ValueError, match="n_steps"):
        sg.project(cap_model, a, n_steps=0)
    with pytest.raises(ValueError, match="fk"):
        sg.reach(cap_model, a, "not a function", b[:2])
    with pytest.raises(ValueError, match="tol"):
        sg.reach(cap_model, a, _xy, b[:2], tol=0.0)


def test_grad_without_differentiable_names_the_flag(cap_model, ends):
    a, b = ends
    with pytest.raises(ValueError, match="differentiable=True"):
        jax.grad(lambda q: sg.geodesic(cap_model, a, q).length)(jnp.asarray(b))


def test_reach_and_project_under_a_users_jit(cap_model, ends):
    a, b = ends
    q = jax.jit(lambda x: sg.project(cap_model, x).q)(jnp.asarray(a * 1.02))
    np.testing.assert_allclose(np.asarray(q), np.asarray(sg.project(cap_model, a * 1.02).q), atol=1e-6)
    s = jax.jit(lambda x: sg.reach(cap_model, a, _xy, x).status)(jnp.asarray(b[:2]))
    assert int(s) == Status.SUCCESS


# --- property: no result claims success unless its own certificate holds --------------------------

_POINTS = st.sampled_from(["sample", "near", "far", "huge"])


def _point(kind, X, i):
    x = X[i % len(X)]
    return {"sample": x, "near": x * 1.02, "far": x + 3.0, "huge": x * 1e6}[kind]


def _inside(model, q):
    d = np.min(np.linalg.norm(np.asarray(model.samples) - np.asarray(q), axis=1))
    return d <= float(model.support) * (1 + 1e-9)


# default iteration caps: the programs are those the other cap tests compile (the persistent cache is shared)
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ka=_POINTS, kb=_POINTS, i=st.integers(0, 10**6), j=st.integers(0, 10**6), nan_model=st.booleans(),
       obstacle=st.sampled_from(["none", "on_path", "at_start", "nan_clearance_free"]))
def test_no_false_success(cap_model, cap_data, ka, kb, i, j, nan_model, obstacle):
    X, _ = cap_data
    model = dataclasses.replace(cap_model, theta=cap_model.theta * jnp.nan) if nan_model else cap_model
    a, b = _point(ka, X, i), _point(kb, X, j)
    g = sg.geodesic(model, a, b)
    if int(g.status) == Status.SUCCESS:
        assert bool(g.converged) and np.all(np.isfinite(np.asarray(g.path))) and np.isfinite(float(g.err_manifold))
        assert _inside(model, a) and _inside(model, b) and not nan_model
    else:
        assert not bool(g.converged)
    obs = {"none": b[None] + 10.0, "on_path": 0.5 * (a + b)[None], "at_start": a[None],
           "nan_clearance_free": a[None] + 5.0}[obstacle]
    c = sg.constrained_geodesic(model, a, b, obs)
    if int(c.status) == Status.SUCCESS:
        assert bool(c.constraint_ok) and float(c.min_clearance) >= float(c.clearance_radius) * (1 - 1e-9) > 0
        assert np.all(np.isfinite(np.asarray(c.path))) and _inside(model, a) and _inside(model, b)
    r = sg.reach(model, a, _xy, b[:2])
    if int(r.status) == Status.SUCCESS:
        assert float(r.residual) <= 1e-6 and np.all(np.isfinite(np.asarray(r.q)))
        assert float(r.support_distance) <= float(model.support)
    p = sg.project(model, b)
    if int(p.status) == Status.SUCCESS:
        assert np.all(np.isfinite(np.asarray(p.q))) and float(p.distance) <= float(model.support)
