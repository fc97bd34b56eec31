"""Batched MJX rollouts of Nao steps: thousands of quasi-static plays in one jitted scan.

A rollout plays position targets ``targets [P, nu]`` (one per generated pose) on the MJX model:
the targets are linearly interpolated with ``rows_per_segment`` rows per pose-to-pose segment,
each row is held for ``n_substeps`` physics steps (time scaling to quasi-static speed: with the
defaults 5 x 10 x 2 ms = 0.1 s per segment), then the last row is held for ``settle_steps``.  The
whole batch is ONE ``jax.jit(jax.vmap(lax.scan(...)))``; outcomes are data
(:class:`RolloutOutcome`), status :class:`skillgeo.status.Status` SUCCESS (stable), FELL or
NON_FINITE (a NaN state), never an exception.

Outcomes per rollout (same thresholds as :func:`skillgeo.sim.cpu.rollout_cpu`):

* fell: torso height < ``min_height`` or tilt > ``max_tilt_deg`` after any row; stable = finite and
  never fell;
* foot_error: x-y distance of the swing sole (after settling) from its target (world);
* support_slip: largest x-y displacement of the support sole from its start during the rollout;
* ball: smallest distance from the swing sole point to the ball centre minus the radius over all
  rows (geometric; ``ball_contact = ball_min_dist < foot_radius``) and, as a stricter figure, the
  foot box (``l_foot``/``r_foot``) to ball-surface distance.

:func:`rollout_sharded` runs the same program with the batch axis sharded over all local devices
(:func:`skillgeo.shard_batch`); each device runs the identical per-rollout computation.

MJX on CPU needs XLA's Cholesky lowering (see :mod:`skillgeo.sim.jax_compat`): :func:`rollout_batch`
and :func:`rollout_sharded` call :func:`skillgeo.sim.use_xla_cholesky_on_cpu` (process-wide, from the
first call on); importing this module changes nothing.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from skillgeo.parallel import batch_mesh, shard_batch
from skillgeo.robots.nao.kinematics import box_distance
from skillgeo.sim.jax_compat import use_xla_cholesky_on_cpu
from skillgeo.sim.mjx import put_model
from skillgeo.sim.rotations import tilt_deg
from skillgeo.status import Status

__all__ = ["rest_data", "servo_target", "RolloutOptions", "RolloutOutcome", "make_mjx_model", "rollout_batch", "rollout_sharded",
           "cpu_outcomes", "outcome_dict"]


@dataclasses.dataclass(frozen=True)
class RolloutOptions:
    """Static time scaling and thresholds (a change recompiles)."""

    rows_per_segment: int = 5
    n_substeps: int = 10
    settle_steps: int = 250
    min_height: float = 0.2
    max_tilt_deg: float = 30.0
    foot_radius: float = 0.0

    @property
    def settle_rows(self) -> int:
        return max(1, -(-self.settle_steps // self.n_substeps))


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["status", "stable", "fell", "fell_at", "finite", "final_height", "final_tilt_deg",
                 "max_tilt_deg", "foot_error", "foot_height", "support_slip", "ball_min_dist",
                 "ball_box_dist", "ball_contact"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class RolloutOutcome:
    """Per-rollout outcomes, each [B]: status (:class:`skillgeo.status.Status`: SUCCESS, FELL, NON_FINITE), stable, fell, fell_at (row, -1 never),
    finite, final_height (m), final_tilt_deg, max_tilt_deg, foot_error (m), foot_height (m, swing sole
    z after settling), support_slip (m), ball_min_dist (m, sole point), ball_box_dist (m, foot box),
    ball_contact."""

    status: jax.Array
    stable: jax.Array
    fell: jax.Array
    fell_at: jax.Array
    finite: jax.Array
    final_height: jax.Array
    final_tilt_deg: jax.Array
    max_tilt_deg: jax.Array
    foot_error: jax.Array
    foot_height: jax.Array
    support_slip: jax.Array
    ball_min_dist: jax.Array
    ball_box_dist: jax.Array
    ball_contact: jax.Array


def _ids(model: mujoco.MjModel) -> tuple:
    """Site ids of the soles and geom ids of the foot boxes (a static jit argument)."""
    site = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
    geom = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    return site("l_sole"), site("r_sole"), geom("l_foot"), geom("r_foot")


def make_mjx_model(model: mujoco.MjModel | None = None, dtype=None):
    """``(mjx.Model, MjModel)`` of the Nao (default: the packaged model); floating arrays cast to ``dtype``."""
    if model is None:
        from skillgeo.robots.nao.model import load_model

        model = load_model()
    return put_model(model, dtype), model


def _rollout_one(mx, qpos0, targets, swing_leg, goal_xy, ball, *, opts: RolloutOptions, ids):
    from mujoco import mjx

    l_site, r_site, l_geom, r_geom = ids
    dt = qpos0.dtype
    P = targets.shape[0]
    R = opts.rows_per_segment
    T = (P - 1) * R + 1
    n_rows = T + opts.settle_rows
    d = rest_data(mx, qpos0)
    left = swing_leg == 0
    sw_site = jnp.where(left, l_site, r_site)
    su_site = jnp.where(left, r_site, l_site)
    sw_geom = jnp.where(left, l_geom, r_geom)
    half = mx.geom_size[sw_geom]
    sup0 = d.site_xpos[su_site][:2]
    centre, radius = ball[:3], ball[3]
    has_ball = radius > 0

    def ctrl_at(i):
        return servo_target(targets, i, R, T)

    def row(carry, i):
        d, fell_at, finite, slip, bmin, bbox, tmax = carry
        d = d.replace(ctrl=ctrl_at(i).astype(d.ctrl.dtype))
        d = jax.lax.fori_loop(0, opts.n_substeps, lambda _, x: mjx.step(mx, x), d)
        ok = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        finite = finite & ok
        h = d.qpos[2]
        tilt = tilt_deg(d.qpos[3:7])
        bad = (~ok) | (h < opts.min_height) | (tilt > opts.max_tilt_deg)
        fell_at = jnp.where((fell_at < 0) & bad, i, fell_at)
        slip = jnp.maximum(slip, jnp.linalg.norm(d.site_xpos[su_site][:2] - sup0))
        bd = jnp.linalg.norm(d.site_xpos[sw_site] - centre) - radius
        bb = box_distance(d.geom_xmat[sw_geom].reshape(3, 3).T @ (centre - d.geom_xpos[sw_geom]), half) - radius
        bmin = jnp.minimum(bmin, jnp.where(has_ball & ok, bd, jnp.inf))
        bbox = jnp.minimum(bbox, jnp.where(has_ball & ok, bb, jnp.inf))
        tmax = jnp.maximum(tmax, jnp.where(ok, tilt, jnp.inf))
        return (d, fell_at, finite, slip, bmin, bbox, tmax), None

    inf = jnp.asarray(jnp.inf, dt)
    z = jnp.asarray(0.0, dt)
    carry = (d, jnp.asarray(-1, jnp.int32), jnp.asarray(True), z, inf, inf, z)
    (d, fell_at, finite, slip, bmin, bbox, tmax), _ = jax.lax.scan(row, carry, jnp.arange(n_rows, dtype=jnp.int32))
    fell = fell_at >= 0
    stable = finite & ~fell
    sw = d.site_xpos[sw_site]
    foot_err = jnp.linalg.norm(sw[:2] - goal_xy)
    status = jnp.where(~finite, int(Status.NON_FINITE), jnp.where(fell, int(Status.FELL), int(Status.SUCCESS))
                       ).astype(jnp.int32)
    nanf = lambda x: jnp.where(finite, x, jnp.nan)  # noqa: E731
    return RolloutOutcome(status, stable, fell, fell_at, finite, nanf(d.qpos[2]), nanf(tilt_deg(d.qpos[3:7])),
                          tmax, nanf(foot_err), nanf(sw[2]), nanf(slip), bmin, bbox,
                          has_ball & (bmin < opts.foot_radius))


def rest_data(mx, qpos0: jax.Array):
    """MJX data at rest in pose qpos0 [nq] (zero velocity), after `mjx.forward`."""
    from mujoco import mjx

    d = mjx.make_data(mx)
    return mjx.forward(mx, d.replace(qpos=qpos0.astype(d.qpos.dtype), qvel=jnp.zeros_like(d.qvel)))


def servo_target(targets: jax.Array, i, rows_per_segment: int, n_rows: int) -> jax.Array:
    """Servo target at control row i: targets [P, nu] interpolated linearly over rows_per_segment
    rows per segment, held at the last pose from row n_rows - 1 on."""
    P, R = targets.shape[0], rows_per_segment
    i = jnp.minimum(i, n_rows - 1)
    k = jnp.minimum(i // R, P - 2)
    s = (i - k * R).astype(targets.dtype) / R
    return targets[k] + s * (targets[k + 1] - targets[k])


@partial(jax.jit, static_argnames=("opts", "ids"))
def _rollout_jit(mx, qpos0, targets, swing_leg, goal_xy, ball, opts, ids):
    fn = partial(_rollout_one, opts=opts, ids=ids)
    return jax.vmap(fn, in_axes=(None, 0, 0, 0, 0, 0))(mx, qpos0, targets, swing_leg, goal_xy, ball)


def _check(qpos0, targets, swing_leg, goal_xy, ball, nq, nu):
    qpos0 = np.asarray(qpos0, float)
    targets = np.asarray(targets, float)
    if qpos0.ndim != 2 or qpos0.shape[1] != nq:
        raise ValueError(f"qpos0: expected [B, {nq}], got {qpos0.shape}")
    B = qpos0.shape[0]
    if targets.ndim != 3 or targets.shape[0] != B or targets.shape[2] != nu or targets.shape[1] < 2:
        raise ValueError(f"targets: expected [{B}, P >= 2, {nu}], got {targets.shape}")
    swing_leg = np.asarray(swing_leg, np.int32).reshape(-1)
    if swing_leg.shape != (B,):
        raise ValueError(f"swing_leg: expected [{B}], got {swing_leg.shape}")
    goal_xy = np.asarray(goal_xy, float)
    if goal_xy.shape != (B, 2):
        raise ValueError(f"goal_xy: expected [{B}, 2], got {goal_xy.shape}")
    ball = np.zeros((B, 4)) if ball is None else np.asarray(ball, float)
    if ball.shape != (B, 4):
        raise ValueError(f"ball: expected [{B}, 4] (centre xyz, radius; radius <= 0: none), got {ball.shape}")
    return qpos0, targets, swing_leg, goal_xy, ball


def rollout_batch(mx, model: mujoco.MjModel, qpos0, targets, swing_leg, goal_xy, ball=None,
                  opts: RolloutOptions = RolloutOptions(), timing: dict | None = None) -> RolloutOutcome:
    """Play B steps on MJX in one jitted, vmapped scan.

    Args:
      mx, model: from :func:`make_mjx_model`.
      qpos0: [B, nq] initial states (at rest).  targets: [B, P, nu] position targets per pose.
      swing_leg: [B] (0 left, 1 right).  goal_xy: [B, 2] world x-y target of the swing sole.
      ball: optional [B, 4] world ball centre and radius (radius <= 0: no ball).
      opts: :class:`RolloutOptions`.
      timing: optional dict; if given, the program is compiled ahead of time and
        ``timing["compile_s"]`` / ``timing["run_s"]`` (wall, run blocked until ready) are filled in.
    Returns a :class:`RolloutOutcome` of [B] arrays.
    """
    import time

    use_xla_cholesky_on_cpu()  # CPU hang of batched LAPACK Cholesky inside mjx.step (see sim.jax_compat)
    qpos0, targets, swing_leg, goal_xy, ball = _check(qpos0, targets, swing_leg, goal_xy, ball, model.nq, model.nu)
    dt = mx.body_mass.dtype
    dev = jax.devices()[0]
    args = (mx, jax.device_put(jnp.asarray(qpos0, dt), dev), jax.device_put(jnp.asarray(targets, dt), dev),
            jax.device_put(jnp.asarray(swing_leg), dev), jax.device_put(jnp.asarray(goal_xy, dt), dev),
            jax.device_put(jnp.asarray(ball, dt), dev))
    if timing is None:
        return _rollout_jit(*args, opts, _ids(model))
    t0 = time.perf_counter()
    compiled = _rollout_jit.lower(*args, opts, _ids(model)).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    timing["compile_s"], timing["run_s"] = t1 - t0, time.perf_counter() - t1
    return out


def rollout_sharded(mx, model: mujoco.MjModel, qpos0, targets, swing_leg, goal_xy, ball=None,
                    opts: RolloutOptions = RolloutOptions(), devices=None) -> RolloutOutcome:
    """:func:`rollout_batch` with the batch axis sharded over ``devices`` (default: all local devices).

    The batch is padded (repeating the last rollout) to a multiple of the device count; inputs are
    placed with ``NamedSharding(Mesh(devices, ("batch",)), P("batch"))`` and the model replicated;
    outputs are gathered and un-padded (numpy arrays).
    """
    from jax.sharding import NamedSharding, PartitionSpec as PS

    use_xla_cholesky_on_cpu()  # CPU hang of batched LAPACK Cholesky inside mjx.step (see sim.jax_compat)
    qpos0, targets, swing_leg, goal_xy, ball = _check(qpos0, targets, swing_leg, goal_xy, ball, model.nq, model.nu)
    mesh = batch_mesh(devices)
    dt = np.dtype(mx.body_mass.dtype)
    (q, tg, leg, gw, bl), B = shard_batch(mesh, qpos0.astype(dt), targets.astype(dt), swing_leg.astype(np.int32),
                                          goal_xy.astype(dt), ball.astype(dt))
    mxr = jax.device_put(mx, NamedSharding(mesh, PS()))
    out = _rollout_jit(mxr, q, tg, leg, gw, bl, opts, _ids(model))
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:B], out)


def outcome_dict(out: RolloutOutcome) -> dict:
    """Outcomes as a dict of numpy arrays."""
    return {f.name: np.asarray(getattr(out, f.name)) for f in dataclasses.fields(RolloutOutcome)}


def cpu_outcomes(model: mujoco.MjModel, qpos0, targets, swing_leg, goal_xy, opts: RolloutOptions = RolloutOptions()):
    """The same plays on C MuJoCo (:func:`skillgeo.sim.cpu.rollout_cpu`), serially.

    Returns dict of [B] arrays: stable, foot_error, seconds (wall, total).
    """
    import time

    from skillgeo.sim.cpu import interpolate_ctrl, rollout_cpu

    qpos0, targets, swing_leg, goal_xy, _ = _check(qpos0, targets, swing_leg, goal_xy, None, model.nq, model.nu)
    d = mujoco.MjData(model)
    stable, err = [], []
    t0 = time.perf_counter()
    for b in range(qpos0.shape[0]):
        ctrl = interpolate_ctrl(targets[b], opts.rows_per_segment)
        out = rollout_cpu(model, qpos0[b], ctrl, n_substeps=opts.n_substeps, settle_steps=opts.settle_rows * opts.n_substeps,
                          min_height=opts.min_height, max_tilt_deg=opts.max_tilt_deg)
        stable.append(bool(out["standing"]) and bool(out["finite"]))
        q = out["qpos"][-1]
        if np.all(np.isfinite(q)):
            d.qpos[:] = q
            mujoco.mj_kinematics(model, d)
            sw = d.site("l_sole" if swing_leg[b] == 0 else "r_sole").xpos
            err.append(float(np.linalg.norm(sw[:2] - goal_xy[b])))
        else:
            err.append(np.nan)
    return dict(stable=np.asarray(stable), foot_error=np.asarray(err), seconds=time.perf_counter() - t0)
