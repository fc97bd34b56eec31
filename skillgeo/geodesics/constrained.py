"""Constrained geodesics around obstacle point sets (paper section II-C, Algorithm 1).

`constrained_geodesic` (the API) solves, per path, in four phases, each a solver driven by
`skillgeo.geodesics.driver.solve`:

1. the unconstrained geodesic (`StickShorten`) to a coarse tolerance (moves <= `COARSE_TOL` of the
   length): it fixes the rest spacing ell = length / (n - 1), the clearance (default 2 ell, the
   paper's range) and the force range r_inf = (1 + skin) clearance, and whether the obstacles are
   in range;
2. the start (``detour=True``, ours): the forces are local, so inside a patch wider than 2 ell they
   cancel and a patch centred on the path is a symmetric deadlock.  When the geodesic comes within
   r_inf of the obstacles, the start is the shortest graph path around them
   (`skillgeo.geodesics.detour`), tightened by `ClearStickShorten` (the geodesic's iterations in
   which a point whose segment would come within r_inf keeps its old position, and an iteration
   leaving the clearance is rejected) to `TIGHTEN_TOL`; otherwise the geodesic, polished to the
   requested tolerance;
3. Algorithm 1 (`skillgeo.geodesics.algorithm1`) from that start, with its feasibility safeguard;
   a geodesic that already keeps r_inf feels no force and is returned as it is;
4. `kkt_polish`: a path that Algorithm 1 moved and left at rest gets up to `polish_iter` iterations of
   `TaskSpaceConstrained` on the point clearances (kept when clear, on the manifold and not longer);
5. `Algorithm1.finish`: the result with its certificate (min_clearance, constraint_ok, optimality:
   SUCCESS only at first-order optimality, else STALLED at rest).

Phase 4, measured on bench_core's 128 pairs (n_points 20, float32, CPU): without it 33 SUCCESS and 59
STALLED (Algorithm 1's rest points are not length-optimal), with it 67 SUCCESS and 27 STALLED; it
shortens 60 paths (median 6.5%, at most 28%) and takes the median iterations 7 -> 20.5.  With the SQP's length-stall
rule (`task_space.STALL_TOL`) the polish stops where its QP step and the retraction balance instead of at its
cap: bench_core's batch of 64, 164 -> 75 ms per path, the same statuses (48 SUCCESS), mean length 2.3583 -> 2.3584.
(`differentiable=True` skips it: the gradient is Algorithm 1's.)

Measured on the arm experiment (20 random cases): Algorithm 1 alone cleared 17/20 and ran to its
iteration cap, with the detour start and the safeguard 20/20 in ~25 iterations.  The thin skin lets
the path come to rest just outside the required clearance, so the stopping rule "no obstacle point
within the clearance and the path moved less than tol" can be met.  Obstacles come with a validity
mask so that batches with different obstacle counts share one compile.  A batch runs every phase in
the backend's batch mode (`driver.batch_mode`: `staged_while` on a GPU, each path's loops in turn on a
CPU), each start phase stepping only its own paths.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._checks import as_finite_array
from skillgeo._jit import jit
from skillgeo.geodesics.anchor import AnchorField, anchor_field, cached_anchor_field
from skillgeo.geodesics.algorithm1 import (
    Algorithm1, Algorithm1State, ConstrainedResult, PathConstraints, clearance, clearance_of,
)
from skillgeo.geodesics.detour import detour_path, segment_clearances
from skillgeo.geodesics.driver import batch_mode, solve
from skillgeo.geodesics.initial import INITS
from skillgeo.geodesics.inputs import (
    check_choice, check_count, check_endpoints, check_number, check_real, concrete_or_traced, guard_reverse_mode, in_dtype,
)
from skillgeo.geodesics.path import path_length, safe_norm
from skillgeo.geodesics.task_space import TaskSpaceConstrained
from skillgeo.geodesics.stick_shorten import STICK_SHORTEN_FIELDS, StickShorten, endpoints_outside, path_certificates
from skillgeo.geodesics.unconstrained import geodesic_path, geodesic_paths, stick_shorten_solver
from skillgeo.manifold.model import TangentModel

__all__ = ["ConstrainedResult", "ConstrainedGeodesic", "ClearStickShorten", "constrained_geodesic",
           "constrained_path", "constrained_paths", "clearance", "keep_segments_clear", "path_constraints",
           "COARSE_TOL", "TIGHTEN_TOL", "MIN_CLEARANCE", "START_CLIP", "POLISH_ITER", "clearance_rows", "kkt_polish"]

# the detour's tightening stops at moves <= this * length: Algorithm 1 polishes the path next
# (1e-3 against 1e-6: the same lengths and clearances on 2 x 256 bench cases, 21 -> ~8 iterations)
TIGHTEN_TOL = 1e-3
# the geodesic decides ell and whether a detour is needed at moves <= this * length (its length
# is then within ~4e-5 of the converged one on the bench pair); a kept geodesic start is polished
COARSE_TOL = 1e-4
# the default clearance (2 ell) is at least this fraction of the model's support
MIN_CLEARANCE = 1e-3
# the geodesic phases clip the shorten step to half a spacing (`StickShorten.shorten_clip`): a whole one
# (the geodesic's default) ends the coarse geodesic elsewhere and moves Algorithm 1's result (bench_core,
# 64 pairs: in every phase, median iterations 7 -> 9, the slowest 309 -> 916; in the coarse phase only,
# one path of 49 to another local optimum 8% longer)
START_CLIP = 0.5
# phase 4's iteration cap (`kkt_polish`): on bench_core's 128 pairs 30 and 100 give 63 and 66 SUCCESS of the 105
# paths at rest (median 20 polish iterations either way)
POLISH_ITER = 100


def keep_segments_clear(old, new, obstacles, mask, clear_r, passes: int = 3):
    """Revert the points of new [n, D] at either end of a segment that comes within clear_r
    of a valid obstacle point to their old positions (a few passes, as reverting a point
    changes its segments): a local rejection, so one blocked point does not stall the rest."""
    def one(p, _):
        bad = segment_clearances(p[:-1], p[1:], obstacles, mask) < clear_r
        bad_pt = jnp.concatenate([bad[:1], bad[:-1] | bad[1:], bad[-1:]])
        return jnp.where(bad_pt[:, None], old, p), None

    return jax.lax.scan(one, new, None, length=passes)[0]


@partial(jax.tree_util.register_dataclass, data_fields=STICK_SHORTEN_FIELDS[0], meta_fields=STICK_SHORTEN_FIELDS[1])
@dataclasses.dataclass(frozen=True)
class ClearStickShorten(StickShorten):
    """`StickShorten` that keeps a path clear of obstacles (the detour's tightening, phase 2):
    a point move that brings one of its segments within r_inf is undone, an iteration that
    leaves the clearance is rejected, and the err_M reference is the last accepted value
    (against obstacles err_M may rise a little as the path wraps them).  consts: `PathConstraints`."""

    def limit(self, old, new, c: PathConstraints):
        return keep_segments_clear(old, new, c.obstacles, c.mask, c.r_inf)

    def feasible(self, path, c: PathConstraints):
        return clearance_of(path, c) >= c.clear_r

    def reference_err(self, err, old_ref):
        return err


@partial(jax.tree_util.register_dataclass, data_fields=["geodesic", "algorithm1", "clearance", "skin"],
         meta_fields=["detour", "n_points", "init", "polish_iter"])
@dataclasses.dataclass(frozen=True)
class ConstrainedGeodesic:
    """The settings of the whole method: geodesic, the start geodesic's solver (its tol is the
    polish tolerance); algorithm1; clearance [] (0: 2 ell); skin [] (force range (1 + skin)
    clearance); static: detour (graph detour start), n_points, init ("graph" or "walk"), polish_iter
    (the iteration cap of phase 4, `kkt_polish`; 0: none)."""

    geodesic: StickShorten = StickShorten()
    algorithm1: Algorithm1 = Algorithm1()
    clearance: jax.Array | float = 0.0
    skin: jax.Array | float = 0.1
    detour: bool = True
    n_points: int = 32
    init: str = "graph"
    polish_iter: int = POLISH_ITER

    def anchored(self, model: TangentModel, field: AnchorField | None = None) -> "ConstrainedGeodesic":
        """These settings with the model's `AnchorField` in every solver (computed unless given or
        already set: inside the jit, once per call)."""
        if self.algorithm1.anchor is not None:
            return self
        field = anchor_field(model) if field is None else field
        return dataclasses.replace(self, geodesic=self.geodesic.anchored(model, field),
                                   algorithm1=dataclasses.replace(self.algorithm1, anchor=field))

    def coarse(self) -> StickShorten:
        """Phase 1's solver: the geodesic to a coarse tolerance."""
        return dataclasses.replace(self.polish(), tol=jnp.maximum(self.geodesic.tol, COARSE_TOL))

    def polish(self) -> StickShorten:
        """The geodesic phases' solver: `geodesic` with the shorten step clipped to `START_CLIP`."""
        return dataclasses.replace(self.geodesic, shorten_clip=START_CLIP)

    def kkt_polisher(self) -> TaskSpaceConstrained:
        """Phase 4's solver: `TaskSpaceConstrained` on the point clearances (`clearance_rows`, in units
        of the clearance), skin / 3 (its KKT band 3 x skin / 3 is Algorithm 1's force range), one round."""
        return TaskSpaceConstrained(clearance_rows, skin=self.skin / 3.0, max_iter=self.polish_iter, respace=0,
                                    anchor=self.algorithm1.anchor)

    def tighten(self) -> ClearStickShorten:
        """Phase 2's detour tightening."""
        g = self.polish()
        fields = {f.name: getattr(g, f.name) for f in dataclasses.fields(g)}
        return ClearStickShorten(**{**fields, "tol": jnp.maximum(g.tol, TIGHTEN_TOL)})


def clearance_rows(q: jax.Array, data) -> jax.Array:
    """[m] the point clearances (||q - o_k|| - clear_r) / clear_r of q [D] (+inf: a masked point);
    data = (obstacles [m, D], mask [m], clear_r [])."""
    obstacles, mask, clear_r = data
    return jnp.where(mask, (safe_norm(q - obstacles) - clear_r) / clear_r, jnp.inf)


def kkt_polish(method: ConstrainedGeodesic, model: TangentModel, s: Algorithm1State, c: PathConstraints, *,
               batched: bool = False, sizes=None, mode: str | None = None) -> Algorithm1State:
    """Phase 4: Algorithm 1's rest points balance springs, repulsion and smoothing, not length (on bench_core's
    128 pairs the 72 detours rest at `kkt_optimality` 0.01-0.25, median 0.11), so a path that Algorithm 1 moved
    and left at rest gets up to `polish_iter` iterations of `ConstrainedGeodesic.kkt_polisher`.  Its path replaces
    Algorithm 1's when it is finite, keeps the segment clearance, is not longer and lies within manifold_tol of the
    data (off_manifold); the iterations add up.
    `Algorithm1.finish` then certifies whichever path it is.  batched: s and c carry a leading axis [B], stepped
    in `driver.batch_mode(mode)` (stage capacities `sizes` when staged)."""
    ts = method.kkt_polisher()
    data = (c.obstacles, c.mask, c.clear_r)
    go = s.converged & (s.it > 0)
    if batched:
        t = solve(ts, model, s.path, data, mode=batch_mode(mode), active=go, sizes=sizes)
    else:
        t = jax.lax.cond(go, lambda: solve(ts, model, s.path, data), lambda: ts.init(model, s.path, data))
    cl = (jax.vmap(clearance_of) if batched else clearance_of)(t.path, c)
    length = jax.vmap(path_length) if batched else path_length
    finite = jnp.all(jnp.isfinite(t.path), axis=(-2, -1))
    off = (jax.vmap if batched else lambda f: f)(lambda p: path_certificates(model, ts.anchor, p)[1])(t.path)
    take = (go & finite & (cl >= c.clear_r) & (length(t.path) <= length(s.path))
            & (off <= method.algorithm1.manifold_tolerance()))
    w = take[..., None, None]
    return s._replace(path=jnp.where(w, t.path, s.path), it=s.it + jnp.where(take, t.it, 0),
                      min_clear=jnp.where(take, cl, s.min_clear), length=length(jnp.where(w, t.path, s.path)))


def path_constraints(method: ConstrainedGeodesic, model: TangentModel, geo_length, q_start, q_end, obstacles,
                     mask) -> PathConstraints:
    """The per-path constants fixed by the coarse geodesic of length geo_length []: ell, the
    clearance (default 2 ell, at least `MIN_CLEARANCE` x the model's support: a zero-length path
    still has a positive clearance), r_inf, whether an endpoint lies inside the clearance, and
    whether one lies outside the data's support."""
    ell = geo_length / (method.n_points - 1)
    clear_r = jnp.where(method.clearance > 0, method.clearance, jnp.maximum(2.0 * ell, MIN_CLEARANCE * model.support))
    # an endpoint inside the clearance makes the problem infeasible: no iterations (ENDPOINT_IN_CLEARANCE)
    end_d = jnp.min(jnp.where(mask, jnp.minimum(safe_norm(obstacles - q_start), safe_norm(obstacles - q_end)), jnp.inf))
    outside = endpoints_outside(model, jnp.stack([q_start, q_end]))
    return PathConstraints(obstacles, mask, ell, clear_r, (1.0 + method.skin) * clear_r, end_d < clear_r,
                           jnp.asarray(False), geo_length, outside)


def _detour(model, q_start, q_end, c: PathConstraints, n: int):
    sg = jax.lax.stop_gradient
    return detour_path(sg(model), sg(q_start), sg(q_end), sg(c.obstacles), c.mask, sg(c.r_inf), n)


def constrained_path(model: TangentModel, q_start, q_end, obstacles, mask, method: ConstrainedGeodesic = ConstrainedGeodesic(),
                     *, differentiable: bool = False) -> ConstrainedResult:
    """One constrained geodesic q_start [D] -> q_end [D] around obstacles [m, D] (mask [m]);
    un-jitted kernel (see `constrained_geodesic`)."""
    mode = "scan" if differentiable else "while"
    method = method.anchored(model)
    n = method.n_points
    geo = geodesic_path(model, q_start, q_end, method.coarse(), n_points=n, init=method.init,
                        differentiable=differentiable, second_start=False)  # phase 1 is a start: one is enough
    c = path_constraints(method, model, geo.length, q_start, q_end, obstacles, mask)

    def polished(path):
        return solve(method.polish(), model, path, c, mode=mode).path

    path0, used_detour = geo.path, jnp.asarray(False)
    if not method.detour:
        path0 = polished(geo.path)
    else:
        # the geodesic when it already keeps r_inf, else the graph detour around the patch, tightened
        # (lax.cond: a clear geodesic pays for no detour; each phase is traced once)
        need = (clearance_of(geo.path, c) < c.r_inf) & ~c.infeasible & ~c.outside
        detour, found = jax.lax.cond(need, lambda: _detour(model, q_start, q_end, c, n),
                                     lambda: (geo.path, jnp.asarray(False)))
        used_detour = need & found
        path0 = jax.lax.cond(used_detour, lambda: solve(method.tighten(), model, detour, c, mode=mode).path,
                             lambda: polished(geo.path))
    c = c._replace(detour=used_detour)
    s = solve(method.algorithm1, model, path0, c, mode=mode)
    if method.polish_iter > 0 and not differentiable:
        s = kkt_polish(method, model, s, c)
    return method.algorithm1.finish(model, s, c)


def constrained_paths(model: TangentModel, q_start, q_end, obstacles, mask, method: ConstrainedGeodesic = ConstrainedGeodesic(),
                      *, differentiable: bool = False, sizes=None, mode: str | None = None) -> ConstrainedResult:
    """A batch ([B, D] endpoints, [B, m, D] obstacles, [B, m] mask; un-jitted kernel): the same
    iterations as `constrained_path` per path, every phase in `driver.batch_mode(mode)`: "staged" (the
    GPU's; `staged_while` with stage capacities `sizes`: a batch pays about the mean trip count of each
    phase, not its slowest path's) or "map" (the CPU's: each path's loops in turn, no masked steps;
    bench_core's batch of 64, float32, 2 cores: 1.53 -> 0.58 s, the same statuses and iterations), each
    start phase stepping only the paths that use it.  Differentiable: plain vmap."""
    method = method.anchored(model)
    if differentiable:
        fn = partial(constrained_path, method=method, differentiable=True)
        return jax.vmap(fn, in_axes=(None, 0, 0, 0, 0))(model, q_start, q_end, obstacles, mask)
    n = method.n_points
    mode = batch_mode(mode)
    geo = geodesic_paths(model, q_start, q_end, method.coarse(), n_points=n, init=method.init, sizes=sizes,
                         second_start=False, mode=mode)
    c = jax.vmap(path_constraints, in_axes=(None, None, 0, 0, 0, 0, 0))(method, model, geo.length, q_start, q_end,
                                                                        obstacles, mask)
    use_detour = jnp.zeros(q_start.shape[:1], bool)
    if method.detour:
        need = (jax.vmap(clearance_of)(geo.path, c) < c.r_inf) & ~c.infeasible & ~c.outside
        detour, found = jax.vmap(_detour, in_axes=(None, 0, 0, 0, None))(model, q_start, q_end, c, n)
        use_detour = need & found
        tight = solve(method.tighten(), model, detour, c, mode=mode, active=use_detour, sizes=sizes).path
    polished = solve(method.polish(), model, geo.path, c, mode=mode, active=~use_detour, sizes=sizes).path
    path0 = jnp.where(use_detour[:, None, None], tight, polished) if method.detour else polished
    c = c._replace(detour=use_detour)
    s = solve(method.algorithm1, model, path0, c, mode=mode, sizes=sizes)
    if method.polish_iter > 0:
        s = kkt_polish(method, model, s, c, batched=True, sizes=sizes, mode=mode)
    return jax.vmap(method.algorithm1.finish, in_axes=(None, 0, 0))(model, s, c)


@partial(jit, static_argnames=("differentiable",))
def _constrained_jit(model, q_start, q_end, obstacles, mask, method, differentiable):
    kernel = constrained_paths if q_start.ndim == 2 else constrained_path
    return kernel(model, q_start, q_end, obstacles, mask, method, differentiable=differentiable)


def constrained_geodesic(
    model: TangentModel,
    q_start,
    q_end,
    obstacles,
    *,
    mask=None,
    clearance: float | None = None,
    skin: float = 0.1,
    gamma: float = 0.5,
    gamma_smooth: float = 0.2,
    eta_stick: float = 0.5,
    smoothing: bool = True,
    stick: bool = True,
    precondition: bool = False,
    detour: bool = True,
    max_iter: int = 1000,
    tol: float = 1e-6,
    n_points: int = 32,
    init: str = "graph",
    geodesic_max_iter: int = 300,
    polish_iter: int = POLISH_ITER,
    differentiable: bool = False,
) -> ConstrainedResult:
    """Geodesic on the learnt manifold that keeps away from obstacle points (Algorithm 1).

    Args:
      model: a fitted `TangentModel`.
      q_start, q_end: [D] on-manifold endpoints, or [B, D] for a batch.
      obstacles: [m, D] joint-space obstacle points ([B, m, D] for a batch).
      mask: optional [m] (or [B, m]) bool validity of each obstacle point, so that
        batches with different obstacle counts (padded to a common m) compile once.
      clearance: required distance to every obstacle point (default 2 ell, ell
        the geodesic's point spacing); forces act within (1 + skin) * clearance.
      gamma, gamma_smooth, eta_stick: step sizes of the force, curvature and
        stick updates.  smoothing / stick: switch those updates off.
      detour: start from the shortest graph path around the obstacles (see
        `skillgeo.geodesics.detour`) when the geodesic does not keep the force
        range from them; False: always start from the geodesic (the paper's).
      max_iter, tol: stop when no obstacle point is within the clearance and the
        largest point move <= tol * ell, or at max_iter.
      n_points, init, geodesic_max_iter: the unconstrained start (`geodesic`).
      polish_iter: iteration cap of the length polish after Algorithm 1 (`kkt_polish`); 0 skips it:
        faster (bench_core's single pair on 2 CPU cores 21 -> 4 ms, its batch of 128 1.3 -> 0.6 s), and a
        path is SUCCESS only where Algorithm 1's own rest point is first-order optimal (on those 128
        pairs 35 SUCCESS against 87, the mean length 6% longer).
      differentiable: fixed-length scans so `jax.grad` flows through.

    Returns:
      `ConstrainedResult` (batched along a leading axis for batched input).
    """
    qs, qe = check_endpoints(model, q_start, q_end, n_points)
    D = model.ambient_dim
    obs = concrete_or_traced(obstacles)
    want = 3 if qs.ndim == 2 else 2
    if obs.ndim != want or obs.shape[-1] != D or (want == 3 and obs.shape[0] != qs.shape[0]):
        lead = f"{qs.shape[0]}, " if want == 3 else ""
        raise ValueError(f"obstacles: expected shape [{lead}m, {D}], got {obs.shape}")
    check_real(obs, "obstacles")
    if isinstance(obs, np.ndarray):
        as_finite_array(obs, "obstacles")
    if obs.shape[-2] == 0:
        raise ValueError("obstacles: need at least one obstacle point (pad with mask=False for none)")
    if mask is None:
        mask = np.ones(obs.shape[:-1], dtype=bool)
    mask = np.asarray(mask, bool) if isinstance(mask, np.ndarray) else jnp.asarray(mask, bool)
    if mask.shape != obs.shape[:-1]:
        raise ValueError(f"mask: expected shape {obs.shape[:-1]}, got {mask.shape}")
    check_choice(init, "init", INITS)
    if clearance is not None:
        check_number(clearance, "clearance")
    for name, v in (("gamma", gamma), ("gamma_smooth", gamma_smooth), ("eta_stick", eta_stick)):
        check_number(v, name, high=1.0, low_open=name == "gamma")
    check_number(tol, "tol")
    check_number(skin, "skin", low_open=False)
    max_iter = check_count(max_iter, "max_iter")
    polish_iter = check_count(polish_iter, "polish_iter", low=0)
    dt = model.theta.dtype
    cast = lambda v: np.asarray(v, dt) if isinstance(v, (int, float, np.number)) else jnp.asarray(v, dt)  # noqa: E731
    method = ConstrainedGeodesic(
        geodesic=stick_shorten_solver(model, 1e-6, 0.5, 0.5, geodesic_max_iter),
        algorithm1=Algorithm1(cast(gamma), cast(gamma_smooth), cast(eta_stick), cast(tol), max_iter,
                              bool(smoothing), bool(stick), bool(precondition)),
        clearance=cast(0.0 if clearance is None else clearance), skin=cast(skin),
        detour=bool(detour), n_points=int(n_points), init=init, polish_iter=polish_iter,
    ).anchored(model, cached_anchor_field(model))
    out = _constrained_jit(model, qs, qe, in_dtype(obs, dt, raw=obstacles), mask, method, bool(differentiable))
    return guard_reverse_mode(out, model, q_start, q_end, obstacles, method, differentiable=bool(differentiable))
