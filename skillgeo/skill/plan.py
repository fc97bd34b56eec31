"""Plan a timed, collision-free motion of a learnt skill (`skillgeo plan`).

1. Endpoints and via points.  A joint-space start or goal must lie on the skill (its data anchor
   |r(q)| within the manifold tolerance, inside the support, inside the joint limits, collision-free);
   a task-space goal or via point x is reached *on the manifold* (`skillgeo.reach`, from the
   demonstration sample whose task position is nearest to x) and must be met to `reach_tol`.
2. The path: geodesics on the learnt manifold between consecutive waypoints (start, vias, goal),
   so each via point is passed exactly, in order; then `TaskSpaceConstrained` bends every segment
   (endpoints fixed) until the robot's own collision geometry keeps `margin` from every obstacle,
   `self_margin` from itself, and the joints stay inside their limits (`robot_constraints`).
3. Time: TOPP-RA under the joint velocity and acceleration limits (`skillgeo.skill.timing`).
4. Certificates on the timed trajectory sampled at 1 kHz: obstacle and self clearance, joint-limit
   margin, velocity / acceleration ratios, via-point errors and order, the path's off-manifold
   distance.  `status` is SUCCESS only when every certificate holds; otherwise the status and a
   one-line `reason` say what failed (an infeasible request is never a confident path).

What SUCCESS claims: the timed trajectory is feasible (the certificates above) and lies on the
skill.  Whether each segment is also a *shortest* feasible path is a separate certificate:
`segment_status` SUCCESS (at rest at first-order KKT optimality, `segment_optimality` <= the
solver's optimality_tol) or STALLED (at rest, feasible and on the skill, short of optimality: the
solver's steps shrank to nothing), and `optimal` says whether every segment is SUCCESS (measured on 16
cup requests of benchmarks/bench_plan_batch.py, float64, the SQP with an l1 merit: every one of the 80
segment starts SUCCESS, optimality <= 0.013, and a restart from the results shortens none; with the
augmented-Lagrangian merit since, the 20 starts of the first 4 likewise in float64 and float32; the first-order solver before the
SQP step left 79 of them STALLED at optimality 0.24 median, restarts shortening them by up to 6%).  A segment in any
other state (MAX_ITER, a violated constraint, off the skill) fails the plan.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.anchor import anchor_field, cached_anchor_field, default_manifold_tol, off_manifold
from skillgeo.geodesics.driver import map_batch
from skillgeo.geodesics.multistart import DELIVERABLE, bent_starts, shortest_deliverable
from skillgeo.geodesics.reaching import Reach, reach_pose
from skillgeo.geodesics.stick_shorten import StickShorten
from skillgeo.geodesics.task_space import TaskSpaceConstrained, constraint_values, task_space_path
from skillgeo.geodesics.unconstrained import geodesic_paths
from skillgeo.manifold.model import TangentModel
from skillgeo.robots.generic import task_point
from skillgeo.skill.constraints import RobotConstraints, constraint_data, robot_constraints
from skillgeo.skill.learn import task_positions
from skillgeo.skill.timing import TimedPath, timed_path
from skillgeo.status import Status

__all__ = ["PlanRequest", "Plan", "plan", "plan_many", "resolve_start", "task_map", "padded"]


@dataclasses.dataclass(frozen=True)
class PlanRequest:
    """start: [D] joint values or an int (row of the demonstrations, `demo:I`); goal: [D] joint values
    or [3] a task-space position; vias: [V, 3] task-space via points, in order; spheres [m, 4]
    (x, y, z, r); boxes [k, 6] (centre, half sizes), axis-aligned; n_points: path points over the
    whole path; margin: obstacle clearance (m) of the robot's geometry; self_margin; vmax, amax [D]
    or scalars (None: the robot file's own limits, `Robot.vel_limit` / `acc_limit`; an error when it has none); reach_tol (m): task
    goals and via points must be met this closely; dt: sampling of the timed trajectory (s)."""

    start: object
    goal: object
    vias: tuple = ()
    spheres: tuple = ()
    boxes: tuple = ()
    n_points: int = 40
    margin: float = 0.02
    self_margin: float = 0.0
    vmax: object = None
    amax: object = None
    reach_tol: float = 1e-4
    dt: float = 1e-3


@dataclasses.dataclass(frozen=True)
class Plan:
    """status (`skillgeo.Status`), reason (one line; "" on success), path [n, D] (geometric), timed
    (`TimedPath` or None), certificates (a JSON-friendly dict), waypoints [W, D] (start, vias, goal)."""

    status: Status
    reason: str
    path: np.ndarray | None
    timed: TimedPath | None
    certificates: dict
    waypoints: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.status == Status.SUCCESS


def _fail(status: Status, reason: str, **cert) -> Plan:
    return Plan(status, reason, None, None, {"status": status.name.lower(), "reason": reason, **cert})


def resolve_start(model: TangentModel, start) -> np.ndarray:
    """[D] the start pose: `start` itself, or row I of the demonstrations for an int I."""
    X = np.asarray(model.samples)
    if isinstance(start, (int, np.integer)) and not isinstance(start, bool):
        if not 0 <= start < len(X):
            raise ValueError(f"start: demo:{start} is not a demonstration sample (0 .. {len(X) - 1})")
        return X[int(start)].copy()
    q = np.asarray(start, np.float64).reshape(-1)
    if q.shape != (X.shape[1],):
        raise ValueError(f"start: expected {X.shape[1]} joint values or demo:I, got {q.shape[0]} values")
    return q


@partial(jit, static_argnames=("task_fn",))
def _reach_many(model, q0, x, task_fn, tol):
    solver = Reach(task_fn, tol=tol, max_step=jnp.asarray(0.1, x.dtype), support=model.support, max_iter=200)
    return jax.vmap(reach_pose, in_axes=(None, 0, 0, None))(model, q0, x, solver)


@partial(jit, static_argnames=("n",))
def _segments(model, qa, qb, n):
    return geodesic_paths(model, qa, qb, StickShorten(max_iter=300), n_points=n)


RESAMPLE = 4  # timed path points per planned point


def equal_arc_length(path: np.ndarray, n: int, keep: np.ndarray) -> np.ndarray:
    """[m, D] the polyline path [k, D] resampled at about n points equally spaced in arc length, with
    the waypoints `keep` [W, D] (the via points: exact path points) kept as points."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    pins = [float(s[np.argmin(np.linalg.norm(path - w, axis=1))]) for w in keep]
    grid = np.unique(np.r_[np.linspace(0.0, s[-1], n), pins])
    return np.stack([np.interp(grid, s, path[:, j]) for j in range(path.shape[1])], 1)


def _refine(model, paths, data):
    """The constrained solve of every segment [S, n, D] from each of its starts (`bent_starts`):
    TaskPathResult leaves [S, C, ...]."""
    starts = jax.vmap(bent_starts, in_axes=(None, 0))(model, paths)  # [S, C, n, D]
    solve_one = partial(task_space_path, solver=TaskSpaceConstrained(robot_constraints), data=data)
    out = map_batch(lambda p: solve_one(model, p), starts.reshape((-1,) + starts.shape[2:]))
    return jax.tree.map(lambda x: x.reshape(starts.shape[:2] + x.shape[1:]), out)


@jit
def _refine_many(model, paths, data_b):
    """`_refine` of requests [B, S, n, D] with their own obstacles (data_b: `_BATCHED` fields [B, ...])."""
    per = [f for f, ax in zip(_BATCHED._fields, _BATCHED) if ax is not None]  # the per-request fields

    def one(p, fields):
        return _refine(model, p, data_b._replace(**dict(zip(per, fields))))

    return map_batch(one, paths, tuple(getattr(data_b, f) for f in per))


@jit
def _pose_checks_many(model, q, data_b):
    """`_pose_checks` of requests' poses [B, W, D] with their own obstacles."""
    return jax.vmap(lambda p, d: _pose_checks(model, p, d), in_axes=(0, _BATCHED))(q, data_b)


def padded(fn, q: jax.Array, bucket: int = 1024) -> np.ndarray:
    """fn(q) [T, ...] for q [T, D], evaluated on q padded (its last row repeated) to a multiple of
    `bucket` rows, so trajectories of different durations share one compiled program."""
    T = q.shape[0]
    pad = -T % bucket
    return np.asarray(fn(jnp.concatenate([q, jnp.repeat(q[-1:], pad, axis=0)])))[:T]


_off_manifold = jit(off_manifold)  # one program per path length (op by op: ~70 tiny compiles per plan)


@jit
def _constraint_rows(q, data):
    return constraint_values(robot_constraints, q, data)


def _pose_checks(model, q, data):
    """(h [B, K] constraint rows, off_manifold [B], support distance [B]) at poses q [B, D]."""
    f = anchor_field(model)
    off = jax.vmap(lambda p: off_manifold(model, f, p[None]))(q)
    d = jnp.sqrt(jnp.min(jnp.sum((q[:, None] - model.samples[None]) ** 2, -1), 1))
    return constraint_values(robot_constraints, q, data), off, d


def _pose_problem(name, h, off, sd, tol, support, lower, upper, q, layout) -> str | None:
    """A one-line reason why the pose q is not a valid endpoint, or None."""
    if not np.all(np.isfinite(q)):
        return f"{name} is not finite"
    out = np.nonzero((q < lower - 1e-9) | (q > upper + 1e-9))[0]
    if len(out):
        return f"{name} violates the joint limits of joints {out.tolist()}"
    if sd > support:
        return f"{name} lies {sd:.3g} from the nearest demonstration (support {support:.3g}): outside the skill's data"
    if off > tol:
        return f"{name} is off the skill: {off:.3g} from the learnt manifold (tolerance {tol:.3g})"
    sp, bx, sf, _ = layout.split(h)
    if sp.size and sp.min() < 0:
        return f"{name} is in collision with sphere {int(np.argmin(sp.min(0)))} (clearance {sp.min():.3g} m below the margin)"
    if bx.size and bx.min() < 0:
        return f"{name} is in collision with box {int(np.argmin(bx.min(0)))} (clearance {bx.min():.3g} m below the margin)"
    if sf.size and sf.min() < 0:
        return f"{name} is in self-collision (pair {int(np.argmin(sf))}, {sf.min():.3g} m)"
    return None


def plan(model: TangentModel, robot, req: PlanRequest) -> Plan:
    """Plan `req` on the learnt skill `model` of `robot` (module docstring).  Returns a `Plan`."""
    return plan_many(model, robot, [req])[0]


#: the per-request fields of `RobotConstraints` (batched by `plan_many`); the robot's are shared
_BATCHED = RobotConstraints(kin=None, col=None, spheres=0, boxes=0, margin=0, self_margin=0, lower=None, upper=None)


def _limits(robot, req):
    vmax = robot.vel_limit if req.vmax is None else req.vmax
    if vmax is None:
        raise ValueError("vmax: the robot file has no joint velocity limits; give them (--vmax)")
    amax = robot.acc_limit if req.amax is None else req.amax
    if amax is None:
        raise ValueError("amax: the robot file has no joint acceleration limits; give them (--amax)")
    return vmax, amax


def _targets(model, req):
    """(q_start [D], task-space targets [V (+1), 3], goal_q [D] or None for a task-space goal)."""
    D = model.ambient_dim
    q_start = resolve_start(model, req.start)
    goal = np.asarray(req.goal, np.float64).reshape(-1)
    targets = [np.asarray(v, float).reshape(3) for v in req.vias]
    if goal.shape == (3,) and D != 3:
        return q_start, targets + [goal], None
    if goal.shape == (D,):
        return q_start, targets, goal
    raise ValueError(f"goal: expected {D} joint values or a task-space position (3 values), got {goal.shape[0]}")


def plan_many(model: TangentModel, robot, reqs, *, timing: bool = True) -> list[Plan]:
    """Plan every request of `reqs` (module docstring): each stage runs once for all requests of the
    same shape (number of via points and obstacles, goal kind, n_points), batched inside one
    program, so a batch of queries compiles once and uses the device's parallelism.  Returns the
    `Plan` s in order.  timing=False stops after the geometric path (no TOPP-RA, no 1 kHz
    certificates: `timed` None, status the constrained solve's; for throughput measurements)."""
    out: list = [None] * len(reqs)
    groups: dict = {}
    for i, r in enumerate(reqs):
        key = (len(r.vias), len(r.spheres), len(r.boxes), np.asarray(r.goal).size, r.n_points)
        groups.setdefault(key, []).append(i)
    for idx in groups.values():
        for i, p in zip(idx, _plan_group(model, robot, [reqs[i] for i in idx], timing)):
            out[i] = p
    return out


def _plan_group(model, robot, reqs, timing: bool = True) -> list[Plan]:
    dt = model.theta.dtype
    D = model.ambient_dim
    if len(robot.joint_names) != D:
        raise ValueError(f"robot: {len(robot.joint_names)} joints, the model has {D}")
    lower, upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    limits = [_limits(robot, r) for r in reqs]
    datas = [constraint_data(robot, r.spheres, r.boxes, r.margin, r.self_margin, dt) for r in reqs]
    layout = datas[0][1]
    data_b = jax.tree_util.tree_map(lambda ax, *xs: xs[0] if ax is None else jnp.stack(xs), _BATCHED,
                                    *[d for d, _ in datas], is_leaf=lambda x: x is None)
    task_fn = task_map(robot, datas[0][0].kin)
    tol = float(default_manifold_tol(cached_anchor_field(model)))  # the solvers' own field
    support = float(model.support)
    X = np.asarray(model.samples)
    Xt = task_positions(task_fn, jnp.asarray(X, dt))
    plans: list = [None] * len(reqs)
    ends = [_targets(model, r) for r in reqs]
    reached = [[] for _ in reqs]
    if ends[0][1]:  # the same number of targets in every request of the group
        x = np.stack([t for _, ts, _ in ends for t in ts])
        near = np.argmin(np.linalg.norm(Xt[None] - x[:, None], axis=-1), axis=1)
        tol_r = jnp.asarray(0.1 * min(r.reach_tol for r in reqs), dt)
        r = _reach_many(model, jnp.asarray(X[near], dt), jnp.asarray(x, dt), task_fn, tol_r)
        st, res, q = (np.asarray(a) for a in (r.status, r.residual, r.q))
        k = 0
        for b, req in enumerate(reqs):
            for i in range(len(ends[b][1])):
                what = f"via point {i}" if i < len(req.vias) else "goal"
                if plans[b] is None and (st[k] != Status.SUCCESS or not res[k] <= req.reach_tol):
                    plans[b] = _fail(Status(int(st[k])) if st[k] != Status.SUCCESS else Status.MAX_ITER,
                                     f"{what} {np.round(x[k], 4).tolist()} is not reachable on the skill: "
                                     f"{Status(int(st[k])).name.lower()}, nearest {float(res[k]):.3g} m away")
                reached[b].append(q[k])
                k += 1
    ways = []
    for b, (q_start, _, goal_q) in enumerate(ends):
        rq = list(reached[b])
        goal_q = rq.pop() if goal_q is None else goal_q
        ways.append(np.stack([q_start, *rq, goal_q]))
    ways = np.stack(ways)  # [B, W, D]
    h, off, sd = (np.asarray(a) for a in _pose_checks_many(model, jnp.asarray(ways, dt), data_b))
    for b, req in enumerate(reqs):
        names = ["start", *(f"via point {i}" for i in range(len(req.vias))), "goal"]
        for k, name in enumerate(names):
            why = plans[b] is None and _pose_problem(name, h[b, k], off[b, k], sd[b, k], tol, support, lower, upper,
                                                     ways[b, k], layout)
            if why:
                plans[b] = _fail(Status.CONSTRAINT_VIOLATED if "collision" in why or "limits" in why
                                 else Status.OFF_MANIFOLD, why)
    live = [b for b in range(len(reqs)) if plans[b] is None]
    if not live:
        return plans
    B, W = len(live), ways.shape[1]
    n_seg = max(8, int(np.ceil(reqs[0].n_points / (W - 1))) + 1)
    wl = jnp.asarray(ways[live], dt)
    geo = _segments(model, wl[:, :-1].reshape(-1, D), wl[:, 1:].reshape(-1, D), n_seg)
    data_l = jax.tree_util.tree_map(lambda ax, x: x if ax is None else x[np.asarray(live)], _BATCHED, data_b,
                                    is_leaf=lambda x: x is None)
    ref_all = _refine_many(model, geo.path.reshape(B, W - 1, n_seg, D), data_l)
    for j, b in enumerate(live):
        take = lambda a: np.asarray(a)[j]  # noqa: E731
        _, ref = shortest_deliverable(jax.tree_util.tree_map(take, ref_all))
        seg_paths = np.asarray(ref.path)
        path = np.concatenate([seg_paths[0], *[p[1:] for p in seg_paths[1:]]])
        if not timing:
            seg = [Status(int(s)) for s in np.asarray(ref.status)]
            st = next((s for s in seg if s not in DELIVERABLE), Status.SUCCESS)
            plans[b] = Plan(st, "", path, None, {"status": st.name.lower(), "optimal": all(s == Status.SUCCESS for s in seg),
                                                 "segment_iterations": np.asarray(ref.iterations).tolist()}, ways[b])
            continue
        # time a spline through the polyline resampled at equal arc length (RESAMPLE x the points), which
        # stays within a fraction of the spacing of the certified polyline (points bunched by the
        # constraints would make the spline overshoot between them); the 1 kHz certificate checks it
        timed = timed_path(equal_arc_length(path, RESAMPLE * len(path), ways[b]), *limits[b], dt=reqs[b].dt)
        geo_b = jax.tree_util.tree_map(lambda a: np.asarray(a).reshape(B, W - 1, *np.shape(a)[1:])[j], geo)
        plans[b] = _certify(model, robot, reqs[b], datas[b][0], layout, task_fn, geo_b, ref, path, ways[b], timed, tol)
    return plans


_TASK_MAPS: dict = {}


def task_map(robot, kin):
    """The robot's task map q [D] -> x [3] (kin: its `Kinematics`, possibly cast; in the robot's
    task frame when it has one, `task_point`) as one function object per (robot, dtype), so that a
    static jit argument of it compiles once per robot."""
    key = (robot, str(jax.tree_util.tree_leaves(kin)[0].dtype))
    if key not in _TASK_MAPS:
        _TASK_MAPS[key] = partial(task_point, kin, robot.frame_kin)
    return _TASK_MAPS[key]


def _certify(model, robot, req, data, layout, task_fn, geo, ref, path, way, timed: TimedPath, tol) -> Plan:
    dt = model.theta.dtype
    qt = jnp.asarray(timed.q, dt)
    h = padded(lambda q: _constraint_rows(q, data), qt)
    sp, bx, sf, lim = layout.split(h)
    xt = padded(lambda q: task_positions(task_fn, q), qt)
    via_err, via_t = [], []
    for v in req.vias:
        d = np.linalg.norm(xt - np.asarray(v, float)[None], axis=1)
        via_err.append(float(d.min()))
        via_t.append(float(timed.t[int(np.argmin(d))]))
    off_path = float(_off_manifold(model, cached_anchor_field(model), jnp.asarray(path, dt)))
    cert = {
        "n_points": int(len(path)), "length": float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))),
        "duration_s": timed.duration, "samples": int(len(timed.t)), "dt": req.dt,
        "margin": req.margin, "self_margin": req.self_margin,
        "sphere_clearance": (sp.min(axis=(0, 1)) + req.margin).tolist() if sp.size else [],
        "box_clearance": (bx.min(axis=(0, 1)) + req.margin).tolist() if bx.size else [],
        "self_clearance": float(sf.min() + req.self_margin) if sf.size else None,
        "joint_limit_margin": float(lim.min()), "vel_ratio": timed.vel_ratio, "acc_ratio": timed.acc_ratio,
        "via_error": via_err, "via_time": via_t, "off_manifold": off_path, "manifold_tol": tol,
        "segment_geodesic_status": [Status(int(s)).name.lower() for s in np.asarray(geo.status)],
        "segment_status": [Status(int(s)).name.lower() for s in np.asarray(ref.status)],
        "segment_iterations": np.asarray(ref.iterations).tolist(),
        "segment_optimality": np.asarray(ref.optimality).tolist(),
    }
    seg = [Status(int(s)) for s in np.asarray(ref.status)]
    cert["optimal"] = all(s == Status.SUCCESS for s in seg)
    failed = [s for s in seg if s not in DELIVERABLE]  # STALLED segments are delivered, flagged by `optimal`
    checks = [
        (sp.size == 0 or sp.min() >= 0, Status.CONSTRAINT_VIOLATED, "the timed trajectory comes closer than the margin to a sphere"),
        (bx.size == 0 or bx.min() >= 0, Status.CONSTRAINT_VIOLATED, "the timed trajectory comes closer than the margin to a box"),
        (sf.size == 0 or sf.min() >= 0, Status.CONSTRAINT_VIOLATED, "the timed trajectory self-collides"),
        (lim.min() >= -1e-9, Status.CONSTRAINT_VIOLATED, "the timed trajectory leaves the joint limits"),
        (timed.vel_ratio <= 1 + 1e-6 and timed.acc_ratio <= 1 + 1e-6, Status.CONSTRAINT_VIOLATED,
         f"the timing exceeds the limits (velocity x{timed.vel_ratio:.4f}, acceleration x{timed.acc_ratio:.4f})"),
        (all(e <= req.reach_tol for e in via_err) and via_t == sorted(via_t), Status.CONSTRAINT_VIOLATED,
         "a via point is missed or passed out of order"),
        (off_path <= tol, Status.OFF_MANIFOLD, f"the path leaves the skill: off_manifold {off_path:.3g} > {tol:.3g}"),
        (not failed, failed[0] if failed else Status.MAX_ITER,
         "the constrained path did not converge: " + ", ".join(cert["segment_status"])),
    ]
    for ok, status, reason in checks:
        if not ok:
            return Plan(status, reason, path, timed, {"status": status.name.lower(), "reason": reason, **cert}, way)
    return Plan(Status.SUCCESS, "", path, timed, {"status": "success", "reason": "", **cert}, way)
