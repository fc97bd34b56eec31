"""Run an experiment into its own folder, atomically.

The runner owns what every experiment shares: float64 (each registry entry says whether
it runs under ``jax_enable_x64``), the `RunContext` (seed, folder, progress, logger), JSON
encoding (`to_json`) and writing ``metrics.json``.

Layout of a finished run folder::

    runs/<name>-<YYYYmmdd-HHMMSS>/
        config.yaml     the resolved config
        metrics.json    the experiment's metrics
        *.png           figures
        model*.npz      learnt models
        DONE            written last

The experiment writes into a hidden sibling `.<folder>.partial-<pid>/`, which is
renamed to the final folder only when everything succeeded; an interrupted run
leaves no half-written run folder.  Running into an existing finished folder
with the same resolved config returns its metrics (resume); with a different
config it refuses.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import jax
import numpy as np
import yaml

from skillgeo.experiments.config import ExperimentConfig, config_to_dict, parse_config
from skillgeo.experiments.context import RunContext
from skillgeo.experiments.registry import EXPERIMENTS

__all__ = ["run", "RunExists", "to_json", "write_json_atomic", "summary"]


class RunExists(RuntimeError):
    """The output folder holds a run with a different config."""


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (np.ndarray, jax.Array)):
        return np.asarray(o).tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"metrics: not JSON serialisable: {type(o).__name__}")


def to_json(obj) -> str:
    """``obj`` as indented JSON with sorted keys; numpy/JAX scalars and arrays as numbers and lists."""
    return json.dumps(obj, indent=2, sort_keys=True, default=_json_default)


def write_json_atomic(path: Path, obj) -> None:
    """Write `to_json(obj)` to ``path`` through a temporary file (never a half-written file)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(to_json(obj))
    os.replace(tmp, path)


def _logger(name: str, on: bool):
    """``log(msg)`` printing ``[name  elapsed s] msg`` when ``on``."""
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        if on:
            print(f"[{name} {time.perf_counter() - t0:7.1f}s] {msg}", flush=True)

    return log


def summary(cfg: ExperimentConfig, metrics: dict, out: Path) -> str:
    """A one-screen text summary of the metrics' top-level numbers."""
    lines = [f"skillgeo run '{cfg.name}' ({cfg.experiment}, seed {cfg.seed}) -> {out}"]

    def walk(d, prefix, depth):
        for k, v in d.items():
            if isinstance(v, dict) and depth < 2:
                walk(v, f"{prefix}{k}.", depth + 1)
            elif isinstance(v, (int, float, bool, str)) and not isinstance(v, str) or isinstance(v, str) and len(v) < 40:
                if isinstance(v, float):
                    v = f"{v:.4g}"
                lines.append(f"  {prefix}{k:<{max(1, 44 - len(prefix))}} {v}")

    walk(metrics, "", 0)
    if len(lines) > 45:
        lines = lines[:44] + [f"  ... ({len(lines) - 44} more in metrics.json)"]
    return "\n".join(lines)


def run(config, out: str | os.PathLike | None = None, *, runs_dir: str | os.PathLike = "runs", progress: bool = True) -> dict:
    """Run an experiment; returns its metrics.

    Args:
      config: an `ExperimentConfig` or a config mapping (validated here).
      out: the run folder (default: `runs_dir/<name>-<timestamp>`).
      progress: show progress bars and log lines.

    The experiment's metrics are returned as written to metrics.json (JSON types).
    """
    cfg = config if isinstance(config, ExperimentConfig) else parse_config(config)
    resolved = config_to_dict(cfg)
    out = Path(out) if out is not None else Path(runs_dir) / f"{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists():
        old_cfg = out / "config.yaml"
        if (out / "DONE").exists() and old_cfg.exists() and yaml.safe_load(old_cfg.read_text()) == resolved:
            print(f"{out} already holds a finished run of this config; returning its metrics")
            return json.loads((out / "metrics.json").read_text())
        if any(out.iterdir()):
            raise RunExists(f"{out} exists and holds a different or unfinished run; choose another --out")
    out.parent.mkdir(parents=True, exist_ok=True)
    work = out.parent / f".{out.name}.partial-{os.getpid()}"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    try:
        (work / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
        exp = EXPERIMENTS[cfg.experiment]
        ctx = RunContext(seed=cfg.seed, out=work, progress=progress, log=_logger(cfg.experiment, progress))
        t0 = time.perf_counter()
        with jax.enable_x64(exp.x64):
            metrics = exp.run(cfg.params, ctx)
        metrics = {"experiment": cfg.experiment, "wall_time_s": time.perf_counter() - t0, **metrics}
        write_json_atomic(work / "metrics.json", metrics)
        metrics = json.loads((work / "metrics.json").read_text())
        (work / "DONE").write_text(time.strftime("%Y-%m-%dT%H:%M:%S\n"))
        if out.exists():
            out.rmdir()  # empty folder named by --out
        os.replace(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    print(summary(cfg, metrics, out))
    return metrics
