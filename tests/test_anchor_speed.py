"""The data anchor's fast paths (issue 16's speed requirement): a field derived once per model object,
the residual as one product with a per-sample table, the certificate from the residual the loop
carries, and the geodesic's whole-spacing shorten clip.  Each against the plain computation."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import sample_cap

import skillgeo as sg
from skillgeo.geodesics.anchor import ANCHOR_WIDTH, anchor_field, anchor_residual, cached_anchor_field
from skillgeo.geodesics.stick_shorten import StickShorten, path_certificates
from skillgeo.geodesics.unconstrained import geodesic_path
from skillgeo.manifold.model import tangent_basis


@pytest.fixture(scope="module")
def cap_pairs():
    rng = np.random.default_rng(10)
    return sample_cap(rng, 40, 60.0), sample_cap(rng, 40, 60.0)


def test_derived_once_per_model_object_never_traced(cap_model):
    calls = []

    def compute(m):
        calls.append(1)
        return jnp.sum(m.samples)

    model = dataclasses.replace(cap_model)  # a fresh object: no memo yet
    a, b = model.derived("probe", compute), model.derived("probe", compute)
    assert len(calls) == 1 and a is b
    # a rebuilt model derives its own (its fields may differ); a traced one is never memoised
    dataclasses.replace(model).derived("probe", compute)
    assert len(calls) == 2
    jax.jit(lambda m: m.derived("probe", compute))(model)
    jax.jit(lambda m: m.derived("probe", compute))(jax.tree_util.tree_map(lambda x: x + 0, model))
    assert len(calls) == 4
    assert "probe" not in jax.tree_util.tree_map(lambda x: x, model).__dict__.get("_derived", {})
    assert cached_anchor_field(model) is cached_anchor_field(model)


def _direct_residual(model, X, F, points):
    """r(p) by the module docstring's formula, summed sample by sample in numpy (float64)."""
    d2 = ((points[:, None, :] - X[None]) ** 2).sum(-1)
    X_ = np.asarray(X)
    h = ANCHOR_WIDTH * np.median(np.sort(np.sqrt(((X_[:, None] - X_[None]) ** 2).sum(-1)), axis=1)[:, 1])
    out = []
    for p, row in zip(points, d2):
        w = np.exp(-(row - row.min()) / h**2)
        Qp = np.asarray(tangent_basis(model, jnp.asarray(p)))
        Np = np.eye(len(p)) - Qp @ Qp.T
        acc = sum(wi * ((np.eye(len(p)) - Fi @ Fi.T) + Np) @ (p - xi) for wi, Fi, xi in zip(w, F, X_))
        out.append(acc / (2 * w.sum()))
    return np.array(out)


def test_table_residual_equals_the_direct_sum(cap_model):
    field = anchor_field(cap_model)
    X = np.asarray(cap_model.samples)
    rng = np.random.default_rng(5)
    pts = X[rng.choice(len(X), 6)] * np.array([[1.0], [0.97], [1.03], [1.0], [0.9], [1.1]])  # on and off the cap
    pts = pts + 0.01 * rng.normal(size=pts.shape)
    want = _direct_residual(cap_model, X, np.asarray(field.frames), pts)
    got = np.asarray(anchor_residual(cap_model, field, jnp.asarray(pts)))
    np.testing.assert_allclose(got, want, atol=1e-12, rtol=1e-9)
    assert np.abs(want).max() > 1e-3  # the off-surface points do have a residual


def test_certificate_from_the_carried_residual_equals_a_full_evaluation(cap_model, cap_pairs):
    P, Q = cap_pairs
    g = sg.geodesic(cap_model, P[:4], Q[:4], n_points=24)
    field = anchor_field(cap_model)
    # jitted (one program each, not hundreds of eager ops): the kernels compose under a user's jit
    certify = jax.jit(lambda m, f, path: path_certificates(m, f, path))
    certify_carried = jax.jit(lambda m, f, path: path_certificates(m, f, path, r=anchor_residual(m, f, path)))
    full = []
    for path in np.asarray(g.path):
        path = jnp.asarray(path)
        full.append(certify(cap_model, field, path))
        carried = certify_carried(cap_model, field, path)
        np.testing.assert_allclose(np.asarray(carried), np.asarray(full[-1]), rtol=1e-12, atol=1e-15)
    # and the result's certificate is that full evaluation
    np.testing.assert_allclose(np.asarray(g.off_manifold), [float(f[1]) for f in full], rtol=1e-9, atol=1e-12)


def test_api_with_the_cached_field_equals_the_kernel_deriving_it(cap_model, cap_pairs):
    """geodesic() hands its program the field derived once; the kernel under a user's jit derives it
    in the program: the same paths."""
    P, Q = cap_pairs
    api = sg.geodesic(cap_model, P[0], Q[0], n_points=24)
    kernel = jax.jit(lambda m, a, b: geodesic_path(m, a, b, StickShorten(), n_points=24))(cap_model, P[0], Q[0])
    np.testing.assert_allclose(np.asarray(api.path), np.asarray(kernel.path), atol=1e-10)
    assert int(api.status) == int(kernel.status) and int(api.iterations) == int(kernel.iterations)


def test_first_call_under_a_users_jit_keeps_no_tracer(cap_model, cap_pairs):
    """A concrete model whose first API call runs inside a user's jit (the model closed over) gets
    the field computed in that program and keeps nothing: later calls, plain and jitted, work and
    agree (kept, the traced field leaked into every later call: UnexpectedTracerError)."""
    P, Q = cap_pairs
    fresh = dataclasses.replace(cap_model)  # a new object: no field derived yet
    fk = lambda q: q[:2]  # noqa: E731
    in_jit = jax.jit(lambda g: sg.reach(fresh, P[0], fk, g).q)(Q[0, :2])
    plain = sg.reach(fresh, P[0], fk, Q[0, :2]).q
    np.testing.assert_allclose(np.asarray(in_jit), np.asarray(plain), atol=1e-10)
    geo = jax.jit(lambda a: sg.geodesic(fresh, a, Q[1], n_points=24).length)(P[1])
    np.testing.assert_allclose(float(geo), float(sg.geodesic(fresh, P[1], Q[1], n_points=24).length), rtol=1e-10)


def test_whole_spacing_clip_reaches_the_half_spacing_result(cap_model, cap_pairs):
    """The geodesic's shorten clip (a whole mean spacing) against half of one: the same statuses and
    lengths (1e-4), and no more iterations on the batch."""
    P, Q = (jnp.asarray(a[:12]) for a in cap_pairs)
    run = jax.jit(lambda mod, clip: sg.geodesics.geodesic_paths(mod, P, Q, StickShorten(shorten_clip=clip), n_points=32))
    whole, half = run(cap_model, 1.0), run(cap_model, 0.5)
    np.testing.assert_array_equal(np.asarray(whole.status), np.asarray(half.status))
    ok = np.asarray(whole.converged)
    assert ok.mean() >= 0.9
    np.testing.assert_allclose(np.asarray(whole.length)[ok], np.asarray(half.length)[ok], rtol=1e-4)
    assert np.asarray(whole.iterations).sum() <= np.asarray(half.iterations).sum()
