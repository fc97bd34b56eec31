"""An obstacle-avoiding initial path through the training samples.

Algorithm 1 of the paper bends the unconstrained geodesic away from the
obstacle points with local forces.  When the no-go patch is wide compared with
the force range (2 ell) the repulsions inside it cancel, and a patch centred on
the path is a symmetric deadlock: the forces never decide on which side to
pass.  A global answer to "which side" is a shortest path on the model's
neighbourhood graph with the obstacles removed:

* a sample is blocked when an obstacle point lies within `radius` of it,
* an edge is blocked when its segment passes within `radius` of an obstacle
  point (point-segment distances from matrix products, [m, E] memory),
* shortest distances from the free sample nearest q_start by Bellman-Ford
  relaxation over the edge list (``segment_min``), until no vertex nearer than
  the goal sample improves,
* the path is walked back through the predecessors and resampled to n points.

The polyline stays outside `radius` of every obstacle point along its sample
to sample chords; Algorithm 1 then pulls it taut against the obstacle set.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

import dataclasses
from functools import partial
from typing import NamedTuple

from skillgeo.geodesics.driver import solve
from skillgeo.geodesics.path import resample
from skillgeo.manifold.model import TangentModel

__all__ = ["BellmanFord", "WalkBack", "RelaxGraph", "detour_path", "detour_vertices", "segment_clearances",
           "segment_distances"]


class RelaxGraph(NamedTuple):
    """Directed edges src [2E] -> dst [2E] with weights w [2E] (inf: blocked), and the target vertex t []."""

    src: jax.Array
    dst: jax.Array
    w: jax.Array
    t: jax.Array


class BellmanFordState(NamedTuple):
    dist: jax.Array  # [N] shortest distances found so far
    improved: jax.Array  # [] the last relaxation improved a vertex nearer than the target
    it: jax.Array  # []


@partial(jax.tree_util.register_dataclass, data_fields=[], meta_fields=["max_iter"])
@dataclasses.dataclass(frozen=True)
class BellmanFord:
    """Shortest distances by Bellman-Ford relaxation over an edge list (``segment_min``).

    y0: initial distances [N] (0 at the source, inf elsewhere); consts: a `RelaxGraph`.  It stops
    once no distance below dist[t] improves: with positive weights nothing longer can shorten the
    path to t, and every vertex on it is then final (so are their predecessors); at most max_iter
    (= N) relaxations."""

    max_iter: int

    def init(self, model, dist0, g: RelaxGraph):
        return BellmanFordState(dist0, jnp.asarray(True), 0)

    def step(self, model, s: BellmanFordState, g: RelaxGraph):
        new = jnp.minimum(s.dist, jax.ops.segment_min(s.dist[g.src] + g.w, g.dst, num_segments=s.dist.shape[0]))
        return BellmanFordState(new, jnp.any((new < s.dist) & (new < new[g.t])), s.it + 1)

    def terminate(self, model, s: BellmanFordState, g: RelaxGraph):
        return ~(s.improved & (s.it < self.max_iter))

    def finish(self, model, s: BellmanFordState, g: RelaxGraph):
        return s.dist


class WalkBackState(NamedTuple):
    v: jax.Array  # [] the current vertex
    k: jax.Array  # [] the next buffer slot (filled from the back)
    buf: jax.Array  # [N] the path's vertices, front-padded with the source


@partial(jax.tree_util.register_dataclass, data_fields=[], meta_fields=["max_iter"])
@dataclasses.dataclass(frozen=True)
class WalkBack:
    """The path t -> s walked back through predecessors into the tail of a buffer of N vertices
    pre-filled with s (as many steps as the path has hops, not N).  y0: t; consts: (pred [N], s)."""

    max_iter: int

    def init(self, model, t, consts):
        pred, s = consts
        return WalkBackState(t, jnp.asarray(self.max_iter - 1, pred.dtype), jnp.full((self.max_iter,), s, dtype=pred.dtype))

    def step(self, model, st: WalkBackState, consts):
        pred, _ = consts
        return WalkBackState(pred[st.v], st.k - 1, st.buf.at[st.k].set(st.v))

    def terminate(self, model, st: WalkBackState, consts):
        _, s = consts
        return ~((st.v != s) & (st.v >= 0) & (st.k >= 0))

    def finish(self, model, st: WalkBackState, consts):
        return st.buf


def segment_distances(a: jax.Array, b: jax.Array, obstacles: jax.Array) -> jax.Array:
    """[m, k] distances from obstacle points [m, D] to the segments [a_j, b_j] (a, b [k, D]).

    With v = b - a and t = clip(((o - a) . v) / ||v||^2, 0, 1):
    ||o - a - t v||^2 = ||o - a||^2 - 2 t (o - a) . v + t^2 ||v||^2, every term a
    matrix product, so no [m, k, D] difference tensor is formed.
    """
    v = b - a
    vv = jnp.sum(v * v, axis=1)  # [k]
    oa = obstacles @ a.T  # [m, k]
    ov = obstacles @ v.T
    av = jnp.sum(a * v, axis=1)
    dist_oa2 = jnp.sum(obstacles**2, axis=1)[:, None] - 2.0 * oa + jnp.sum(a * a, axis=1)[None, :]
    proj = ov - av[None, :]  # (o - a) . v
    t = jnp.clip(proj / jnp.maximum(vv, jnp.finfo(vv.dtype).tiny)[None, :], 0.0, 1.0)
    d2 = dist_oa2 - 2.0 * t * proj + t * t * vv[None, :]
    return jnp.sqrt(jnp.maximum(d2, 0.0))


def segment_clearances(a: jax.Array, b: jax.Array, obstacles: jax.Array, mask: jax.Array) -> jax.Array:
    """[k] distance from each segment [a_j, b_j] to its nearest valid obstacle point (inf if none)."""
    d = jnp.where(mask[:, None], segment_distances(a, b, obstacles), jnp.inf)
    return jnp.min(d, axis=0)


def detour_vertices(model: TangentModel, q0, q1, obstacles, mask, radius):
    """Shortest graph path between the free samples nearest q0 and q1 avoiding the obstacles.

    Returns (verts [N] sample indices s ... t, padded at the front by repeats of s;
    graph length []; found []).  Unreachable t: found is False and verts is not a path.
    """
    X = model.samples
    N = X.shape[0]
    far = jnp.asarray(jnp.inf, X.dtype)

    def clear_of_obstacles(a, b):  # [k] segments [a, b] at least radius from every valid obstacle
        return segment_clearances(a, b, obstacles, mask) >= radius

    e = model.edges
    i, j = e[:, 0], e[:, 1]
    seg_ok = clear_of_obstacles(X[i], X[j])  # [E]
    node_ok = clear_of_obstacles(X, X)  # [N] (zero-length segments: point distances)
    ok = seg_ok & node_ok[i] & node_ok[j]
    w = jnp.where(ok, jnp.sqrt(jnp.sum((X[j] - X[i]) ** 2, axis=1)), far)
    src = jnp.concatenate([i, j])
    dst = jnp.concatenate([j, i])
    w = jnp.concatenate([w, w])

    def nearest_free(q):
        d = jnp.sum((X - q) ** 2, axis=1)
        return jnp.argmin(jnp.where(node_ok, d, far))

    s, t = nearest_free(q0), nearest_free(q1)
    graph = RelaxGraph(src, dst, w, t)
    dist = solve(BellmanFord(max_iter=N), None, jnp.full((N,), far).at[s].set(0.0), graph).dist
    found = jnp.isfinite(dist[t]) & node_ok[s] & node_ok[t]

    # predecessor of v: the source of an incoming edge that attains dist[v]
    cand = dist[src] + w
    tight = (cand <= dist[dst]) & jnp.isfinite(cand)
    pred = jax.ops.segment_max(jnp.where(tight, src, -1), dst, num_segments=N)
    verts = solve(WalkBack(max_iter=N), None, t.astype(pred.dtype), (pred, s.astype(pred.dtype))).buf
    return verts, dist[t], found


def detour_path(model: TangentModel, q0, q1, obstacles, mask, radius, n_points: int):
    """Shortest graph path q0 -> q1 that keeps `radius` from valid obstacle points.

    Args:
      model: fitted model (its samples [N, D] and edges [E, 2]).
      q0, q1: [D] endpoints.  obstacles: [m, D], mask: [m] validity.
      radius: [] required distance of samples and edges from the obstacles.
      n_points: points of the resampled path.

    Returns:
      (path [n_points, D], found []) where found is False when the obstacles cut
      every graph path (then the path is the straight chord and should not be used).
    """
    X = model.samples
    verts, _, found = detour_vertices(model, q0, q1, obstacles, mask, radius)
    poly = jnp.concatenate([q0[None], X[verts], q1[None]])
    path = resample(poly, n_points)
    chord = q0 + jnp.linspace(0.0, 1.0, n_points, dtype=X.dtype)[:, None] * (q1 - q0)
    return jnp.where(found, path, chord), found
