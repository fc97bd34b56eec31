"""Optimal geodesic paths on a learnt manifold (paper section II-B).

`geodesic` (the API: validation, one jit, batches) builds a `StickShorten` solver
(`skillgeo.geodesics.stick_shorten`), starts it from an initial path
(`skillgeo.geodesics.initial`: the graph path through the training samples, or the paper's
tangent walk) and drives it with `skillgeo.geodesics.driver.solve`: one `lax.while_loop` per
path, a `lax.scan` when `differentiable=True`, and for a batch `staged_while`, which hands the
unfinished paths on to smaller gathered batches so a batch pays about its mean iteration count.

`geodesic_path` / `geodesic_paths` are the un-jitted kernels (one path, a batch) that other
solvers and users compose inside their own jit.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.anchor import cached_anchor_field
from skillgeo.geodesics.driver import chunk_size, map_sub_batches, solve, stage_sizes, sub_batch_size
from skillgeo.geodesics.initial import INITS, initial_path
from skillgeo.geodesics.inputs import check_choice, check_count, check_endpoints, check_number, guard_reverse_mode
from skillgeo.geodesics.stick_shorten import GeodesicResult, StickShorten
from skillgeo.manifold.model import TangentModel
from skillgeo.status import Status

__all__ = ["GeodesicResult", "StickShorten", "geodesic", "geodesic_path", "geodesic_paths"]


def geodesic_path(model: TangentModel, q_start: jax.Array, q_end: jax.Array, solver: StickShorten = StickShorten(),
                  *, n_points: int = 32, init: str = "graph", walk_steps: int = 0,
                  differentiable: bool = False, second_start: bool = False) -> GeodesicResult:
    """One geodesic q_start [D] -> q_end [D] of n_points points (un-jitted kernel; see `geodesic`).
    second_start: a path whose first solve stops short of a geodesic (`needs_second`) is solved
    again from the other start (`second_init`), under `lax.cond` (the other paths pay nothing),
    keeping the better result (`take_second`); not with differentiable=True (the scan path has one
    start)."""
    solver = solver.anchored(model)
    path0 = initial_path(model, q_start, q_end, n_points, init, walk_steps)
    s = solve(solver, model, path0, mode="scan" if differentiable else "while")
    first = solver.finish(model, s)
    other = second_init(model, init)
    if differentiable or not second_start or other is None:
        return first

    def again(first):
        # the loop's done also tests need: under a user's vmap (cond -> select) the lanes that do
        # not need the second start take no loop trips of their own
        need = needs_second(solver, first)
        path1 = initial_path(model, q_start, q_end, n_points, other, walk_steps)
        second = solver.finish(model, solve(solver, model, path1, mode="while", active=need))
        return choose(first, second, need)

    return jax.lax.cond(needs_second(solver, first), again, lambda r: r, first)


def geodesic_paths(model: TangentModel, q_start: jax.Array, q_end: jax.Array, solver: StickShorten = StickShorten(),
                   *, n_points: int = 32, init: str = "graph", walk_steps: int = 0, differentiable: bool = False,
                   sizes=None, second_start: bool = False, mode: str = "staged") -> GeodesicResult:
    """A batch of geodesics [B, D] -> [B, D] (un-jitted kernel): the per-path loop under
    `staged_while` (stage capacities `sizes`, default per backend), or with mode "map" each path's loop
    in turn (`driver.solve`; on bench_core's CPU batch of 64 within 5% of staged, whose vectorised steps
    and short tail cost little, so staged stays the default on every backend), or vmapped whole when
    differentiable.  Each path takes exactly the iterations of `geodesic_path`, the second start
    included: the paths that need it are gathered into chunks of `driver.CHUNK` paths (a while loop over
    the chunks: none when no path needs it), so the other paths pay nothing.  A staged batch larger than
    the backend's `driver.SUB_BATCH` (default sizes) runs as consecutive sub-batches of that size."""
    solver = solver.anchored(model)
    if differentiable:
        fn = partial(geodesic_path, solver=solver, n_points=n_points, init=init, walk_steps=walk_steps,
                     differentiable=True)
        return jax.vmap(fn, in_axes=(None, 0, 0))(model, q_start, q_end)
    sub = sub_batch_size(q_start.shape[0]) if sizes is None and mode == "staged" else None
    if sub is not None:  # a batch larger than the backend's sub-batch: consecutive sub-batches (`driver.SUB_BATCH`)
        return map_sub_batches(partial(geodesic_paths, model, solver=solver, n_points=n_points, init=init,
                                       walk_steps=walk_steps, second_start=second_start, mode=mode), sub, q_start, q_end)
    start = jax.vmap(initial_path, in_axes=(None, 0, 0, None, None, None))
    path0 = start(model, q_start, q_end, n_points, init, walk_steps)
    s = solve(solver, model, path0, mode=mode, sizes=sizes)
    first = jax.vmap(solver.finish, in_axes=(None, 0))(model, s)
    other = second_init(model, init)
    if not second_start or other is None:
        return first
    batch = q_start.shape[0]
    cap = chunk_size(batch) if sizes is None else int(tuple(sizes)[-1])  # see `driver.CHUNK`
    need = needs_second(solver, first)
    order = jnp.argsort(~need, stable=True)  # the paths that need it first
    n_need = jnp.sum(need)

    def chunk(k, res):
        pos = k * cap + jnp.arange(cap)
        valid = pos < n_need
        idx = order[jnp.minimum(pos, batch - 1)]
        path1 = start(model, q_start[idx], q_end[idx], n_points, other, walk_steps)
        s1 = solve(solver, model, path1, mode=mode, active=valid, sizes=stage_sizes(cap))
        second = jax.vmap(solver.finish, in_axes=(None, 0))(model, s1)
        new = choose(jax.tree_util.tree_map(lambda x: x[idx], res), second, valid)
        put = jnp.where(valid, idx, batch)  # out of range: dropped (the clamped repeats)
        return jax.tree_util.tree_map(lambda x, y: x.at[put].set(y, mode="drop"), res, new)

    return jax.lax.fori_loop(0, (n_need + cap - 1) // cap, chunk, first)


def second_init(model: TangentModel, init: str) -> str | None:
    """The second start of a path whose first does not succeed: the other of "graph" and "walk"
    (None: the model has no stored graph paths, so "graph" would be the walk again)."""
    if model.pred is None:
        return None
    return "walk" if init == "graph" else "graph"


def needs_second(solver: StickShorten, first: GeodesicResult) -> jax.Array:
    """[] (or [B]) bool: the first solve stopped short of a geodesic, so another start may help: its
    status is STALLED, OFF_MANIFOLD or MAX_ITER *and* it is not first-order optimal (optimality >
    solver.optimality_tol).  A failed path that is first-order optimal is a geodesic of the learnt
    field that leaves the data (OFF_MANIFOLD at an optimum): another start converges to it again.
    Measured on bench_core's 256 pairs: 25 failures, 8 of them not optimal, 5 of those rescued by
    the walk (none of the 17 optimal ones); on the sparse-band cylinder (tests/test_second_start.py)
    15 of the 16 rescued failures were not optimal."""
    failed = jnp.isin(first.status, jnp.asarray([Status.STALLED, Status.OFF_MANIFOLD, Status.MAX_ITER]))
    return failed & ~(first.optimality <= solver.optimality_tol)


def take_second(first: GeodesicResult, second: GeodesicResult) -> jax.Array:
    """[] (or [B]) bool: keep the second result: it is certified (SUCCESS) and the first is not, or
    both are and it is shorter."""
    ok1, ok2 = first.status == Status.SUCCESS, second.status == Status.SUCCESS
    return ok2 & (~ok1 | (second.length < first.length))


def choose(first: GeodesicResult, second: GeodesicResult, ran: jax.Array) -> GeodesicResult:
    """Per path the better of two results (`take_second`, where the second ran: ran [] or [B]);
    iterations: both solves' together."""
    take = ran & take_second(first, second)
    out = jax.tree_util.tree_map(
        lambda a, b: jnp.where(take.reshape(take.shape + (1,) * (a.ndim - take.ndim)), b, a), first, second)
    return dataclasses.replace(out, iterations=first.iterations + jnp.where(ran, second.iterations, 0))


@partial(jit, static_argnames=("n_points", "init", "differentiable", "second_start"))
def _geodesic_jit(model, q_start, q_end, solver, n_points, init, differentiable, second_start=False):
    kernel = geodesic_paths if q_start.ndim == 2 else geodesic_path
    return kernel(model, q_start, q_end, solver, n_points=n_points, init=init, differentiable=differentiable,
                  second_start=second_start)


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
    second_start: bool = False,
) -> GeodesicResult:
    """Shortest path on the learnt manifold between two on-manifold poses.

    Args:
      model: a fitted `TangentModel`.
      q_start, q_end: [D] endpoints, or [B, D] for a batch (one compile for the
        whole batch, vmap inside the jit).
      n_points: via points including both endpoints (>= 3).
      init: "graph" (default) or "walk"; see `skillgeo.geodesics.initial`.
      max_iter, tol: stop when the largest point move <= tol * path length.
      eta_stick, eta_length: step sizes of the two alternating updates (0, 1].
      differentiable: run a fixed-length scan so `jax.grad` flows through (one start).
      second_start: a path whose first solve fails short of first-order optimality (`needs_second`)
        is solved again from the other start ("walk" after "graph", and back), keeping the certified
        (then the shorter) result; its iterations count both solves.  Opt-in: the other paths pay
        little at run time (bench_core b64 +6% CPU), but the program compiles the second solve too
        (cap, 2-core CPU: single 4.1 -> 6.6 s, batch of 16 4.3 -> 10.0 s cold).

    Returns:
      `GeodesicResult` (fields batched along a leading axis for batched input).
    """
    check_choice(init, "init", INITS)
    qs, qe = check_endpoints(model, q_start, q_end, n_points)
    solver = stick_shorten_solver(model, tol, eta_stick, eta_length, max_iter)
    solver = solver.anchored(model, cached_anchor_field(model))  # the field once per model object
    out = _geodesic_jit(model, qs, qe, solver, int(n_points), init, bool(differentiable), bool(second_start))
    return guard_reverse_mode(out, model, q_start, q_end, solver, differentiable=bool(differentiable))


def stick_shorten_solver(model: TangentModel, tol, eta_stick, eta_length, max_iter: int) -> StickShorten:
    """A `StickShorten` with its numeric settings in the model's dtype (numpy scalars when concrete),
    checked: tol > 0, step sizes in (0, 1], max_iter >= 1 (a ValueError naming the argument)."""
    check_number(tol, "tol")
    check_number(eta_stick, "eta_stick", high=1.0)
    check_number(eta_length, "eta_length", high=1.0)
    max_iter = check_count(max_iter, "max_iter")
    dt = model.theta.dtype
    cast = lambda v: np.asarray(v, dt) if isinstance(v, (int, float, np.number)) else v  # noqa: E731
    return StickShorten(cast(tol), cast(eta_stick), cast(eta_length), int(max_iter))
