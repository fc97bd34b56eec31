"""Initial paths of the geodesic solvers (paper section II-B), two ways:

* ``"walk"`` (the paper's): from q_start, repeatedly step a fixed length along the tangent-space
  projection of the direction to q_end (midpoint rule), until within one step of q_end, then
  resample to n_points.  Cheap and needs no training data, but on a strongly bent manifold (or
  one whose patch does not close around the chord) the projected direction to the goal shrinks
  or turns away, and the walk stalls or leaves the data's support.
* ``"graph"`` (default, robust): the shortest path through the training samples on the model's
  neighbourhood graph from the sample nearest q_start to the one nearest q_end, resampled.
  Every vertex lies on the manifold's support, so it follows the manifold however it curves.
  Needs the stored shortest-path predecessors (`fit(..., store_paths=True)`); models without
  them use "walk".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from skillgeo.geodesics.path import resample, safe_norm
from skillgeo.manifold.model import TangentModel, tangent_basis

__all__ = ["INITS", "initial_path", "walk_path", "graph_path"]

INITS = ("graph", "walk")


def walk_path(model: TangentModel, q0: jax.Array, q1: jax.Array, n_points: int, n_steps: int) -> jax.Array:
    """[n_points, D] the paper's initialisation: n_steps walk steps along the tangent frames toward q1 [D]."""
    h = safe_norm(q1 - q0) / (0.5 * n_steps)

    def direction(p):
        Q = tangent_basis(model, p)
        v = Q @ (Q.T @ (q1 - p))
        return v / jnp.maximum(safe_norm(v), 1e-30)

    def step(p, _):
        remaining = safe_norm(q1 - p)
        k = direction(p)
        k = direction(p + 0.5 * jnp.minimum(h, remaining) * k)
        p_new = jnp.where(remaining > h, p + h * k, q1)
        return p_new, p_new

    _, pts = jax.lax.scan(step, q0, None, length=n_steps)
    poly = jnp.concatenate([q0[None], pts, q1[None]])
    return resample(poly, n_points)


def graph_path(model: TangentModel, q0: jax.Array, q1: jax.Array, n_points: int) -> jax.Array:
    """[n_points, D] shortest path through the training samples (nearest sample to each endpoint), resampled."""
    X = model.samples
    s = jnp.argmin(jnp.sum((X - q0) ** 2, axis=1))
    t = jnp.argmin(jnp.sum((X - q1) ** 2, axis=1))

    # pred[t, v] is the vertex before v on the path t -> v: walking back from s lists s ... t.
    def hop(v, _):
        nxt = jnp.where(v == t, t, model.pred[t, v])
        return nxt, v

    _, verts = jax.lax.scan(hop, s, None, length=model.max_hops + 1)
    poly = jnp.concatenate([q0[None], X[verts], X[t][None], q1[None]])
    # Both endpoints nearest the same sample: the detour through it would fold the path back on
    # itself (q0 -> x_s -> q1, twice their distance to x_s, shortened only slowly); go straight.
    straight = q0 + jnp.linspace(0.0, 1.0, poly.shape[0], dtype=q0.dtype)[:, None] * (q1 - q0)
    return resample(jnp.where(s == t, straight, poly), n_points)


def initial_path(model: TangentModel, q_start: jax.Array, q_end: jax.Array, n_points: int, init: str = "graph",
                 walk_steps: int = 0) -> jax.Array:
    """[n_points, D] initial path by `init` ("graph" falls back to "walk" without stored paths);
    walk_steps: steps of the walk (0: 4 * n_points)."""
    if init == "graph" and model.pred is not None:
        return graph_path(model, q_start, q_end, n_points)
    return walk_path(model, q_start, q_end, n_points, walk_steps or 4 * n_points)
