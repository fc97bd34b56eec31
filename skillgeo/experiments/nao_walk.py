"""Nao walking experiment (paper section IV): data, skill manifolds, CV of the dimension, random and
obstacle steps, MJX validation, C MuJoCo agreement, timings, figures.

``run_nao_walk(cfg, out_dir) -> metrics`` (JSON-serialisable).  :class:`NaoWalkConfig` defaults run on
a 2-core CPU in a few minutes (64 steps); ``n_steps=4096`` for a GPU.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class NaoWalkConfig:
    """Experiment settings (YAML section ``nao_walk``).

    Data: ``n_traj_per_leg`` trajectories of ``points_per_phase`` poses per phase (paper: 25 x 20 =
    500 points per manifold); apex range widened to ``apex`` so that the swing manifold contains the
    higher steps obstacle avoidance needs (paper Fig. 8: ~2 -> ~5 cm).  ``data_dir``: load/save
    ``nao_left.npz``/``nao_right.npz`` there (None: generate in memory).  ``render_frames``: poses
    per row of the offscreen-rendered step over the ball (``fig7_step_over_ball.png``; 0: none; a
    machine without offscreen GL records ``render.skipped`` instead).
    """

    seed: int = 0
    data_dir: str | None = None
    n_traj_per_leg: int = 25
    points_per_phase: int = 20
    apex: tuple = (0.015, 0.045)
    dim: int = 4
    n_rbf: int = 20
    restarts: int = 8
    cv_dims: tuple = (1, 2, 3, 4, 5, 6)
    cv_folds: int = 3
    cv_penalty: float = 1.0
    cv_floor: float = 1e-6
    cv_skills: tuple = ("swing_left",)
    n_steps: int = 32
    step_length: tuple = (0.0, 0.12)
    n_swing: int = 16
    n_shift: int = 16
    min_apex: float = 0.015
    n_obstacle: int = 8
    ball_radius: float = 0.015
    ball_margin: float = 0.01
    rows_per_segment: int = 5
    n_substeps: int = 10
    settle_steps: int = 250
    mjx_float32: bool = False
    n_cpu_compare: int = 8
    n_baseline: int = 4
    render_frames: int = 5
    figures: bool = True
    progress: bool = True

    def __post_init__(self):
        if self.n_steps < 2 or self.n_traj_per_leg < self.cv_folds:
            raise ValueError("n_steps must be >= 2 and n_traj_per_leg >= cv_folds")
        if not 1 <= self.dim < 11:
            raise ValueError(f"dim: need 1 <= dim < 11, got {self.dim}")


def _cfg(cfg) -> NaoWalkConfig:
    if isinstance(cfg, NaoWalkConfig):
        return cfg
    if cfg is None:
        return NaoWalkConfig()
    d = dict(cfg)
    d = d.get("nao_walk", d)
    names = {f.name for f in dataclasses.fields(NaoWalkConfig)}
    bad = set(d) - names
    if bad:
        raise ValueError(f"cfg: unknown NaoWalkConfig fields {sorted(bad)}")
    d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return NaoWalkConfig(**d)


def _stats(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0}
    return {"n": int(len(x)), "median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "max": float(x.max()), "mean": float(x.mean())}


def run_nao_walk(cfg=None, out_dir: Path | str = Path("out/nao_walk")) -> dict:
    """Run the whole experiment; writes PNG figures and ``metrics.json`` into ``out_dir``."""
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import skillgeo as sg
    from skillgeo.robots.nao import data as nd
    from skillgeo.robots.nao import generate as gen
    from skillgeo.robots.nao import skills as sk
    from skillgeo.robots.nao import steps as nst
    from skillgeo.sim import rollout as ro

    cfg = _cfg(cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    M: dict = {"config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()},
               "device": str(jax.devices()[0]),
         "device_kind": jax.devices()[0].device_kind, "jax": jax.__version__}
    T0 = time.perf_counter()

    def log(msg):
        if cfg.progress:
            print(f"[nao_walk {time.perf_counter() - T0:7.1f}s] {msg}", flush=True)

    # ---- data
    dcfg = nd.NaoDataConfig(seed=cfg.seed, n_traj_per_leg=cfg.n_traj_per_leg, points_per_phase=cfg.points_per_phase,
                            apex=tuple(cfg.apex), oversample=2.5, playback=False)
    paths = None if cfg.data_dir is None else {k: Path(cfg.data_dir) / f"nao_{k}.npz" for k in ("left", "right")}
    t = time.perf_counter()
    if paths and all(p.exists() for p in paths.values()):
        datasets = {k: nd.load_dataset(p) for k, p in paths.items()}
        M["data"] = {"loaded": True}
    else:
        datasets, dm = nd.generate(dcfg, progress=False)
        M["data"] = {"loaded": False, "seconds_per_trajectory_jax": dm["seconds_per_trajectory"],
                     "kept": {k: dm[k]["n_kept"] for k in ("left", "right")}}
        if paths:
            Path(cfg.data_dir).mkdir(parents=True, exist_ok=True)
            for k, p in paths.items():
                nd.save_dataset(p, datasets[k])
    M["data"]["seconds"] = time.perf_counter() - t

    # ---- manifolds
    log("manifolds")
    t = time.perf_counter()
    key = jax.random.key(cfg.seed)
    skills, graphs = sk.learn_skills(datasets, cfg.dim, cfg.n_rbf, key=key, restarts=cfg.restarts,
                                     n_traj=cfg.n_traj_per_leg)
    M["manifolds"] = {"info": skills.info, "seconds": time.perf_counter() - t,
                      "coordinates": "11 independent leg angles (RHipYawPitch = LHipYawPitch)"}

    # ---- CV of the dimension
    log("cv")
    t = time.perf_counter()
    M["cv"] = {}
    for name in cfg.cv_skills:
        M["cv"][name] = sk.cv_dimension(graphs[name][0], cfg.cv_dims, cfg.n_rbf, key=jax.random.fold_in(key, 7),
                                        n_folds=cfg.cv_folds, penalty=cfg.cv_penalty, floor=cfg.cv_floor, restarts=2)
    M["cv_seconds"] = time.perf_counter() - t

    # ---- random steps (half per leg)
    log("random steps")
    rng = np.random.default_rng(cfg.seed + 1)
    opts = gen.StepOptions(n_swing=cfg.n_swing, n_shift=cfg.n_shift, min_apex=cfg.min_apex)
    half = [cfg.n_steps // 2, cfg.n_steps - cfg.n_steps // 2]
    steps, goals, lengths, widths = {}, {}, {}, {}
    timing = {}
    for leg in (0, 1):
        s, g, L, w = gen.random_step_goals(half[leg], leg, rng, length=tuple(cfg.step_length))
        tc = time.perf_counter()
        b = gen.generate_steps(skills, leg, s, g, opts=opts)
        jax.block_until_ready(b.qpos)
        timing[f"compile_and_first_batch_s_leg{leg}"] = time.perf_counter() - tc
        tb = time.perf_counter()
        b = gen.generate_steps(skills, leg, s, g, opts=opts)
        jax.block_until_ready(b.qpos)
        timing[f"batch_s_leg{leg}"] = time.perf_counter() - tb
        steps[leg], goals[leg], lengths[leg], widths[leg] = b, (s, g), np.ptp(np.stack([s[:, 0], g[:, 0]]), 0), np.abs(g[:, 1])
    # single-step latency (after compile of batch 1)
    s1, g1 = goals[0][0][:1], goals[0][1][:1]
    jax.block_until_ready(gen.generate_steps(skills, 0, s1, g1, opts=opts).qpos)
    reps = 5
    tb = time.perf_counter()
    for _ in range(reps):
        jax.block_until_ready(gen.generate_steps(skills, 0, s1, g1, opts=opts).qpos)
    timing["single_step_s"] = (time.perf_counter() - tb) / reps
    timing["batched_s_per_step"] = (timing["batch_s_leg0"] + timing["batch_s_leg1"]) / cfg.n_steps

    # baselines: numerical optimisation of the same steps (per trajectory)
    nb = cfg.n_baseline
    s, g = goals[0][0][:nb], goals[0][1][:nb]
    sup = np.tile(gen.default_support_xy(0), (nb, 1))
    tgt = nst.step_targets(np.zeros(nb), s + sup, g + sup, np.full(nb, 0.02), sup, cfg.points_per_phase)
    sol_s = nst.solve_scipy(tgt)
    sol_j = nst.solve_jax(tgt)
    timing["scipy_trf_s_per_traj"] = sol_s.seconds / nb
    timing["jax_lm_s_per_traj_batched"] = sol_j.seconds / nb
    timing["speedup_single_vs_scipy"] = timing["scipy_trf_s_per_traj"] / timing["single_step_s"]
    timing["speedup_batched_vs_scipy"] = timing["scipy_trf_s_per_traj"] / timing["batched_s_per_step"]
    timing["speedup_batched_vs_jax_lm_batched"] = timing["jax_lm_s_per_traj_batched"] / timing["batched_s_per_step"]
    timing["paper_seconds"] = {"geodesic": "1-2", "numerical_optimisation": 45.0}
    M["timing"] = timing

    st_all = np.concatenate([np.asarray(steps[l].status) for l in (0, 1)])
    res_all = np.concatenate([np.asarray(steps[l].reach_residual) for l in (0, 1)])
    apex_all = np.concatenate([np.asarray(steps[l].sole)[:, :cfg.n_swing, 2].max(1) for l in (0, 1)])
    M["generation"] = {"status_counts": {gen.STEP_STATUS[k]: int((st_all == k).sum()) for k in gen.STEP_STATUS},
                       "reach_residual_goal_m": _stats(res_all[:, 1]), "reach_residual_start_m": _stats(res_all[:, 0]),
                       "reach_residual_shift_m": _stats(res_all[:, 2]), "apex_m": _stats(apex_all)}

    # ---- obstacles (left swings)
    log("obstacles")
    leg = 0
    no = min(cfg.n_obstacle, half[0])
    ok_idx = np.nonzero(np.asarray(steps[0].status) == 0)[0][:no]
    base = jax.tree_util.tree_map(lambda a: a[ok_idx], steps[0])
    sole = np.asarray(base.sole)[:, :cfg.n_swing]
    mid = cfg.n_swing // 2
    centre = sole[:, mid].copy()
    centre[:, 2] -= 0.5 * cfg.ball_radius  # the unconstrained sole passes through the ball
    radius = np.full(len(ok_idx), cfg.ball_radius)
    pool = gen.obstacle_pool(skills, leg, np.random.default_rng(cfg.seed + 3), n_geodesics=32, opts=opts)
    t = time.perf_counter()
    ra, _, mask = gen.avoid_joint_space(skills, leg, base, centre, radius, pool, margin=cfg.ball_margin, opts=opts)
    jax.block_until_ready(ra.path)
    ta = time.perf_counter() - t
    t = time.perf_counter()
    pb, _ = gen.avoid_task_space(skills, leg, base, centre, radius, margin=cfg.ball_margin, opts=opts)
    jax.block_until_ready(pb)
    tbk = time.perf_counter() - t
    sole_a = np.asarray(gen.sole_paths(ra.path, leg))
    sole_b = np.asarray(gen.sole_paths(pb, leg))
    clear = lambda sp: np.linalg.norm(sp - centre[:, None], axis=-1).min(1) - radius  # noqa: E731
    M["obstacle"] = {
        "n_cases": int(len(ok_idx)), "ball_radius_m": cfg.ball_radius, "margin_m": cfg.ball_margin,
        "n_obstacle_points": _stats(mask.sum(1)),
        "unconstrained": {"clearance_m": _stats(clear(sole)), "apex_m": _stats(sole[:, :, 2].max(1))},
        "joint_space_points": {"clearance_m": _stats(clear(sole_a)), "apex_m": _stats(sole_a[:, :, 2].max(1)),
                               "constraint_ok_joint_space": float(np.mean(np.asarray(ra.constraint_ok))),
                               "length_ratio": _stats(np.asarray(ra.length) / np.asarray(ra.geodesic_length)),
                               "seconds_incl_compile": ta},
        "task_space_fk": {"clearance_m": _stats(clear(sole_b)), "apex_m": _stats(sole_b[:, :, 2].max(1)),
                          "seconds_incl_compile": tbk},
    }
    obst_steps = {"joint": gen.with_swing(skills, leg, base, ra.path, opts), "task": gen.with_swing(skills, leg, base, pb, opts)}

    # ---- MJX validation
    log("mjx")
    mx, mjm = ro.make_mjx_model(dtype=jnp.float32 if cfg.mjx_float32 else None)
    ropts = ro.RolloutOptions(rows_per_segment=cfg.rows_per_segment, n_substeps=cfg.n_substeps,
                              settle_steps=cfg.settle_steps, foot_radius=0.0)

    def play(b, legv, goal_s, ball=None):
        q = np.asarray(b.qpos)
        tg = np.asarray(sk.ctrl_from_qpos_jax(jnp.asarray(q)))
        sup_w = np.stack([gen.default_support_xy(int(x)) for x in legv])
        return q, tg, goal_s + sup_w

    qs, tgs, gws, legs_all = [], [], [], []
    for l in (0, 1):
        q, tg, gw = play(steps[l], np.full(half[l], l), goals[l][1])
        qs.append(q); tgs.append(tg); gws.append(gw); legs_all.append(np.full(half[l], l))
    n_std = cfg.n_steps
    sup0 = gen.default_support_xy(0)
    ball_w = np.concatenate([centre[:, :2] + sup0, centre[:, 2:], radius[:, None]], 1)
    for k in ("unconstrained", "joint", "task"):
        b = base if k == "unconstrained" else obst_steps[k]
        q, tg, gw = play(b, np.zeros(len(ok_idx), int), np.asarray(base.goal))
        qs.append(q); tgs.append(tg); gws.append(gw); legs_all.append(np.zeros(len(ok_idx), int))
    Q0 = np.concatenate([q[:, 0] for q in qs]); TG = np.concatenate(tgs); GW = np.concatenate(gws)
    LG = np.concatenate(legs_all)
    BALL = np.concatenate([np.zeros((n_std, 4)), np.tile(ball_w, (3, 1))])
    tm: dict = {}
    o = ro.rollout_batch(mx, mjm, Q0, TG, LG, GW, BALL, ropts, timing=tm)
    t_first, t_run = tm["compile_s"], tm["run_s"]
    od = ro.outcome_dict(o)
    gen_ok = st_all == 0
    stab = od["stable"][:n_std]
    n_rows = (TG.shape[1] - 1) * ropts.rows_per_segment + 1 + ropts.settle_rows
    env_steps = n_rows * ropts.n_substeps * len(Q0)
    M["mjx"] = {
        "n_rollouts": int(len(Q0)), "n_random_steps": n_std,
        "stable_fraction": float(stab.mean()), "stable_fraction_gen_ok": float(stab[gen_ok].mean()) if gen_ok.any() else None,
        "foot_error_m": _stats(od["foot_error"][:n_std][gen_ok]), "support_slip_m": _stats(od["support_slip"][:n_std]),
        "max_step_length_m": float(np.concatenate([lengths[0], lengths[1]])[stab & gen_ok].max()) if (stab & gen_ok).any() else 0.0,
        "non_finite": int((od["status"] == 2).sum()),
        "compile_s": t_first, "run_s": t_run, "env_steps_per_s": env_steps / t_run,
        "rollouts_per_s": len(Q0) / t_run, "simulated_seconds_per_rollout": n_rows * ropts.n_substeps * float(mjm.opt.timestep),
    }
    ob = {}
    for j, k in enumerate(("unconstrained", "joint", "task")):
        sl = slice(n_std + j * len(ok_idx), n_std + (j + 1) * len(ok_idx))
        ob[k] = {"ball_contacts_sole_point": int(od["ball_contact"][sl].sum()),
                 "ball_min_dist_m": _stats(od["ball_min_dist"][sl]), "ball_box_contacts": int((od["ball_box_dist"][sl] < 0).sum()),
                 "stable": int(od["stable"][sl].sum()), "foot_error_m": _stats(od["foot_error"][sl])}
    hit = od["ball_contact"][n_std:n_std + len(ok_idx)]
    for k in ("joint", "task"):
        j = 1 if k == "joint" else 2
        sl = od["ball_contact"][n_std + j * len(ok_idx):n_std + (j + 1) * len(ok_idx)]
        ob[k]["contacts_among_unconstrained_hits"] = int(sl[hit].sum())
    ob["n_unconstrained_hits"] = int(hit.sum())
    M["mjx_obstacle"] = ob

    # ---- CPU agreement
    log("cpu")
    nc = min(cfg.n_cpu_compare, n_std)
    idx = np.linspace(0, n_std - 1, nc).astype(int)
    c = ro.cpu_outcomes(mjm, Q0[idx], TG[idx], LG[idx], GW[idx], ropts)
    M["cpu_agreement"] = {"n": int(nc), "agreement_rate": float(np.mean(c["stable"] == od["stable"][idx])),
                          "max_foot_error_diff_m": float(np.nanmax(np.abs(c["foot_error"] - od["foot_error"][idx]))),
                          "cpu_s_per_rollout": c["seconds"] / nc, "mjx_s_per_rollout_batched": t_run / len(Q0)}

    # ---- figures
    log("figures")
    if cfg.figures:
        M["figures"] = _figures(out, graphs, steps, cfg, sole, sole_a, sole_b, centre, radius, lengths, widths, od, n_std, half)
    if cfg.render_frames > 0:
        log("render")
        M["render"] = _render(out, cfg, base, obst_steps, sole, sole_a, sole_b, centre, ball_w, sup0)
    M["total_seconds"] = time.perf_counter() - T0
    M = json.loads(json.dumps(M, default=_json_default))
    (out / "metrics.json").write_text(json.dumps(M, indent=2))
    return M


def _json_default(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _render(out, cfg, base, obst_steps, sole, sole_a, sole_b, centre, ball_w, sup0):
    """Offscreen frames of the obstacle case whose task-space swing rises most (rows: unconstrained,
    joint-space points, task-space FK); ``{"skipped": reason}`` without offscreen GL."""
    from skillgeo.robots.nao import plots

    k = int(np.argmax(sole_b[:, :, 2].max(1) - sole[:, :, 2].max(1)))
    off = np.array([sup0[0], sup0[1], 0.0])
    n = cfg.n_swing
    rows = {"unconstrained": np.asarray(base.qpos)[k, :n], "joint-space points (paper)": np.asarray(obst_steps["joint"].qpos)[k, :n],
            "task space via FK": np.asarray(obst_steps["task"].qpos)[k, :n]}
    soles = {lab: sp[k] + off for lab, sp in zip(rows, (sole, sole_a, sole_b))}
    r = plots.render_step_over_ball(out / "fig7_step_over_ball.png", rows, ball=ball_w[k], soles=soles,
                                    n_frames=cfg.render_frames)
    return {"case": k, **r}


def _figures(out, graphs, steps, cfg, sole, sole_a, sole_b, centre, radius, lengths, widths, od, n_std, half):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    # Fig. 4: neighbourhood graphs of the swing manifolds in task space
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, name in zip(axes, ("swing_left", "swing_right")):
        s, e = graphs[name]
        P = s["task"]
        for i, j in e[:: max(1, len(e) // 3000)]:
            ax.plot(P[[i, j], 0], P[[i, j], 2], "-", color="0.8", lw=0.3)
        ax.scatter(P[:, 0], P[:, 2], s=3, c=s["traj"], cmap="viridis")
        ax.set(title=f"Fig. 4 {name}: graph ({len(e)} edges)", xlabel="swing sole x (m)", ylabel="z (m)")
    files.append(_save(fig, out / "fig4_neighbourhood_graphs.png"))
    # Fig. 5: generated foot trajectories
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, leg in zip(axes, (0, 1)):
        sp = np.asarray(steps[leg].sole)[:, :cfg.n_swing]
        ok = np.asarray(steps[leg].status) == 0
        for p in sp[ok]:
            ax.plot(p[:, 0], p[:, 2], "-", lw=0.8)
        ax.set(title=f"Fig. 5 generated swings, {'left' if leg == 0 else 'right'}", xlabel="x (m)", ylabel="z (m)")
    files.append(_save(fig, out / "fig5_generated_swings.png"))
    # Fig. 6: constrained vs unconstrained around the ball
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (lab, sp) in zip(axes, (("joint-space points (paper)", sole_a), ("task-space via FK", sole_b))):
        for k in range(len(centre)):
            ax.plot(sole[k, :, 0] - centre[k, 0], sole[k, :, 2], "r--", lw=0.8)
            ax.plot(sp[k, :, 0] - centre[k, 0], sp[k, :, 2], "b-", lw=0.8)
            ax.add_patch(plt.Circle((0, centre[k, 2]), radius[k], color="r", alpha=0.1))
        ax.set(title=f"Fig. 6 {lab}", xlabel="x - ball x (m)", ylabel="z (m)", aspect="equal")
    files.append(_save(fig, out / "fig6_obstacle.png"))
    # outcome histograms by step length / width
    L = np.concatenate([lengths[0], lengths[1]])
    W = np.concatenate([widths[0], widths[1]])
    st = od["stable"][:n_std]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    bins = np.linspace(0, 0.12, 7)
    axes[0].hist([L[st], L[~st]], bins=bins, stacked=True, label=["stable", "fell"])
    axes[0].set(xlabel="step length (m)", title="outcomes by length")
    axes[0].legend()
    axes[1].hist([W[st], W[~st]], bins=6, stacked=True, label=["stable", "fell"])
    axes[1].set(xlabel="step width (m)", title="outcomes by width")
    fe = od["foot_error"][:n_std]
    axes[2].scatter(L, fe * 1e3, s=8, c=st, cmap="coolwarm_r")
    axes[2].set(xlabel="step length (m)", ylabel="foot error (mm)", title="placement error")
    files.append(_save(fig, out / "outcomes_by_length_width.png"))
    return files


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return str(path.name)


__all__ = ["NaoWalkConfig", "run_nao_walk"]
