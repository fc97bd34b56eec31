"""Shared test setup: float64 for accuracy assertions, a persistent compilation cache,
and reference manifolds with analytic geometry."""

from __future__ import annotations

import os
from pathlib import Path

try:  # before jax: scikit-learn's compiled modules (and their OpenMP runtime) load before XLA starts its
    # threads.  Imported late, inside a test of a worker that had run XLA programs, it crashed that worker
    # once (a segfault in sklearn/__check_build's extension import, test_cap_great_circle_and_isomap).
    import sklearn.manifold  # noqa: F401
except ImportError:  # pragma: no cover - a test dependency
    pass

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", str(Path(__file__).resolve().parents[1] / ".jax_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(autouse=True)
def lapack_cholesky_after_each_test():
    """A test that runs MJX batches on the CPU in-process (the nao_walk experiment) switches the process to XLA's
    Cholesky lowering (`skillgeo.sim.use_xla_cholesky_on_cpu`, process-wide by design); the LAPACK lowering is
    restored after it, so that a later test in the same xdist worker that audits its programs' LAPACK calls
    (test_alternation) sees the programs users compile (found when the test order changed: two such failures)."""
    yield
    from skillgeo.sim import jax_compat

    if jax_compat.xla_cholesky_on_cpu_in_use():
        jax_compat.restore_lapack_cholesky_on_cpu()


def sample_cap(rng: np.random.Generator, n: int, max_polar_deg: float = 70.0) -> np.ndarray:
    """[n, 3] uniform samples of the unit sphere's cap with polar angle < max_polar_deg."""
    u = rng.uniform(np.cos(np.deg2rad(max_polar_deg)), 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    s = np.sqrt(1 - u**2)
    return np.stack([s * np.cos(phi), s * np.sin(phi), u], axis=1)


def sample_swiss_roll(rng: np.random.Generator, n: int, t_range=(1.5 * np.pi, 4.5 * np.pi), height=10.0):
    """Swiss roll x = (t cos t, h, t sin t); returns X [n, 3], t [n], h [n]."""
    t = rng.uniform(*t_range, n)
    h = rng.uniform(0.0, height, n)
    return np.stack([t * np.cos(t), h, t * np.sin(t)], axis=1), t, h


def roll_arclength(t):
    """Arc length of the spiral r = t from 0 to t: (t sqrt(1+t^2) + asinh t) / 2."""
    return 0.5 * (t * np.sqrt(1 + t**2) + np.arcsinh(t))


@pytest.fixture(scope="session")
def cap_data():
    rng = np.random.default_rng(0)
    return sample_cap(rng, 500), sample_cap(rng, 200, 65.0)


@pytest.fixture(scope="session")
def cap_model(cap_data):
    import skillgeo as sg

    X, _ = cap_data
    edges = sg.neighborhood_graph(X)
    return sg.fit(X, edges, 2, 20, key=jax.random.key(0))


@pytest.fixture(scope="session")
def roll_data():
    rng = np.random.default_rng(1)
    return sample_swiss_roll(rng, 1000), sample_swiss_roll(rng, 200, (1.7 * np.pi, 4.3 * np.pi), 10.0)


@pytest.fixture(scope="session")
def roll_model(roll_data):
    import skillgeo as sg

    (X, _, _), _ = roll_data
    edges = sg.neighborhood_graph(X)
    return sg.fit(X, edges, 2, 40, key=jax.random.key(0))
