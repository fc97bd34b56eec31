"""Several starts and the choice among their results (skillgeo.geodesics.multistart)."""

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

import skillgeo as sg
from skillgeo.geodesics.multistart import BEND, bent_starts, shortest_deliverable


class Res(NamedTuple):  # a result pytree with the fields the choice reads
    status: np.ndarray
    length: np.ndarray
    min_constraint: np.ndarray


OK, STALL, MAXIT, VIOL = sg.Status.SUCCESS, sg.Status.STALLED, sg.Status.MAX_ITER, sg.Status.CONSTRAINT_VIOLATED


def test_shortest_deliverable_against_a_plain_reading():
    status = np.array([[OK, STALL, MAXIT], [VIOL, MAXIT, VIOL], [MAXIT, STALL, OK]], np.int32)
    length = np.array([[2.0, 1.5, 0.5], [0.3, 0.2, 0.1], [0.1, 3.0, 2.5]])
    h = np.array([[0.0, 0.0, 0.0], [-0.3, -0.1, -0.2], [0.0, 0.0, 0.0]])
    res = Res(status, length, h)
    best, picked = shortest_deliverable(res)
    # row 0: the shorter failure (MAX_ITER 0.5) does not count, STALLED 1.5 beats SUCCESS 2.0 on length;
    # row 1: nothing deliverable, the largest min_constraint; row 2: SUCCESS 2.5 beats STALLED 3.0
    np.testing.assert_array_equal(best, [1, 1, 2])
    np.testing.assert_array_equal(picked.length, [1.5, 0.2, 2.5])
    np.testing.assert_array_equal(picked.status, [STALL, MAXIT, OK])


def test_bent_starts_are_the_path_and_symmetric_bends_normal_to_the_chord(cap_model):
    t = np.linspace(0.0, 1.0, 11)
    a, b = np.array([0.3, 0.0, np.sqrt(1 - 0.09)]), np.array([-0.3, 0.1, np.sqrt(1 - 0.1)])
    path = np.stack([(1 - s) * a + s * b for s in t])
    path /= np.linalg.norm(path, axis=1, keepdims=True)
    starts = np.asarray(bent_starts(cap_model, jnp.asarray(path)))
    d = cap_model.theta.shape[-1]
    assert starts.shape == (1 + 2 * (d - 1), 11, 3)
    np.testing.assert_allclose(starts[0], path, atol=0)
    np.testing.assert_allclose(starts[:, [0, -1]], np.broadcast_to(path[[0, -1]], (len(starts), 2, 3)), atol=1e-15)
    plus, minus = starts[1:d], starts[d:]
    np.testing.assert_allclose(0.5 * (plus + minus), np.broadcast_to(path, plus.shape), atol=1e-15)
    u = (b - a) / np.linalg.norm(b - a)
    bump = plus[0, 5] - path[5]  # the midpoint's push: BEND x length, normal to the chord
    L = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    np.testing.assert_allclose(np.linalg.norm(bump), BEND * L, rtol=1e-12)
    assert abs(bump @ u) < 1e-12
