"""Figures of the Nao walking experiment: Fig. 4 (graphs), 5 (generated swings), 6 (obstacle avoidance),
outcome histograms, and the offscreen-rendered step past the obstacles (Fig. 7)."""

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
    # Fig. 6: the swing sole past the obstacles (top and side views of the first case)
    files.append(_fig6(out, obst))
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


def _fig6(out: Path, obst) -> str:
    """Top (x-y) and side (x-z) views of the swing-sole paths of the first case with its obstacles."""
    from matplotlib.patches import Circle, Rectangle

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    if obst.n == 0:  # no drawn step generated a certified swing: no case to draw (the metrics say why)
        for ax in axes:
            ax.text(0.5, 0.5, "no obstacle case\n(no drawn step generated)", ha="center", va="center",
                    transform=ax.transAxes)
            ax.set_axis_off()
        return _save(fig, out / "fig6_obstacle.png")
    k = 0
    lab = {"unconstrained": ("unconstrained", "r--"), "joint": ("joint-space points (Alg. 1) + lift", "g-"),
           "task": ("task space via FK", "b-")}
    for name, sp in (("unconstrained", obst.sole), ("joint", obst.sole_joint), ("task", obst.sole_task)):
        axes[0].plot(sp[k, :, 0], sp[k, :, 1], lab[name][1], lw=1.0, label=f"{lab[name][0]}: "
                     f"min leg clearance {1e3 * obst.clearance[name][k].min():.1f} mm")
        axes[1].plot(sp[k, :, 0], sp[k, :, 2], lab[name][1], lw=1.0)
    for c in obst.obstacles.capsules[k]:
        axes[0].add_patch(Circle((c[0], c[1]), c[6], color="r", alpha=0.4))
        axes[1].add_patch(Rectangle((c[0] - c[6], 0), 2 * c[6], c[5] + c[6], color="r", alpha=0.2))
    for bx in obst.obstacles.boxes[k]:
        axes[0].add_patch(Rectangle((bx[0] - bx[3], bx[1] - bx[4]), 2 * bx[3], 2 * bx[4], color="orange", alpha=0.4))
        axes[1].add_patch(Rectangle((bx[0] - bx[3], 0), 2 * bx[3], 2 * bx[5], color="orange", alpha=0.3))
    from skillgeo.robots.nao.constants import FOOT_HALF, FOOT_X
    for sp, ls in ((obst.sole[k, 0], "k:"), (obst.sole[k, -1], "k--")):
        x0, y0 = sp[0] + FOOT_X - FOOT_HALF[0], sp[1] - FOOT_HALF[1]
        axes[0].add_patch(Rectangle((x0, y0), 2 * FOOT_HALF[0], 2 * FOOT_HALF[1], fill=False, ls=ls[1:], ec="k"))
    axes[0].add_patch(Rectangle((FOOT_X - FOOT_HALF[0], -FOOT_HALF[1]), 2 * FOOT_HALF[0], 2 * FOOT_HALF[1], color="0.7",
                                alpha=0.5))
    axes[0].set(title="Fig. 6 top view (frame S; grey: support foot; dotted / dashed: swing start / goal)",
                xlabel="x (m)", ylabel="y (m)", aspect="equal")
    axes[0].legend(fontsize=7, loc="lower left")
    axes[1].set(title="side view: swing sole height", xlabel="x (m)", ylabel="z (m)")
    return _save(fig, out / "fig6_obstacle.png")


def render(out: Path, cfg, obst) -> dict:
    """Offscreen frames of the first obstacle case (rows: unconstrained, joint-space points, task space
    via FK) in the scene with the post and the box, the camera on the swing foot, as
    ``fig7_step_past_obstacles.png``; ``{"skipped": reason}`` without offscreen GL."""
    from skillgeo.robots.nao import generate as gen
    from skillgeo.robots.nao import scene
    from skillgeo.sim import render as rd

    if not obst.steps:  # the draw made no obstacle case (every drawn step refused): nothing to show
        return {"skipped": "no obstacle case"}
    k, n = 0, cfg.n_swing
    sup0 = gen.default_support_xy(0)
    off = np.array([sup0[0], sup0[1], 0.0])
    rows = {"unconstrained": np.asarray(obst.base.qpos)[k, :n],
            "joint-space points (Alg. 1) + lift": np.asarray(obst.steps["joint"].qpos)[k, :n],
            "task space via FK": np.asarray(obst.steps["task"].qpos)[k, :n]}
    soles = np.stack([sp[k] + off for sp in (obst.sole, obst.sole_joint, obst.sole_task)])
    idx = np.unique(np.linspace(0, n - 1, max(1, int(cfg.render_frames))).round().astype(int))
    q = np.stack([r[idx] for r in rows.values()])
    look = soles[0, n // 2] * np.array([1, 1, 0]) + np.array([0.0, 0.0, 0.03])
    cam = rd.side_camera(look, distance=0.42, azimuth=-30.0, elevation=-40.0)
    xml = scene.scene_xml(obst.capsules_world[k], obst.boxes_world[k])
    r = rd.render_strip(xml, q, out / "fig7_step_past_obstacles.png", labels=list(rows), markers=soles, camera=cam)
    return {"case": k, **r}
