"""Obstacles for Nao steps: a ball in the support-sole frame S, and the floor.

Obstacles (a ball, centre ``c`` and radius ``r`` in frame ``S``; the swing sole point ``p_sw^S``
must keep ``||p_sw^S - c|| >= r + margin``, the paper's foot-midpoint-vs-circle test of Fig. 6):

* :func:`avoid_joint_space` (the paper's way, section II-C): joint-space obstacle points are
  manifold points (training samples, a pool of generated geodesic points, and the unconstrained
  path resampled densely) whose swing sole lies inside the inflated ball; then
  ``skillgeo.constrained_geodesic`` (Algorithm 1) keeps the path away from them.
* :func:`avoid_task_space` (task-space pull-back, :class:`skillgeo.robots.nao.refine.TaskSpaceRefine`):
  constraints ``h(q) >= 0`` (a ball and the floor profile) on the swing sole; every interior point
  with ``h < skin`` is moved by the Gauss-Newton step ``dq = (skin - h) P g / ||P g||^2``
  (``g = grad h``, ``P`` the learnt tangent projector), then curvature smoothing and a length
  (Sobolev) step in the tangent space and a stick step on err_M, until at rest with every
  constraint met.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.path import resample
from skillgeo.robots.nao import skills as sk
from skillgeo.robots.nao.generate import StepBatch, StepOptions, generate_steps, random_step_goals, sole_paths
from skillgeo.robots.nao.refine import Ball, FloorProfile, SoleConstraints, TaskSpaceRefine, refine_path

__all__ = ["ball_distance", "obstacle_pool", "floor_points", "FLOOR_DEPTHS", "avoid_joint_space", "avoid_task_space"]


def ball_distance(sole, centre, radius):
    """Signed distance ``[..., P]`` from sole points ``[..., P, 3]`` to the ball surface."""
    return jnp.linalg.norm(sole - centre[..., None, :], axis=-1) - radius[..., None]


def obstacle_pool(skills: sk.SkillSet, leg: int, rng: np.random.Generator, n_geodesics: int = 64,
                  opts: StepOptions = StepOptions()) -> np.ndarray:
    """Dense on-manifold points ``[m, 11]`` of the swing manifold: training samples + the via points
    of ``n_geodesics`` generated swings (random targets)."""
    s, g, _, _ = random_step_goals(n_geodesics, leg, rng)
    st = generate_steps(skills, leg, s, g, opts=opts)
    ok = np.asarray(st.status) == 0  # Status.SUCCESS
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


@jit
def _avoid_task_jit(model, paths, centre, radius, margin, min_apex, solver):
    def one(p, ce, r):
        return refine_path(model, p, solver, SoleConstraints(Ball(ce, r, margin), FloorProfile(min_apex)))

    return jax.vmap(one)(paths, centre, radius)


def avoid_task_space(skills: sk.SkillSet, leg: int, steps: StepBatch, centre, radius, *, margin: float = 0.01,
                     skin: float = 0.002, gamma: float = 0.5, gamma_smooth: float = 0.2, eta_length: float = 0.05,
                     eta_stick: float = 0.5, n_iter: int = 300, opts: StepOptions = StepOptions()):
    """Constrained swings around a ball through the differentiable FK (module docstring).

    Starts from the generated swing of ``steps``; keeps the floor clearance profile of ``opts``.
    centre [B, 3], radius [B] in frame S.  Returns ``(paths [B, n_swing, 11], clearance [B])``
    with clearance = min_i ||p_sw^S(q_i) - c|| - r at the via points.
    """
    model = skills.swing(leg)
    dt = model.theta.dtype
    swing = jnp.asarray(steps.leg[:, :opts.n_swing], dt)
    solver = TaskSpaceRefine(*(jnp.asarray(v, dt) for v in (skin, gamma, gamma_smooth, eta_length, eta_stick)),
                             leg=int(leg), max_iter=int(n_iter))
    return _avoid_task_jit(model, swing, jnp.asarray(centre, dt), jnp.asarray(radius, dt), jnp.asarray(margin, dt),
                           jnp.asarray(opts.min_apex, dt), solver)
