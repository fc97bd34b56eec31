"""Constrained geodesics around obstacle point sets (paper section II-C, Algorithm 1).

Starting from the optimal geodesic q (n points, spacing ell = length / (n - 1)),
each iteration does, for the interior points:

1. Forces.  Consecutive points are springs of rest length ell,
     f^q_ij = (||q_j - q_i|| - ell) u_ij,   u_ij = (q_j - q_i) / ||q_j - q_i||,
   repulsive below ell and attractive above.  Each valid obstacle point o_k
   within the influence radius r_inf of q_i pushes it away,
     f^o_ik = (r_inf - ||q_i - o_k||) u_ki.
   Inside a densely sampled patch these repulsions nearly cancel, so their sum
   keeps its direction but takes the summed magnitude sum_k (r_inf - ||q_i - o_k||).
   The forces on a point are averaged; only points with an obstacle in range
   ("affected" points) move:  q_i <- q_i + gamma P_i mean(f_i).
2. Curvature smoothing over all points: C_i = (q_{i+1} - 2 q_i + q_{i-1}) / s^2,
   Cbar = mean_i C_i, and q_i <- q_i + gamma_c s^2 P_i (C_i - Cbar).  This moves
   every local curvature toward the mean, i.e. spreads a local bend along the
   whole path.  (Algorithm 1 prints the vector as Cbar - C_i; with C defined as
   the second difference, that sign would *sharpen* the bend, so we use the
   smoothing direction, the text's stated intent.)  `precondition=True` applies
   the Sobolev preconditioner (2L)^{-1} to this step (faster, but with the same
   gamma_c it pulls long stretches through the patch: measured on the cap, not
   the default).
3. Stick: one preconditioned err_M step along the normal space (as in
   `skillgeo.geodesics`), because tangent-space moves leave a curved manifold at
   second order.  Not in Algorithm 1; without it the path drifts off the manifold.

P_i is the learnt tangent projector at q_i.  The influence radius is
r_inf = (1 + skin) * clearance with clearance = 2 ell by default (the paper's
2 ell range, configurable): the thin skin lets the path come to rest just
outside the required clearance, so the stopping rule "no obstacle point within
the clearance and the path moved less than tol" can be met.  Obstacles come
with a validity mask so that batches with different obstacle counts share one
compile.

Where we add to the paper (each measured on the arm experiment, 20 random
cases: Algorithm 1 alone cleared 17/20 and ran to its iteration cap, with this
20/20 in ~25 iterations):

* Start (``detour=True``).  The forces are local: inside a patch wider than
  2 ell they cancel, and a patch centred on the path is a symmetric deadlock.
  When the geodesic does not keep r_inf from the obstacles, the start is the
  shortest graph path around them (`skillgeo.geodesics.detour`), tightened by the
  geodesic's own stick/shorten iterations (`skillgeo.geodesics`) in which any
  point that would bring one of its segments within r_inf of an obstacle point
  keeps its old position (a local rejection, `keep_segments_clear`), and an
  iteration that leaves the clearance is rejected.  A geodesic that already
  keeps r_inf feels no force and is returned as it is.
* Feasibility safeguard.  Once the path clears every obstacle point, an
  Algorithm 1 iteration that re-enters the clearance is rejected and the step
  sizes halve (accepted iterations grow them back); below a factor 1e-3 the
  path is at rest against the obstacles and counts as converged, as does a clear
  path whose length changed by <= 1e-4 (relative) in 3 iterations in a row
  (near the obstacles the forces and the safeguard can cycle forever).  The tightening
  stops at a coarse tolerance (moves <= 1e-3 of the length), as Algorithm 1 follows.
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
from skillgeo.geodesics.unconstrained import (
    GeodesicOptions,
    _geodesic_batch,
    _geodesic_one,
    _optimise,
    _optimise_batch,
    check_endpoints,
    concrete_or_traced,
    in_dtype,
)
from skillgeo.geodesics.detour import detour_path, segment_clearances
from skillgeo.geodesics.path import (
    err_manifold,
    frames,
    inv_laplacian,
    iterate,
    path_frames,
    path_length,
    safe_norm,
    staged_while,
    stick_step,
    tangential,
)
from skillgeo.manifold.model import TangentModel

__all__ = ["ConstrainedResult", "ConstrainedOptions", "constrained_geodesic", "clearance", "STATUS"]

STATUS = {0: "clear", 1: "max_iter", 2: "non-finite", 3: "endpoint inside clearance"}


@partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "path", "length", "converged", "iterations", "status", "min_clearance",
        "constraint_ok", "clearance_radius", "geodesic_length", "max_curvature", "err_manifold", "detour",
    ],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class ConstrainedResult:
    """path [n, D]; length []; converged [] (stopping rule met); iterations [];
    status [] (STATUS); min_clearance [] smallest distance from the path's
    segments to a valid obstacle point; constraint_ok [] min_clearance >= the
    clearance radius; clearance_radius []; geodesic_length [] of the
    unconstrained geodesic (to moves <= 1e-4 of its length; its length within ~1e-4 of the fully converged one); max_curvature [] max ||C_i||; err_manifold [];
    detour [] the start was the graph detour (the geodesic came within the force range)."""

    path: jax.Array
    length: jax.Array
    converged: jax.Array
    iterations: jax.Array
    status: jax.Array
    min_clearance: jax.Array
    constraint_ok: jax.Array
    clearance_radius: jax.Array
    geodesic_length: jax.Array
    max_curvature: jax.Array
    err_manifold: jax.Array
    detour: jax.Array


@dataclasses.dataclass(frozen=True)
class ConstrainedOptions:
    """Static settings (a change recompiles)."""

    geodesic: GeodesicOptions = GeodesicOptions()
    max_iter: int = 1000
    smoothing: bool = True
    stick: bool = True
    precondition: bool = False
    detour: bool = True


_MIN_SCALE = 1e-3  # the safeguard gives up shrinking the steps below this factor
# a clear path whose length changed by <= _STALL_TOL (relative) for _STALL_ITERS iterations
# in a row is at rest: the forces and the safeguard can cycle with moves above tol forever
_STALL_TOL = 1e-4
_STALL_ITERS = 3
# the detour's tightening stops at moves <= this * length: Algorithm 1 polishes the path next
# (1e-3 against 1e-6: the same lengths and clearances on 2 x 256 bench cases, 21 -> ~8 iterations)
_TIGHTEN_TOL = 1e-3
# the geodesic decides ell and whether a detour is needed at moves <= this * length (its length
# is then within ~4e-5 of the converged one on the bench pair); a kept geodesic start is polished
_COARSE_TOL = 1e-4


class ConstrainedState(NamedTuple):
    path: jax.Array  # [n, D]
    it: jax.Array
    moved: jax.Array  # largest per-point move of the last iteration (inf if rejected)
    min_clear: jax.Array  # clearance of the path's segments from the obstacles
    clear: jax.Array  # min_clear >= the required clearance
    scale: jax.Array  # step-size factor of the feasibility safeguard
    length: jax.Array  # path length
    stall: jax.Array  # consecutive iterations that changed the length by <= _STALL_TOL
    converged: jax.Array


def clearance(path, obstacles, mask) -> jax.Array:
    """Smallest distance [] from the segments of path [n, D] to valid obstacles [m, D]."""
    return jnp.min(segment_clearances(path[:-1], path[1:], obstacles, mask))


def keep_segments_clear(old, new, obstacles, mask, clear_r, passes: int = 3):
    """Revert the points of new [n, D] at either end of a segment that comes within clear_r
    of a valid obstacle point to their old positions (a few passes, as reverting a point
    changes its segments): a local rejection, so one blocked point does not stall the rest."""
    def one(p, _):
        bad = segment_clearances(p[:-1], p[1:], obstacles, mask) < clear_r
        bad_pt = jnp.concatenate([bad[:1], bad[:-1] | bad[1:], bad[-1:]])
        return jnp.where(bad_pt[:, None], old, p), None

    return jax.lax.scan(one, new, None, length=passes)[0]


def curvature(path, s):
    """Discrete curvature vectors C_i = (q_{i+1} - 2 q_i + q_{i-1}) / s^2, [n-2, D]."""
    return (path[2:] - 2.0 * path[1:-1] + path[:-2]) / (s * s)


def s_mean_curv(path, s):
    """Mean curvature vector Cbar [D]."""
    return jnp.mean(curvature(path, s), axis=0)


def _forces(path, obstacles, mask, ell, r_inf):
    """Mean spring + obstacle force per interior point [n-2, D] and the affected mask [n-2]."""
    q = path[1:-1]
    diff = q[:, None, :] - obstacles[None, :, :]  # [n-2, m, D]
    d = safe_norm(diff)
    active = mask[None, :] & (d < r_inf)
    u = diff / jnp.maximum(d, 1e-30)[..., None]
    pen = jnp.where(active, r_inf - d, 0.0)
    f_obs = jnp.sum(pen[..., None] * u, axis=1)
    # Inside a densely sampled patch the repulsions nearly cancel; keep their net
    # direction but give it the summed magnitude, so deep points still leave.
    f_obs = f_obs * (jnp.sum(pen, axis=1) / jnp.maximum(safe_norm(f_obs), 1e-30))[:, None]
    n_obs = jnp.sum(active, axis=1)

    def spring(a, b):  # force on a from its neighbour b
        v = b - a
        dist = safe_norm(v)
        return ((dist - ell) / jnp.maximum(dist, 1e-30))[:, None] * v

    f_spring = spring(q, path[2:]) + spring(q, path[:-2])
    f = (f_obs + f_spring) / (n_obs + 2)[:, None]
    return f, n_obs > 0


class _Setup(NamedTuple):
    """Per-path constants of the loops, fixed by the coarse geodesic (batched along with the paths)."""

    obstacles: jax.Array  # [m, D]
    mask: jax.Array  # [m]
    ell: jax.Array  # [] rest length: the geodesic's point spacing
    clear_r: jax.Array  # [] required clearance
    r_inf: jax.Array  # [] force range (1 + skin) clear_r
    infeasible: jax.Array  # [] an endpoint lies inside the clearance


def _setup(geo_length, q_start, q_end, obstacles, mask, n: int, params) -> _Setup:
    clear_r, skin = params[0], params[1]
    ell = geo_length / (n - 1)
    clear_r = jnp.where(clear_r > 0, clear_r, 2.0 * ell)
    # an endpoint inside the clearance makes the problem infeasible: no iterations (status 3)
    end_d = jnp.min(jnp.where(mask, jnp.minimum(safe_norm(obstacles - q_start), safe_norm(obstacles - q_end)), jnp.inf))
    return _Setup(obstacles, mask, ell, clear_r, (1.0 + skin) * clear_r, end_d < clear_r)


def _clear_of(p, c: _Setup):
    return clearance(p, c.obstacles, c.mask)


def _start_settings(opts: ConstrainedOptions, params):
    """`_optimise` settings of the start's two loops: (polish, tighten).

    polish: the geodesic to the requested g_tol (a kept geodesic start).  tighten: the
    detour, by the geodesic's iterations in which a point move that brings a segment within
    r_inf is undone and an iteration leaving the clearance is rejected, to _TIGHTEN_TOL."""
    g_tol, g_eta_s, g_eta_l = params[6], params[7], params[8]
    polish = dict(opts=opts.geodesic, tol=g_tol, eta_stick=g_eta_s, eta_len=g_eta_l)
    tighten = dict(
        opts=opts.geodesic, tol=jnp.maximum(g_tol, _TIGHTEN_TOL), eta_stick=g_eta_s, eta_len=g_eta_l,
        limit=lambda old, new, c: keep_segments_clear(old, new, c.obstacles, c.mask, c.r_inf),
        feasible=lambda p, c: _clear_of(p, c) >= c.clear_r, err_ref="current",
    )
    return polish, tighten


def _detour(model, q_start, q_end, c: _Setup, n: int):
    sg = jax.lax.stop_gradient
    return detour_path(sg(model), sg(q_start), sg(q_end), sg(c.obstacles), c.mask, sg(c.r_inf), n)


def _algorithm1(model, opts: ConstrainedOptions, params):
    """Algorithm 1's loop as (start(path0, used_detour, c), step(s, c), done(s, c)) for one path."""
    _, _, gamma, gamma_c, eta_stick, tol = (params[i] for i in range(6))
    Linv = inv_laplacian(opts.geodesic.n_points, model.theta.dtype)

    def trial(p, scale, c: _Setup):
        Q = frames(model, p)
        f, affected = _forces(p, c.obstacles, c.mask, c.ell, c.r_inf)
        move = jnp.where(affected[:, None], tangential(Q[1:-1], f), 0.0)
        p = p.at[1:-1].add(scale * gamma * move)
        if opts.smoothing:
            Q = frames(model, p)
            g = tangential(Q[1:-1], (curvature(p, c.ell) - s_mean_curv(p, c.ell)) * c.ell * c.ell)
            if opts.precondition:
                g = tangential(Q[1:-1], 2.0 * (Linv @ g))
            p = p.at[1:-1].add(scale * gamma_c * g)
        if opts.stick:
            Qp, Qm = path_frames(model, p)
            p = stick_step(model, p, Qp, Linv, scale * eta_stick, Qm=Qm)
        return p

    def step(s: ConstrainedState, c: _Setup) -> ConstrainedState:
        p = trial(s.path, s.scale, c)
        cl = _clear_of(p, c)
        # Feasibility safeguard: once clear, an iteration that re-enters the clearance is
        # rejected and the step sizes halve (accepted iterations grow them back to 1).
        ok = jnp.all(jnp.isfinite(p)) & ~(s.clear & (cl < c.clear_r))
        p = jnp.where(ok, p, s.path)
        cl = jnp.where(ok, cl, s.min_clear)
        scale = jnp.where(ok, jnp.minimum(1.0, 1.5 * s.scale), 0.5 * s.scale)
        moved = jnp.where(ok, jnp.max(safe_norm(p - s.path)), jnp.inf)
        clear = cl >= c.clear_r
        L = path_length(p)
        stall = jnp.where(jnp.abs(L - s.length) <= _STALL_TOL * L, s.stall + 1, 0)
        conv = clear & ((moved <= tol * c.ell) | (scale < _MIN_SCALE) | (stall >= _STALL_ITERS))
        return ConstrainedState(p, s.it + 1, moved, cl, clear, scale, L, stall, conv)

    def done(s, c: _Setup):
        return s.converged | (s.it >= opts.max_iter) | (s.scale < _MIN_SCALE) | c.infeasible

    def start(path0, used_detour, c: _Setup):
        dt = path0.dtype
        cl0 = _clear_of(path0, c)
        # a geodesic that already keeps r_inf from every obstacle feels no force: it is the answer
        return ConstrainedState(path0, jnp.asarray(0), jnp.asarray(jnp.inf, dt), cl0, cl0 >= c.clear_r,
                                jnp.asarray(1.0, dt), path_length(path0), jnp.asarray(0),
                                ~used_detour & (cl0 >= c.r_inf))

    return start, step, done


def _finish(model, s: ConstrainedState, c: _Setup, geo_length, used_detour) -> ConstrainedResult:
    cl = _clear_of(s.path, c)
    ok = cl >= c.clear_r * (1.0 - 1e-9)
    finite = jnp.all(jnp.isfinite(s.path))
    status = jnp.where(~finite, 2, jnp.where(c.infeasible, 3, jnp.where(s.converged, 0, 1)))
    return ConstrainedResult(
        path=s.path,
        length=path_length(s.path),
        converged=s.converged & finite,
        iterations=s.it,
        status=status.astype(jnp.int32),
        min_clearance=cl,
        constraint_ok=ok & finite,
        clearance_radius=c.clear_r,
        geodesic_length=geo_length,
        max_curvature=jnp.max(safe_norm(curvature(s.path, c.ell))),
        err_manifold=err_manifold(model, s.path),
        detour=used_detour,
    )


def _coarse_tol(params):
    # The geodesic to a coarse tolerance first: it fixes ell and whether the obstacles are in
    # range; only a start that is kept (no detour) is polished to g_tol.
    return jnp.maximum(params[6], _COARSE_TOL)


def _constrained_one(model, q_start, q_end, obstacles, mask, opts: ConstrainedOptions, params):
    g_eta_s, g_eta_l = params[7], params[8]
    n = opts.geodesic.n_points
    geo = _geodesic_one(model, q_start, q_end, opts.geodesic, _coarse_tol(params), g_eta_s, g_eta_l)
    c = _setup(geo.length, q_start, q_end, obstacles, mask, n, params)
    polish, tighten = _start_settings(opts, params)

    def polished(path):
        return _optimise(model, path, **polish, consts=c).path

    path0, used_detour = geo.path, jnp.asarray(False)
    if not opts.detour:
        path0 = polished(geo.path)
    else:
        # the geodesic when it already keeps r_inf, else the graph detour around the patch,
        # tightened (lax.cond: a clear geodesic pays for none of it)
        def around():
            detour, found = _detour(model, q_start, q_end, c, n)
            tightened = lambda p: _optimise(model, p, **tighten, consts=c).path  # noqa: E731
            return jax.lax.cond(found, tightened, lambda _: polished(geo.path), detour), found

        path0, used_detour = jax.lax.cond((_clear_of(geo.path, c) < c.r_inf) & ~c.infeasible, around,
                                          lambda: (polished(geo.path), jnp.asarray(False)))

    start, step, done = _algorithm1(model, opts, params)
    s = iterate(lambda s: step(s, c), lambda s: done(s, c), start(path0, used_detour, c), opts.max_iter,
                opts.geodesic.differentiable)
    return _finish(model, s, c, geo.length, used_detour)


def _constrained_batch(model, q_start, q_end, obstacles, mask, opts: ConstrainedOptions, params, stages=None):
    """[B, ...] inputs: the same iterations as `_constrained_one` per path, with every loop under
    `staged_while` (a batch pays about the mean trip count of each phase, not its slowest path's)
    and each start loop stepping only the paths that use it.  Differentiable: plain vmap."""
    if opts.geodesic.differentiable:
        fn = partial(_constrained_one, opts=opts, params=params)
        return jax.vmap(fn, in_axes=(None, 0, 0, 0, 0))(model, q_start, q_end, obstacles, mask)
    g_eta_s, g_eta_l = params[7], params[8]
    n = opts.geodesic.n_points
    geo = _geodesic_batch(model, q_start, q_end, opts.geodesic, _coarse_tol(params), g_eta_s, g_eta_l, stages)
    c = jax.vmap(_setup, in_axes=(0, 0, 0, 0, 0, None, None))(geo.length, q_start, q_end, obstacles, mask, n, params)
    polish, tighten = _start_settings(opts, params)
    use_detour = jnp.zeros(q_start.shape[:1], bool)
    if opts.detour:
        need = (jax.vmap(_clear_of)(geo.path, c) < c.r_inf) & ~c.infeasible
        detour, found = jax.vmap(_detour, in_axes=(None, 0, 0, 0, None))(model, q_start, q_end, c, n)
        use_detour = need & found
        tight = _optimise_batch(model, detour, **tighten, consts=c, active=use_detour, sizes=stages).path
    polished = _optimise_batch(model, geo.path, **polish, consts=c, active=~use_detour, sizes=stages).path
    path0 = jnp.where(use_detour[:, None, None], tight, polished) if opts.detour else polished
    start, step, done = _algorithm1(model, opts, params)
    s0 = jax.vmap(start)(path0, use_detour, c)
    s = staged_while(step, done, s0, stages, consts=c)
    return jax.vmap(_finish, in_axes=(None, 0, 0, 0, 0))(model, s, c, geo.length, use_detour)


@partial(jit, static_argnames=("opts",))
def _constrained_jit(model, q_start, q_end, obstacles, mask, opts, params):
    if q_start.ndim == 2:
        return _constrained_batch(model, q_start, q_end, obstacles, mask, opts, params)
    return _constrained_one(model, q_start, q_end, obstacles, mask, opts, params)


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
    if isinstance(obs, np.ndarray):
        as_finite_array(obs, "obstacles")
    if obs.shape[-2] == 0:
        raise ValueError("obstacles: need at least one obstacle point (pad with mask=False for none)")
    if mask is None:
        mask = np.ones(obs.shape[:-1], dtype=bool)
    mask = np.asarray(mask, bool) if isinstance(mask, np.ndarray) else jnp.asarray(mask, bool)
    if mask.shape != obs.shape[:-1]:
        raise ValueError(f"mask: expected shape {obs.shape[:-1]}, got {mask.shape}")
    if init not in ("graph", "walk"):
        raise ValueError(f"init: expected 'graph' or 'walk', got {init!r}")
    if clearance is not None and not clearance > 0:
        raise ValueError(f"clearance: must be positive, got {clearance}")
    gopts = GeodesicOptions(n_points=int(n_points), init=init, max_iter=int(geodesic_max_iter), differentiable=bool(differentiable))
    opts = ConstrainedOptions(geodesic=gopts, max_iter=int(max_iter), smoothing=bool(smoothing), stick=bool(stick), precondition=bool(precondition),
                              detour=bool(detour))
    dt = model.theta.dtype
    # one [9] array (a single transfer; the values are traced, so changing them does not recompile)
    vals = (0.0 if clearance is None else clearance, skin, gamma, gamma_smooth, eta_stick, tol, 1e-6, 0.5, 0.5)
    if all(isinstance(v, (int, float, np.number)) for v in vals):
        params = np.asarray(vals, dt)
    else:  # a traced setting (e.g. differentiating with respect to the clearance)
        params = jnp.stack([jnp.asarray(v, dt) for v in vals])
    return _constrained_jit(model, qs, qe, in_dtype(obs, dt, raw=obstacles), mask, opts, params)
