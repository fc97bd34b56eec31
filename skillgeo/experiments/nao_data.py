"""The Nao training-data experiment (paper section IV-A) for the runner.

Generates the walking-step datasets of both legs by the paper's redundancy
resolution (`skillgeo.robots.nao.data.generate`), saves them as versioned .npz
files (`nao_left.npz`, `nao_right.npz`), the swing-foot figure (Fig. 4 insets)
and the per-pose accuracy table in the metrics.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from skillgeo.robots.nao.data import NaoDataConfig

__all__ = ["NaoDataExperiment", "run_nao_data"]

# The section's fields are NaoDataConfig's; the top-level seed replaces its own.
NaoDataExperiment = NaoDataConfig


def run_nao_data(cfg: NaoDataConfig, seed: int, out: Path, progress: bool = True) -> dict:
    from skillgeo.robots.nao import data, plots

    cfg = dataclasses.replace(cfg, seed=seed)
    datasets, metrics = data.generate(cfg, progress=progress)
    files = {}
    for leg, ds in datasets.items():
        files[leg] = data.save_dataset(out / f"nao_{leg}.npz", ds).name
    plots.plot_swing_trajectories(datasets, out / "fig4_swing_paths.png")
    return {"files": files, **metrics}
