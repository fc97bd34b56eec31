"""Step generation on the learnt Nao skill manifolds (paper sections II-B/C, IV-C).

One step of swing leg ``l`` (0 left, 1 right), task-space targets in the support-sole frame
``S`` (see :mod:`skillgeo.robots.nao.skills`): swing sole from ``(x_0, y_0, 0)`` to
``(x_1, y_1, 0)``.

1. Start stance ``q_0`` and swing goal ``q_1``: ``skillgeo.reach`` on the swing manifold with
   ``fk = p_sw^S`` (the differentiable FK), seeded at the training sample whose task point is
   nearest the target (the paper, section III-D: only the goal must be searched, on the manifold).
2. Swing: the geodesic ``q_0 -> q_1`` on the swing manifold (section II-B).
3. Weight shift: from ``q_1`` (the last swing pose, a double-support pose that the weight-shift
   manifold contains by construction) to the pose ``q_2`` of the weight-shift manifold with the
   swing sole still at ``(x_1, y_1, 0)`` and the COM over it, ``c^S_xy = (x_1, y_1)`` (the end of
   the training weight shifts): ``reach`` with ``fk = [p_sw^S, c^S_xy]`` from ``q_1``, then the
   geodesic ``q_1 -> q_2`` on the weight-shift manifold.
4. Leg vectors -> full qpos with the support sole flat at ``support_xy`` (world)
   (:func:`skills.leg_to_qpos`).

The four stages run in ONE jitted XLA program, vmapped over a batch of steps of one leg (it
calls the per-point kernels ``_reach_one``/``_geodesic_one`` of :mod:`skillgeo.geodesics`, the same
code that ``skillgeo.reach``/``skillgeo.geodesics`` jit one by one).  A goal whose reach leaves the
manifold's support (or does not converge) gets a status (:data:`STEP_STATUS`), never a silent
extrapolation.

Obstacles (a ball, centre ``c`` and radius ``r`` in frame ``S``; the swing sole point ``p_sw^S``
must keep ``||p_sw^S - c|| >= r + margin``, the paper's foot-midpoint-vs-circle test of Fig. 6):

* :func:`avoid_joint_space` (the paper's way, section II-C): joint-space obstacle points are
  manifold points (training samples, a pool of generated geodesic points, and the unconstrained
  path resampled densely) whose swing sole lies inside the inflated ball; then
  ``skillgeo.constrained_geodesic`` (Algorithm 1) keeps the path away from them.
* :func:`avoid_task_space` (task-space pull-back): with ``h(q) = ||p_sw^S(q) - c|| - (r + margin)``,
  every interior point with ``h < skin`` is moved by the Gauss-Newton step
  ``dq = (skin - h) P g / ||P g||^2`` (``g = grad h``, ``P`` the learnt tangent projector), then
  curvature smoothing and a length (Sobolev) step in the tangent space and a stick step on err_M
  (helpers of :mod:`skillgeo.geodesics.path`), until at rest with every constraint met (a while_loop).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.constrained import curvature, s_mean_curv
from skillgeo.geodesics.unconstrained import GeodesicOptions, _geodesic_one, in_dtype
from skillgeo.geodesics.path import (
    clip_moves, frames, inv_laplacian, path_length, resample, safe_norm, stick_step, tangential,
)
from skillgeo.geodesics.reaching import _reach_one
from skillgeo.robots.nao import skills as sk

__all__ = ["STEP_STATUS", "StepOptions", "StepBatch", "generate_steps", "random_step_goals",
           "sole_paths", "ball_distance", "floor_points", "FLOOR_DEPTHS", "avoid_joint_space", "avoid_task_space", "obstacle_pool",
           "default_support_xy", "with_swing"]

STEP_STATUS = {0: "ok", 1: "start outside support", 2: "start not reached", 3: "goal outside support",
               4: "goal not reached", 5: "shift goal outside support", 6: "shift goal not reached",
               7: "non-finite"}
FOOT_Y = 0.05


@dataclasses.dataclass(frozen=True)
class StepOptions:
    """Static settings of step generation (a change recompiles).

    n_swing / n_shift: via points of each geodesic; reach_tol (m, sole) and shift_tol (m, sole +
    COM: the data's COM tolerance is 1 mm) and reach_iter of the reaches; geo_iter: geodesic
    iterations; min_apex (m): floor clearance profile ``z_i >= min_apex sin(pi i / (n - 1))``
    enforced on the swing by :func:`_refine_one` for up to lift_iter iterations (0 disables: the raw
    geodesic then slides the sole along the floor, see the module docstring).
    """

    n_swing: int = 16
    n_shift: int = 16
    reach_tol: float = 1e-4
    shift_tol: float = 1e-3
    reach_iter: int = 60
    geo_iter: int = 300
    min_apex: float = 0.015
    lift_iter: int = 80  # at most; measured on 64 random steps: profile met with >= 0.9 mm to spare, as with 150


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["leg", "qpos", "status", "reach_residual", "support_distance", "swing_status",
                 "shift_status", "sole", "goal", "start"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class StepBatch:
    """B generated steps (P = n_swing + n_shift - 1 poses, swing first).

    leg [B, P, 11] leg angles; qpos [B, P, 33]; status [B] (STEP_STATUS); reach_residual [B, 3]
    (start, goal, shift goal; m); support_distance [B, 3]; swing_status / shift_status [B]
    (geodesic STATUS); sole [B, P, 3] swing sole in frame S; goal [B, 2], start [B, 2].
    """

    leg: jax.Array
    qpos: jax.Array
    status: jax.Array
    reach_residual: jax.Array
    support_distance: jax.Array
    swing_status: jax.Array
    shift_status: jax.Array
    sole: jax.Array
    goal: jax.Array
    start: jax.Array


def default_support_xy(swing_leg: int) -> np.ndarray:
    """World x-y [2] of the support sole used by the data (support = the other foot)."""
    return np.array([0.0, -FOOT_Y if swing_leg == 0 else FOOT_Y])


def _max_step(model) -> float:
    X, E = np.asarray(model.samples), np.asarray(model.edges)
    return float(np.median(np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1)))


def _task_points(model, fk):
    return jit(jax.vmap(fk))(model.samples)


def _nearest(tasks, x):
    return jnp.argmin(jnp.sum((tasks - x) ** 2, axis=1))


def _step_one(sw_model, sh_model, sw_tasks, sh_tasks, start, goal, support_xy, leg: int,
              opts: StepOptions, sw_step, sh_step):
    dt = sw_model.theta.dtype
    fk_sw = sk.swing_task_left if leg == 0 else sk.swing_task_right
    fk_sh = sk.shift_task_left if leg == 0 else sk.shift_task_right
    z = jnp.zeros(1, dt)
    x0 = jnp.concatenate([start, z])
    x1 = jnp.concatenate([goal, z])
    x2 = jnp.concatenate([goal, z, goal])
    tol = jnp.asarray(opts.reach_tol, dt)
    mu = jnp.asarray(1e-6, dt)
    r0 = _reach_one(sw_model, sw_model.samples[_nearest(sw_tasks, x0)], x0, fk_sw, opts.reach_iter, tol, mu,
                    sw_step, sw_model.support)
    r1 = _reach_one(sw_model, sw_model.samples[_nearest(sw_tasks, x1)], x1, fk_sw, opts.reach_iter, tol, mu,
                    sw_step, sw_model.support)
    r2 = _reach_one(sh_model, r1.q, x2, fk_sh, opts.reach_iter, jnp.asarray(opts.shift_tol, dt), mu, sh_step,
                    sh_model.support)
    g1 = _geodesic_one(sw_model, r0.q, r1.q, GeodesicOptions(n_points=opts.n_swing, max_iter=opts.geo_iter),
                       1e-6, 0.5, 0.5)
    if opts.min_apex > 0 and opts.lift_iter > 0:
        swing, _ = _refine_one(sw_model, g1.path, jnp.zeros(3, dt), jnp.asarray(-1.0, dt), leg, opts.lift_iter,
                               jnp.asarray(opts.min_apex, dt), *_default_params(dt))
    else:
        swing = g1.path
    g2 = _geodesic_one(sh_model, r1.q, r2.q, GeodesicOptions(n_points=opts.n_shift, max_iter=opts.geo_iter),
                       1e-6, 0.5, 0.5)
    legs = jnp.concatenate([swing, g2.path[1:]])
    qpos = jax.vmap(lambda q: sk.leg_to_qpos(q, leg, support_xy))(legs)
    sole = jax.vmap(lambda q: sk.swing_sole_rel(q, leg))(legs)
    res = jnp.stack([r0.residual, r1.residual, r2.residual])
    sd = jnp.stack([r0.support_distance, r1.support_distance, r2.support_distance])
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(res))
    status = jnp.asarray(0)
    # priority: the first failing stage
    for k, r in ((5, r2), (3, r1), (1, r0)):
        status = jnp.where(r.status == 1, k + 1, status)
        status = jnp.where(r.status == 2, k, status)
    status = jnp.where(finite, status, 7).astype(jnp.int32)
    return StepBatch(legs, qpos, status, res, sd, g1.status, g2.status, sole, goal, start)


@partial(jit, static_argnames=("leg", "opts"))
def _steps_jit(sw_model, sh_model, sw_tasks, sh_tasks, start, goal, support_xy, leg, opts, sw_step, sh_step):
    fn = partial(_step_one, leg=leg, opts=opts, sw_step=sw_step, sh_step=sh_step)
    return jax.vmap(fn, in_axes=(None, None, None, None, 0, 0, None))(
        sw_model, sh_model, sw_tasks, sh_tasks, start, goal, support_xy)


class _Prepared:
    """Per-(SkillSet, leg) constants: task points of the samples, reach step sizes (cached)."""

    _cache: dict = {}

    @classmethod
    def get(cls, skills: sk.SkillSet, leg: int):
        key = (id(skills), leg)
        if key not in cls._cache:
            sw, sh = skills.swing(leg), skills.shift(leg)
            fk_sw = sk.swing_task_left if leg == 0 else sk.swing_task_right
            fk_sh = sk.shift_task_left if leg == 0 else sk.shift_task_right
            cls._cache[key] = (skills, sw, sh, _task_points(sw, fk_sw), _task_points(sh, fk_sh),
                               jnp.asarray(_max_step(sw), sw.theta.dtype), jnp.asarray(_max_step(sh), sh.theta.dtype))
        return cls._cache[key][1:]


def generate_steps(skills: sk.SkillSet, swing_leg: int, start, goal, *, support_xy=None,
                   opts: StepOptions = StepOptions()) -> StepBatch:
    """Generate whole steps (swing + weight shift) for a batch of task-space targets.

    Args:
      skills: the learnt :class:`skills.SkillSet`.
      swing_leg: 0 (left swings) or 1 (right swings); one leg per call (static).
      start: [B, 2] (or [2]) swing-sole start x-y in the support-sole frame (m).
      goal: [B, 2] (or [2]) swing-sole goal x-y in the support-sole frame (m).
      support_xy: [2] world x-y of the support sole (default :func:`default_support_xy`).
      opts: :class:`StepOptions`.

    Returns a :class:`StepBatch` (batched even for one step).
    """
    if swing_leg not in (0, 1):
        raise ValueError(f"swing_leg: expected 0 or 1, got {swing_leg!r}")
    if not isinstance(skills, sk.SkillSet):
        raise ValueError("skills: expected a SkillSet (skills.learn_skills)")
    s = np.atleast_2d(np.asarray(start, float))
    g = np.atleast_2d(np.asarray(goal, float))
    if s.ndim != 2 or s.shape[1] != 2 or not np.all(np.isfinite(s)):
        raise ValueError(f"start: expected finite [B, 2], got shape {s.shape}")
    if g.shape != s.shape or not np.all(np.isfinite(g)):
        raise ValueError(f"goal: expected finite [B, 2] matching start {s.shape}, got {g.shape}")
    sup = default_support_xy(swing_leg) if support_xy is None else np.asarray(support_xy, float)
    if sup.shape != (2,):
        raise ValueError(f"support_xy: expected shape [2], got {sup.shape}")
    sw, sh, swt, sht, sws, shs = _Prepared.get(skills, int(swing_leg))
    dt = sw.theta.dtype
    return _steps_jit(sw, sh, swt, sht, in_dtype(s, dt, raw=start), in_dtype(g, dt, raw=goal),
                      jnp.asarray(sup, dt), int(swing_leg), opts, sws, shs)


def random_step_goals(n: int, swing_leg: int, rng: np.random.Generator, length=(0.0, 0.12),
                      width=(0.09, 0.105), offset=(-0.01, 0.01)):
    """Random step targets like the training data: ``(start [n, 2], goal [n, 2], length [n], width [n])``.

    Step length ``L ~ U(length)``: start x = ``-L/2 + U(offset)``, goal x = start x + L; lateral
    sole separations at start and goal ``~ U(width)`` (``width [n]`` returns the goal's).
    """
    side = 1.0 if swing_leg == 0 else -1.0
    L = rng.uniform(*length, n)
    sx = -L / 2 + rng.uniform(*offset, n)
    w0, w1 = rng.uniform(*width, n), rng.uniform(*width, n)
    return np.stack([sx, side * w0], 1), np.stack([sx + L, side * w1], 1), L, w1


@partial(jit, static_argnames=("leg",))
def sole_paths(legs, leg: int):
    """Swing sole ``[..., P, 3]`` (frame S) of leg-angle paths ``[..., P, 11]``."""
    flat = legs.reshape(-1, legs.shape[-1])
    out = jax.vmap(lambda q: sk.swing_sole_rel(q, leg))(flat)
    return out.reshape(legs.shape[:-1] + (3,))


def ball_distance(sole, centre, radius):
    """Signed distance ``[..., P]`` from sole points ``[..., P, 3]`` to the ball surface."""
    return jnp.linalg.norm(sole - centre[..., None, :], axis=-1) - radius[..., None]


# ----------------------------------------------------------------------------------------------
# Obstacles (a): the paper's joint-space obstacle points + constrained_geodesic


def obstacle_pool(skills: sk.SkillSet, leg: int, rng: np.random.Generator, n_geodesics: int = 64,
                  opts: StepOptions = StepOptions()) -> np.ndarray:
    """Dense on-manifold points ``[m, 11]`` of the swing manifold: training samples + the via points
    of ``n_geodesics`` generated swings (random targets)."""
    s, g, _, _ = random_step_goals(n_geodesics, leg, rng)
    st = generate_steps(skills, leg, s, g, opts=opts)
    ok = np.asarray(st.status) == 0
    pts = np.asarray(st.leg[:, :opts.n_swing])[ok].reshape(-1, sk.D)
    return np.concatenate([np.asarray(skills.swing(leg).samples), pts])


#: Depths (m) below the floor of the joint-space floor no-go points (:func:`floor_points`).
FLOOR_DEPTHS = (0.004, 0.012)


def floor_points(skills: sk.SkillSet, leg: int, swing, *, depths=FLOOR_DEPTHS, n: int = 32, tol: float = 1e-3):
    """Joint-space floor no-go points: on-manifold poses whose swing sole is below the floor.

    For every point of each swing ``[B, P, 11]`` resampled to ``n`` points and every depth ``h`` of
    ``depths``, ``skillgeo.reach`` on the swing manifold (started at that point) moves the sole to
    the point's x-y at height ``-h``.  Returns ``(points [B, n * len(depths), 11], ok [B, ...])``,
    ok where the reach residual is below ``tol`` (m).  Points beyond the data's support are kept:
    they only need to be manifold points that a path must not visit.
    """
    import skillgeo as sg

    model = skills.swing(leg)
    dt = model.theta.dtype
    dense = jax.vmap(lambda p: resample(p, n))(jnp.asarray(swing, dt)) if swing.shape[1] != n else jnp.asarray(swing, dt)
    B, k = dense.shape[0], len(depths)
    sole = np.asarray(sole_paths(dense, leg))
    tgt = np.repeat(sole[:, :, None], k, axis=2)
    tgt[..., 2] = -np.asarray(depths, float)
    q0 = np.repeat(np.asarray(dense)[:, :, None], k, axis=2)
    fk = sk.swing_task_left if leg == 0 else sk.swing_task_right
    r = sg.reach(model, q0.reshape(-1, sk.D), fk, tgt.reshape(-1, 3), tol=0.1 * tol, max_iter=40)
    ok = np.asarray(r.residual) < tol
    return np.asarray(r.q).reshape(B, n * k, sk.D), ok.reshape(B, n * k)


def avoid_joint_space(skills: sk.SkillSet, leg: int, steps: StepBatch, centre, radius, pool, *,
                      margin: float = 0.01, opts: StepOptions = StepOptions(), dense: int = 64,
                      max_iter: int = 1500, floor_depths=FLOOR_DEPTHS):
    """Constrained swings around a ball, the paper's way (module docstring, (a)).

    centre [B, 3], radius [B] (frame S).  Obstacle points: every point of ``pool [m, 11]`` and of the
    unconstrained swing resampled to ``dense`` points whose swing sole is within ``radius +
    margin`` of the centre, plus the floor: the points of :func:`floor_points` (``floor_depths``;
    ``()`` leaves them out) and every candidate whose sole is deeper than the shallowest depth,
    except those within the force range (2.2 segment lengths of the swing) of an endpoint, which
    would make the endpoints themselves infeasible (padded + masked).  Without the floor the ball
    points alone let the path escape under the ball, through the floor.
    Returns ``(ConstrainedResult, obstacles [B, M, 11], mask [B, M])``.
    """
    import skillgeo as sg

    model = skills.swing(leg)
    swing = np.asarray(steps.leg[:, :opts.n_swing])
    dense_pts = np.asarray(jax.vmap(lambda p: resample(p, dense))(jnp.asarray(swing)))
    B = swing.shape[0]
    cand = np.concatenate([np.broadcast_to(pool, (B,) + pool.shape), dense_pts], 1)  # [B, M, 11]
    sole = np.asarray(sole_paths(jnp.asarray(cand), leg))
    d = np.linalg.norm(sole - np.asarray(centre)[:, None], axis=-1)
    mask = d < (np.asarray(radius) + margin)[:, None]
    if len(floor_depths):
        geo = np.asarray(sg.geodesic(model, swing[:, 0], swing[:, -1], n_points=opts.n_swing).path)
        fp, fok = floor_points(skills, leg, np.concatenate([swing, geo], 1), depths=floor_depths)
        below = np.concatenate([sole[..., 2] < -min(floor_depths), fok], 1)
        cand = np.concatenate([cand, fp], 1)
        seg = np.linalg.norm(np.diff(geo, axis=1), axis=-1).sum(1) / (opts.n_swing - 1)
        end_d = np.minimum(np.linalg.norm(cand - swing[:, :1], axis=-1), np.linalg.norm(cand - swing[:, -1:], axis=-1))
        mask = np.concatenate([mask, np.zeros_like(fok)], 1) | (below & (end_d > 2.05 * seg[:, None]))
    mask[:, 0] |= ~mask.any(1)  # constrained_geodesic needs a valid point; flagged below
    res = sg.constrained_geodesic(model, swing[:, 0], swing[:, -1], cand, mask=mask, n_points=opts.n_swing,
                                  max_iter=max_iter)
    return res, cand, mask


# ----------------------------------------------------------------------------------------------
# Obstacles (b): task-space distance pulled back through the FK


def _default_params(dt):
    """(margin, skin, gamma, gamma_smooth, eta_length, eta_stick) of :func:`_refine_one`."""
    return tuple(jnp.asarray(v, dt) for v in (0.01, 0.002, 0.5, 0.2, 0.05, 0.5))


_REFINE_TOL = 1e-3  # _refine_one stops when an iteration changes the path length by less than this (relative)


def _refine_one(model, path0, centre, radius, leg: int, n_iter: int, min_apex, margin, skin, gamma, gamma_c,
                eta_len, eta_stick):
    """Task-space constraints pulled back through the FK onto the learnt tangent spaces.

    Constraints on the interior via points ``q_i`` (``s_i = i / (n - 1)``), each ``h >= 0``:
      ball (if radius > 0):  h_b(q) = ||p_sw^S(q) - c|| - (r + margin)
      floor:                 h_f,i(q) = p_sw^S(q)_z - min_apex sin(pi s_i)
    Per iteration: GN push ``dq_i = sum_h (skin - h)_+ P g_h / ||P g_h||^2`` (g_h = grad h),
    trust-region clipped; curvature smoothing ``gamma_c s^2 P (C_i - Cbar)``; a Sobolev length step
    on the points where no constraint is active; a stick step on err_M.  Up to n_iter
    iterations (a while_loop): it stops once every constraint holds (within skin / 2) and an
    iteration changes the path length by less than 1e-3 (relative).  Returns (path, ball clearance ||p - c|| - r min over via points).
    """
    n = path0.shape[0]
    dt = path0.dtype
    Linv = inv_laplacian(n, dt)
    req = radius + margin
    zmin = (min_apex * jnp.sin(jnp.pi * jnp.arange(n, dtype=dt) / (n - 1)))[1:-1]
    use_ball = radius > 0

    def hs(q, zm):
        p = sk.swing_sole_rel(q, leg)
        hb = jnp.where(use_ball, safe_norm(p - centre) - req, 1.0)
        return jnp.stack([hb, p[2] - zm])

    hj = jax.vmap(lambda q, zm: (hs(q, zm), jax.jacfwd(hs)(q, zm)))

    def pushes(p, Q):
        hv, g = hj(p[1:-1], zmin)  # [k, 2], [k, 2, D]
        pg = jnp.einsum("kDd,kcd->kcD", Q[1:-1], jnp.einsum("kDd,kcD->kcd", Q[1:-1], g))
        viol = jnp.maximum(skin - hv, 0.0)
        dq = jnp.sum((viol / jnp.maximum(jnp.sum(pg * pg, -1), 1e-12))[..., None] * pg, axis=1)
        return dq, jnp.any(hv <= skin, axis=1)

    def step(c):
        p0, it, _ = c
        p = p0
        Q = frames(model, p)
        dq, _ = pushes(p, Q)
        p = p.at[1:-1].add(clip_moves(gamma * dq, p))
        Q = frames(model, p)
        ell = path_length(p) / (n - 1)
        c = tangential(Q[1:-1], (curvature(p, ell) - s_mean_curv(p, ell)) * ell * ell)
        p = p.at[1:-1].add(gamma_c * c)
        Q = frames(model, p)
        _, active = pushes(p, Q)
        glen = 2.0 * (2.0 * p[1:-1] - p[:-2] - p[2:])
        sl = tangential(Q[1:-1], Linv @ tangential(Q[1:-1], glen))
        p = p.at[1:-1].add(-clip_moves(jnp.where(active[:, None], 0.0, eta_len * sl), p))
        p = stick_step(model, p, frames(model, p), Linv, eta_stick)
        L0, L1 = path_length(p0), path_length(p)
        return p, it + 1, jnp.abs(L1 - L0) / jnp.maximum(L1, 1e-30)

    def more(c):
        p, it, change = c
        hv = jax.vmap(hs)(p[1:-1], zmin)
        # stop early once every constraint holds (within half the skin) and the length is at rest:
        # after that the smoothing and length steps only creep (measured: 1e-4 relative per iteration)
        return (it < n_iter) & ((change > _REFINE_TOL) | jnp.any(hv < -0.5 * skin))

    p, _, _ = jax.lax.while_loop(more, step, (path0, jnp.asarray(0), jnp.asarray(jnp.inf, dt)))
    sole = jax.vmap(lambda q: sk.swing_sole_rel(q, leg))(p)
    clear = jnp.min(safe_norm(sole - centre)) - radius
    return p, clear


@partial(jit, static_argnames=("leg", "n_iter"))
def _avoid_task_jit(model, paths, centre, radius, leg, n_iter, min_apex, params):
    fn = partial(_refine_one, leg=leg, n_iter=n_iter)
    return jax.vmap(lambda p, c, r: fn(model, p, c, r, min_apex=min_apex, margin=params[0], skin=params[1],
                                       gamma=params[2], gamma_c=params[3], eta_len=params[4],
                                       eta_stick=params[5]))(paths, centre, radius)


def avoid_task_space(skills: sk.SkillSet, leg: int, steps: StepBatch, centre, radius, *, margin: float = 0.01,
                     skin: float = 0.002, gamma: float = 0.5, gamma_smooth: float = 0.2, eta_length: float = 0.05,
                     eta_stick: float = 0.5, n_iter: int = 300, opts: StepOptions = StepOptions()):
    """Constrained swings around a ball through the differentiable FK (module docstring, (b)).

    Starts from the generated swing of ``steps``; keeps the floor clearance profile of ``opts``.
    centre [B, 3], radius [B] in frame S.  Returns ``(paths [B, n_swing, 11], clearance [B])``
    with clearance = min_i ||p_sw^S(q_i) - c|| - r at the via points.
    """
    model = skills.swing(leg)
    dt = model.theta.dtype
    swing = jnp.asarray(steps.leg[:, :opts.n_swing], dt)
    params = tuple(jnp.asarray(v, dt) for v in (margin, skin, gamma, gamma_smooth, eta_length, eta_stick))
    return _avoid_task_jit(model, swing, jnp.asarray(centre, dt), jnp.asarray(radius, dt), int(leg), int(n_iter),
                           jnp.asarray(opts.min_apex, dt), params)


@partial(jit, static_argnames=("leg",))
def _legs_to_qpos(legs, leg, sup):
    return jax.vmap(jax.vmap(lambda q: sk.leg_to_qpos(q, leg, sup)))(legs)


def with_swing(skills: sk.SkillSet, leg: int, steps: StepBatch, new_swing, opts: StepOptions = StepOptions(),
               support_xy=None) -> StepBatch:
    """``steps`` with the swing part replaced by ``new_swing [B, n_swing, 11]`` (same endpoints)."""
    sup = jnp.asarray(default_support_xy(leg) if support_xy is None else support_xy, steps.leg.dtype)
    legs = jnp.concatenate([jnp.asarray(new_swing, steps.leg.dtype), steps.leg[:, opts.n_swing:]], 1)
    return dataclasses.replace(steps, leg=legs, qpos=_legs_to_qpos(legs, int(leg), sup), sole=sole_paths(legs, leg))
