"""Figures of the Nao stepping data (task-space swing-foot paths per leg, cf. the paper's Fig. 4 insets)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_swing_trajectories(datasets, path, use_fk: bool = True, title: str = "Nao swing-foot paths") -> Path:
    """Plot the swing-sole paths of each dataset (x-z side view and x-y top view); save a PNG.

    ``datasets``: a NaoDataset, or a dict ``{name: NaoDataset}`` (e.g. ``{"left": ..., "right": ...}``).
    With ``use_fk`` the paths come from the forward kinematics of the stored qpos (as in the
    paper); otherwise from the stored targets.
    """
    from skillgeo.robots.nao.data import NaoDataset

    if isinstance(datasets, NaoDataset):
        datasets = {"steps": datasets}
    if not isinstance(datasets, dict) or not all(isinstance(d, NaoDataset) for d in datasets.values()):
        raise ValueError("datasets: expected a NaoDataset or a dict of them")
    fig, axes = plt.subplots(2, len(datasets), figsize=(4.5 * len(datasets), 6), squeeze=False)
    for c, (name, ds) in enumerate(datasets.items()):
        if use_fk and ds.n_traj:
            from skillgeo.robots.nao.kinematics import forward_kinematics

            fk = forward_kinematics(ds.qpos.astype(np.float32))
            pts = np.where((ds.swing_leg == 0)[:, None, None], np.asarray(fk.l_sole_pos), np.asarray(fk.r_sole_pos))
        else:
            pts = ds.swing_target
        swing = ds.phase == 0
        for i in range(ds.n_traj):
            p = pts[i][swing[i]]
            axes[0, c].plot(p[:, 0] * 100, p[:, 2] * 100, "-", lw=0.8)
            axes[1, c].plot(p[:, 0] * 100, p[:, 1] * 100, "-", lw=0.8)
        axes[0, c].set(title=f"{name} ({ds.n_traj} trajectories)", xlabel="x [cm]", ylabel="z [cm]")
        axes[1, c].set(xlabel="x [cm]", ylabel="y [cm]")
        axes[1, c].set_aspect("equal", adjustable="datalim")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def render_step_over_ball(path, rows: dict, ball=None, soles: dict | None = None, n_frames: int = 5,
                          backends=None) -> dict:
    """Offscreen frames of swings over a ball as one PNG strip (a row per swing).

    ``rows``: label -> qpos ``[P, 33]`` of one swing (world); ``n_frames`` evenly spaced poses of each
    are drawn; ``ball``: ``[4]`` world centre + radius; ``soles``: label -> world sole path ``[P, 3]``
    drawn as dots.  Returns :func:`skillgeo.sim.render.render_strip`'s dict: the file written, or
    ``{"skipped": reason}`` where the machine has no offscreen GL (never raises for that).
    """
    from skillgeo.robots import nao
    from skillgeo.sim import render

    labels = list(rows)
    P = min(len(np.asarray(rows[k])) for k in labels)
    idx = np.unique(np.linspace(0, P - 1, max(1, int(n_frames))).round().astype(int))
    q = np.stack([np.asarray(rows[k], float)[idx] for k in labels])
    markers = None if soles is None else np.stack([np.asarray(soles[k], float) for k in labels])
    kw = {} if backends is None else {"backends": tuple(backends)}
    return render.render_strip(nao.model_xml(), q, path, labels=labels, ball=ball, markers=markers,
                               camera=render.side_camera(ball[:3] if ball is not None else q[0, 0, :3] * [1, 1, 0],
                                                         distance=0.55), **kw)


__all__ = ["plot_swing_trajectories", "render_step_over_ball"]
