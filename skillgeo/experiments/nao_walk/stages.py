"""The stages of the Nao walking experiment (paper section IV), each returning its part of the metrics.

``data`` -> ``learn`` (the four skill manifolds) -> ``cross_validation`` (of the dimension) ->
``random_steps`` (+ ``baselines``: numerical optimisation of the same steps) -> ``obstacles`` (left
swings past a post and a low box, :mod:`.obstacle_scene`) -> ``mjx_validation`` (all steps in MJX)
-> ``cpu_agreement`` (C MuJoCo on a subset, and the obstacle swings with colliding obstacles).  The intermediate results travel as the small records below; `experiment.run` chains them.
Run under float64 (the runner enables it).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.experiments.nao_walk import obstacle_scene
from skillgeo.experiments.nao_walk.obstacle_scene import Obstacles
from skillgeo.experiments.nao_walk.summary import stats
from skillgeo.manifold.select import cv_dimension
from skillgeo.robots import nao
from skillgeo.robots.nao import data as nd
from skillgeo.robots.nao import generate as gen
from skillgeo.robots.nao import rollout as ro
from skillgeo.robots.nao import skills as sk
from skillgeo.robots.nao import steps as nst

__all__ = [
    "RandomSteps", "Obstacles", "Rollouts", "stats", "data", "learn", "cross_validation", "step_options",
    "random_steps", "baselines", "obstacles", "mjx_validation", "cpu_agreement",
]


def data(cfg, seed: int) -> tuple[dict, dict]:
    """The stepping datasets ``{"left", "right"}`` (loaded from ``cfg.data_dir`` or generated; saved
    there when given) and their metrics."""
    dcfg = nd.NaoDataConfig(seed=seed, n_traj_per_leg=cfg.n_traj_per_leg, points_per_phase=cfg.points_per_phase,
                            apex=tuple(cfg.apex), oversample=2.5, playback=False)
    paths = None if cfg.data_dir is None else {k: Path(cfg.data_dir) / f"nao_{k}.npz" for k in ("left", "right")}
    t = time.perf_counter()
    if paths and all(p.exists() for p in paths.values()):
        datasets = {k: nd.load_dataset(p) for k, p in paths.items()}
        m = {"loaded": True}
    else:
        datasets, dm = nd.generate(dcfg, progress=False)
        m = {"loaded": False, "seconds_per_trajectory_jax": dm["seconds_per_trajectory"],
             "kept": {k: dm[k]["n_kept"] for k in ("left", "right")}}
        if paths:
            Path(cfg.data_dir).mkdir(parents=True, exist_ok=True)
            for k, p in paths.items():
                nd.save_dataset(p, datasets[k])
    m["seconds"] = time.perf_counter() - t
    return datasets, m


def learn(cfg, datasets: dict, key: jax.Array):
    """The four skill manifolds: ``(SkillSet, graphs, metrics)`` (``graphs[name] = (samples, edges)``)."""
    t = time.perf_counter()
    skills, graphs = sk.learn_skills(datasets, cfg.dim, cfg.n_rbf, key=key, restarts=cfg.restarts,
                                     n_traj=cfg.n_traj_per_leg)
    m = {"info": skills.info, "seconds": time.perf_counter() - t,
         "coordinates": "11 independent leg angles (RHipYawPitch = LHipYawPitch)"}
    return skills, graphs, m


def cross_validation(cfg, graphs: dict, key: jax.Array) -> dict:
    """``{skill: cv_dimension(...)}`` for ``cfg.cv_skills`` (fits keyed by ``fold_in(key, 7)``)."""
    return {name: cv_dimension(graphs[name][0], cfg.cv_dims, cfg.n_rbf, key=jax.random.fold_in(key, 7),
                               n_folds=cfg.cv_folds, penalty=cfg.cv_penalty, floor=cfg.cv_floor, restarts=2)
            for name in cfg.cv_skills}


def step_options(cfg) -> gen.StepOptions:
    return gen.StepOptions(n_swing=cfg.n_swing, n_shift=cfg.n_shift, min_apex=cfg.min_apex)


@dataclasses.dataclass(frozen=True)
class RandomSteps:
    """Random steps, half per leg (``leg`` 0: left swings).  Per leg: ``batches[leg]`` the generated
    step batch, ``goals[leg] = (start [B, 2], goal [B, 2])`` (support frame), ``lengths[leg] [B]``,
    ``widths[leg] [B]``; ``half = (B_0, B_1)``."""

    batches: dict
    goals: dict
    lengths: dict
    widths: dict
    half: tuple
    opts: gen.StepOptions

    @property
    def status(self) -> np.ndarray:
        """Generation status ``[n_steps]`` of both legs, left first."""
        return np.concatenate([np.asarray(self.batches[leg].status) for leg in (0, 1)])


def random_steps(cfg, skills, seed: int) -> tuple[RandomSteps, dict, dict]:
    """Generate ``cfg.n_steps`` random steps (goals from ``default_rng(seed + 1)``) twice per leg (compile,
    then timed).  Returns ``(RandomSteps, timing, generation metrics)``."""
    rng = np.random.default_rng(seed + 1)
    opts = step_options(cfg)
    planners = {leg: gen.step_planner(skills, leg) for leg in (0, 1)}
    half = (cfg.n_steps // 2, cfg.n_steps - cfg.n_steps // 2)
    batches, goals, lengths, widths = {}, {}, {}, {}
    timing = {}
    for leg in (0, 1):
        s, g, _, _ = gen.random_step_goals(half[leg], leg, rng, length=tuple(cfg.step_length))
        tc = time.perf_counter()
        b = gen.generate_steps(planners[leg], leg, s, g, opts=opts)
        jax.block_until_ready(b.qpos)
        timing[f"compile_and_first_batch_s_leg{leg}"] = time.perf_counter() - tc
        tb = time.perf_counter()
        b = gen.generate_steps(planners[leg], leg, s, g, opts=opts)
        jax.block_until_ready(b.qpos)
        timing[f"batch_s_leg{leg}"] = time.perf_counter() - tb
        batches[leg], goals[leg] = b, (s, g)
        lengths[leg], widths[leg] = np.ptp(np.stack([s[:, 0], g[:, 0]]), 0), np.abs(g[:, 1])
    # single-step latency (after compile of batch 1)
    s1, g1 = goals[0][0][:1], goals[0][1][:1]
    jax.block_until_ready(gen.generate_steps(planners[0], 0, s1, g1, opts=opts).qpos)
    reps = 5
    tb = time.perf_counter()
    for _ in range(reps):
        jax.block_until_ready(gen.generate_steps(planners[0], 0, s1, g1, opts=opts).qpos)
    timing["single_step_s"] = (time.perf_counter() - tb) / reps
    timing["batched_s_per_step"] = (timing["batch_s_leg0"] + timing["batch_s_leg1"]) / cfg.n_steps
    steps = RandomSteps(batches, goals, lengths, widths, half, opts)

    counts = [gen.outcome_counts(batches[leg]) for leg in (0, 1)]
    res_all = np.concatenate([np.asarray(batches[leg].reach_residual) for leg in (0, 1)])
    apex_all = np.concatenate([np.asarray(batches[leg].sole)[:, :cfg.n_swing, 2].max(1) for leg in (0, 1)])
    generation = {"status_counts": {k: counts[0].get(k, 0) + counts[1].get(k, 0) for k in {**counts[0], **counts[1]}},
                  "reach_residual_goal_m": stats(res_all[:, 1]), "reach_residual_start_m": stats(res_all[:, 0]),
                  "reach_residual_shift_m": stats(res_all[:, 2]), "apex_m": stats(apex_all)}
    return steps, timing, generation


def baselines(cfg, steps: RandomSteps, timing: dict) -> dict:
    """Numerical optimisation of the first ``cfg.n_baseline`` left steps (scipy TRF, batched JAX LM):
    seconds per trajectory and speedups against ``timing`` (of `random_steps`)."""
    nb = cfg.n_baseline
    s, g = steps.goals[0][0][:nb], steps.goals[0][1][:nb]
    sup = np.tile(gen.default_support_xy(0), (nb, 1))
    tgt = nst.step_targets(np.zeros(nb), s + sup, g + sup, np.full(nb, 0.02), sup, cfg.points_per_phase)
    sol_s = nst.solve_scipy(tgt)
    sol_j = nst.solve_jax(tgt)
    out = {"scipy_trf_s_per_traj": sol_s.seconds / nb, "jax_lm_s_per_traj_batched": sol_j.seconds / nb}
    out["speedup_single_vs_scipy"] = out["scipy_trf_s_per_traj"] / timing["single_step_s"]
    out["speedup_batched_vs_scipy"] = out["scipy_trf_s_per_traj"] / timing["batched_s_per_step"]
    out["speedup_batched_vs_jax_lm_batched"] = out["jax_lm_s_per_traj_batched"] / timing["batched_s_per_step"]
    out["paper_seconds"] = {"geodesic": "1-2", "numerical_optimisation": 45.0}
    return out


def obstacles(cfg, skills, steps: RandomSteps, seed: int):
    """A post and a low box that the swing leg must really avoid, avoided by joint-space obstacle points
    (the paper's) and in task space via the FK (:mod:`skillgeo.experiments.nao_walk.obstacle_scene`):
    ``(Obstacles, metrics)``."""
    return obstacle_scene.obstacles(cfg, skills, steps.opts, seed)


@dataclasses.dataclass(frozen=True)
class Rollouts:
    """The MJX rollouts of the random steps: ``outcomes`` (`rollout.outcome_dict`, rows: the ``n_random``
    random steps); their inputs
    ``qpos0 [R, 33]``, ``targets [R, T, 26]``, ``legs [R]``, ``goals_world [R, 2]``; the C MuJoCo
    model ``mjm``, the ``opts`` and the batch run time ``run_s``."""

    outcomes: dict
    n_random: int
    qpos0: np.ndarray
    targets: np.ndarray
    legs: np.ndarray
    goals_world: np.ndarray
    mjm: object
    opts: object
    run_s: float


def _play(b, legv, goal_s):
    """Rollout inputs of a step batch: qpos ``[B, T, 33]``, position targets, world goals ``[B, 2]``."""
    q = np.asarray(b.qpos)
    tg = np.asarray(nao.ctrl_from_qpos(jnp.asarray(q)))
    sup_w = np.stack([gen.default_support_xy(int(x)) for x in legv])
    return q, tg, goal_s + sup_w


def mjx_validation(cfg, steps: RandomSteps, obst: Obstacles) -> tuple[Rollouts, dict, dict]:
    """Every random step in MJX, one batch, and the obstacle swings in the scene with colliding
    obstacles, another (:func:`.obstacle_scene.mjx_obstacles`).  Returns ``(Rollouts, metrics of the
    random steps, metrics of the obstacle swings)``."""
    mx, mjm = ro.make_mjx_model(dtype=jnp.float32 if cfg.mjx_float32 else None)
    ropts = ro.RolloutOptions(rows_per_segment=cfg.rows_per_segment, n_substeps=cfg.n_substeps,
                              settle_steps=cfg.settle_steps, foot_radius=0.0)
    half = steps.half
    qs, tgs, gws, legs_all = [], [], [], []
    for leg in (0, 1):
        q, tg, gw = _play(steps.batches[leg], np.full(half[leg], leg), steps.goals[leg][1])
        qs.append(q)
        tgs.append(tg)
        gws.append(gw)
        legs_all.append(np.full(half[leg], leg))
    n_std = cfg.n_steps
    Q0 = np.concatenate([q[:, 0] for q in qs])
    TG = np.concatenate(tgs)
    GW = np.concatenate(gws)
    LG = np.concatenate(legs_all)
    BALL = np.zeros((len(Q0), 4))
    tm: dict = {}
    o = ro.rollout_batch(mx, mjm, Q0, TG, LG, GW, BALL, ropts, timing=tm)
    t_first, t_run = tm["compile_s"], tm["run_s"]
    od = ro.outcome_dict(o)
    gen_ok = steps.status == 0
    stab = od["stable"][:n_std]
    lengths = np.concatenate([steps.lengths[0], steps.lengths[1]])
    n_rows = (TG.shape[1] - 1) * ropts.rows_per_segment + 1 + ropts.settle_rows
    env_steps = n_rows * ropts.n_substeps * len(Q0)
    m = {
        "n_rollouts": int(len(Q0)), "n_random_steps": n_std,
        "stable_fraction": float(stab.mean()), "stable_fraction_gen_ok": float(stab[gen_ok].mean()) if gen_ok.any() else None,
        "foot_error_m": stats(od["foot_error"][:n_std][gen_ok]), "support_slip_m": stats(od["support_slip"][:n_std]),
        "max_step_length_m": float(lengths[stab & gen_ok].max()) if (stab & gen_ok).any() else 0.0,
        "non_finite": int((od["status"] == 2).sum()),
        "compile_s": t_first, "run_s": t_run, "env_steps_per_s": env_steps / t_run,
        "rollouts_per_s": len(Q0) / t_run, "simulated_seconds_per_rollout": n_rows * ropts.n_substeps * float(mjm.opt.timestep),
    }
    ob = obstacle_scene.mjx_obstacles(cfg, obst)  # its own batch: the scene with colliding obstacles
    return Rollouts(od, n_std, Q0, TG, LG, GW, mjm, ropts, t_run), m, ob


def cpu_agreement(cfg, roll: Rollouts, obst: Obstacles | None = None) -> dict:
    """C MuJoCo rollouts of ``cfg.n_cpu_compare`` evenly spaced random steps against their MJX outcomes,
    and (``obst`` given) every obstacle swing with the obstacles as colliding geoms
    (``obstacle_scene``: contacts with any robot geom, stability, foot error)."""
    n_std, od = roll.n_random, roll.outcomes
    nc = min(cfg.n_cpu_compare, n_std)
    idx = np.linspace(0, n_std - 1, nc).astype(int)
    c = ro.cpu_outcomes(roll.mjm, roll.qpos0[idx], roll.targets[idx], roll.legs[idx], roll.goals_world[idx], roll.opts)
    return {"n": int(nc), "agreement_rate": float(np.mean(c["stable"] == od["stable"][idx])),
            "max_foot_error_diff_m": float(np.nanmax(np.abs(c["foot_error"] - od["foot_error"][idx]))),
            "cpu_s_per_rollout": c["seconds"] / nc, "mjx_s_per_rollout_batched": roll.run_s / len(roll.qpos0),
            **({} if obst is None else {"obstacle_scene": obstacle_scene.scene_validation(cfg, obst)})}
