"""Kinematic stepping trajectories of the Nao by point-wise sum-of-squares optimisation.

Redundancy resolution as in the paper (section IV-A): each pose solves

    min_z  J(z) = |r(z)|^2,   r = [w_p (p_sup - p_sup*), w_r e(R_sup), w_p (p_sw - p_sw*), w_r e(R_sw),
                                  w_c (c_xy - c_xy*), w_u (R_torso[0:2, 2]), w_reg (z_j - z_j^0)]
    s.t.   lo <= z <= hi  (joint limits)

with ``e(R) = vee(R - R^T) / 2`` (zero iff the foot frame is aligned with the world x/y/z axes:
flat and facing forward), ``c`` the centre of mass, ``R_torso[0:2, 2]`` the tilt of the torso's z
axis.  The support foot stays flat where it is through its pose residuals; the small
regulariser ``w_reg`` picks, among the exact solutions (16 constraints, 17 unknowns), the one
nearest the default pose with slightly bent knees.

Unknowns ``z [17]``: torso position (3), torso rotation vector (3), 11 leg angles (the hip
yaw-pitch pair is one DoF: ``LHipYawPitch = RHipYawPitch``), see :data:`Z_JOINTS`.

A step (``swing_leg`` 0 left / 1 right) has two phases of ``n`` points each:

* swing (phase 0), ``s_k = k / (n - 1)``: swing foot at ``start + s (goal - start)`` in x-y,
  height ``apex sin(pi s)``; COM over the support sole in x-y;
* weight shift (phase 1), ``t_k = (k + 1) / n``: both feet on the floor, COM moving from the support
  sole to the new support (swing goal) sole: ``c* = sup + t (goal - sup)``.

Two solvers give the same optimum: :func:`solve_jax` (batched projected Levenberg-Marquardt,
vmap over trajectories, ``lax.scan`` along the poses with warm start) and :func:`solve_scipy`
(scipy ``least_squares(method="trf")`` with bounds, the paper's trust-region-reflective baseline).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.robots.nao.constants import Z_JOINTS, qpos_indices
from skillgeo.robots.nao.kinematics import leg_chain, leg_fk, swing_support
from skillgeo.robots.nao.model import joint_limits
from skillgeo.sim.rotations import rotation_angle_deg, rotvec_to_quat, vee_skew
from skillgeo.status import Status

#: Unknowns per pose: torso position (3), torso rotation vector (3), the 11 :data:`Z_JOINTS`.
NZ = 6 + len(Z_JOINTS)  # 17


@dataclass(frozen=True)
class Weights:
    """Residual weights: positions (1/m), rotations (1/rad), COM (1/m), torso tilt, regulariser (1/rad)."""

    pos: float = 10.0
    rot: float = 1.0
    com: float = 10.0
    upright: float = 1.0
    reg: float = 1e-3


@dataclass(frozen=True)
class Tolerances:
    """Convergence tolerances of a pose (status SUCCESS if all hold, else MAX_ITER)."""

    pos: float = 1e-4  # m, swing and support foot positions
    rot_deg: float = 0.05  # deg, foot rotations and torso tilt
    com: float = 1e-3  # m, COM x-y


class StepTargets(NamedTuple):
    """Task-space targets of a batch of steps; ``P = 2 n`` points.

    swing_pos [B, P, 3], com_xy [B, P, 2], support_pos [B, 3], swing_leg [B] (0 left, 1 right),
    phase [P] (0 swing, 1 weight shift).
    """

    swing_pos: np.ndarray
    com_xy: np.ndarray
    support_pos: np.ndarray
    swing_leg: np.ndarray
    phase: np.ndarray


class StepSolution(NamedTuple):
    """Solved poses of a batch of steps (``B`` trajectories, ``P`` points).

    qpos [B, P, nq]; z [B, P, 17]; status [B, P] int8 (:class:`skillgeo.status.Status`: SUCCESS, MAX_ITER
    when the tolerances are not met after the iterations, e.g. a goal out of reach, NON_FINITE); residual [B, P] (norm of the
    weighted constraint residuals, regulariser excluded); cost [B, P] (full J); errors: swing_pos,
    support_pos, com [B, P] (m), swing_rot, support_rot, torso_tilt [B, P] (deg); seconds (wall).
    """

    qpos: np.ndarray
    z: np.ndarray
    status: np.ndarray
    residual: np.ndarray
    cost: np.ndarray
    swing_pos_err: np.ndarray
    support_pos_err: np.ndarray
    com_err: np.ndarray
    swing_rot_err: np.ndarray
    support_rot_err: np.ndarray
    torso_tilt: np.ndarray
    seconds: float
    compile_seconds: float = 0.0


def step_targets(swing_leg, start, goal, apex, support, points_per_phase: int = 10) -> StepTargets:
    """Targets of ``B`` steps.

    swing_leg [B] (0/1), start [B, 2] and goal [B, 2] swing-sole x-y (world), apex [B] (m),
    support [B, 2] support-sole x-y; soles on the floor at z = 0.
    """
    swing_leg = np.asarray(swing_leg, dtype=np.int64).reshape(-1)
    b = swing_leg.shape[0]
    start, goal, support = (np.asarray(a, float) for a in (start, goal, support))
    apex = np.asarray(apex, float).reshape(-1)
    for name, a in (("start", start), ("goal", goal), ("support", support)):
        if a.shape != (b, 2):
            raise ValueError(f"{name}: expected shape [{b}, 2], got {a.shape}")
    if apex.shape != (b,):
        raise ValueError(f"apex: expected shape [{b}], got {apex.shape}")
    if points_per_phase < 2:
        raise ValueError(f"points_per_phase: need >= 2, got {points_per_phase}")
    n = points_per_phase
    s = np.linspace(0.0, 1.0, n)
    t = np.arange(1, n + 1) / n
    sw_xy = start[:, None] + s[None, :, None] * (goal - start)[:, None]
    sw_z = apex[:, None] * np.sin(np.pi * s)[None]
    swing = np.concatenate([np.concatenate([sw_xy, sw_z[..., None]], -1),
                            np.broadcast_to(np.concatenate([goal, np.zeros((b, 1))], -1)[:, None], (b, n, 3))], 1)
    com = np.concatenate([np.broadcast_to(support[:, None], (b, n, 2)),
                          support[:, None] + t[None, :, None] * (goal - support)[:, None]], 1)
    sup = np.concatenate([support, np.zeros((b, 1))], -1)
    phase = np.concatenate([np.zeros(n, np.int64), np.ones(n, np.int64)])
    return StepTargets(swing, com, sup, swing_leg, phase)


# ----------------------------------------------------------------------------------------------
# Residuals


@lru_cache(maxsize=1)
def _problem():
    """Static pieces of the IK problem (numpy), computed once from the packaged model: joint-limit
    box ``lo, hi [17]``, the default unknowns ``z0 [17]`` and pose ``q0 [nq]`` (the leg chain of
    :func:`skillgeo.robots.nao.kinematics.leg_chain` carries the mass lump)."""
    lo_j, hi_j = joint_limits(Z_JOINTS)
    lo = np.concatenate([np.full(6, -np.inf), lo_j])
    hi = np.concatenate([np.full(6, np.inf), hi_j])
    q0 = leg_chain().q0
    z0 = np.concatenate([q0[:3], np.zeros(3), q0[qpos_indices(Z_JOINTS)]])
    return dict(lo=lo, hi=hi, z0=z0, q0=q0)


def z_to_qpos(z: jax.Array) -> jax.Array:
    """Full MuJoCo qpos ``[33]`` of unknowns ``z [17]`` (arms/head at the hold pose)."""
    q0 = jnp.asarray(_problem()["q0"], z.dtype)
    return jnp.concatenate([z[0:3], rotvec_to_quat(z[3:6]), q0[7:9], z[6:12], z[6:7], z[12:17], q0[21:]])


def _frames(z, swing_leg):
    lp, lr, rp, rr, com, rt = leg_fk(z)
    return (*swing_support(lp, lr, rp, rr, swing_leg), com, rt)


def residuals(z, swing_pos, com_xy, support_pos, swing_leg, w: Weights = Weights()):
    """Weighted residual vector ``[27]``: 16 constraint rows then 11 regulariser rows."""
    return _residuals_from_frames(z, _frames(z, swing_leg), swing_pos, com_xy, support_pos, w)


def _residuals_from_frames(z, frames, swing_pos, com_xy, support_pos, w):
    z0 = jnp.asarray(_problem()["z0"], z.dtype)
    sw_p, sw_r, su_p, su_r, com, tr = frames
    return jnp.concatenate([
        w.pos * (su_p - support_pos), w.rot * vee_skew(su_r),
        w.pos * (sw_p - swing_pos), w.rot * vee_skew(sw_r),
        w.com * (com[:2] - com_xy), w.upright * tr[:2, 2],
        w.reg * (z[6:] - z0[6:]),
    ])


N_CONSTRAINT_ROWS = 16


def pose_errors(z, swing_pos, com_xy, support_pos, swing_leg, w: Weights = Weights()):
    """Unweighted errors of a pose: swing_pos, support_pos, com (m), swing_rot, support_rot, tilt (deg);
    then the norm of the weighted constraint residuals."""
    frames = _frames(z, swing_leg)
    sw_p, sw_r, su_p, su_r, com, tr = frames
    r = _residuals_from_frames(z, frames, swing_pos, com_xy, support_pos, w)[:N_CONSTRAINT_ROWS]
    tilt = jnp.degrees(jnp.arccos(jnp.clip(tr[2, 2], -1.0, 1.0)))
    return (jnp.linalg.norm(sw_p - swing_pos), jnp.linalg.norm(su_p - support_pos),
            jnp.linalg.norm(com[:2] - com_xy), rotation_angle_deg(sw_r), rotation_angle_deg(su_r), tilt,
            jnp.linalg.norm(r))


# ----------------------------------------------------------------------------------------------
# JAX solver: projected Levenberg-Marquardt


def _lm_pose(z, args, lo, hi, n_iter, w):
    """``n_iter`` damped Gauss-Newton steps ``dz = -(J^T J + mu (I + diag J^T J))^{-1} J^T r``,
    projected on the box ``[lo, hi]``; a step is kept only if it lowers the cost."""
    fun = lambda x: residuals(x, *args, w=w)  # noqa: E731
    eye = jnp.eye(z.shape[0], dtype=z.dtype)

    def step(carry, _):
        x, mu, cost = carry
        r = fun(x)
        jac = jax.jacfwd(fun)(x)
        h = jac.T @ jac
        dx = jnp.linalg.solve(h + mu * (eye + jnp.diag(jnp.diag(h))), -(jac.T @ r))
        xn = jnp.clip(x + dx, lo, hi)
        rn = fun(xn)
        cn = rn @ rn
        ok = jnp.isfinite(cn) & (cn <= cost)
        x = jnp.where(ok, xn, x)
        cost = jnp.where(ok, cn, cost)
        mu = jnp.clip(jnp.where(ok, mu * 0.3, mu * 5.0), 1e-10, 1e6)
        return (x, mu, cost), None

    r0 = fun(z)
    (z, _, cost), _ = jax.lax.scan(step, (z, jnp.asarray(1e-3, z.dtype), r0 @ r0), None, length=n_iter)
    return z, cost


@lru_cache(maxsize=8)
def _jax_solver(n_iter: int, n_warm: int, w: Weights):
    pr = _problem()

    def one_traj(swing_pos, com_xy, support_pos, swing_leg):
        dt = swing_pos.dtype
        lo, hi = jnp.asarray(pr["lo"], dt), jnp.asarray(pr["hi"], dt)
        # n_warm extra passes on the first pose (the larger move from the default pose), then the
        # poses in order, each warm-started from the previous solution: one scan, one LM trace.
        idx = jnp.concatenate([jnp.zeros(n_warm, jnp.int32), jnp.arange(swing_pos.shape[0], dtype=jnp.int32)])

        def along(z, k):
            sp, cx = swing_pos[k], com_xy[k]
            z, cost = _lm_pose(z, (sp, cx, support_pos, swing_leg), lo, hi, n_iter, w)
            errs = pose_errors(z, sp, cx, support_pos, swing_leg, w=w)
            return z, (z, cost, errs[-1], z_to_qpos(z), *errs[:-1])

        _, out = jax.lax.scan(along, jnp.asarray(pr["z0"], dt), idx)
        return tuple(a[n_warm:] for a in out)

    return jit(jax.vmap(one_traj))


def _finish(out, tol: Tolerances, seconds: float) -> StepSolution:
    z, cost, res, qpos, e_sw, e_su, e_c, r_sw, r_su, tilt = (np.asarray(a, np.float64) for a in out)
    ok = ((e_sw <= tol.pos) & (e_su <= tol.pos) & (e_c <= tol.com)
          & (r_sw <= tol.rot_deg) & (r_su <= tol.rot_deg) & (tilt <= tol.rot_deg))
    finite = np.isfinite(qpos).all(-1) & np.isfinite(cost)
    status = np.where(~finite, Status.NON_FINITE, np.where(ok, Status.SUCCESS, Status.MAX_ITER)).astype(np.int8)
    return StepSolution(qpos, z, status, res, cost, e_sw, e_su, e_c, r_sw, r_su, tilt, seconds)


def _check_targets(targets: StepTargets):
    if not isinstance(targets, StepTargets):
        raise ValueError("targets: expected a StepTargets (see step_targets)")
    b, p = targets.swing_pos.shape[:2]
    if targets.swing_pos.shape != (b, p, 3) or targets.com_xy.shape != (b, p, 2) \
            or targets.support_pos.shape != (b, 3) or targets.swing_leg.shape != (b,):
        raise ValueError(f"targets: inconsistent shapes {[np.shape(a) for a in targets]}")


def solve_jax(targets: StepTargets, n_iter: int = 10, n_warm: int = 4,
              tol: Tolerances = Tolerances(), weights: Weights = Weights(), dtype=None) -> StepSolution:
    """Solve all poses of all steps with the batched JAX LM solver (vmap over steps, scan along poses).

    Each pose gets ``n_iter`` LM iterations; the first pose ``(1 + n_warm) n_iter``.
    ``dtype`` defaults to JAX's default float (float32 unless x64 is enabled).
    """
    _check_targets(targets)
    fn = _jax_solver(int(n_iter), int(n_warm), weights)
    dt = jnp.result_type(float) if dtype is None else dtype
    args = (jnp.asarray(targets.swing_pos, dt), jnp.asarray(targets.com_xy, dt),
            jnp.asarray(targets.support_pos, dt), jnp.asarray(targets.swing_leg, jnp.int32))
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    return _finish(out, tol, time.perf_counter() - t1)._replace(compile_seconds=t1 - t0)


# ----------------------------------------------------------------------------------------------
# scipy TRF baseline


@lru_cache(maxsize=4)
def _scipy_fns(w: Weights):
    def f(z, sp, cx, sup, leg):
        return residuals(z, sp, cx, sup, leg, w=w)

    def post(z, sp, cx, sup, leg):
        r = residuals(z, sp, cx, sup, leg, w=w)
        errs = pose_errors(z, sp, cx, sup, leg, w=w)
        return (r @ r, errs[-1], z_to_qpos(z), *errs[:-1])

    return jit(f), jit(jax.jacfwd(f)), jit(post)


def solve_scipy(targets: StepTargets, tol: Tolerances = Tolerances(), weights: Weights = Weights(),
                ftol: float = 1e-12, xtol: float = 1e-12, gtol: float = 1e-12,
                max_nfev: int = 200) -> StepSolution:
    """Solve pose by pose with scipy ``least_squares(method="trf")`` and joint-limit bounds (float64).

    Residuals/Jacobians come from the same JAX functions, evaluated in float64; poses are
    warm-started along each trajectory from the default pose. ``seconds`` excludes compilation.
    """
    from scipy.optimize import least_squares

    _check_targets(targets)
    pr = _problem()
    lo, hi = pr["lo"], pr["hi"]
    b, p = targets.swing_pos.shape[:2]
    outs = []
    with jax.enable_x64(True):
        f, jac, post = _scipy_fns(weights)
        a0 = (targets.swing_pos[0, 0], targets.com_xy[0, 0], targets.support_pos[0], int(targets.swing_leg[0]))
        tc = time.perf_counter()
        jax.block_until_ready((f(pr["z0"], *a0), jac(pr["z0"], *a0), post(pr["z0"], *a0)))  # compile
        t0 = time.perf_counter()
        for i in range(b):
            sup, leg = targets.support_pos[i], int(targets.swing_leg[i])
            z = np.clip(pr["z0"].copy(), lo, hi)
            traj = []
            for k in range(p):
                a = (targets.swing_pos[i, k], targets.com_xy[i, k], sup, leg)
                sol = least_squares(lambda x: np.asarray(f(x, *a)), z, jac=lambda x: np.asarray(jac(x, *a)),
                                    bounds=(lo, hi), method="trf", ftol=ftol, xtol=xtol, gtol=gtol,
                                    max_nfev=max_nfev)
                z = sol.x
                traj.append((z, *(np.asarray(v) for v in post(z, *a))))
            outs.append([np.stack(c) for c in zip(*traj)])
        seconds = time.perf_counter() - t0
    out = [np.stack(c) for c in zip(*outs)]
    return _finish(out, tol, seconds)._replace(compile_seconds=t0 - tc)


__all__ = ["Z_JOINTS", "NZ", "Weights",
           "Tolerances", "StepTargets", "StepSolution", "step_targets", "residuals", "pose_errors",
           "z_to_qpos", "solve_jax", "solve_scipy", "N_CONSTRAINT_ROWS"]
