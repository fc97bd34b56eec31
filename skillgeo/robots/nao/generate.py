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
composes the per-instance kernels `reach_pose` / `geodesic_path` of :mod:`skillgeo.geodesics`, the
same code that ``skillgeo.reach`` / ``skillgeo.geodesic`` jit one by one).  A :class:`StepPlanner`
(a pytree: the two manifolds of one leg, their samples' task points and reach step sizes) is
built once per skill set and leg.  A goal whose reach leaves the manifold's support (or does not
converge) gets a status (`skillgeo.Status`) and the stage that failed (:data:`STAGES`), never a
silent extrapolation.

Obstacles: :mod:`skillgeo.robots.nao.obstacles`.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.inputs import in_dtype
from skillgeo.geodesics.reaching import Reach, default_max_step, reach_pose
from skillgeo.geodesics.anchor import anchor_field
from skillgeo.geodesics.stick_shorten import StickShorten, path_certificates
from skillgeo.geodesics.unconstrained import geodesic_path
from skillgeo.robots.nao import skills as sk
from skillgeo.robots.nao.refine import lift_swing
from skillgeo.status import Status

__all__ = ["STAGES", "StepOptions", "StepBatch", "StepPlanner", "step_planner", "generate_steps", "step_status",
           "outcome_names", "outcome_counts", "OUTCOMES", "PATH_OUTCOMES", "random_step_goals", "sole_paths", "default_support_xy", "with_swing", "FOOT_Y"]

#: the stage of a step that failed (StepBatch.stage): none, the start reach, the goal reach, the shift
#: reach, the swing path, the weight-shift path
STAGES = ("", "start", "goal", "shift goal", "swing path", "shift path")
_FIRST_PATH_STAGE = STAGES.index("swing path")
FOOT_Y = 0.05


@dataclasses.dataclass(frozen=True)
class StepOptions:
    """Static settings of step generation (a change recompiles).

    n_swing / n_shift: via points of each geodesic; reach_tol (m, sole) and shift_tol (m, sole +
    COM: the data's COM tolerance is 1 mm) and reach_iter of the reaches; geo_iter: geodesic
    iterations; min_apex (m): floor clearance profile ``z_i >= min_apex sin(pi i / (n - 1))``
    enforced on the swing by :class:`skillgeo.robots.nao.refine.TaskSpaceRefine` for up to lift_iter iterations (0 disables: the raw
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
    data_fields=["leg", "qpos", "status", "stage", "reach_residual", "support_distance", "swing_status",
                 "shift_status", "sole", "goal", "start", "off_manifold"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class StepBatch:
    """B generated steps (P = n_swing + n_shift - 1 poses, swing first).

    leg [B, P, 11] leg angles; qpos [B, P, 33]; status [B] int32 (`skillgeo.Status`: SUCCESS only
    when every stage succeeded and its certificate holds; else OUTSIDE_SUPPORT or MAX_ITER of the
    first failing reach, the status of the first failing path (OFF_MANIFOLD, STALLED, MAX_ITER, ...),
    or NON_FINITE); stage [B] int32 index into :data:`STAGES` of that stage (0 when none failed);
    reach_residual [B, 3] (start, goal, shift goal; m); support_distance [B, 3]; swing_status /
    shift_status [B] (the paths' `Status`: the shift geodesic's; the swing geodesic's, or with the
    lift, OFF_MANIFOLD when the lifted swing's certificate exceeds the manifold tolerance);
    sole [B, P, 3] swing sole in frame S; goal [B, 2], start [B, 2]; off_manifold [B, 2] the final
    swing's and weight shift's distance from their manifolds' data (`skillgeo.geodesics.anchor`,
    max over points and segment midpoints; the swing as lifted).
    """

    leg: jax.Array
    qpos: jax.Array
    status: jax.Array
    stage: jax.Array
    reach_residual: jax.Array
    support_distance: jax.Array
    swing_status: jax.Array
    shift_status: jax.Array
    sole: jax.Array
    goal: jax.Array
    start: jax.Array
    off_manifold: jax.Array


def default_support_xy(swing_leg: int) -> np.ndarray:
    """World x-y [2] of the support sole used by the data (support = the other foot)."""
    return np.array([0.0, -FOOT_Y if swing_leg == 0 else FOOT_Y])


def swing_fk(leg: int):
    """The swing manifold's task map q [11] -> p_sw^S [3] of leg 0 / 1."""
    return sk.swing_task_left if leg == 0 else sk.swing_task_right


def shift_fk(leg: int):
    """The weight-shift manifold's task map q [11] -> [p_sw^S, c^S_xy] [5] of leg 0 / 1."""
    return sk.shift_task_left if leg == 0 else sk.shift_task_right


@partial(jit, static_argnames=("fk",))
def task_points(model, fk):
    """[n, T] task points fk(x) of the model's training samples [n, D]."""
    return jax.vmap(fk)(model.samples)


@partial(jax.tree_util.register_dataclass,
         data_fields=["swing", "shift", "swing_tasks", "shift_tasks", "swing_step", "shift_step"], meta_fields=["leg"])
@dataclasses.dataclass(frozen=True)
class StepPlanner:
    """What step generation needs of one leg, built once (:func:`step_planner`): swing / shift
    [`TangentModel`]; swing_tasks [n_sw, 3] / shift_tasks [n_sh, 5] their samples' task points;
    swing_step / shift_step [] the reaches' largest moves (median training-edge length); leg static."""

    swing: object
    shift: object
    swing_tasks: jax.Array
    shift_tasks: jax.Array
    swing_step: jax.Array
    shift_step: jax.Array
    leg: int


def step_planner(skills: sk.SkillSet, leg: int) -> StepPlanner:
    """The :class:`StepPlanner` of a skill set's leg 0 (left swings) or 1."""
    if leg not in (0, 1):
        raise ValueError(f"swing_leg: expected 0 or 1, got {leg!r}")
    if not isinstance(skills, sk.SkillSet):
        raise ValueError("skills: expected a SkillSet (skills.learn_skills)")
    sw, sh = skills.swing(leg), skills.shift(leg)
    return StepPlanner(sw, sh, task_points(sw, swing_fk(leg)), task_points(sh, shift_fk(leg)),
                       jnp.asarray(default_max_step(sw), sw.theta.dtype), jnp.asarray(default_max_step(sh), sh.theta.dtype),
                       int(leg))


def _nearest(tasks, x):
    return jnp.argmin(jnp.sum((tasks - x) ** 2, axis=1))


def step_kernel(planner: StepPlanner, start, goal, support_xy, opts: StepOptions) -> StepBatch:
    """One step (un-jitted kernel): start [2], goal [2] swing-sole x-y in frame S, support_xy [2]."""
    leg, sw_model, sh_model = planner.leg, planner.swing, planner.shift
    dt = sw_model.theta.dtype
    z = jnp.zeros(1, dt)
    x0 = jnp.concatenate([start, z])
    x1 = jnp.concatenate([goal, z])
    x2 = jnp.concatenate([goal, z, goal])
    tol = jnp.asarray(opts.reach_tol, dt)
    mu = jnp.asarray(1e-6, dt)
    field_sw, field_sh = anchor_field(sw_model), anchor_field(sh_model)
    reach_sw = Reach(swing_fk(leg), tol, mu, planner.swing_step, sw_model.support, opts.reach_iter, anchor=field_sw)
    reach_sh = Reach(shift_fk(leg), jnp.asarray(opts.shift_tol, dt), mu, planner.shift_step, sh_model.support,
                     opts.reach_iter, anchor=field_sh)
    r0 = reach_pose(sw_model, sw_model.samples[_nearest(planner.swing_tasks, x0)], x0, reach_sw)
    r1 = reach_pose(sw_model, sw_model.samples[_nearest(planner.swing_tasks, x1)], x1, reach_sw)
    r2 = reach_pose(sh_model, r1.q, x2, reach_sh)
    geo = StickShorten(1e-6, 0.5, 0.5, opts.geo_iter)
    # one start per path (second_start=False): a step whose path is not certified is reported by its
    # status (step_status); a second solve under cond would add to the step program's compile (~90 s on 2 cores)
    g1 = geodesic_path(sw_model, r0.q, r1.q, geo.anchored(sw_model, field_sw), n_points=opts.n_swing, second_start=False)
    lift = opts.min_apex > 0 and opts.lift_iter > 0
    swing = lift_swing(sw_model, g1.path, leg, opts.min_apex, opts.lift_iter) if lift else g1.path
    g2 = geodesic_path(sh_model, r1.q, r2.q, geo.anchored(sh_model, field_sh), n_points=opts.n_shift, second_start=False)
    off = jnp.stack([path_certificates(sw_model, field_sw, swing)[1], g2.off_manifold])
    legs = jnp.concatenate([swing, g2.path[1:]])
    qpos = jax.vmap(lambda q: sk.leg_to_qpos(q, leg, support_xy))(legs)
    sole = jax.vmap(lambda q: sk.swing_sole_rel(q, leg))(legs)
    res = jnp.stack([r0.residual, r1.residual, r2.residual])
    sd = jnp.stack([r0.support_distance, r1.support_distance, r2.support_distance])
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(res))
    # the swing's status: the lifted swing's own off-manifold certificate decides OFF_MANIFOLD
    sw_tol = geo.anchored(sw_model, field_sw).manifold_tolerance(sw_model)
    swing_status = jnp.where(off[0] > sw_tol, Status.OFF_MANIFOLD,
                             jnp.where(g1.status == Status.OFF_MANIFOLD, Status.SUCCESS, g1.status)) if lift else g1.status
    status, stage = step_status(jnp.stack([r0.status, r1.status, r2.status, swing_status, g2.status]), finite)
    return StepBatch(legs, qpos, status, stage, res, sd, swing_status.astype(jnp.int32),
                     g2.status, sole, goal, start, off)


def step_status(stage_status: jax.Array, finite) -> tuple[jax.Array, jax.Array]:
    """(status [] int32, stage [] int32) of a step from its stages' statuses [5] (start, goal and
    shift-goal reaches, swing and shift paths; `skillgeo.Status`): the first failing stage decides.
    A reach fails with MAX_ITER or OUTSIDE_SUPPORT, a path with any status but SUCCESS; not `finite`
    gives NON_FINITE.  stage indexes :data:`STAGES` (0: none failed)."""
    status, stage = jnp.asarray(Status.SUCCESS), jnp.asarray(0)
    for k in range(len(STAGES) - 1, 0, -1):
        st = stage_status[k - 1]
        failed = (st != Status.SUCCESS) if k >= _FIRST_PATH_STAGE else (st == Status.MAX_ITER) | (st == Status.OUTSIDE_SUPPORT)
        status, stage = jnp.where(failed, st, status), jnp.where(failed, k, stage)
    return jnp.where(finite, status, Status.NON_FINITE).astype(jnp.int32), stage.astype(jnp.int32)


@partial(jit, static_argnames=("opts",))
def _steps_jit(planner, start, goal, support_xy, opts):
    return jax.vmap(step_kernel, in_axes=(None, 0, 0, None, None))(planner, start, goal, support_xy, opts)


def generate_steps(skills, swing_leg: int, start, goal, *, support_xy=None,
                   opts: StepOptions = StepOptions()) -> StepBatch:
    """Generate whole steps (swing + weight shift) for a batch of task-space targets.

    Args:
      skills: a :class:`StepPlanner` of `swing_leg` (build it once with :func:`step_planner`), or
        the learnt :class:`skills.SkillSet` (a planner is then built for this call).
      swing_leg: 0 (left swings) or 1 (right swings); one leg per call (static).
      start: [B, 2] (or [2]) swing-sole start x-y in the support-sole frame (m).
      goal: [B, 2] (or [2]) swing-sole goal x-y in the support-sole frame (m).
      support_xy: [2] world x-y of the support sole (default :func:`default_support_xy`).
      opts: :class:`StepOptions`.

    Returns a :class:`StepBatch` (batched even for one step).
    """
    planner = skills if isinstance(skills, StepPlanner) else step_planner(skills, swing_leg)
    if planner.leg != swing_leg:
        raise ValueError(f"swing_leg: {swing_leg!r} does not match the planner's leg {planner.leg}")
    s = np.atleast_2d(np.asarray(start, float))
    g = np.atleast_2d(np.asarray(goal, float))
    if s.ndim != 2 or s.shape[1] != 2 or not np.all(np.isfinite(s)):
        raise ValueError(f"start: expected finite [B, 2], got shape {s.shape}")
    if g.shape != s.shape or not np.all(np.isfinite(g)):
        raise ValueError(f"goal: expected finite [B, 2] matching start {s.shape}, got {g.shape}")
    sup = default_support_xy(swing_leg) if support_xy is None else np.asarray(support_xy, float)
    if sup.shape != (2,):
        raise ValueError(f"support_xy: expected shape [2], got {sup.shape}")
    dt = planner.swing.theta.dtype
    return _steps_jit(planner, in_dtype(s, dt, raw=start), in_dtype(g, dt, raw=goal), jnp.asarray(sup, dt), opts)


#: how a failed path stage (swing path, shift path) is named, by its status
PATH_OUTCOMES = {Status.OUTSIDE_SUPPORT: "outside support", Status.OFF_MANIFOLD: "off manifold",
                 Status.STALLED: "stalled", Status.MAX_ITER: "not converged"}


def outcome_names(steps: StepBatch) -> list[str]:
    """Per step [B] a name: "ok", "<reach stage> outside support" / "not reached", "<path stage>
    outside support" / "off manifold" / "stalled" / "not converged", or "non-finite"."""
    out = []
    for st, sg in zip(np.asarray(steps.status).ravel(), np.asarray(steps.stage).ravel()):
        st, sg = Status(int(st)), int(sg)
        if st == Status.SUCCESS:
            out.append("ok")
        elif st == Status.NON_FINITE:
            out.append("non-finite")
        elif sg >= _FIRST_PATH_STAGE:
            out.append(f"{STAGES[sg]} {PATH_OUTCOMES.get(st, st.name.lower())}")
        else:
            out.append(f"{STAGES[sg]} {'outside support' if st == Status.OUTSIDE_SUPPORT else 'not reached'}")
    return out


#: every name :func:`outcome_names` can give, in a fixed order
OUTCOMES = (("ok",) + tuple(f"{s} {w}" for s in STAGES[1:_FIRST_PATH_STAGE] for w in ("outside support", "not reached"))
            + tuple(f"{s} {w}" for s in STAGES[_FIRST_PATH_STAGE:] for w in PATH_OUTCOMES.values()) + ("non-finite",))


def outcome_counts(steps: StepBatch) -> dict[str, int]:
    """{outcome name: how many} over a batch (every name of :data:`OUTCOMES`, zeros included, and any
    other status a path stage ended with)."""
    names = outcome_names(steps)
    return {k: names.count(k) for k in OUTCOMES + tuple(sorted(set(names) - set(OUTCOMES)))}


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


@partial(jit, static_argnames=("leg",))
def _legs_to_qpos(legs, leg, sup):
    return jax.vmap(jax.vmap(lambda q: sk.leg_to_qpos(q, leg, sup)))(legs)


def with_swing(skills, leg: int, steps: StepBatch, new_swing, opts: StepOptions = StepOptions(),
               support_xy=None) -> StepBatch:
    """``steps`` with the swing part replaced by ``new_swing [B, n_swing, 11]`` (same endpoints)."""
    sup = jnp.asarray(default_support_xy(leg) if support_xy is None else support_xy, steps.leg.dtype)
    legs = jnp.concatenate([jnp.asarray(new_swing, steps.leg.dtype), steps.leg[:, opts.n_swing:]], 1)
    return dataclasses.replace(steps, leg=legs, qpos=_legs_to_qpos(legs, int(leg), sup), sole=sole_paths(legs, leg))
