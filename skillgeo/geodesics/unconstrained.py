"""Optimal geodesic paths on a learnt manifold (paper section II-B).

Initial path, two ways (`init=`):

* ``"walk"`` (the paper's): from q_start, repeatedly step a fixed length along
  the tangent-space projection of the direction to q_end (midpoint rule),
  until within one step of q_end, then resample to n_points.  Cheap and needs no
  training data, but on a strongly bent manifold (or one whose patch does not
  close around the chord) the projected direction to the goal shrinks or turns
  away, and the walk stalls or leaves the data's support.
* ``"graph"`` (default, robust): the shortest path through the training
  samples on the model's neighbourhood graph from the sample nearest q_start to
  the one nearest q_end, resampled.  Every vertex lies on the manifold's support,
  so it follows the manifold however it curves.  Needs the stored shortest-path
  predecessors (`fit(..., store_paths=True)`); models without them use "walk".

Then alternate (both with fixed endpoints):

  stick:   q <- q - eta_M * N (2L)^{-1} N grad err_M(q)     (normal space; sticks to the manifold)
  shorten: q <- q - eta_L * P (2L)^{-1} P grad err_length(q)  (tangent space; shortens the path)

with err_length = sum ||q_i - q_{i-1}||^2, P = Q Q^T and N = I - P at each point,
and (2L)^{-1} the inverse Hessian of err_length (a Sobolev preconditioner: the
fixed points are those of the paper's plain projected gradient steps, reached in
tens instead of thousands of iterations).  The loop is one `lax.while_loop`
(or a `lax.scan`, `differentiable=True`) over a `GeodesicState`; it stops when
the largest per-point move falls under tol * length, or at max_iter.  A batch
runs it under `staged_while`, which hands the unfinished paths on to smaller
gathered batches, so the batch pays about its mean iteration count, not its
slowest path's (each path's iterates are those of its own loop).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._checks import as_finite_array
from skillgeo._jit import jit
from skillgeo.geodesics.path import (
    support_distance,
    err_manifold,
    clip_moves,
    frames,
    inv_laplacian,
    iterate,
    path_frames,
    path_length,
    resample,
    safe_norm,
    staged_while,
    stick_step,
    tangential,
)
from skillgeo.manifold.model import TangentModel, tangent_basis

__all__ = ["GeodesicResult", "GeodesicOptions", "geodesic", "initial_path", "STATUS"]

STATUS = {0: "converged", 1: "max_iter", 2: "non-finite"}


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["path", "length", "converged", "iterations", "status", "err_manifold"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class GeodesicResult:
    """path [n_points, D] (endpoints exactly q_start, q_end); length []; converged [];
    iterations []; status [] int (see STATUS); err_manifold [] final err_M."""

    path: jax.Array
    length: jax.Array
    converged: jax.Array
    iterations: jax.Array
    status: jax.Array
    err_manifold: jax.Array


@dataclasses.dataclass(frozen=True)
class GeodesicOptions:
    """Static settings (a change recompiles): points, init, iteration cap, reverse-mode support."""

    n_points: int = 32
    init: str = "graph"
    max_iter: int = 300
    differentiable: bool = False
    walk_steps: int = 0  # 0: 4 * n_points


class GeodesicState(NamedTuple):
    path: jax.Array  # [n, D]
    it: jax.Array  # []
    moved: jax.Array  # [] largest per-point move of the last iteration
    converged: jax.Array  # []
    err: jax.Array  # [] lowest err_M accepted so far
    scale: jax.Array  # [] step-size factor of the safeguard
    Q: jax.Array  # [n, D, d] tangent bases at the path's points
    Qm: jax.Array  # [n-1, D, d] and at its midpoints (carried: 2 frame evaluations per iteration)


def _walk_path(model: TangentModel, q0, q1, n_points: int, n_steps: int):
    """The paper's initialisation: walk along the tangent frames toward q1, resample."""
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


def _graph_path(model: TangentModel, q0, q1, n_points: int):
    """Shortest path through the training samples (nearest sample to each endpoint), resampled."""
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


def initial_path(model: TangentModel, q_start, q_end, opts: GeodesicOptions):
    """[n_points, D] initial path by `opts.init` ("graph" falls back to "walk" without paths)."""
    if opts.init == "graph" and model.pred is not None:
        return _graph_path(model, q_start, q_end, opts.n_points)
    n_steps = opts.walk_steps or 4 * opts.n_points
    return _walk_path(model, q_start, q_end, opts.n_points, n_steps)


def _loop(model, opts: GeodesicOptions, tol, eta_stick, eta_len, limit=None, feasible=None, err_ref="best"):
    """The alternating stick/shorten loop with a safeguard on err_M, as (start, step, done):
    `start(path0) -> GeodesicState`, `step(state) -> state`, `done(state) -> bool`, all for one path.

    `limit(old, new, c) -> new'` (optional) adjusts each trial path (e.g. undoes point moves);
    `feasible(path, c) -> bool` (optional) is one more acceptance test of an iteration; c is
    the loop's per-instance constants: `step(state, c)`, `done(state, c)` (None for none).
    `err_ref="current"` compares err_M with the last accepted value instead of the
    lowest (against obstacles err_M may rise a little as the path wraps them).
    These serve the tightening phase of `constrained_geodesic`.

    An iteration that raises err_M above twice the lowest value accepted so far (plus a floor 1e-6 L^2), or takes a
    point farther than `model.support` from every training sample, is rejected and
    both step sizes are halved; accepted iterations grow them back (x1.5, capped at
    the requested ones).  This keeps the path from cutting through the ambient
    space where the model is extrapolating (e.g. between swiss-roll layers).

    Converged: the largest point move of an accepted iteration is <= tol * max(L, 1e-6 *
    model.support); the floor keeps the rounding noise of a (near) zero-length path from
    counting as motion (with q_start == q_end the graph start is already the constant path).
    """
    Linv = inv_laplacian(opts.n_points, model.theta.dtype)

    def trial(s: GeodesicState):
        p = stick_step(model, s.path, s.Q, Linv, s.scale * eta_stick, Qm=s.Qm)
        Q = frames(model, p)
        g = 2.0 * (2.0 * p[1:-1] - p[:-2] - p[2:])  # grad err_length
        g = tangential(Q[1:-1], g)
        return p.at[1:-1].add(-clip_moves(s.scale * eta_len * tangential(Q[1:-1], Linv @ g), p))

    def step(s: GeodesicState, c=None) -> GeodesicState:
        p = trial(s)
        if limit is not None:
            p = limit(s.path, p, c)
        Q, Qm = path_frames(model, p)
        e = err_manifold(model, p, Qm)
        L = path_length(p)
        L_ref = jnp.maximum(L, 1e-6 * model.support)  # length scale of the tests, floored
        inside = jnp.all(support_distance(model, p) <= model.support)
        ok = (e <= 2.0 * s.err + 1e-6 * L_ref * L_ref) & jnp.isfinite(e) & inside
        if feasible is not None:
            ok = ok & feasible(p, c)
        keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
        moved = jnp.where(ok, jnp.max(safe_norm(p - s.path)), jnp.inf)
        scale = jnp.where(ok, jnp.minimum(1.0, 1.5 * s.scale), 0.5 * s.scale)
        new_ref = jnp.minimum(e, s.err) if err_ref == "best" else e
        return GeodesicState(keep(p, s.path), s.it + 1, moved, moved <= tol * L_ref,
                             keep(new_ref, s.err), scale, keep(Q, s.Q), keep(Qm, s.Qm))

    def done(s, c=None):
        return s.converged | (s.it >= opts.max_iter) | (s.scale < 1e-6)

    def start(path0):
        dt = path0.dtype
        Q0, Qm0 = path_frames(model, path0)
        return GeodesicState(
            path0, jnp.asarray(0), jnp.asarray(jnp.inf, dt), jnp.asarray(False),
            err_manifold(model, path0, Qm0), jnp.asarray(1.0, dt), Q0, Qm0,
        )

    return start, step, done


def _optimise(model, path0, opts: GeodesicOptions, tol, eta_stick, eta_len, consts=None, **loop_kw):
    """Run `_loop` on one path from path0 [n, D] (consts and keywords: see `_loop`)."""
    start, step, done = _loop(model, opts, tol, eta_stick, eta_len, **loop_kw)
    return iterate(lambda s: step(s, consts), lambda s: done(s, consts), start(path0), opts.max_iter,
                   opts.differentiable)


def _optimise_batch(model, path0, opts: GeodesicOptions, tol, eta_stick, eta_len, consts=None, active=None,
                    sizes=None, **loop_kw):
    """`_optimise` over a batch path0 [B, n, D] under `staged_while` (consts batched too;
    active [B]: the paths to optimise, the others come back as they start)."""
    start, step, done = _loop(model, opts, tol, eta_stick, eta_len, **loop_kw)
    return staged_while(step, done, jax.vmap(start)(path0), sizes, consts=consts, active=active)


def _result(model, s: GeodesicState) -> GeodesicResult:
    finite = jnp.all(jnp.isfinite(s.path))
    status = jnp.where(~finite, 2, jnp.where(s.converged, 0, 1))
    return GeodesicResult(
        path=s.path,
        length=path_length(s.path),
        converged=s.converged & finite,
        iterations=s.it,
        status=status.astype(jnp.int32),
        err_manifold=err_manifold(model, s.path, s.Qm),
    )


def _geodesic_one(model, q_start, q_end, opts: GeodesicOptions, tol, eta_stick, eta_len):
    path0 = initial_path(model, q_start, q_end, opts)
    return _result(model, _optimise(model, path0, opts, tol, eta_stick, eta_len))


def _geodesic_batch(model, q_start, q_end, opts: GeodesicOptions, tol, eta_stick, eta_len, stages=None):
    """[B, D] endpoints: the per-path loop under `staged_while` (the batch's slow tail runs on a
    gathered few, not on all B), or vmapped whole when differentiable."""
    if opts.differentiable:
        fn = partial(_geodesic_one, opts=opts, tol=tol, eta_stick=eta_stick, eta_len=eta_len)
        return jax.vmap(fn, in_axes=(None, 0, 0))(model, q_start, q_end)
    path0 = jax.vmap(initial_path, in_axes=(None, 0, 0, None))(model, q_start, q_end, opts)
    s = _optimise_batch(model, path0, opts, tol, eta_stick, eta_len, sizes=stages)
    return jax.vmap(_result, in_axes=(None, 0))(model, s)


@partial(jit, static_argnames=("opts",))
def _geodesic_jit(model, q_start, q_end, opts, tol, eta_stick, eta_len):
    if q_start.ndim == 2:
        return _geodesic_batch(model, q_start, q_end, opts, tol, eta_stick, eta_len)
    return _geodesic_one(model, q_start, q_end, opts, tol, eta_stick, eta_len)


def concrete_or_traced(x):
    """x as a numpy array when concrete, unchanged when traced (under grad/jit/vmap)."""
    try:
        return np.asarray(x)
    except jax.errors.TracerArrayConversionError:
        return x


def in_dtype(x, dtype, raw=None):
    """x in the model's dtype: a numpy array when concrete (the jitted call transfers it in its
    fast path; a jnp conversion here costs a dispatch per argument), else a jnp array.

    raw: the caller's argument that x was validated from; a jax array of x's shape is used as it
    is, so a batch-sharded input (`skillgeo.sharded`) stays sharded."""
    if isinstance(raw, jax.Array) and raw.shape == np.shape(x):
        x = raw
    if isinstance(x, np.ndarray):
        return np.asarray(x, dtype)
    return jnp.asarray(x, dtype)


def check_endpoints(model: TangentModel, q_start, q_end, n_points: int):
    """Boundary validation shared by the geodesic entry points; returns arrays in the model's dtype."""
    D = model.ambient_dim
    qs, qe = concrete_or_traced(q_start), concrete_or_traced(q_end)
    for name, q in (("q_start", qs), ("q_end", qe)):
        if q.ndim not in (1, 2) or q.shape[-1] != D:
            raise ValueError(f"{name}: expected shape [{D}] or [batch, {D}], got {q.shape}")
        if isinstance(q, np.ndarray):
            as_finite_array(q, name)
    if qs.shape != qe.shape:
        raise ValueError(f"q_end: shape {qe.shape} must match q_start's {qs.shape}")
    if not isinstance(n_points, (int, np.integer)) or n_points < 3:
        raise ValueError(f"n_points: must be an integer >= 3, got {n_points}")
    dt = model.theta.dtype
    return in_dtype(qs, dt, raw=q_start), in_dtype(qe, dt, raw=q_end)


def geodesic(
    model: TangentModel,
    q_start,
    q_end,
    *,
    n_points: int = 32,
    init: str = "graph",
    max_iter: int = 300,
    tol: float = 1e-6,
    eta_stick: float = 0.5,
    eta_length: float = 0.5,
    differentiable: bool = False,
) -> GeodesicResult:
    """Shortest path on the learnt manifold between two on-manifold poses.

    Args:
      model: a fitted `TangentModel`.
      q_start, q_end: [D] endpoints, or [B, D] for a batch (one compile for the
        whole batch, vmap inside the jit).
      n_points: via points including both endpoints (>= 3).
      init: "graph" (default) or "walk"; see the module docstring.
      max_iter, tol: stop when the largest point move <= tol * path length.
      eta_stick, eta_length: step sizes of the two alternating updates (0, 1].
      differentiable: run a fixed-length scan so `jax.grad` flows through.

    Returns:
      `GeodesicResult` (fields batched along a leading axis for batched input).
    """
    if init not in ("graph", "walk"):
        raise ValueError(f"init: expected 'graph' or 'walk', got {init!r}")
    qs, qe = check_endpoints(model, q_start, q_end, n_points)
    opts = GeodesicOptions(n_points=int(n_points), init=init, max_iter=int(max_iter), differentiable=bool(differentiable))
    return _geodesic_jit(model, qs, qe, opts, tol, eta_stick, eta_length)
