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

from functools import partial

import jax
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.anchor import cached_anchor_field
from skillgeo.geodesics.driver import solve
from skillgeo.geodesics.initial import INITS, initial_path
from skillgeo.geodesics.inputs import check_choice, check_count, check_endpoints, check_number, guard_reverse_mode
from skillgeo.geodesics.stick_shorten import GeodesicResult, StickShorten
from skillgeo.manifold.model import TangentModel

__all__ = ["GeodesicResult", "StickShorten", "geodesic", "geodesic_path", "geodesic_paths"]


def geodesic_path(model: TangentModel, q_start: jax.Array, q_end: jax.Array, solver: StickShorten = StickShorten(),
                  *, n_points: int = 32, init: str = "graph", walk_steps: int = 0,
                  differentiable: bool = False) -> GeodesicResult:
    """One geodesic q_start [D] -> q_end [D] of n_points points (un-jitted kernel; see `geodesic`)."""
    solver = solver.anchored(model)
    path0 = initial_path(model, q_start, q_end, n_points, init, walk_steps)
    s = solve(solver, model, path0, mode="scan" if differentiable else "while")
    return solver.finish(model, s)


def geodesic_paths(model: TangentModel, q_start: jax.Array, q_end: jax.Array, solver: StickShorten = StickShorten(),
                   *, n_points: int = 32, init: str = "graph", walk_steps: int = 0, differentiable: bool = False,
                   sizes=None) -> GeodesicResult:
    """A batch of geodesics [B, D] -> [B, D] (un-jitted kernel): the per-path loop under
    `staged_while` (stage capacities `sizes`, default per backend), or vmapped whole when
    differentiable.  Each path takes exactly the iterations of `geodesic_path`."""
    solver = solver.anchored(model)
    if differentiable:
        fn = partial(geodesic_path, solver=solver, n_points=n_points, init=init, walk_steps=walk_steps,
                     differentiable=True)
        return jax.vmap(fn, in_axes=(None, 0, 0))(model, q_start, q_end)
    path0 = jax.vmap(initial_path, in_axes=(None, 0, 0, None, None, None))(model, q_start, q_end, n_points, init,
                                                                           walk_steps)
    s = solve(solver, model, path0, mode="staged", sizes=sizes)
    return jax.vmap(solver.finish, in_axes=(None, 0))(model, s)


@partial(jit, static_argnames=("n_points", "init", "differentiable"))
def _geodesic_jit(model, q_start, q_end, solver, n_points, init, differentiable):
    kernel = geodesic_paths if q_start.ndim == 2 else geodesic_path
    return kernel(model, q_start, q_end, solver, n_points=n_points, init=init, differentiable=differentiable)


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
      init: "graph" (default) or "walk"; see `skillgeo.geodesics.initial`.
      max_iter, tol: stop when the largest point move <= tol * path length.
      eta_stick, eta_length: step sizes of the two alternating updates (0, 1].
      differentiable: run a fixed-length scan so `jax.grad` flows through.

    Returns:
      `GeodesicResult` (fields batched along a leading axis for batched input).
    """
    check_choice(init, "init", INITS)
    qs, qe = check_endpoints(model, q_start, q_end, n_points)
    solver = stick_shorten_solver(model, tol, eta_stick, eta_length, max_iter)
    solver = solver.anchored(model, cached_anchor_field(model))  # the field once per model object
    out = _geodesic_jit(model, qs, qe, solver, int(n_points), init, bool(differentiable))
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
