"""Training data of the planar arm: task points in the upper half disc with their ``q*``, and a
visual trimesh of the true manifold (paper, section III-A)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np
import scipy.spatial

from skillgeo.robots.planar_arm.arm import PlanarArm
from skillgeo.robots.planar_arm.redundancy import solve_redundancy

__all__ = ["sample_task_points", "ReferenceSurface", "reference_surface"]


# --------------------------------------------------------------------------- #
# Data
# --------------------------------------------------------------------------- #
def _rng_from(key_or_seed) -> np.random.Generator:
    if isinstance(key_or_seed, (int, np.integer)):
        return np.random.default_rng(int(key_or_seed))
    try:  # JAX PRNG key (new-style or raw uint32[2])
        seed = int(jax.random.randint(key_or_seed, (), 0, 2**31 - 1))
    except Exception as e:  # pragma: no cover
        raise ValueError(f"key_or_seed must be an int or a jax PRNG key, got {key_or_seed!r}") from e
    return np.random.default_rng(seed)


def sample_task_points(key_or_seed, n: int, arm: PlanarArm = PlanarArm(), *,
                       max_radius_frac: float = 0.98, min_radius: float = 0.0,
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Random task points in the upper half disc and their ``q*`` (section III-A data).

    Points are uniform in ``{(x, y): y >= 0, min_radius <= |(x,y)| <= max_radius_frac * reach}``
    (for the default arm: inside ``[-1, 1] x [0, 1]``), by rejection sampling.
    The default margin ``0.98`` keeps away from the fully stretched (singular)
    boundary where ``dq*/dx`` is unbounded; use ``1.0`` for the paper's full disc.

    Returns:
      ``(x [n, 2], q [n, n_links])`` float64.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not 0 < max_radius_frac <= 1:
        raise ValueError(f"max_radius_frac must be in (0, 1], got {max_radius_frac}")
    rng = _rng_from(key_or_seed)
    R = max_radius_frac * arm.reach
    pts = np.empty((0, 2))
    while len(pts) < n:
        c = rng.uniform([-R, 0.0], [R, R], size=(2 * n + 16, 2))
        r = np.linalg.norm(c, axis=-1)
        pts = np.concatenate([pts, c[(r <= R) & (r >= min_radius)]])
    x = pts[:n]
    return x, solve_redundancy(arm, x) if n else np.empty((0, arm.n_links))


class ReferenceSurface(NamedTuple):
    """Visual trimesh of the true manifold (section III-A).

    x: task points ``[m, 2]`` (data first, then dense); q: ``q*(x)`` ``[m, n_links]``;
    triangles: vertex indices ``[t, 3]``; is_data: ``[m]`` bool (the first ``n_data``).
    """

    x: np.ndarray
    q: np.ndarray
    triangles: np.ndarray
    is_data: np.ndarray


def reference_surface(arm: PlanarArm = PlanarArm(), n_dense: int = 900, seed: int = 0, *,
                      n_data: int = 100, max_radius_frac: float = 0.98,
                      alpha: float = 2.5) -> ReferenceSurface:
    """``n_data`` data points + ``n_dense`` dense points, Delaunay-triangulated in task space.

    Triangles are dropped when their longest task-space edge exceeds
    ``alpha * median edge length`` (removes the long slivers along the hull
    of the sampled half disc), or when their centroid leaves the half disc.
    """
    x, q = sample_task_points(seed, n_data + n_dense, arm, max_radius_frac=max_radius_frac)
    tri = scipy.spatial.Delaunay(x).simplices
    e = np.stack([np.linalg.norm(x[tri[:, i]] - x[tri[:, (i + 1) % 3]], axis=-1) for i in range(3)], -1)
    emax = e.max(-1)
    cen = x[tri].mean(1)
    keep = (emax <= alpha * np.median(e)) & (cen[:, 1] >= 0) & (np.linalg.norm(cen, axis=-1) <= arm.reach)
    is_data = np.zeros(len(x), bool)
    is_data[:n_data] = True
    return ReferenceSurface(x, q, tri[keep], is_data)


