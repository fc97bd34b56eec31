"""Constrained geodesics (Algorithm 1) on the spherical cap, reach and project."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import sample_cap

import skillgeo as sg

# one xdist worker runs this file: its module fixtures (two constrained compiles) are built once
pytestmark = pytest.mark.xdist_group("constrained")


@pytest.fixture(scope="module")
def patch_case():
    rng = np.random.default_rng(20)
    qs = np.array([np.sin(0.8), 0.0, np.cos(0.8)])
    qe = np.array([-np.sin(0.8), 0.0, np.cos(0.8)])
    dense = sample_cap(rng, 20000)
    c = np.array([0.05, 0.04, 1.0])
    c /= np.linalg.norm(c)
    obs = dense[np.linalg.norm(dense - c, axis=1) < 0.15][:300]
    return qs, qe, obs


@pytest.fixture(scope="module")
def constrained_pair(cap_model, patch_case):
    qs, qe, obs = patch_case
    on = sg.constrained_geodesic(cap_model, qs, qe, obs)
    off = sg.constrained_geodesic(cap_model, qs, qe, obs, smoothing=False)
    return on, off


def test_clears_patch_and_stays_on_manifold(cap_model, patch_case, constrained_pair):
    qs, qe, obs = patch_case
    r, _ = constrained_pair
    geo = sg.geodesic(cap_model, qs, qe)
    # the unconstrained path goes through the patch
    assert float(sg.clearance(geo.path, jnp.asarray(obs), jnp.ones(len(obs), bool))) < 0.05
    assert bool(r.constraint_ok)
    assert float(r.min_clearance) >= float(r.clearance_radius)
    # independent check: distance of every path segment to every obstacle point
    p = np.asarray(r.path)
    t = np.linspace(0, 1, 50)
    seg = (p[:-1, None, :] * (1 - t[:, None]) + p[1:, None, :] * t[:, None]).reshape(-1, 3)
    dmin = np.min(np.linalg.norm(seg[:, None] - obs[None], axis=-1))
    assert dmin >= float(r.clearance_radius) * (1 - 1e-6)
    assert np.abs(np.linalg.norm(p, axis=1) - 1).max() <= 0.01
    np.testing.assert_array_equal(p[0], qs)
    np.testing.assert_array_equal(p[-1], qe)
    assert float(r.length) > float(geo.length)


def test_smoothing_lowers_max_curvature(constrained_pair):
    on, off = constrained_pair
    print(f"max curvature with smoothing {float(on.max_curvature):.3f}, without {float(off.max_curvature):.3f}")
    assert float(on.max_curvature) < float(off.max_curvature)


def test_batch_with_masks_compiles_once(cap_model, patch_case):
    from test_geodesic import compiles_during

    qs, qe, obs = patch_case
    m = 320
    B = 3
    O = np.zeros((B, m, 3))
    M = np.zeros((B, m), bool)
    for b, k in enumerate([300, 120, 40]):
        O[b, :k] = obs[:k]
        M[b, :k] = True
    QS, QE = np.tile(qs, (B, 1)), np.tile(qe, (B, 1))
    r = sg.constrained_geodesic(cap_model, QS, QE, O, mask=M, max_iter=300)
    M2 = M.copy()
    M2[2, :] = False
    M2[2, :10] = True
    r2 = None

    def second():
        nonlocal r2
        r2 = sg.constrained_geodesic(cap_model, QS, QE, O, mask=M2, max_iter=300, gamma=0.45)

    assert compiles_during(second) == 0
    assert r.path.shape == (B, 32, 3) and r2.min_clearance.shape == (B,)
    # a masked-out obstacle point does not count: batch row 2 (the CPU's batch mode "map") against only its
    # 40 valid points
    single = sg.constrained_geodesic(cap_model, qs, qe, obs[:40], max_iter=300)
    np.testing.assert_allclose(np.asarray(r.path[2]), np.asarray(single.path), atol=1e-10)


def test_gradient_wrt_obstacles_matches_finite_differences(cap_model, patch_case):
    qs, qe, obs = patch_case
    obs = jnp.asarray(obs[::10])
    shift = jnp.array([0.0, 1.0, 0.0])

    # the force model alone (detour=False): the detour's hard clearance safeguard rests the
    # path on the constraint by rejected steps, which autodiff does not see
    def length(a):
        r = sg.constrained_geodesic(cap_model, qs, qe, obs + a * shift, differentiable=True, max_iter=150,
                                    geodesic_max_iter=60, detour=False)
        return r.length

    a0 = 0.01
    g = jax.grad(length)(a0)
    h = 1e-6  # the anchored path's length has a kink within 1e-5 of a0 (FD there: -0.627 vs -0.605)
    fd = (length(a0 + h) - length(a0 - h)) / (2 * h)
    assert np.isfinite(float(g))
    # piecewise smooth (the set of in-range obstacle points changes): 1% agreement
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-2, atol=1e-6)


def test_centred_patch_is_no_deadlock(cap_model):
    """A patch centred on the geodesic: the forces across the path cancel (Algorithm 1 alone
    stays inside); the graph detour picks a side and the result clears every point."""
    rng = np.random.default_rng(3)
    qs = np.array([np.sin(0.8), 0.0, np.cos(0.8)])
    qe = np.array([-np.sin(0.8), 0.0, np.cos(0.8)])
    dense = sample_cap(rng, 20000)
    obs = dense[np.linalg.norm(dense - np.array([0.0, 0.0, 1.0]), axis=1) < 0.2][:300]
    r = sg.constrained_geodesic(cap_model, qs, qe, obs)
    paper = sg.constrained_geodesic(cap_model, qs, qe, obs, detour=False, max_iter=300)
    assert bool(r.detour) and bool(r.constraint_ok) and int(r.status) == 0
    assert not bool(paper.constraint_ok)
    # the shortest way round a geodesic disc of radius rho + clearance on the unit sphere is
    # longer than the great circle by a bounded amount: check it is taut (< 1.6x)
    assert float(r.geodesic_length) < float(r.length) < 1.6 * float(r.geodesic_length)
    assert np.abs(np.linalg.norm(np.asarray(r.path), axis=1) - 1).max() <= 0.01


def test_detour_matches_scipy_dijkstra(cap_model, patch_case):
    """The jitted Bellman-Ford detour equals scipy's Dijkstra on the graph without the
    blocked samples and edges (same length through the samples)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from skillgeo.geodesics.detour import detour_path, detour_vertices

    qs, qe, obs = patch_case
    X = np.asarray(cap_model.samples)
    E = np.asarray(cap_model.edges)
    radius = 0.1
    # independent blocking: the closed-form distance from each obstacle point to each edge segment
    a, ab = X[E[:, 0]], X[E[:, 1]] - X[E[:, 0]]  # [E, 3]
    t = np.clip(np.einsum("emk,ek->em", obs[None] - a[:, None], ab) / np.sum(ab**2, 1)[:, None], 0.0, 1.0)
    dmin = np.min(np.linalg.norm(a[:, None] + t[..., None] * ab[:, None] - obs[None], axis=-1), axis=1)  # [E]
    node_ok = np.min(np.linalg.norm(X[:, None] - obs[None], axis=-1), axis=1) >= radius
    keep = (dmin >= radius + 1e-9) & node_ok[E[:, 0]] & node_ok[E[:, 1]]
    w = np.linalg.norm(X[E[keep, 1]] - X[E[keep, 0]], axis=1)
    n = len(X)
    G = coo_matrix((np.r_[w, w], (np.r_[E[keep, 0], E[keep, 1]], np.r_[E[keep, 1], E[keep, 0]])), shape=(n, n))
    s = np.argmin(np.where(node_ok, np.sum((X - qs) ** 2, 1), np.inf))
    e = np.argmin(np.where(node_ok, np.sum((X - qe) ** 2, 1), np.inf))
    ref = dijkstra(G.tocsr(), indices=s)[e]
    args = (cap_model, jnp.asarray(qs), jnp.asarray(qe), jnp.asarray(obs), jnp.ones(len(obs), bool), radius)
    detour_vertices = jax.jit(detour_vertices)  # the kernel under a user's jit: one program for every query
    verts, length, found = detour_vertices(*args)
    assert bool(found) and int(verts[0]) == s and int(verts[-1]) == e
    np.testing.assert_allclose(float(length), ref, rtol=1e-9)
    v = np.asarray(verts)
    np.testing.assert_allclose(np.sum(np.linalg.norm(np.diff(X[v], axis=0), axis=1)), ref, rtol=1e-9)
    assert np.all(node_ok[v])
    path, found = detour_path(*args, 64)
    assert bool(found) and path.shape == (64, 3)
    # the early stop (no vertex nearer than the goal improves) still gives exact lengths and
    # paths for goals near and far from the start
    dist_all = dijkstra(G.tocsr(), indices=np.flatnonzero(node_ok))
    rng = np.random.default_rng(0)
    free = np.flatnonzero(node_ok)
    for a, b in rng.choice(free, size=(12, 2)):
        verts, length, found = detour_vertices(cap_model, jnp.asarray(X[a]), jnp.asarray(X[b]), *args[3:])
        ref = dist_all[np.searchsorted(free, a), b]
        assert bool(found) == np.isfinite(ref)
        if np.isfinite(ref):
            v = np.asarray(verts)
            np.testing.assert_allclose(float(length), ref, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(np.sum(np.linalg.norm(np.diff(X[v], axis=0), axis=1)), ref, rtol=1e-9, atol=1e-12)


def test_bad_input(cap_model, patch_case):
    qs, qe, obs = patch_case
    with pytest.raises(ValueError, match="obstacles"):
        sg.constrained_geodesic(cap_model, qs, qe, obs[:, :2])
    with pytest.raises(ValueError, match="obstacles"):
        sg.constrained_geodesic(cap_model, qs, qe, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="mask"):
        sg.constrained_geodesic(cap_model, qs, qe, obs, mask=np.ones(3, bool))
    # an obstacle point on an endpoint is reported as a status inside jit (the fixture's program: the
    # same number of obstacle points and options)
    r = sg.constrained_geodesic(cap_model, qs, qe, np.concatenate([obs[:-1], qs[None]]))
    assert int(r.status) == 3


def _cap_xy(q):
    return q[:2]


def test_reach_task_goal_and_project(cap_model):
    q0 = jnp.array([0.0, 0.0, 1.0])
    goal = jnp.array([0.3, -0.4])
    r = sg.reach(cap_model, q0, _cap_xy, goal)
    assert int(r.status) == 0
    assert float(r.residual) <= 1e-6
    assert abs(float(jnp.linalg.norm(r.q)) - 1) <= 0.01  # stayed on the sphere
    # batched goals, one outside the data's support (polar angle > 70 deg)
    goals = jnp.array([[0.3, -0.4], [0.0, 0.5], [0.0, 1.0]])  # the last: the equator, 20 deg past the data
    rb = sg.reach(cap_model, q0, _cap_xy, goals, support=0.1)
    st = np.asarray(rb.status)
    assert st[0] == 0 and st[1] == 0 and st[2] == sg.Status.OUTSIDE_SUPPORT  # not silently kept
    assert float(rb.support_distance[2]) > 0.2
    # project a point off the sphere back onto it: the nearest sphere point is q/|q|
    q = np.array([0.2, 0.1, 1.1])
    p = sg.project(cap_model, q)
    np.testing.assert_allclose(np.asarray(p.q), q / np.linalg.norm(q), atol=5e-3)
    assert int(p.status) == sg.Status.SUCCESS and float(p.support_distance) <= float(cap_model.support)
    with pytest.raises(ValueError, match="x_goal"):
        sg.reach(cap_model, q0, _cap_xy, np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="q"):
        sg.project(cap_model, q[:2])


def test_staged_batch_equals_per_path(cap_model, patch_case):
    """The batched pipeline in the GPU's batch mode (every loop under `staged_while`, each start loop
    stepping only its paths) gives every path the iterations of its own single-path run: detoured,
    clear, force-bent and infeasible cases mixed in one batch."""
    from skillgeo.geodesics import Algorithm1, ConstrainedGeodesic, constrained_path, constrained_paths

    qs, qe, obs = patch_case
    rng = np.random.default_rng(5)
    A, Bq = sample_cap(rng, 5, 60.0), sample_cap(rng, 5, 60.0)
    QS = np.concatenate([[qs, qs, qs], A])
    QE = np.concatenate([[qe, qe, qe], Bq])
    m = len(obs)
    O = np.tile(obs, (len(QS), 1, 1))
    M = np.ones((len(QS), m), bool)
    M[1, 40:] = False  # a smaller patch
    O[2] += 0.3 * np.array([0.0, 1.0, 0.0])  # off the path: within force range or clear
    O[3, :] = QS[3]  # infeasible: the start inside the clearance
    method = ConstrainedGeodesic(algorithm1=Algorithm1(max_iter=300), n_points=24)
    B = len(QS)
    args = (jnp.asarray(QS), jnp.asarray(QE), jnp.asarray(O), jnp.asarray(M))
    # the GPU's batch mode, run here: stages (B, 4), one hand-on (one program, as users run it); the CPU's
    # ("map") against a single path: test_batch_with_masks_compiles_once
    batch = jax.jit(lambda mod, *a: constrained_paths(mod, *a, method, sizes=(B, 4), mode="staged"))(cap_model, *args)
    assert bool(jnp.any(batch.detour)) and not bool(jnp.all(batch.detour))
    assert int(batch.status[3]) == sg.Status.ENDPOINT_IN_CLEARANCE
    single = jax.jit(lambda mod, *a: constrained_path(mod, *a, method))
    for i in range(B):
        one = single(cap_model, jnp.asarray(QS[i]), jnp.asarray(QE[i]), jnp.asarray(O[i]), jnp.asarray(M[i]))
        for f in ("iterations", "status", "detour", "constraint_ok"):
            assert bool(getattr(batch, f)[i] == getattr(one, f)), (i, f)
        np.testing.assert_allclose(np.asarray(batch.path[i]), np.asarray(one.path), rtol=0, atol=1e-9)
        np.testing.assert_allclose(float(batch.geodesic_length[i]), float(one.geodesic_length), rtol=1e-12)
