"""The Nao training-data experiment (paper section IV-A) for the runner.

Generates the walking-step datasets of both legs by the paper's redundancy
resolution (`skillgeo.robots.nao.data.generate`), saves them as versioned .npz
files (`nao_left.npz`, `nao_right.npz`), the swing-foot figure (Fig. 4 insets)
and the per-pose accuracy table in the metrics.
"""

from __future__ import annotations

import dataclasses

from skillgeo.robots.nao.data import NaoDataConfig

__all__ = ["NaoDataExperiment", "run"]

# The section's fields are NaoDataConfig's; the run's seed replaces its own.
NaoDataExperiment = NaoDataConfig


def run(cfg: NaoDataConfig, ctx) -> dict:
    """Generate, save and plot the datasets into ``ctx.out``; returns the metrics."""
    from skillgeo.robots.nao import data, plots

    cfg = dataclasses.replace(cfg, seed=ctx.seed)
    datasets, metrics = data.generate(cfg, progress=ctx.progress)
    files = {}
    for leg, ds in datasets.items():
        files[leg] = data.save_dataset(ctx.out / f"nao_{leg}.npz", ds).name
    plots.plot_swing_trajectories(datasets, ctx.out / "fig4_swing_paths.png")
    return {"files": files, **metrics}
