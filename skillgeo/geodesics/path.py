"""Discrete-path utilities shared by geodesics, constrained geodesics and reaching.

A path is [n, D] via points q_1..q_n with fixed endpoints.  All functions act on
one path; vmap outside.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from skillgeo.manifold.model import TangentModel, tangent_basis

__all__ = [
    "frames",
    "path_frames",
    "tangential",
    "normal",
    "path_length",
    "resample",
    "safe_norm",
    "inv_laplacian",
    "err_manifold",
    "stick_step",
    "iterate",
    "staged_while",
    "stage_sizes",
    "trip",
]


def safe_norm(v: jax.Array, axis: int = -1) -> jax.Array:
    """||v|| with a zero (not NaN) gradient at v = 0."""
    s = jnp.sum(v * v, axis=axis)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def frames(model: TangentModel, points: jax.Array) -> jax.Array:
    """Orthonormal tangent bases Q [n, D, d] at points [n, D]."""
    return jax.vmap(tangent_basis, in_axes=(None, 0))(model, points)


def path_frames(model: TangentModel, path: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Tangent bases at the points and at the midpoints of path [n, D] in one evaluation:
    (Q [n, D, d], Qm [n-1, D, d]).  The loops carry both between iterations: the
    midpoint frames serve err_M and the next stick step, the point frames its projection."""
    n = path.shape[0]
    Q = frames(model, jnp.concatenate([path, 0.5 * (path[1:] + path[:-1])]))
    return Q[:n], Q[n:]


def tangential(Q: jax.Array, v: jax.Array) -> jax.Array:
    """Per-point tangent component Q Q^T v of v [n, D] (Q [n, D, d]).

    Written as products and sums, not batched matrix products: XLA fuses them into one loop
    kernel, where [n] tiny dot products would each be a library call (measured on CPU: a
    stick/shorten iteration 20% faster)."""
    c = jnp.sum(Q * v[:, :, None], axis=1)  # [n, d] = Q^T v
    return jnp.sum(Q * c[:, None, :], axis=2)


def normal(Q: jax.Array, v: jax.Array) -> jax.Array:
    """Per-point normal component (I - Q Q^T) v."""
    return v - tangential(Q, v)


def path_length(path: jax.Array) -> jax.Array:
    """Polyline length sum ||q_{i+1} - q_i||."""
    return jnp.sum(safe_norm(jnp.diff(path, axis=0)))


def resample(points: jax.Array, n: int) -> jax.Array:
    """[n, D] points equally spaced in arc length along the polyline points [m, D].

    Zero-length segments (repeated points, e.g. masked padding) are skipped.
    """
    seg = safe_norm(jnp.diff(points, axis=0))
    cum = jnp.concatenate([jnp.zeros((1,), seg.dtype), jnp.cumsum(seg)])
    s = jnp.linspace(0.0, 1.0, n, dtype=seg.dtype) * cum[-1]
    idx = jnp.clip(jnp.searchsorted(cum, s, side="right") - 1, 0, points.shape[0] - 2)
    t = (s - cum[idx]) / jnp.maximum(seg[idx], jnp.finfo(seg.dtype).tiny)
    t = jnp.clip(t, 0.0, 1.0)
    out = points[idx] + t[:, None] * (points[idx + 1] - points[idx])
    return out.at[0].set(points[0]).at[-1].set(points[-1])


def inv_laplacian(n: int, dtype) -> jax.Array:
    """[(n-2), (n-2)] inverse of the Hessian 2L of err_length over interior points.

    L = tridiag(-1, 2, -1) is the discrete Laplacian with fixed endpoints; using
    (2L)^{-1} as a preconditioner turns a gradient step into a Sobolev (H^1)
    gradient step, so the slowest (longest-wavelength) modes of the path no
    longer need O(n^2) iterations.  In closed form (the discrete Green's function,
    1-based i, j, m = n - 2):  (L^{-1})_ij = min(i, j) (m + 1 - max(i, j)) / (m + 1),
    so no LU factorisation enters the compiled programs.
    """
    m = n - 2
    i = jnp.arange(1, m + 1, dtype=dtype)
    lo = jnp.minimum(i[:, None], i[None, :])
    hi = jnp.maximum(i[:, None], i[None, :])
    return lo * (m + 1 - hi) / (2.0 * (m + 1))


def err_manifold(model: TangentModel, path: jax.Array, Qm: jax.Array | None = None) -> jax.Array:
    """err_M(q) = sum_i ||(I - P(qbar_i)) (q_{i+1} - q_i)||^2 (paper section II-B).

    The part of each consecutive difference that the tangent space at its midpoint
    cannot explain (the eps-minimisation of the paper's err_M in closed form).
    Qm [n-1, D, d]: the midpoint frames when already at hand.
    """
    if Qm is None:
        Qm = frames(model, 0.5 * (path[1:] + path[:-1]))
    return jnp.sum(normal(Qm, jnp.diff(path, axis=0)) ** 2)


def stick_step(model: TangentModel, path: jax.Array, Q: jax.Array, Linv: jax.Array, eta,
               Qm: jax.Array | None = None) -> jax.Array:
    """One preconditioned descent step on err_M along the normal space (interior points).

    q <- q - eta * N (2L)^{-1} N g, N = I - Q Q^T per point, with g the gradient of
    err_M for frozen midpoint frames (Gauss-Newton: g_i = 2 (N_{i-1/2} d_{i-1} - N_{i+1/2} d_i),
    d_i = q_{i+1} - q_i); differentiating the frames too makes the step unstable
    on strongly curved models.  Each point moves at most half the mean spacing.
    Q [n, D, d]: frames at the points; Qm [n-1, D, d]: at the midpoints (computed when None).
    """
    d = jnp.diff(path, axis=0)
    if Qm is None:
        Qm = frames(model, 0.5 * (path[1:] + path[:-1]))
    r = normal(Qm, d)  # [n-1, D]
    g = 2.0 * (r[:-1] - r[1:])
    step = normal(Q[1:-1], Linv @ normal(Q[1:-1], g))
    return path.at[1:-1].add(-clip_moves(eta * step, path))


def support_distance(model: TangentModel, points: jax.Array) -> jax.Array:
    """[n] distance from each point [n, D] to its nearest training sample."""
    X = model.samples
    # ||p||^2 - 2 p.x + ||x||^2: a matrix product instead of an [n, N, D] difference tensor
    d2 = jnp.sum(points**2, axis=1)[:, None] - 2.0 * points @ X.T + jnp.sum(X**2, axis=1)[None, :]
    return jnp.sqrt(jnp.maximum(jnp.min(d2, axis=1), 0.0))


def clip_moves(step: jax.Array, path: jax.Array, frac: float = 0.5) -> jax.Array:
    """Scale each row of step [k, D] down to at most frac * mean spacing of path (a trust region)."""
    ell = path_length(path) / (path.shape[0] - 1)
    n = safe_norm(step)
    return step * jnp.minimum(1.0, frac * ell / jnp.maximum(n, 1e-30))[:, None]


def iterate(step, done, state, max_iter: int, differentiable: bool):
    """Run `state = step(state)` until `done(state)` or `max_iter` steps.

    A `lax.while_loop` for speed, or (differentiable=True) a `lax.scan` over
    max_iter steps whose body is skipped once done, so that reverse-mode
    differentiation works.
    """
    if not differentiable:
        return jax.lax.while_loop(lambda s: ~done(s), trip(step, done), state)

    def body(s, _):
        return jax.lax.cond(done(s), lambda x: x, step, s), None

    return jax.lax.scan(body, state, None, length=max_iter)[0]


# loop steps per while-loop trip (per check of the loop predicate), per backend: XLA:GPU reads the
# predicate back to the host after every trip, so k guarded steps per trip cut those round trips
# k-fold at the price of at most k - 1 masked (no-op) steps per instance and k copies of the body
STEPS_PER_TRIP = {"gpu": 1, "cpu": 1}


def _backend() -> str:
    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def _where_done(fin, old, new):
    """Per instance: old where fin [B] (or a scalar) is True, else new (pytrees alike)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(fin.reshape(fin.shape + (1,) * (a.ndim - fin.ndim)), a, b),
                                  old, new)


def trip(step, done=None, k: int | None = None):
    """One while-loop trip of k steps (default `STEPS_PER_TRIP`), each a no-op once done(state)
    (the loop's own predicate), so the iterates are exactly those of one step per trip.
    done=None: step masks finished instances itself and is simply repeated."""
    k = STEPS_PER_TRIP[_backend()] if k is None else int(k)
    if k < 1:
        raise ValueError(f"k: expected at least one step per trip, got {k}")
    if k == 1:
        return step

    def body(s):
        for _ in range(k):
            s = step(s) if done is None else _where_done(done(s), s, step(s))
        return s

    return body


# each stage of `staged_while` keeps at most 1/shrink of the previous one's instances, and no
# stage is smaller than `smallest`: on a GPU a loop trip over fewer than ~100 paths costs the
# same launch latency as over 100, on a CPU the cost is per instance (each stage is one more copy
# of the loop body to compile: fewer, coarser stages keep the first call short)
STAGES = {"gpu": (8, 128), "cpu": (8, 8)}


def stage_sizes(batch: int, shrink: int | None = None, smallest: int | None = None) -> tuple[int, ...]:
    """Static capacities of the stages of `staged_while` for a batch: batch, batch/shrink, ... >= smallest
    (defaults per backend: `STAGES`)."""
    d_shrink, d_small = STAGES[_backend()]
    shrink, smallest = shrink or d_shrink, smallest or d_small
    sizes = [batch]
    while sizes[-1] // shrink >= smallest:
        sizes.append(sizes[-1] // shrink)
    return tuple(sizes)


def staged_while(step, done, state, sizes: tuple[int, ...] | None = None, consts=None, active=None,
                 steps_per_trip: int | None = None):
    """A batched `lax.while_loop` that stops paying for the finished instances.

    step, done: act on one instance (as for `iterate`), as step(s) / done(s), or as
    step(s, c) / done(s, c) when per-instance constants `consts` are given; state (and
    consts): batched along a leading axis [B, ...].  active: optional [B] bool, False for
    instances that are not to be stepped at all (they come back unchanged).

    A vmapped while loop runs every instance until the batch's *slowest* is done (the
    finished ones masked, not skipped), so a batch costs max_b(iterations_b) trips of the
    whole batch.  Here stage k runs a while loop over a gathered subset of sizes[k]
    instances (the unfinished ones first) until at most sizes[k+1] of them are
    unfinished, then hands those on; the last stage runs until all are done.  Cost
    ~ sum_k sizes[k] * (trips of stage k): for thousands of paths with a tail of slow
    ones, about the mean trip count instead of the maximum.

    Every instance takes exactly the steps it takes in `iterate` (a finished instance is
    never stepped again), so the results are those of the plain vmapped loop.  sizes:
    static stage capacities, sizes[0] == B (default `stage_sizes(B)`).  steps_per_trip:
    masked steps per loop trip (default `STEPS_PER_TRIP`); a stage may then hand on fewer
    than sizes[k+1] instances, never other iterates.
    """
    batch = jax.tree_util.tree_leaves(state)[0].shape[0]
    sizes = stage_sizes(batch) if sizes is None else tuple(sizes)
    if sizes[0] != batch or any(b > a for a, b in zip(sizes, sizes[1:])):
        raise ValueError(f"sizes: expected non-increasing stage sizes starting at the batch {batch}, got {sizes}")
    if active is None:
        active = jnp.ones((batch,), bool)
    one_step = (lambda sc: (step(sc[0], sc[1][0]), sc[1])) if consts is not None else (lambda sc: (step(sc[0]), sc[1]))
    one_done = (lambda sc: done(sc[0], sc[1][0]) | ~sc[1][1]) if consts is not None else (lambda sc: done(sc[0]) | ~sc[1][1])
    vstep, vdone = jax.vmap(one_step), jax.vmap(one_done)

    def masked_step(sub):
        return _where_done(vdone(sub), sub, vstep(sub))

    full = (state, (consts, active))
    idx = jnp.arange(batch)
    for k, cap in enumerate(sizes):
        hand_on = sizes[k + 1] if k + 1 < len(sizes) else 0
        sub = jax.tree_util.tree_map(lambda x: x[idx], full) if k else full
        sub = jax.lax.while_loop(lambda s: jnp.sum(~vdone(s)) > hand_on, trip(masked_step, None, steps_per_trip), sub)
        full = jax.tree_util.tree_map(lambda x, y: x.at[idx].set(y), full, sub) if k else sub
        if hand_on:
            # the unfinished first (a stable sort of the done flags), then fill up with finished ones
            idx = idx[jnp.argsort(vdone(sub), stable=True)[:hand_on]]
    return full[0]
