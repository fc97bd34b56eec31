"""Figures of the Nao walking experiment: Fig. 4 (graphs), 5 (generated swings), 6 (ball avoidance),
outcome histograms, and the offscreen-rendered step over the ball (Fig. 7)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["figures", "render"]


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path.name)


def figures(out: Path, cfg, graphs: dict, steps, obst, roll) -> list[str]:
    """Write the PNG figures into ``out``; returns their file names.

    ``graphs``: `stages.learn`'s; ``steps``: `stages.RandomSteps`; ``obst``: `stages.Obstacles`;
    ``roll``: `stages.Rollouts`.
    """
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
        sp = np.asarray(steps.batches[leg].sole)[:, :cfg.n_swing]
        ok = np.asarray(steps.batches[leg].status) == 0
        for p in sp[ok]:
            ax.plot(p[:, 0], p[:, 2], "-", lw=0.8)
        ax.set(title=f"Fig. 5 generated swings, {'left' if leg == 0 else 'right'}", xlabel="x (m)", ylabel="z (m)")
    files.append(_save(fig, out / "fig5_generated_swings.png"))
    # Fig. 6: constrained vs unconstrained around the ball
    sole, centre, radius = obst.sole, obst.centre, obst.radius
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (lab, sp) in zip(axes, (("joint-space points (paper)", obst.sole_joint), ("task-space via FK", obst.sole_task))):
        for k in range(len(centre)):
            ax.plot(sole[k, :, 0] - centre[k, 0], sole[k, :, 2], "r--", lw=0.8)
            ax.plot(sp[k, :, 0] - centre[k, 0], sp[k, :, 2], "b-", lw=0.8)
            ax.add_patch(plt.Circle((0, centre[k, 2]), radius[k], color="r", alpha=0.1))
        ax.set(title=f"Fig. 6 {lab}", xlabel="x - ball x (m)", ylabel="z (m)", aspect="equal")
    files.append(_save(fig, out / "fig6_obstacle.png"))
    # outcome histograms by step length / width
    n_std, od = roll.n_random, roll.outcomes
    L = np.concatenate([steps.lengths[0], steps.lengths[1]])
    W = np.concatenate([steps.widths[0], steps.widths[1]])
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


def render(out: Path, cfg, obst) -> dict:
    """Offscreen frames of the obstacle case whose task-space swing rises most (rows: unconstrained,
    joint-space points, task-space FK) as ``fig7_step_over_ball.png``; ``{"skipped": reason}``
    without offscreen GL."""
    from skillgeo.robots.nao import generate as gen
    from skillgeo.robots.nao import plots

    sole, sole_a, sole_b = obst.sole, obst.sole_joint, obst.sole_task
    k = int(np.argmax(sole_b[:, :, 2].max(1) - sole[:, :, 2].max(1)))
    sup0 = gen.default_support_xy(0)
    off = np.array([sup0[0], sup0[1], 0.0])
    n = cfg.n_swing
    rows = {"unconstrained": np.asarray(obst.base.qpos)[k, :n],
            "joint-space points (paper)": np.asarray(obst.steps["joint"].qpos)[k, :n],
            "task space via FK": np.asarray(obst.steps["task"].qpos)[k, :n]}
    soles = {lab: sp[k] + off for lab, sp in zip(rows, (sole, sole_a, sole_b))}
    r = plots.render_step_over_ball(out / "fig7_step_over_ball.png", rows, ball=obst.ball_world[k], soles=soles,
                                    n_frames=cfg.render_frames)
    return {"case": k, **r}
