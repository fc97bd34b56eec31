"""The obstacle scene in MJX: batched plays with colliding obstacles, per-case obstacle positions.

One :func:`skillgeo.robots.nao.scene.scene_model` (the obstacles of one case, as colliding geoms)
is put on the device once; each rollout moves the obstacle geoms to its own case's positions
(``geom_pos`` of those geoms, vmapped: the post's radius and height, and the box's size, are the
same in every case) and plays its position targets as :mod:`skillgeo.robots.nao.rollout` does (the
same time scaling and thresholds).  After every physics step it reads MJX's contacts: any contact
between an obstacle geom and a robot geom with ``dist < 0`` counts, and the smallest such distance
is kept (MJX computes every pair of the scene, near or not, so this is exact for each step).  The
whole batch is one ``jax.jit(jax.vmap(lax.scan(...)))``.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from skillgeo.robots.nao.rollout import RolloutOptions, rest_data, servo_target
from skillgeo.robots.nao.scene import OBSTACLE_PREFIX
from skillgeo.sim.jax_compat import use_xla_cholesky_on_cpu
from skillgeo.sim.mjx import put_model
from skillgeo.sim.rotations import tilt_deg

__all__ = ["ObstacleOutcome", "obstacle_geoms", "rollout_obstacles"]


@partial(jax.tree_util.register_dataclass,
         data_fields=["stable", "finite", "foot_error", "support_slip", "contact_steps", "min_contact_dist"],
         meta_fields=[])
@dataclasses.dataclass(frozen=True)
class ObstacleOutcome:
    """Per rollout [B]: stable (finite, never fell), finite, foot_error (m, swing sole x-y after settling
    vs the goal), support_slip (m), contact_steps (physics steps with an obstacle-robot contact at
    ``dist < 0``), min_contact_dist (m, smallest obstacle-robot contact distance seen; MJX reports
    pairs within their margin, else ``inf``)."""

    stable: jax.Array
    finite: jax.Array
    foot_error: jax.Array
    support_slip: jax.Array
    contact_steps: jax.Array
    min_contact_dist: jax.Array


def obstacle_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Geom ids of the obstacles of a scene model, in order."""
    return np.array([g for g in range(model.ngeom) if (model.geom(g).name or "").startswith(OBSTACLE_PREFIX)], int)


def _one(mx, qpos0, targets, swing_leg, goal_xy, obs_pos, *, opts: RolloutOptions, ids, obs_ids, pair_mask):
    from mujoco import mjx

    l_site, r_site = ids
    mx = mx.replace(geom_pos=mx.geom_pos.at[jnp.asarray(obs_ids)].set(obs_pos.astype(mx.geom_pos.dtype)))
    dt = qpos0.dtype
    P = targets.shape[0]
    R = opts.rows_per_segment
    T = (P - 1) * R + 1
    d = rest_data(mx, qpos0)
    left = swing_leg == 0
    sw_site = jnp.where(left, l_site, r_site)
    su_site = jnp.where(left, r_site, l_site)
    sup0 = d.site_xpos[su_site][:2]
    mask = jnp.asarray(pair_mask)

    def ctrl_at(i):
        return servo_target(targets, i, R, T)

    def substep(_, x):
        d, n, dmin = x
        d = mjx.step(mx, d)
        dist = jnp.where(mask, d._impl.contact.dist, jnp.inf)
        return d, n + jnp.any(dist < 0).astype(jnp.int32), jnp.minimum(dmin, jnp.min(dist))

    def row(carry, i):
        d, fell, finite, slip, n, dmin = carry
        d = d.replace(ctrl=ctrl_at(i).astype(d.ctrl.dtype))
        d, n, dmin = jax.lax.fori_loop(0, opts.n_substeps, substep, (d, n, dmin))
        ok = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        finite = finite & ok
        fell = fell | ~ok | (d.qpos[2] < opts.min_height) | (tilt_deg(d.qpos[3:7]) > opts.max_tilt_deg)
        slip = jnp.maximum(slip, jnp.linalg.norm(d.site_xpos[su_site][:2] - sup0))
        return (d, fell, finite, slip, n, dmin), None

    carry = (d, jnp.asarray(False), jnp.asarray(True), jnp.asarray(0.0, dt), jnp.asarray(0, jnp.int32),
             jnp.asarray(jnp.inf, d.qpos.dtype))
    (d, fell, finite, slip, n, dmin), _ = jax.lax.scan(row, carry, jnp.arange(T + opts.settle_rows, dtype=jnp.int32))
    err = jnp.linalg.norm(d.site_xpos[sw_site][:2] - goal_xy)
    return ObstacleOutcome(finite & ~fell, finite, jnp.where(finite, err, jnp.nan), slip, n, dmin)


@partial(jax.jit, static_argnames=("opts", "ids", "obs_ids", "pair_mask"))
def _jit(mx, qpos0, targets, swing_leg, goal_xy, obs_pos, opts, ids, obs_ids, pair_mask):
    fn = partial(_one, opts=opts, ids=ids, obs_ids=obs_ids, pair_mask=pair_mask)
    return jax.vmap(fn, in_axes=(None, 0, 0, 0, 0, 0))(mx, qpos0, targets, swing_leg, goal_xy, obs_pos)


def _pair_mask(mx, obs_ids, floor: int) -> tuple:
    """Which of MJX's contact slots join an obstacle and a robot geom (static: MJX's pair layout)."""
    from mujoco import mjx

    g = np.asarray(jax.jit(lambda m: mjx.forward(m, mjx.make_data(m))._impl.contact.geom)(mx))  # eager: minutes
    o = np.isin(g, obs_ids)
    robot = (g >= 0) & ~np.isin(g, obs_ids) & (g != floor)
    return tuple(bool(v) for v in ((o[:, 0] & robot[:, 1]) | (o[:, 1] & robot[:, 0])))


def rollout_obstacles(model: mujoco.MjModel, qpos0, targets, swing_leg, goal_xy, obstacle_pos,
                      opts: RolloutOptions = RolloutOptions(), dtype=None, timing: dict | None = None) -> dict:
    """Play ``B`` rollouts in MJX in the scene ``model`` (:func:`skillgeo.robots.nao.scene.scene_model`)
    with its obstacle geoms at ``obstacle_pos [B, k, 3]`` (world centres, in :func:`obstacle_geoms`
    order).  ``qpos0 [B, nq]``, ``targets [B, P, nu]``, ``swing_leg [B]``, ``goal_xy [B, 2]`` (world)
    as :func:`skillgeo.robots.nao.rollout.rollout_batch`.  Returns :class:`ObstacleOutcome`'s fields as
    numpy arrays; ``timing`` (a dict) gets ``compile_s`` and ``run_s``."""
    import time

    use_xla_cholesky_on_cpu()
    obs_ids = obstacle_geoms(model)
    pos = np.asarray(obstacle_pos, float)
    if pos.shape[1:] != (len(obs_ids), 3):
        raise ValueError(f"obstacle_pos: expected [B, {len(obs_ids)}, 3], got {pos.shape}")
    mx = put_model(model, dtype)
    dt = mx.body_mass.dtype
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    site = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
    static = (opts, (site("l_sole"), site("r_sole")), tuple(int(i) for i in obs_ids), _pair_mask(mx, obs_ids, floor))
    args = (mx, jnp.asarray(qpos0, dt), jnp.asarray(targets, dt), jnp.asarray(np.asarray(swing_leg, np.int32)),
            jnp.asarray(goal_xy, dt), jnp.asarray(pos, dt))
    t0 = time.perf_counter()
    compiled = _jit.lower(*args, *static).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    if timing is not None:
        timing["compile_s"], timing["run_s"] = t1 - t0, time.perf_counter() - t1
    return {f.name: np.asarray(getattr(out, f.name)) for f in dataclasses.fields(ObstacleOutcome)}
