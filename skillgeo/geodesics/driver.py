"""The one loop driver of every skillgeo solver (diffrax/optax style).

A solver is a small frozen dataclass pytree: numeric settings (tolerances, step sizes) are
traced data fields, shape settings (iteration caps, switches) static meta fields.  It
implements the protocol

    init(model, y0, consts)            -> state      (one instance)
    step(model, state, consts)         -> state
    terminate(model, state, consts)    -> bool []     (True: stop stepping this instance)
    finish(model, state, consts)       -> result      (a result pytree with a `status`)

with `consts` the per-instance constants (obstacles, goals; None for none).  `solve` drives it
in one of three modes:

* ``"while"``: one instance, a `lax.while_loop` (the fast path);
* ``"scan"``: one instance, a `lax.scan` of `solver.max_iter` steps whose body is skipped
  once terminated, so reverse-mode differentiation works (``differentiable=True``);
* ``"staged"``: a batch ([B, ...] y0 and consts), `staged_while`: the unfinished instances are
  handed on to smaller gathered batches, so a batch pays about its mean trip count, not its
  slowest instance's.  Every instance takes exactly the steps of its own ``"while"`` loop;
* ``"map"``: a batch, each instance its own ``"while"`` loop, one after the other (`lax.map`):
  no masked steps at all, and a solver's inner loops (the SQP's QP) stop at the instance's own
  trip count, not the batch's slowest.  On a CPU a vmapped step costs about the sum of its
  lanes' (bench_core's constrained batch of 64, float32, per path and step: SQP 496 us vmapped
  against 396 us mapped, Algorithm 1 96 / 87, stick/shorten 97 / 110), so the staged loop's
  masked lanes are pure cost there (`BATCH_MODES`).

`trip` packs k guarded steps into one while-loop trip (`STEPS_PER_TRIP`).
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp

__all__ = ["Solver", "solve", "iterate", "staged_while", "stage_sizes", "trip", "STEPS_PER_TRIP", "STAGES",
           "MODES", "CHUNK", "chunk_size", "SUB_BATCH", "sub_batch_size", "map_sub_batches", "backend", "batch_mode",
           "BATCH_MODES", "map_batch"]

MODES = ("while", "scan", "staged", "map")


class Solver(Protocol):
    """The protocol every skillgeo solver implements (see the module docstring)."""

    max_iter: int

    def init(self, model, y0, consts) -> Any: ...

    def step(self, model, state, consts) -> Any: ...

    def terminate(self, model, state, consts) -> jax.Array: ...

    def finish(self, model, state, consts) -> Any: ...


def solve(solver: Solver, model, y0, consts=None, *, mode: str = "while", sizes=None, active=None,
          steps_per_trip: int | None = None):
    """Run `solver` from y0 and return its final state (call `solver.finish` for the result).

    Args:
      solver: a `Solver`.  model: the fitted model (or any pytree the solver reads; not batched).
      y0: the solver's start (e.g. an initial path [n, D]); [B, ...] in modes "staged" and "map".
      consts: per-instance constants (a pytree, [B, ...] leaves in the batch modes) or None.
      mode: "while", "scan" (differentiable, `solver.max_iter` steps), "staged" or "map" (a batch).
      sizes: mode "staged" only (see `staged_while`).  active: [B] bool in the batch modes (see
        `staged_while`); [] bool in modes "while" and "scan": False stops the instance before its
        first step (under a user's vmap a lane that is not active costs no loop trips of its own).
      steps_per_trip: see `trip`.
    """
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
    if mode == "map":
        go = jnp.ones(jax.tree_util.tree_leaves(y0)[0].shape[:1], bool) if active is None else active
        return map_batch(lambda y, c, a: solve(solver, model, y, c, active=a, steps_per_trip=steps_per_trip),
                         y0, consts, go, mode="map")
    if mode == "staged":
        state = jax.vmap(lambda y, c: solver.init(model, y, c))(y0, consts)
        return staged_while(lambda s, c=None: solver.step(model, s, c), lambda s, c=None: solver.terminate(model, s, c),
                            state, sizes, consts=consts, active=active, steps_per_trip=steps_per_trip)
    state = solver.init(model, y0, consts)
    done = lambda s: solver.terminate(model, s, consts)  # noqa: E731
    if active is not None:
        done = lambda s, d=done: d(s) | ~active  # noqa: E731
    return iterate(lambda s: solver.step(model, s, consts), done, state, solver.max_iter, mode == "scan",
                   steps_per_trip=steps_per_trip)


def iterate(step, done, state, max_iter: int, differentiable: bool, steps_per_trip: int | None = None):
    """Run `state = step(state)` until `done(state)` or `max_iter` steps.

    A `lax.while_loop` for speed, or (differentiable=True) a `lax.scan` over
    max_iter steps whose body is skipped once done, so that reverse-mode
    differentiation works.
    """
    if not differentiable:
        return jax.lax.while_loop(lambda s: ~done(s), trip(step, done, steps_per_trip), state)

    def body(s, _):
        return jax.lax.cond(done(s), lambda x: x, step, s), None

    return jax.lax.scan(body, state, None, length=max_iter)[0]


# loop steps per while-loop trip (per check of the loop predicate), per backend: XLA:GPU reads the
# predicate back to the host after every trip, so k guarded steps per trip cut those round trips
# k-fold at the price of at most k - 1 masked (no-op) steps per instance and k copies of the body
STEPS_PER_TRIP = {"gpu": 1, "cpu": 1}


def backend() -> str:
    """"cpu" or "gpu" (any accelerator): the key of the per-backend tables here."""
    return "cpu" if jax.default_backend() == "cpu" else "gpu"


# the batch mode of the constrained pipeline per backend (`batch_mode`): on a GPU a vmapped step costs
# about one lane's up to thousands of lanes, on a CPU the sum of its lanes' (module docstring)
BATCH_MODES = {"cpu": "map", "gpu": "staged"}


def batch_mode(mode: str | None = None) -> str:
    """mode when given (checked), else `BATCH_MODES` for this backend."""
    mode = BATCH_MODES[backend()] if mode is None else mode
    if mode not in ("staged", "map"):
        raise ValueError(f"mode: expected 'staged' or 'map' for a batch, got {mode!r}")
    return mode


def map_batch(fn, *xs, mode: str | None = None):
    """fn applied to every instance of xs (pytrees with [B, ...] leaves): `jax.vmap` where `batch_mode(mode)`
    is "staged" (a GPU), one instance after another (`lax.map`) where it is "map" (a CPU: a vmapped
    solver loop would step every lane, masked, until the slowest is done, and run its inner loops to
    the slowest lane's trip count)."""
    if batch_mode(mode) == "map":
        return jax.lax.map(lambda a: fn(*a), xs)
    return jax.vmap(fn)(*xs)


def _where_done(fin, old, new):
    """Per instance: old where fin [B] (or a scalar) is True, else new (pytrees alike)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(fin.reshape(fin.shape + (1,) * (a.ndim - fin.ndim)), a, b),
                                  old, new)


def trip(step, done=None, k: int | None = None):
    """One while-loop trip of k steps (default `STEPS_PER_TRIP`), each a no-op once done(state)
    (the loop's own predicate), so the iterates are exactly those of one step per trip.
    done=None: step masks finished instances itself and is simply repeated."""
    k = STEPS_PER_TRIP[backend()] if k is None else int(k)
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
    d_shrink, d_small = STAGES[backend()]
    shrink, smallest = shrink or d_shrink, smallest or d_small
    sizes = [batch]
    while sizes[-1] // shrink >= smallest:
        sizes.append(sizes[-1] // shrink)
    return tuple(sizes)


# instances per chunk of a follow-up solve over a gathered few of a batch (the second start of
# `skillgeo.geodesics.unconstrained.geodesic_paths`), per backend: a chunk steps all its instances
# until its slowest is done; small on a CPU, whose cost is per instance (bench_core b64, 4 paths
# needing a second start: chunks of 8 cost +16% CPU time, of 4 +6%), the smallest stage on a GPU,
# whose trip costs the same up to there
CHUNK = {"cpu": 4, "gpu": STAGES["gpu"][1]}


def chunk_size(batch: int) -> int:
    """Static instances per chunk (`CHUNK`) for a batch of `batch`."""
    return min(int(batch), CHUNK[backend()])


# paths per sub-batch of a large batched solve, per backend (`map_sub_batches`; None: one batch).  On an H200 the
# staged geodesic loop costs 0.30 us per lane step at 4,096 paths and 0.42 us from 16,384 up (one vmapped step
# alone 0.44-0.49 us per path at every size: `benchmarks/bench_geodesic_parts.py`,
# `results/geodesic_parts_gpu_h200.json`; 16 calls of 4,096 took 544 ms against 680 ms for one of 65,536), so a
# larger batch runs as consecutive sub-batches of 4,096.  Timed on one H100 (`results/geodesic_subbatch_gpu_h100.json`
# against `geodesic_whole_batch_gpu_h100.json`, same machine): 117k against 78k paths/s at 16,384 and 65,536
SUB_BATCH = {"gpu": 4096, "cpu": None}


def sub_batch_size(batch: int) -> int | None:
    """The static sub-batch (`SUB_BATCH`) for a batch of `batch`, or None where the batch runs whole."""
    size = SUB_BATCH[backend()]
    return size if size is not None and int(batch) > size else None


def map_sub_batches(fn, size: int, *xs):
    """fn (a batch function: [b, ...] leaves in, a pytree of [b, ...] leaves out) over xs ([B, ...] leaves) in
    consecutive sub-batches of `size` (one `lax.map`; the last padded with copies of the first instance,
    whose results are dropped): fn's results for the B instances, batched along a leading axis."""
    batch = jax.tree_util.tree_leaves(xs)[0].shape[0]
    n_sub = -(-batch // size)
    pad = n_sub * size - batch

    def split(x):
        x = jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])]) if pad else x
        return x.reshape((n_sub, size) + x.shape[1:])

    out = jax.lax.map(lambda a: fn(*a), jax.tree_util.tree_map(split, xs))
    return jax.tree_util.tree_map(lambda y: y.reshape((n_sub * size,) + y.shape[2:])[:batch], out)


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
