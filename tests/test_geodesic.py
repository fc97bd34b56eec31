"""Geodesics against analytic geometry: great circles on a cap, the unrolled swiss roll."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from conftest import roll_arclength, sample_cap

import skillgeo as sg


@pytest.fixture(scope="module")
def cap_pairs():
    rng = np.random.default_rng(10)
    return sample_cap(rng, 40, 60.0), sample_cap(rng, 40, 60.0)


@pytest.fixture(scope="module")
def cap_geodesics(cap_model, cap_pairs):
    P, Q = cap_pairs
    return sg.geodesic(cap_model, P, Q)


def test_cap_great_circle_and_isomap(cap_model, cap_data, cap_pairs, cap_geodesics):
    from sklearn.manifold import Isomap

    P, Q = cap_pairs
    r = cap_geodesics
    gc = np.arccos(np.clip(np.sum(P * Q, 1), -1, 1))
    rel = np.abs(np.asarray(r.length) - gc) / gc
    assert np.all(np.asarray(r.status) == 0)
    assert np.median(rel) <= 0.01 and rel.max() <= 0.03
    assert np.abs(np.linalg.norm(np.asarray(r.path), axis=-1) - 1).max() <= 0.01
    # endpoints exact
    np.testing.assert_array_equal(np.asarray(r.path[:, 0]), P)
    np.testing.assert_array_equal(np.asarray(r.path[:, -1]), Q)
    # Isomap graph distances on the same samples (plus the endpoints)
    X, _ = cap_data
    allp = np.concatenate([X, P, Q])
    iso = Isomap(n_neighbors=8, n_components=2).fit(allp)
    n = len(X)
    d_iso = iso.dist_matrix_[n + np.arange(40), n + 40 + np.arange(40)]
    rel_iso = np.abs(d_iso - gc) / gc
    print(f"cap: ours median {np.median(rel):.2e} max {rel.max():.2e}; isomap median {np.median(rel_iso):.2e}")
    assert np.median(rel_iso) >= 5 * np.median(rel)


def test_walk_init_also_works_on_cap(cap_model, cap_pairs):
    P, Q = cap_pairs
    r = sg.geodesic(cap_model, P[:10], Q[:10], init="walk")
    gc = np.arccos(np.clip(np.sum(P[:10] * Q[:10], 1), -1, 1))
    assert np.max(np.abs(np.asarray(r.length) - gc) / gc) <= 0.03


def test_swiss_roll_unrolled_distance(roll_model):
    rng = np.random.default_rng(11)
    t = rng.uniform(2.0 * np.pi, 4.0 * np.pi, (2, 20))
    h = rng.uniform(1.0, 9.0, (2, 20))
    pts = np.stack([t * np.cos(t), h, t * np.sin(t)], -1)
    true = np.hypot(roll_arclength(t[0]) - roll_arclength(t[1]), h[0] - h[1])
    r = sg.geodesic(roll_model, pts[0], pts[1], n_points=32)
    rel = np.abs(np.asarray(r.length) - true) / true
    print(f"roll: median {np.median(rel):.2e} max {rel.max():.2e}")
    assert np.median(rel) <= 0.01 and rel.max() <= 0.03
    # stays on the roll: radius in the xz-plane equals the angle
    p = np.asarray(r.path).reshape(-1, 3)
    rad = np.hypot(p[:, 0], p[:, 2])
    ang = np.unwrap(np.arctan2(p[:, 2], p[:, 0]))
    off = np.min(np.abs(rad[:, None] - (ang[:, None] + 2 * np.pi * np.arange(-2, 3))), axis=1)
    assert off.max() <= 0.1  # 1% of the roll's scale


def compiles_during(fn) -> int:
    """How many programs fn() traces for compilation (jax.monitoring's trace events; a persistent
    compilation cache hit still traces, so this counts what a fresh process would compile)."""
    n = [0]

    def listener(event, duration, **kw):
        n[0] += event == "/jax/core/compile/jaxpr_trace_duration"

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        fn()
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    return n[0]


def test_second_call_does_not_recompile(cap_model, cap_pairs):
    P, Q = cap_pairs
    assert compiles_during(lambda: sg.geodesic(cap_model, P[0], Q[0], n_points=27)) >= 1  # the counter counts
    assert compiles_during(lambda: sg.geodesic(cap_model, P[1], Q[1], n_points=27, tol=3e-6, eta_stick=0.4)) == 0


def test_bad_input(cap_model):
    q = np.array([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="q_start"):
        sg.geodesic(cap_model, q[:2], q)
    with pytest.raises(ValueError, match="q_end"):
        sg.geodesic(cap_model, q, np.array([np.nan, 0, 1.0]))
    with pytest.raises(ValueError, match="n_points"):
        sg.geodesic(cap_model, q, q, n_points=2)
    with pytest.raises(ValueError, match="init"):
        sg.geodesic(cap_model, q, q, init="straight")


def test_nan_inside_jit_is_a_status(cap_model):
    from skillgeo.geodesics import geodesic_paths

    q = jnp.array([[0.0, 0.0, 1.0], [jnp.nan, 0.0, 1.0]])
    qe = jnp.array([[0.3, 0.0, 0.95], [0.3, 0.0, 0.95]])
    r = jax.jit(lambda mod, a, b: geodesic_paths(mod, a, b))(cap_model, q, qe)  # the kernel under a user's jit
    assert int(r.status[1]) == sg.Status.NON_FINITE and int(r.status[0]) != sg.Status.NON_FINITE


def test_gradient_of_length_wrt_end_matches_finite_differences(cap_model):
    qs = jnp.array([np.sin(0.5), 0.0, np.cos(0.5)])

    def end(a):
        return jnp.array([jnp.sin(0.6) * jnp.cos(a), jnp.sin(0.6) * jnp.sin(a), jnp.cos(0.6)])

    def length(a):
        return sg.geodesic(cap_model, qs, end(a), differentiable=True, tol=1e-10, max_iter=80).length

    a0 = 1.3
    g = jax.grad(length)(a0)
    h = 1e-4
    fd = (length(a0 + h) - length(a0 - h)) / (2 * h)
    # analytic: d/da of the great-circle distance
    def gc(a):
        return jnp.arccos(jnp.dot(qs, end(a)))
    ga = jax.grad(gc)(a0)
    np.testing.assert_allclose(float(g), float(fd), rtol=2e-3)
    np.testing.assert_allclose(float(g), float(ga), rtol=2e-2)


@pytest.mark.parametrize("n", [3, 4, 20, 65])
def test_inv_laplacian_closed_form_equals_numpy_inverse(n):
    from skillgeo.geodesics.path import inv_laplacian

    m = n - 2
    L = 2 * np.eye(m) - np.eye(m, k=1) - np.eye(m, k=-1)
    np.testing.assert_allclose(np.asarray(inv_laplacian(n, jnp.float64)), np.linalg.inv(2 * L), rtol=1e-12, atol=1e-14)


def test_staged_batch_equals_per_path_loops(cap_model, cap_pairs):
    """The batched geodesic's staged loop (the slow tail handed on to ever smaller gathered
    subsets) takes, for every path, exactly the iterations of that path's own loop."""
    
    from skillgeo.geodesics import StickShorten, geodesic_path, geodesic_paths

    P, Q = (jnp.asarray(a) for a in cap_pairs)
    staged = jax.jit(lambda mod, a, b: geodesic_paths(mod, a, b, StickShorten(), n_points=32, sizes=(40, 6)))(cap_model, P, Q)
    single = jax.jit(lambda mod, a, b: geodesic_path(mod, a, b, StickShorten(), n_points=32))
    for i in range(len(P)):
        one = single(cap_model, P[i], Q[i])
        assert int(staged.iterations[i]) == int(one.iterations)
        assert int(staged.status[i]) == int(one.status)
        np.testing.assert_allclose(np.asarray(staged.path[i]), np.asarray(one.path), rtol=0, atol=1e-10)
    assert len(set(np.asarray(staged.iterations).tolist())) > 3  # a real spread of trip counts


@settings(max_examples=12, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=24), st.data())
def test_staged_while_steps_each_instance_to_its_own_stop(targets, data):
    from skillgeo.geodesics.driver import staged_while

    B = len(targets)
    sizes = [B]
    while sizes[-1] > 1:
        sizes.append(data.draw(st.integers(1, sizes[-1])))
        if sizes[-1] == sizes[-2]:
            break
    k = data.draw(st.integers(1, 4))  # steps per loop trip: more masked steps, the same iterates
    state = {"t": jnp.asarray(targets), "n": jnp.zeros(B, jnp.int32), "x": jnp.ones((B, 3))}
    out = staged_while(lambda s: {"t": s["t"], "n": s["n"] + 1, "x": 2.0 * s["x"]},
                       lambda s: s["n"] >= s["t"], state, tuple(sizes), steps_per_trip=k)
    np.testing.assert_array_equal(np.asarray(out["n"]), targets)
    np.testing.assert_array_equal(np.asarray(out["x"]), np.ones((B, 3)) * 2.0 ** np.asarray(targets)[:, None])


@pytest.mark.parametrize("k", [1, 3])
def test_iterate_with_several_steps_per_trip_stops_where_one_does(k, monkeypatch):
    from skillgeo.geodesics import driver as pathmod

    step = lambda s: (s[0] + 1, s[1] * 1.5)  # noqa: E731
    done = lambda s: s[0] >= 7  # noqa: E731
    monkeypatch.setitem(pathmod.STEPS_PER_TRIP, "cpu", k)
    n, x = pathmod.iterate(step, done, (jnp.asarray(0), jnp.asarray(1.0)), 50, differentiable=False)
    assert int(n) == 7 and float(x) == 1.5**7
    with pytest.raises(ValueError, match="k: expected"):
        pathmod.trip(step, done, 0)


def test_sub_batches_give_the_whole_batch_paths(cap_model, monkeypatch):
    """A batch larger than the backend's `driver.SUB_BATCH` runs as consecutive sub-batches (the last padded):
    every path, status and iteration count as in one batch; `map_sub_batches` against a plain batch call."""
    from skillgeo.geodesics import driver
    from skillgeo.geodesics.stick_shorten import StickShorten
    from skillgeo.geodesics.unconstrained import geodesic_paths

    x = jnp.arange(23.0)
    out = driver.map_sub_batches(lambda a, b: {"s": a + b, "p": (a * b)[:, None] * jnp.arange(3.0)}, 8, x, 2 * x)
    np.testing.assert_array_equal(np.asarray(out["s"]), 3 * np.arange(23.0))
    np.testing.assert_array_equal(np.asarray(out["p"]), (2 * np.arange(23.0) ** 2)[:, None] * np.arange(3.0))
    rng = np.random.default_rng(7)
    A, B = sample_cap(rng, 19, 60.0), sample_cap(rng, 19, 60.0)
    kernel = lambda m, a, b: geodesic_paths(m, a, b, StickShorten(), n_points=16)  # noqa: E731
    whole = jax.jit(kernel)(cap_model, A, B)
    monkeypatch.setitem(driver.SUB_BATCH, driver.backend(), 8)
    assert driver.sub_batch_size(19) == 8 and driver.sub_batch_size(8) is None
    sub = jax.jit(lambda m, a, b: kernel(m, a, b))(cap_model, A, B)  # a new function: traced with sub-batches of 8
    np.testing.assert_array_equal(np.asarray(sub.status), np.asarray(whole.status))
    np.testing.assert_array_equal(np.asarray(sub.iterations), np.asarray(whole.iterations))
    np.testing.assert_allclose(np.asarray(sub.path), np.asarray(whole.path), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(sub.off_manifold), np.asarray(whole.off_manifold), rtol=1e-9, atol=1e-15)


def test_staged_while_rejects_bad_sizes():
    from skillgeo.geodesics.driver import staged_while

    with pytest.raises(ValueError, match="sizes"):
        staged_while(lambda s: s + 1, lambda s: s > 3, jnp.zeros(8), (4, 2))
    with pytest.raises(ValueError, match="sizes"):
        staged_while(lambda s: s + 1, lambda s: s > 3, jnp.zeros(8), (8, 2, 4))


def test_coinciding_endpoints_converge_at_once(cap_model, cap_pairs):
    """q_start == q_end is a zero-length path: converged in a few iterations, not at the cap.
    (The graph start used to go out to the endpoints' shared nearest sample and back, a fold that
    the shortening steps undid only geometrically slowly: 300 iterations, status 1.)"""
    P, Q = cap_pairs
    qs = np.concatenate([P[:3], P[:2]])
    qe = np.concatenate([P[:3], Q[:2]])  # 3 coinciding pairs, 2 ordinary ones in the same batch
    for r in (sg.geodesic(cap_model, qs, qe), sg.geodesic(cap_model, qs[0], qe[0])):
        st = np.atleast_1d(np.asarray(r.status))
        it = np.atleast_1d(np.asarray(r.iterations))
        L = np.atleast_1d(np.asarray(r.length))
        k = min(3, st.size)
        assert np.all(st == 0), st
        assert np.all(it[:k] <= 5), it
        assert np.all(L[:k] < 1e-9), L
