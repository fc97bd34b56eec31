"""Run an experiment into its own folder; an interrupted run resumes.

The runner owns what every experiment shares: float64 (each registry entry says whether
it runs under ``jax_enable_x64``), the `RunContext` (seed, folder, progress, logger, stage
checkpoints), JSON encoding (`to_json`) and writing ``metrics.json``.

Layout of a finished run folder::

    runs/<name>-<YYYYmmdd-HHMMSS>/
        config.yaml     the resolved config
        metrics.json    the experiment's metrics
        *.png           figures
        model*.npz      learnt models
        DONE            written last

The experiment writes into the hidden sibling ``.<folder>.partial/`` (`skillgeo.experiments.folders`:
one per output folder, locked by the running process), which is renamed to the final folder when
everything succeeded.  An interrupted run (Ctrl-C, SIGTERM, SIGKILL, a crash) leaves it with the
checkpoints of its finished stages (`RunContext.stage`): running the same config into the same
folder again continues from the last finished stage, with the same numbers.  A second run into a
folder that a live run holds, a different config into a folder holding a run (finished or not), or
a finished folder whose metrics or config are damaged are refused (`RunExists`, `RunLocked`); the
same config into a finished folder returns its metrics.  SIGTERM is raised as
`skillgeo.errors.Terminated` (a KeyboardInterrupt) while a run is in progress.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import jax

from skillgeo.errors import UserError, clear_terminated, note_log_folder, raise_if_terminated, terminate
from skillgeo.experiments.config import ExperimentConfig, config_to_dict, parse_config
from skillgeo.experiments.context import (
    STAGES,
    RunContext,
    to_json,
    write_json_atomic,
    write_text_atomic,
)
from skillgeo.experiments.folders import (
    RunExists,
    RunLock,
    RunLocked,
    check_work_config,
    finished_metrics,
    remove_old_partials,
    work_folder,
)
from skillgeo.experiments.registry import EXPERIMENTS

__all__ = ["run", "RunExists", "RunLocked", "to_json", "write_json_atomic", "summary", "sigterm_raises"]


@contextlib.contextmanager
def sigterm_raises():
    """While inside: SIGTERM raises `Terminated` where the main thread runs (cleanup runs as for Ctrl-C)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        terminate(signum)

    clear_terminated()
    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
        raise_if_terminated()  # a SIGTERM whose exception was swallowed (e.g. inside a gc callback)
    finally:
        signal.signal(signal.SIGTERM, old)
        clear_terminated()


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
    """Run an experiment, or resume its interrupted run in ``out``; returns its metrics.

    Args:
      config: an `ExperimentConfig` or a config mapping (validated here).
      out: the run folder (default: `runs_dir/<name>-<timestamp>`).
      progress: show progress bars and log lines.

    The experiment's metrics are returned as written to metrics.json (JSON types).  Raises
    `UserError` (`RunExists`, `RunLocked`) before any work when ``out`` cannot take this run.
    Any exception from the experiment leaves the work folder for a resume; the folder is recorded
    on the exception (`skillgeo.errors.log_folder`).
    """
    cfg = config if isinstance(config, ExperimentConfig) else parse_config(config)
    resolved = config_to_dict(cfg)
    out = Path(out) if out is not None else Path(runs_dir) / f"{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(os.path.abspath(out))  # "." or "runs/x/" name their folder
    done = finished_metrics(out, resolved)
    if done is not None:
        print(f"{out} already holds a finished run of this config; returning its metrics")
        return done
    work = work_folder(out)
    try:
        work.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {out}: cannot create the run folder ({e.strerror or e})") from None
    remove_old_partials(out)
    lock = RunLock(work, out).acquire()
    try:
        done = finished_metrics(out, resolved)  # finished by a run that held the lock before us
        if done is not None:
            shutil.rmtree(work, ignore_errors=True)
            return done
        resumed = check_work_config(work, resolved)
        if resumed:
            stages = sorted(p.name[:-5] for p in (work / STAGES).glob("*.done"))
            print(f"resuming the unfinished run in {work} (finished stages: {', '.join(stages) or 'none'})")
        metrics = _finished_in(work) if resumed else None  # killed between DONE and the rename
        if metrics is None:
            with sigterm_raises():
                metrics = _run_in(cfg, work, progress)
            write_text_atomic(work / "DONE", time.strftime("%Y-%m-%dT%H:%M:%S\n"))
        if out.exists():
            out.rmdir()  # empty folder named by --out
        os.replace(work, out)
        lock.path = out / lock.path.name
        shutil.rmtree(out / STAGES, ignore_errors=True)
        (out / "code.txt").unlink(missing_ok=True)
    except BaseException as e:
        note_log_folder(e, work if work.exists() else out)
        raise
    finally:
        lock.release()
    print(summary(cfg, metrics, out))
    return metrics


def _finished_in(work: Path) -> dict | None:
    """The metrics of a work folder whose run finished (DONE written), or None."""
    try:
        if (work / "DONE").exists():
            return json.loads((work / "metrics.json").read_text())
    except (OSError, ValueError):
        pass
    return None


def _run_in(cfg: ExperimentConfig, work: Path, progress: bool) -> dict:
    """The experiment into ``work``: its metrics (as read back from metrics.json)."""
    exp = EXPERIMENTS[cfg.experiment]
    ctx = RunContext(seed=cfg.seed, out=work, progress=progress, log=_logger(cfg.experiment, progress))
    t0 = time.perf_counter()
    with jax.enable_x64(exp.x64):
        metrics = exp.run(cfg.params, ctx)
    metrics = {"experiment": cfg.experiment, "wall_time_s": time.perf_counter() - t0, **metrics}
    text = to_json(metrics)
    write_text_atomic(work / "metrics.json", text)
    return json.loads(text)
