"""A geodesic whose shortest path would leave the data is never reported as a success.

Reference nobody here wrote: plane geometry.  Samples of a flat annulus 1.5 <= r <= 3 (a tilted
plane in R^3), endpoints at r = 2.2, angles +-75 deg: the straight chord (the plane's geodesic)
passes r = 0.57, deep inside the hole and farther than `model.support` from every sample.  Every
path within the data's support lies in r >= 1.5 - support, so it is at least as long as the path
hugging that circle (two tangent segments and an arc), which is longer than the chord: no path
the solver may return is both a geodesic and on the data.  The loop rests with a point on the
support bound; that must read STALLED (never SUCCESS), single and batched, with every point
inside the support.

A per-point support safeguard with a KKT-style certificate under the bound was tried on this case
(2026-12-24) and rejected: its rest points hugged the bound over 105 deg instead of 30 deg,
4.63 against a lower bound of 4.38, yet passed the projected-step test.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import skillgeo as sg
from skillgeo import Status

R_IN, R_OUT, R_END, ANGLE = 1.5, 3.0, 2.2, np.deg2rad(75.0)


def _hug_length(rho: float) -> float:
    """Shortest plane path between the endpoints outside the disc of radius rho (< R_END cos ANGLE
    would be the chord): two tangent segments and the arc between their tangent points."""
    arc = 2.0 * ANGLE - 2.0 * np.arccos(rho / R_END)
    return 2.0 * np.sqrt(R_END**2 - rho**2) + rho * max(arc, 0.0)


@pytest.fixture(scope="module")
def annulus():
    rng = np.random.default_rng(0)
    n = 1500
    r = np.sqrt(rng.uniform(R_IN**2, R_OUT**2, n))
    th = rng.uniform(-np.pi, np.pi, n)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    X = np.stack([r * np.cos(th), r * np.sin(th), np.zeros(n)], 1) @ rot.T
    model = sg.fit(X, sg.neighborhood_graph(X), 2, 10, key=jax.random.key(0))

    def point(angle):
        return np.array([R_END * np.cos(angle), R_END * np.sin(angle), 0.0]) @ rot.T

    return X, rot, model, point(ANGLE), point(-ANGLE)


def test_shortest_path_leaving_the_data_is_not_a_success(annulus):
    X, rot, model, a, b = annulus
    s = float(model.support)
    assert R_END * np.cos(ANGLE) < R_IN - s  # the chord leaves the support: the premise of the test
    lower = _hug_length(R_IN - s)
    single = sg.geodesic(model, a, b, n_points=20)
    batch = sg.geodesic(model, np.stack([a, b]), np.stack([b, a]), n_points=20)
    for st, conv, path, length in [(single.status, single.converged, single.path, single.length)] + [
            (batch.status[k], batch.converged[k], batch.path[k], batch.length[k]) for k in range(2)]:
        path = np.asarray(path)
        assert int(st) == Status.STALLED and not bool(conv)
        sd = np.min(np.linalg.norm(path[:, None] - X[None], axis=-1), axis=1)
        assert np.all(sd <= s * (1 + 1e-9))  # the path stayed with the data ...
        assert float(length) >= lower * (1 - 1e-9)  # ... so it cannot be the plane's geodesic
        assert np.max(np.abs((path @ rot)[:, 2])) < 1e-6  # and on the plane
