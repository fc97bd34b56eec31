"""The chunked, restart-batched LSML alternation (skillgeo.manifold.alternation) against references:
the chunked edge sums equal the one-chunk sums and dense numpy formulas to 1e-12 (float64), the
small SPD solve equals numpy's, and the opt-in "tangent" stopping rule stops where its criterion
says (a test that fails if the rule stopped early, late, or changed the iterates)."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skillgeo as sg
from conftest import sample_cap
from skillgeo.manifold import alternation as alt
from skillgeo.manifold.lsml import centre_residuals, eps_step


@pytest.fixture(scope="module")
def edges_problem():
    rng = np.random.default_rng(0)
    R, E, f, D, d = 3, 2048, 5, 4, 3
    Phi = rng.uniform(size=(E, f))
    Phi[-100:] = 0.0  # padding rows
    Delta = rng.normal(size=(E, D))
    Delta[-100:] = 0.0
    theta = rng.normal(size=(R, f, D, d))
    eps = rng.normal(size=(R, E, d))
    return tuple(jnp.asarray(a) for a in (Phi, Delta, theta, eps))


@pytest.mark.parametrize("layout", ["restart", "edge"])
def test_chunked_normal_equations_match_dense(edges_problem, layout):
    Phi, Delta, _, eps = edges_problem
    R, E, d = eps.shape
    f = Phi.shape[1]
    one = alt.normal_equations(eps, Phi, Delta, E, layout)
    four = alt.normal_equations(eps, Phi, Delta, 512, layout)
    P, De, ep = np.asarray(Phi), np.asarray(Delta), np.asarray(eps)
    for r in range(R):
        Z = (P[:, :, None] * ep[r][:, None, :]).reshape(E, f * d)
        np.testing.assert_allclose(np.asarray(one[0][r]), Z.T @ Z, rtol=1e-12, atol=1e-12 * E)
        np.testing.assert_allclose(np.asarray(four[0][r]), Z.T @ Z, rtol=1e-12, atol=1e-12 * E)
        np.testing.assert_allclose(np.asarray(four[1][r]), Z.T @ De, rtol=1e-12, atol=1e-12 * E)
    np.testing.assert_allclose(np.asarray(four[0]), np.asarray(one[0]), rtol=1e-12, atol=1e-12 * E)


@pytest.mark.parametrize("layout", ["restart", "edge"])
def test_chunked_eps_step_and_data_match_reference(edges_problem, layout):
    Phi, Delta, theta, _ = edges_problem
    E = Phi.shape[0]
    lam = 1e-3
    eps4, data4, e24 = alt.eps_and_data(theta, Phi, Delta, lam, 512, layout)
    eps1, data1, _ = alt.eps_and_data(theta, Phi, Delta, lam, E, layout)
    for r in range(theta.shape[0]):
        ref = np.asarray(eps_step(theta[r], Phi, Delta, lam))  # the per-edge LU solve
        np.testing.assert_allclose(np.asarray(eps4[r]), ref, rtol=1e-10, atol=1e-12)
        H = np.einsum("ek,kDd->eDd", np.asarray(Phi), np.asarray(theta[r]))
        res = np.einsum("eDd,ed->eD", H, ref) - np.asarray(Delta)
        np.testing.assert_allclose(float(data4[r]), np.sum(res**2), rtol=1e-12)
        np.testing.assert_allclose(float(e24[r]), np.sum(ref**2), rtol=1e-10)
    assert np.all(np.asarray(eps4)[:, -100:] == 0.0)  # padding rows give eps = 0
    np.testing.assert_allclose(np.asarray(data4), np.asarray(data1), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(eps4), np.asarray(eps1), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("d", [1, 3, 6])
def test_edge_gram_equals_the_per_edge_products(d):
    """H_e^T H_e by `edge_gram` (H_e transposed, [R, C, d, D]) against numpy's per-edge matrix products,
    float64 to 1e-12 and float32 to 1e-5 (relative to the largest entry)."""
    rng = np.random.default_rng(d)
    H = rng.normal(size=(2, 64, 5, d))
    ref = np.einsum("rcDa,rcDb->rcab", H, H)
    for dt, tol in ((jnp.float64, 1e-12), (jnp.float32, 1e-5)):
        G = np.asarray(alt.edge_gram(jnp.asarray(np.swapaxes(H, -1, -2), dt)), np.float64)
        np.testing.assert_allclose(G, ref, rtol=0, atol=tol * np.abs(ref).max())


def test_chunked_scatter_and_centre_sums(edges_problem):
    Phi, Delta, theta, eps = edges_problem
    ref = np.einsum("ek,eD,eF->kDF", np.asarray(Phi), np.asarray(Delta), np.asarray(Delta))
    np.testing.assert_allclose(np.asarray(alt.local_scatter(Phi, Delta, 512)), ref, rtol=1e-12, atol=1e-10)
    a = centre_residuals(theta[0], eps[0], Phi, Delta, 512)
    b = centre_residuals(theta[0], eps[0], Phi, Delta)
    H = np.einsum("ek,kDd->eDd", np.asarray(Phi), np.asarray(theta[0]))
    r2 = np.sum((np.einsum("eDd,ed->eD", H, np.asarray(eps[0])) - np.asarray(Delta)) ** 2, axis=1)
    w = np.abs(np.asarray(Phi))
    np.testing.assert_allclose(np.asarray(a), (w.T @ r2) / (w.T @ np.sum(np.asarray(Delta) ** 2, axis=1)), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)


@pytest.mark.parametrize("d", [1, 2, 4, 6, 9])
def test_spd_solve_matches_numpy(d):
    rng = np.random.default_rng(d)
    M = rng.normal(size=(50, d, d))
    A = M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(d)
    b = rng.normal(size=(50, d))
    x = np.asarray(alt.spd_solve(jnp.asarray(A), jnp.asarray(b)))
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-9, atol=1e-12)


def test_chunk_size_does_not_change_the_fit():
    """A fit streamed in chunks of 512 edges equals the one-chunk fit to rounding (float64)."""
    X = sample_cap(np.random.default_rng(0), 200)
    E = sg.neighborhood_graph(X)
    assert len(E) > 1024  # several chunks of 512
    kw = dict(key=jax.random.key(0), restarts=2, store_paths=False)
    a = sg.fit(X, E, 2, 6, options=sg.FitOptions(max_iter=10), **kw)
    b = sg.fit(X, E, 2, 6, options=sg.FitOptions(max_iter=10, chunk=512), **kw)
    np.testing.assert_allclose(np.asarray(b.theta), np.asarray(a.theta), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(b.diagnostics.objective_history),
                               np.asarray(a.diagnostics.objective_history), rtol=1e-10)


def test_edge_layout_gives_the_restart_layouts_fit():
    """The GPU's edge-major layout of the edge passes (`alternation.LAYOUTS`), run here on the CPU, gives
    the CPU's restart-major fit to rounding (float64), with the heldout rule's extra pass too."""
    X = sample_cap(np.random.default_rng(0), 200)
    E = sg.neighborhood_graph(X)
    kw = dict(key=jax.random.key(0), restarts=3, store_paths=False)
    for stop in ("objective", "heldout"):
        a, b = (sg.fit(X, E, 2, 6, options=sg.FitOptions(max_iter=10, chunk=512, stop=stop, layout=lay), **kw)
                for lay in ("restart", "edge"))
        np.testing.assert_allclose(np.asarray(b.theta), np.asarray(a.theta), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(b.diagnostics.objective_history),
                                   np.asarray(a.diagnostics.objective_history), rtol=1e-10)
    assert alt.resolve_layout("auto") == alt.LAYOUTS["cpu"] == "restart"


def _moves(m1, m2):
    """Largest tangent-plane move at the centres between two models (root sum of squared sines)."""
    Q1, Q2 = (np.asarray(jax.vmap(sg.tangent_basis, in_axes=(None, 0))(m, m1.centres)) for m in (m1, m2))
    M = Q2 - np.einsum("kDa,kFa,kFb->kDb", Q1, Q1, Q2)
    return float(np.sqrt(np.max(np.sum(M**2, axis=(1, 2)))))


def test_tangent_stopping_rule_stops_where_the_planes_stop_moving():
    X = sample_cap(np.random.default_rng(1), 150)
    E = sg.neighborhood_graph(X)
    kw = dict(key=jax.random.key(2), restarts=1, store_paths=False)
    tol = 3e-3
    m = sg.fit(X, E, 2, 6, options=sg.FitOptions(stop="tangent", tol_tangent=tol, max_iter=40), **kw)
    k = int(m.diagnostics.n_iter)
    assert 2 < k < 40, k  # it stopped, and not before the 2 alternations it must run
    full = sg.fit(X, E, 2, 6, options=sg.FitOptions(tol=0.0, max_iter=40), **kw)  # never stops early
    L, Lf = np.asarray(m.diagnostics.objective_history), np.asarray(full.diagnostics.objective_history)
    np.testing.assert_array_equal(L[:k], Lf[:k])  # the rule only truncates the same iterates
    assert np.all(np.isnan(L[k:])) and int(full.diagnostics.n_iter) == 40
    # the criterion: the k-th alternation moved the planes by <= tol, the one before by more
    prev = sg.fit(X, E, 2, 6, options=sg.FitOptions(tol=0.0, max_iter=k - 1), **kw)
    prev2 = sg.fit(X, E, 2, 6, options=sg.FitOptions(tol=0.0, max_iter=k - 2), **kw) if k > 3 else None
    assert _moves(prev, m) <= tol * (1 + 1e-6)
    if prev2 is not None:
        assert _moves(prev2, prev) > tol


@pytest.mark.parametrize("d, calls", [(4, 0), (17, 2)])
def test_tangent_change_makes_at_most_one_lapack_call_at_a_time(d, calls):
    """Two independent batched LAPACK calls in one XLA:CPU program can deadlock jaxlib's thread pool
    (the opt-in tangent stop hung at n=2000, D=30, d=6, 40 RBFs): `tangent_change` orthonormalises by
    fused Gram-Schmidt up to d = 16 and beyond in one Cholesky and one triangular solve (dependent);
    its values equal numpy's principal-angle formula."""
    rng = np.random.default_rng(d)
    f, D = 3, d + 2
    new, old = rng.normal(size=(2, 2, f, D, d))
    Pc = np.eye(f)
    hlo = jax.jit(alt.tangent_change).lower(new, old, Pc).compile().as_text()
    assert len(re.findall(r"custom-call\(", hlo)) == calls
    ref = []
    for r in range(2):
        Qn, Qo = (np.linalg.qr(t[r])[0] for t in (new, old))  # any orthonormal bases of the same planes
        ref.append(np.sqrt(max(np.sum((Qn[k] - Qo[k] @ Qo[k].T @ Qn[k]) ** 2) for k in range(f))))
    np.testing.assert_allclose(np.asarray(alt.tangent_change(new, old, Pc)), ref, rtol=1e-10)


def test_bad_stop_options():
    X = sample_cap(np.random.default_rng(0), 30)
    E = sg.neighborhood_graph(X)
    for opts, name in [(sg.FitOptions(stop="never"), "options.stop"), (sg.FitOptions(chunk=1000), "options.chunk"),
                       (sg.FitOptions(layout="column"), "options.layout"),
                       (sg.FitOptions(tol_tangent=-1.0), "options.tol_tangent")]:
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            sg.fit(X, E, 2, 5, key=jax.random.key(0), options=opts)


@pytest.mark.parametrize("normalized", [True, False])
def test_edge_terms_one_loop_body_and_values(normalized):
    """`problem.edge_terms` evaluates the features chunk by chunk in one loop, so its compiled program
    is the same size for 3 and for 12 chunks of edges (a Python loop over chunks unrolled one copy per
    chunk: a GPU compile that outlasted the fit at n = 10^4); the features equal numpy's Gaussian RBFs
    (softmax-normalised, or with a constant feature) at the midpoints and the endpoints."""
    from skillgeo.manifold.problem import edge_terms

    rng = np.random.default_rng(1)
    X, c, w = rng.normal(size=(300, 4)), rng.normal(size=(6, 4)), 0.8

    def n_ops(E):
        edges = jnp.zeros((E, 2), jnp.int32)
        hlo = jax.jit(edge_terms, static_argnums=(4, 5)).lower(X, c, w, edges, normalized, 512).as_text()
        return len(hlo.splitlines())

    assert n_ops(3 * 512 + 7) == n_ops(12 * 512 + 7)
    edges = rng.integers(0, 300, size=(2 * 512 + 70, 2))
    Delta, Phi, dPhi, s2, Pc = edge_terms(jnp.asarray(X), jnp.asarray(c), w, jnp.asarray(edges), normalized, 512)

    def phi(p):  # [m, D] -> [m, f]
        g = np.exp(-0.5 * ((p[:, None] - c[None]) ** 2).sum(-1) / w**2)
        return g / g.sum(1, keepdims=True) if normalized else np.concatenate([g, np.ones((len(p), 1))], 1)

    xi, xj = X[edges[:, 0]], X[edges[:, 1]]
    np.testing.assert_allclose(np.asarray(Phi), phi(0.5 * (xi + xj)), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(np.asarray(dPhi), phi(xi) - phi(xj), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(np.asarray(Delta), xj - xi, rtol=1e-14)
    np.testing.assert_allclose(float(s2), np.mean(np.sum((xj - xi) ** 2, 1)), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(Pc), phi(c), rtol=1e-10)


def test_lapack_audit_flags_independent_calls_and_public_programs_have_none(cap_model):
    """The HLO audit (tests/lapack_audit.py) flags two independent batched Cholesky calls and not a
    dependent pair; the fit's tangent stop at d = 17 (its Cholesky path, 2 LAPACK calls) and `reach`
    (6) compile to programs whose LAPACK calls form one dependent chain.  (Audited once over the 3087
    programs compiled by the CLI, Nao, fit, task-space and arm7 tests: none had a concurrent pair.)"""
    from lapack_audit import concurrent_lapack_pairs

    a = jnp.eye(20)[None].repeat(3, 0)

    def hlo(f, *args):
        return jax.jit(f).lower(*args).compile().as_text()

    assert len(concurrent_lapack_pairs(hlo(lambda x, y: jnp.linalg.cholesky(x) + jnp.linalg.cholesky(y), a, a))) == 1
    assert concurrent_lapack_pairs(hlo(lambda x, y: jnp.linalg.cholesky(y + jnp.linalg.cholesky(x)), a, a)) == []
    rng = np.random.default_rng(0)
    new, old = rng.normal(size=(2, 2, 3, 19, 17))
    assert concurrent_lapack_pairs(hlo(alt.tangent_change, new, old, np.eye(3))) == []
    X = np.asarray(cap_model.samples)
    fk = lambda q: q[:2]  # noqa: E731
    assert concurrent_lapack_pairs(hlo(lambda q, g: sg.reach(cap_model, q, fk, g).q, X[0], X[5, :2])) == []
