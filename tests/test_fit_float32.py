"""`fit` in float32 (JAX's default, what users get) agrees with float64 and never returns NaN; bad
settings and non-finite models are refused with a ValueError naming the argument or the file
(issue 18, "No silent failures").

conftest.py turns jax_enable_x64 on for the whole suite; the float32 fits here run under
`jax.enable_x64(False)`.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import skillgeo as sg
from conftest import sample_cap
from skillgeo.manifold import io as model_io
from skillgeo.manifold import lsml


def _sphere_cap(rng, n, d, max_polar_deg=70.0):
    """[n, d + 1] uniform samples of the unit d-sphere's cap around the last axis."""
    out, c = [], np.cos(np.deg2rad(max_polar_deg))
    while sum(len(o) for o in out) < n:
        z = rng.normal(size=(4 * n + 100, d + 1))
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        out.append(z[z[:, -1] > c])
    return np.concatenate(out)[:n]


SMALL = dict(restarts=2, options=sg.FitOptions(max_iter=5))  # small fits share one compiled program


def _projectors(model, X):
    return np.asarray(jax.vmap(sg.projector, in_axes=(None, 0))(model, jnp.asarray(X)), np.float64)


def _fit32(X, E, dim, n_rbf, **kw):
    with jax.enable_x64(False):
        m = sg.fit(X, E, dim, n_rbf, key=jax.random.key(0), store_paths=False, **kw)
        return m, _projectors(m, X)


# cases that gave all-NaN models in float32 before (issue 18): the README call shape on 100 cap
# samples, and an n_rbf >= 15 setting of the float32/float64 grid (an arc of a circle in R^2);
# the whole grid (n, n_rbf, dim) is measured by a script, see the closing note
CASES = [("cap", 100, 20, 2), ("circle", 200, 20, 1)]


@pytest.mark.parametrize("name,n,n_rbf,dim", CASES, ids=[c[0] for c in CASES])
def test_float32_fit_is_finite_and_matches_float64(name, n, n_rbf, dim):
    rng = np.random.default_rng(0)
    if name == "cap":
        X = sample_cap(rng, n)
    else:
        R = np.linalg.qr(rng.normal(size=(dim + 1, dim + 1)))[0]
        X = _sphere_cap(rng, n, dim) @ R.T
    E = sg.neighborhood_graph(X)
    m32, P32 = _fit32(X, E, dim, n_rbf)
    assert m32.theta.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(m32.theta))) and np.isfinite(float(m32.diagnostics.residual))
    m64 = sg.fit(X, E, dim, n_rbf, key=jax.random.key(0), store_paths=False)
    assert m64.theta.dtype == jnp.float64
    # the same key gives the same centres in both precisions (drawn in float64)
    np.testing.assert_allclose(np.asarray(m32.centres), np.asarray(m64.centres), atol=1e-6)
    P64 = _projectors(m64, X)
    assert np.all(np.isfinite(P32))
    assert np.abs(P32 - P64).max() < 1e-3


def test_float32_n_rbf_equal_to_n_is_finite():
    X = sample_cap(np.random.default_rng(3), 20)
    E = sg.neighborhood_graph(X)
    m, P = _fit32(X, E, 2, 20, **SMALL)  # one RBF per sample
    assert np.all(np.isfinite(np.asarray(m.theta))) and np.all(np.isfinite(P))
    m64 = sg.fit(X, E, 2, 20, key=jax.random.key(0), store_paths=False, **SMALL)
    assert np.abs(P - _projectors(m64, X)).max() < 1e-3


def test_fit_refuses_bad_settings():
    X = sample_cap(np.random.default_rng(0), 30)
    E = sg.neighborhood_graph(X)
    k = jax.random.key(0)
    bad = [
        (dict(width_scale=-1.0), "width_scale"),
        (dict(width_scale=0.0), "width_scale"),
        (dict(width_scale=float("nan")), "width_scale"),
        (dict(width_scale=float("inf")), "width_scale"),
        (dict(width=float("inf")), "width"),
        (dict(width=-0.5), "width"),
        (dict(restarts=True), "restarts"),
        (dict(normalized="yes"), "normalized"),
        (dict(options=sg.FitOptions(lam_theta=-1e-6)), "options.lam_theta"),
        (dict(options=sg.FitOptions(lam_eps=float("nan"))), "options.lam_eps"),
        (dict(options=sg.FitOptions(tol=float("inf"))), "options.tol"),
        (dict(options=sg.FitOptions(max_iter=0)), "options.max_iter"),
    ]
    for kw, name in bad:
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            sg.fit(X, E, 2, 5, key=k, **kw)
    with pytest.raises(ValueError, match="dim"):
        sg.fit(X, E, 3, 5, key=k)  # dim >= D
    with pytest.raises(ValueError, match="dim"):
        sg.fit(X, E, 2.0, 5, key=k)
    # key=0 used to fail inside JAX ("invalid PRNG key data")
    for key in (0, np.float32(1.0), jax.random.split(k, 3)):
        with pytest.raises(ValueError, match="key.*jax.random.key"):
            sg.fit(X, E, 2, 5, key=key)
    sg.fit(X, E, 2, 5, key=jax.random.PRNGKey(0), **SMALL)  # raw uint32 keys still do


def test_fit_refuses_degenerate_samples():
    k = jax.random.key(0)
    same = np.tile([[0.1, 0.2, 0.97]], (10, 1))
    with pytest.raises(ValueError, match="X: all 10 samples are identical"):
        sg.fit(same, np.array([[0, 1], [1, 2]]), 2, 2, key=k)
    # 12 samples, only 4 distinct: n_rbf is bounded by the distinct ones
    X = np.repeat(sample_cap(np.random.default_rng(1), 4), 3, axis=0)
    with pytest.raises(ValueError, match="n_rbf: 5 RBFs but X has only 4 distinct samples"):
        sg.fit(X, sg.neighborhood_graph(X), 2, 5, key=k)
    with pytest.raises(ValueError, match="edges: every edge joins two identical samples"):
        sg.fit(X, np.array([[0, 1], [1, 2]]), 2, 2, key=k)


def test_fit_raises_instead_of_returning_non_finite(monkeypatch):
    """Whatever goes wrong in the solver, no model with NaN parameters comes back."""
    X = sample_cap(np.random.default_rng(0), 60)
    E = sg.neighborhood_graph(X)
    original = lsml.als_restarts

    def poisoned(theta0, *args):
        st = original(theta0, *args)
        return st._replace(theta=st.theta * jnp.nan)

    monkeypatch.setattr(lsml, "als_restarts", poisoned)
    with pytest.raises(ValueError, match="no restart gave finite parameters.*n_rbf.*width_scale"):
        sg.fit(X, E, 2, 5, key=jax.random.key(0), **SMALL)


@pytest.fixture(scope="module")
def small_model():
    X = sample_cap(np.random.default_rng(0), 60)
    return sg.fit(X, sg.neighborhood_graph(X), 2, 5, key=jax.random.key(0), **SMALL)


def test_save_load_refuse_non_finite(tmp_path, small_model):
    import dataclasses

    nan_model = dataclasses.replace(small_model, theta=small_model.theta.at[0, 0, 0].set(jnp.nan))
    with pytest.raises(ValueError, match="model: .*non-finite.*theta"):
        sg.save(tmp_path / "nan.npz", nan_model)
    assert not (tmp_path / "nan.npz").exists()
    p = sg.save(tmp_path / "good.npz", small_model)
    data = dict(np.load(p))
    for key in ("theta", "width", "centres"):
        bad = dict(data)
        bad[key] = np.full_like(bad[key], np.inf)
        path = tmp_path / f"bad_{key}.npz"
        np.savez(path, **bad)
        with pytest.raises(ValueError, match=f"bad_{key}.npz: model has non-finite parameters: {key}"):
            sg.load(path)


def test_load_paths_and_foreign_files(tmp_path, small_model):
    p = sg.save(tmp_path / "model", small_model)
    assert p == tmp_path / "model.npz"
    m = sg.load(tmp_path / "model")  # what save("model") wrote
    np.testing.assert_array_equal(np.asarray(m.theta), np.asarray(small_model.theta))
    with pytest.raises(FileNotFoundError):
        sg.load(tmp_path / "absent")
    np.save(tmp_path / "arr.npy", np.zeros(3))
    with pytest.raises(ValueError, match="arr.npy: not a skillgeo model file"):
        sg.load(tmp_path / "arr.npy")
    data = dict(np.load(p))
    for v in ("1.1", "one", np.array([1, 1])):
        data["version"] = np.asarray(v)
        q = tmp_path / "ver.npz"
        np.savez(q, **data)
        with pytest.raises(ValueError, match=r"ver\.npz: invalid model file version"):
            sg.load(q)
    with pytest.raises(ValueError, match="is a directory"):
        sg.load(tmp_path)


def test_save_honours_umask(tmp_path, small_model):
    for mask, mode in ((0o022, 0o644), (0o077, 0o600), (0o002, 0o664)):
        old = os.umask(mask)
        try:
            p = sg.save(tmp_path / f"m{mask:o}.npz", small_model)
        finally:
            os.umask(old)
        assert p.stat().st_mode & 0o777 == mode


def test_save_cleans_temp_files_of_killed_saves(tmp_path, small_model):
    sg.save(tmp_path / "m.npz", small_model)
    # a real save killed mid-write (SIGKILL while np.savez writes) leaves its hidden temp file
    code = (
        "import os, signal, numpy as np, skillgeo as sg\n"
        "from skillgeo.manifold import io\n"
        "m = sg.load(%r)\n"
        "def savez(fh, **kw):\n"
        "    fh.write(b'PK partial'); fh.flush(); os.kill(os.getpid(), signal.SIGKILL)\n"
        "np.savez = savez\n"
        "sg.save(%r, m)\n" % (str(tmp_path / "m.npz"), str(tmp_path / "killed.npz"))
    )
    r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert r.returncode == -signal.SIGKILL
    left = sorted(p.name for p in tmp_path.glob(".tmp-*.npz"))
    assert len(left) == 1 and not (tmp_path / "killed.npz").exists()
    # an old-style name (no owner recorded) counts as stale once old; a live owner's is kept
    old = tmp_path / ".tmp-abc123xy.npz"
    old.write_bytes(b"x")
    t = time.time() - 2 * model_io.STALE_TMP_S
    os.utime(old, (t, t))
    fresh = tmp_path / ".tmp-zz9fresh.npz"
    fresh.write_bytes(b"x")
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = tmp_path / f".tmp-{left[0].split('-')[1]}-{sleeper.pid}-live1234.npz"  # host as save writes it
        live.write_bytes(b"x")
        sg.save(tmp_path / "m2.npz", small_model)
        remaining = {p.name for p in tmp_path.glob(".tmp-*")}
        assert remaining == {fresh.name, live.name}, remaining
    finally:
        sleeper.kill()
        sleeper.wait()
    assert sg.load(tmp_path / "m2.npz").theta.shape == small_model.theta.shape
    assert Path(tmp_path / "m.npz").exists()


def test_float32_width_too_small_for_the_features():
    X = sample_cap(np.random.default_rng(0), 30)
    with jax.enable_x64(False), pytest.raises(ValueError, match="width: the RBF features are not finite"):
        sg.fit(X, sg.neighborhood_graph(X), 2, 5, key=jax.random.key(0), width=1e-25, **SMALL)
