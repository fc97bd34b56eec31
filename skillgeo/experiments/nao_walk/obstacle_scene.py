"""The obstacle part of the Nao walking experiment: a post and a low box that the swing leg must
really avoid (:mod:`skillgeo.robots.nao.leg_obstacles` says why these, and how), both avoidance
methods, and their validation with the obstacles as colliding geoms, in MJX
(:mod:`skillgeo.robots.nao.scene_mjx`, the ``mjx`` stage) and in C MuJoCo
(:mod:`skillgeo.robots.nao.scene`, the ``cpu`` stage).  Called by those stages and ``obstacles`` of
:mod:`skillgeo.experiments.nao_walk.stages`.

The joint-space method is Algorithm 1 with the paper's start (the manifold geodesic), which runs
along the floor and loses the step generator's floor lift (measured: apex 0 mm, the swing foot
drags, floor impulse 20-30 N s, every case falls), followed by the step generator's lift done as a
constrained refinement that keeps the leg-obstacle distances
(:func:`skillgeo.robots.nao.leg_obstacles.avoid_task_space` started from Algorithm 1's path); the
metrics keep Algorithm 1's own path (``joint_space_points.algorithm1``) and how far the lift moved it.

The swings are played with static feed-forward targets (:mod:`skillgeo.robots.nao.feedforward`,
``cfg.feedforward``): without them the position servos let the swing foot sag 11-12 mm toward the
support side and 10 mm low mid-swing, more than the obstacle gap.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.experiments.nao_walk.summary import stats

__all__ = ["Obstacles", "obstacles", "draw_steps", "play_inputs", "mjx_obstacles", "scene_validation", "METHODS"]

#: the swings played per obstacle case, in rollout order
METHODS = ("unconstrained", "joint", "task")


@dataclasses.dataclass(frozen=True)
class Obstacles:
    """Left swings that move the foot out past a post and a low box, and both avoidance methods.

    ``base``: the unconstrained step batch ``[K]``; ``obstacles``: their
    :class:`~skillgeo.robots.nao.leg_obstacles.ObstacleSet` (frame S); ``capsules_world [K, m, 7]``,
    ``boxes_world [K, k, 6]``; ``sole``, ``sole_joint``, ``sole_task [K, P, 3]`` the swing-sole paths
    (unconstrained, joint-space points, task space via the FK); ``clearance``: ``{method: [K, P]}``
    the smallest leg-obstacle distance per pose; ``steps``: ``{"joint", "task"}`` the step batches
    of the avoiding swings."""

    base: object
    obstacles: object
    capsules_world: np.ndarray
    boxes_world: np.ndarray
    sole: np.ndarray
    sole_joint: np.ndarray
    sole_task: np.ndarray
    clearance: dict
    steps: dict

    @property
    def n(self) -> int:
        return int(self.capsules_world.shape[0])

    def batch(self, method: str):
        return self.base if method == "unconstrained" else self.steps[method]


def draw_steps(cfg, skills, leg: int, opts, rng: np.random.Generator):
    """(start [k, 2], goal [k, 2], StepBatch of k): ``cfg.n_obstacle`` drawn obstacle steps, generated,
    and while fewer than ``cfg.n_obstacle`` generate and fewer than ``cfg.obstacle_rounds`` draws ran,
    another ``cfg.n_obstacle`` from the same rng (the same batch size: one compiled generator)."""
    from skillgeo.robots.nao import generate as gen
    from skillgeo.robots.nao import leg_obstacles as lo

    parts = []
    while True:
        s, g = lo.obstacle_steps(cfg.n_obstacle, rng)
        parts.append((s, g, gen.generate_steps(skills, leg, s, g, opts=opts)))
        n_ok = sum(int(np.sum(np.asarray(b.status) == 0)) for _, _, b in parts)
        if n_ok >= cfg.n_obstacle or len(parts) >= cfg.obstacle_rounds:
            break
    cat = lambda *a: np.concatenate([np.asarray(x) for x in a])  # noqa: E731
    return (cat(*(p[0] for p in parts)), cat(*(p[1] for p in parts)),
            jax.tree_util.tree_map(lambda *a: jnp.asarray(cat(*a)), *(p[2] for p in parts)))


def obstacles(cfg, skills, opts, seed: int):
    """``cfg.n_obstacle`` obstacle steps (targets from ``default_rng(seed + 5)``; the pool of joint-space
    candidates from ``default_rng(seed + 3)``), their obstacles and both avoidance methods:
    ``(Obstacles, metrics)``."""
    from skillgeo.robots.nao import generate as gen
    from skillgeo.robots.nao import leg_obstacles as lo
    from skillgeo.robots.nao import obstacles as obs
    from skillgeo.robots.nao import scene

    leg = 0
    s, g, allb = draw_steps(cfg, skills, leg, opts, np.random.default_rng(seed + 5))
    refused = np.asarray(allb.status) != 0
    ok = np.nonzero(~refused)[0][:cfg.n_obstacle]
    # why drawn steps make no case (a step is a case only when its generation is certified)
    drawn = {"n_generated": int(len(s)), "draw_rounds": int(len(s) // max(cfg.n_obstacle, 1)),
             "generation_outcomes": {k: v for k, v in gen.outcome_counts(allb).items() if v},
             "step_length_m": {"case": stats(g[ok, 0] - s[ok, 0]) if ok.size else None,
                               "refused": stats((g[:, 0] - s[:, 0])[refused]) if refused.any() else None}}
    if ok.size == 0:  # no step of the draw generated: no obstacle case (the later stages skip)
        e = np.zeros((0, 0, 3))
        return (Obstacles(allb, None, np.zeros((0, 0, 7)), np.zeros((0, 0, 6)), e, e, e, {}, {}),
                {"n_cases": 0, **drawn, "kinds": list(cfg.obstacle_kinds)})
    base = jax.tree_util.tree_map(lambda a: a[ok], allb)
    swing = jnp.asarray(base.leg[:, :opts.n_swing])
    ob = lo.place_obstacles(swing, leg, post_radius=cfg.post_radius, post_gap=cfg.obstacle_gap,
                            box_gap=cfg.obstacle_gap, box_height=cfg.box_height,
                            which=tuple(cfg.obstacle_kinds))
    pool = obs.obstacle_pool(skills, leg, np.random.default_rng(seed + 3), n_geodesics=32, opts=opts)
    t = time.perf_counter()
    rj, _, mask = lo.avoid_joint_space(skills, leg, swing, ob, pool, margin=cfg.joint_margin)
    jax.block_until_ready(rj.path)
    tj = time.perf_counter() - t
    t = time.perf_counter()
    rt = lo.avoid_task_space(skills.swing(leg), leg, swing, ob, margin=cfg.obstacle_margin, max_iter=cfg.task_iter,
                             starts=cfg.task_starts)
    jax.block_until_ready(rt.path)
    tt = time.perf_counter() - t
    t = time.perf_counter()
    rl = lo.avoid_task_space(skills.swing(leg), leg, rj.path, ob, margin=cfg.obstacle_margin, max_iter=cfg.task_iter)
    jax.block_until_ready(rl.path)
    tl = time.perf_counter() - t
    alg1 = {"leg_clearance_m": stats(lo.leg_clearance(rj.path, leg, ob).min(1)),
            "apex_m": stats(np.asarray(gen.sole_paths(rj.path, leg))[:, :, 2].max(1)),
            "status_counts": _counts(rj.status), "seconds_incl_compile": tj}
    lift = {"status_counts": _counts(rl.status), "max_joint_move_rad": stats(np.abs(np.asarray(rl.path - rj.path)).max((1, 2))),
            "seconds": tl}
    rj = rl
    clear = {"unconstrained": lo.leg_clearance(swing, leg, ob), "joint": lo.leg_clearance(rj.path, leg, ob),
             "task": lo.leg_clearance(rt.path, leg, ob)}
    soles = {k: np.asarray(gen.sole_paths(p, leg)) for k, p in (("unconstrained", swing), ("joint", rj.path),
                                                                 ("task", rt.path))}
    sup = gen.default_support_xy(leg)
    cw, bw = zip(*(scene.to_world(ob.capsules[k], ob.boxes[k], sup) for k in range(len(ok))))

    def method_metrics(k, res, secs):
        m = {"leg_clearance_m": stats(clear[k].min(1)), "apex_m": stats(soles[k][:, :, 2].max(1)),
             "hit_cases_leg_proxies": int((clear[k].min(1) < 0).sum())}
        if res is not None:
            m.update({"status_counts": _counts(res.status), "status_per_case": [int(v) for v in np.asarray(res.status)],
                      "length_ratio": stats(np.asarray(res.length) / np.asarray(path_len(swing))),
                      "seconds_incl_compile": secs})
        return m

    def path_len(p):
        return jnp.sum(jnp.linalg.norm(jnp.diff(p, axis=1), axis=-1), axis=1)

    m = {"n_cases": int(len(ok)), **drawn, "kinds": list(cfg.obstacle_kinds), "post_radius_m": cfg.post_radius,
         "box_height_m": cfg.box_height, "gap_m": cfg.obstacle_gap, "margin_task_m": cfg.obstacle_margin,
         "margin_joint_m": cfg.joint_margin, "endpoint_clearance_m": stats(np.minimum(clear["unconstrained"][:, 0],
                                                                                        clear["unconstrained"][:, -1])),
         "n_obstacle_points": stats(mask.sum(1)),
         "unconstrained": method_metrics("unconstrained", None, 0.0),
         "joint_space_points": method_metrics("joint", rj, tj), "task_space_fk": method_metrics("task", rt, tt)}
    m["task_space_fk"]["min_constraint_m"] = stats(np.asarray(rt.min_constraint))
    m["joint_space_points"].update({"algorithm1": alg1, "lift": lift})
    avoid = {"joint": gen.with_swing(skills, leg, base, rj.path, opts), "task": gen.with_swing(skills, leg, base, rt.path, opts)}
    return Obstacles(base, ob, np.stack(cw), np.stack(bw), soles["unconstrained"], soles["joint"], soles["task"],
                     clear, avoid), m


def _counts(status) -> dict:
    st = np.asarray(status)
    return {str(int(v)): int((st == v).sum()) for v in np.unique(st)}


def play_inputs(cfg, obst: Obstacles, method: str):
    """``(qpos0 [K, nq], targets [K, P, nu], goals_world [K, 2])`` of one method's swings: the targets
    with the static feed-forward (``cfg.feedforward``) or the planned angles."""
    from skillgeo.robots import nao
    from skillgeo.robots.nao import feedforward as ff
    from skillgeo.robots.nao import generate as gen

    q = np.asarray(obst.batch(method).qpos)
    if cfg.feedforward:
        model = nao.load_model()
        sups = ["r"] * cfg.n_swing + ["lr"] * (q.shape[1] - cfg.n_swing)
        tg = np.stack([ff.feedforward_targets(model, qk, sups) for qk in q])
    else:
        tg = np.asarray(nao.ctrl_from_qpos(jnp.asarray(q)))
    return q[:, 0], tg, np.asarray(obst.base.goal) + gen.default_support_xy(0)


def _scene_metrics(rows_contact, stable, err) -> dict:
    return {"cases_with_contact": int((np.asarray(rows_contact) > 0).sum()), "contact_steps": [int(v) for v in rows_contact],
            "stable": int(np.sum(stable)), "foot_error_m": stats(err)}


def mjx_obstacles(cfg, obst: Obstacles) -> dict:
    """Every obstacle swing (unconstrained, joint-space points, task space) in MJX with the obstacles as
    colliding geoms (:mod:`skillgeo.robots.nao.scene_mjx`; one batch, one compile): contacts between
    an obstacle and any robot geom, stability, foot error."""
    from skillgeo.robots.nao import scene
    from skillgeo.robots.nao import scene_mjx
    from skillgeo.robots.nao.rollout import RolloutOptions

    K = obst.n
    if K == 0:
        return {"n_cases": 0}
    ins = [play_inputs(cfg, obst, k) for k in METHODS]
    model = scene.scene_model(obst.capsules_world[0], obst.boxes_world[0])
    cen = np.concatenate([0.5 * (obst.capsules_world[:, :, :3] + obst.capsules_world[:, :, 3:6]),
                          obst.boxes_world[:, :, :3]], 1)  # [K, m + k, 3]
    ropts = RolloutOptions(rows_per_segment=cfg.rows_per_segment, n_substeps=cfg.n_substeps, settle_steps=cfg.settle_steps)
    tm: dict = {}
    o = scene_mjx.rollout_obstacles(model, np.concatenate([i[0] for i in ins]), np.concatenate([i[1] for i in ins]),
                                    np.zeros(3 * K, int), np.concatenate([i[2] for i in ins]), np.tile(cen, (3, 1, 1)),
                                    ropts, dtype=jnp.float32 if cfg.mjx_float32 else None, timing=tm)
    out = {}
    for j, k in enumerate(METHODS):
        sl = slice(j * K, (j + 1) * K)
        out[k] = {**_scene_metrics(o["contact_steps"][sl], o["stable"][sl], o["foot_error"][sl]),
                  "min_contact_dist_m": stats(o["min_contact_dist"][sl]), "support_slip_m": stats(o["support_slip"][sl])}
    out.update({"n_cases": K, "feedforward": bool(cfg.feedforward), "compile_s": tm["compile_s"], "run_s": tm["run_s"]})
    return out


def scene_validation(cfg, obst: Obstacles) -> dict:
    """Every obstacle swing (unconstrained, joint-space points, task space) played in C MuJoCo with
    the post and the box as colliding geoms: contacts with any robot geom, stability, foot error."""
    from skillgeo.robots.nao import scene

    if obst.n == 0:
        return {"n_cases": 0}
    R = cfg.rows_per_segment
    out = {}
    t = time.perf_counter()
    for meth in METHODS:
        q0, tg, gw = play_inputs(cfg, obst, meth)
        rows = []
        for k in range(obst.n):
            model = scene.scene_model(obst.capsules_world[k], obst.boxes_world[k])
            rows.append(scene.play_cpu(model, q0[k], tg[k], 0, gw[k],
                                       rows_per_segment=R, n_substeps=cfg.n_substeps, settle_steps=cfg.settle_steps,
                                       swing_rows=(R, (cfg.n_swing - 2) * R)))
        out[meth] = {
            "cases_with_contact": int(sum(r["contact_steps"] > 0 for r in rows)),
            "contact_steps": [r["contact_steps"] for r in rows],
            "contact_geoms": sorted({g for r in rows for g in r["contact_geoms"]}),
            "min_distance_any_geom_m": stats([r["min_distance"] for r in rows]),
            "closest_geoms": sorted({r["closest_geom"] for r in rows if r["closest_geom"]}),
            "stable": int(sum(r["stable"] for r in rows)),
            "fell_cases": [k for k, r in enumerate(rows) if not r["stable"]],
            "foot_error_m": stats([r["foot_error"] for r in rows]),
            "support_slip_m": stats([r["max_support_slip"] for r in rows]),
            "swing_foot_floor_impulse_Ns": stats([r["swing_floor_force"] for r in rows]),
        }
    out["n_cases"] = obst.n
    out["feedforward"] = bool(cfg.feedforward)
    out["seconds"] = time.perf_counter() - t
    return out
