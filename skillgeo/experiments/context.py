"""What the runner hands an experiment besides its config section: `RunContext`, with its
stage checkpoints (`RunContext.stage`), and the JSON encoding of results (`to_json`).

A stage is a named step of an experiment whose result is written to the run's work folder
when it finishes and read back instead of recomputed when an interrupted run resumes::

    X = ctx.stage("data", lambda: make_data(cfg), *ARRAYS)           # dict of arrays <-> arrays.npz
    m = ctx.stage("fit", lambda: fit(X), save=lambda d, m: sg.save(ctx.out / "model.npz", m),
                  load=lambda d: sg.load(ctx.out / "model.npz"))    # a deliverable in the run folder
    cv = ctx.stage("cv", lambda: {"score": 0.1})                     # JSON (the default)

Layout under ``ctx.out``: ``stages/<name>/`` (what ``save(folder, value)`` wrote: a stage folder
is written as ``stages/.<name>.tmp/`` and renamed, so it is whole or absent) and
``stages/<name>.done`` (JSON: seconds, finish time; written last, atomically).  A stage whose
marker exists is loaded with ``load(folder)``; one that is computed removes the markers of every
stage not yet reached in this run (their inputs may change).  The value a stage returns is always
the one read back (``load(save(compute()))``), so a fresh and a resumed run see the same values.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import re
import shutil
import time
from pathlib import Path
from typing import Callable, TypeVar

import jax
import numpy as np

from skillgeo.errors import raise_if_terminated
from skillgeo.experiments.progress import bar

__all__ = ["RunContext", "STAGES", "JSON", "ARRAYS", "PICKLE", "to_json", "write_json_atomic", "write_text_atomic"]

T = TypeVar("T")
STAGES = "stages"  # the checkpoint folder inside the run's work folder
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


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


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in its folder (never a half-written file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json_atomic(path: Path, obj) -> None:
    """Write `to_json(obj)` to ``path`` atomically (`write_text_atomic`)."""
    write_text_atomic(path, to_json(obj))


def _save_json(folder: Path, value) -> None:
    write_json_atomic(folder / "value.json", value)


def _load_json(folder: Path):
    return json.loads((folder / "value.json").read_text())


def _save_arrays(folder: Path, value: dict) -> None:
    np.savez(folder / "arrays.npz", **{k: np.asarray(v) for k, v in value.items()})


def _load_arrays(folder: Path) -> dict:
    with np.load(folder / "arrays.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _save_pickle(folder: Path, value) -> None:
    with open(folder / "value.pkl", "wb") as fh:
        pickle.dump(value, fh, protocol=pickle.HIGHEST_PROTOCOL)


def _load_pickle(folder: Path):
    with open(folder / "value.pkl", "rb") as fh:  # our own run folder's file
        return pickle.load(fh)


# (save, load) pairs for `RunContext.stage`: ``ctx.stage(name, compute, *ARRAYS)``
JSON = (_save_json, _load_json)  # JSON-friendly values (the default); tuples come back as lists
ARRAYS = (_save_arrays, _load_arrays)  # a flat dict of arrays (numpy on load)
PICKLE = (_save_pickle, _load_pickle)  # anything picklable (records of arrays)


def _quiet(msg: str) -> None:
    pass


@dataclasses.dataclass(frozen=True)
class RunContext:
    """The run's seed, output folder, progress switch, logger and stage checkpoints.

    ``seed``: all randomness of the run derives from it (``key`` is ``jax.random.key(seed)``).
    ``out``: the folder the experiment writes its figures and files into (the runner writes
    ``config.yaml`` and ``metrics.json``).  ``progress``: show progress bars (``bar``).
    ``log(msg)``: one line of progress text (silent by default).  ``stage``: a checkpointed step
    (module docstring).
    """

    seed: int
    out: Path
    progress: bool = True
    log: Callable[[str], None] = _quiet
    _reached: list = dataclasses.field(default_factory=list, repr=False, compare=False)

    @property
    def key(self) -> jax.Array:
        return jax.random.key(self.seed)

    def bar(self, total: int, desc: str):
        """A progress bar context (``update(n)``, ``set_postfix_str(s)``), inert without ``progress``."""
        return bar(total, desc, disable=not self.progress)

    def stage(self, name: str, compute: Callable[[], T], save: Callable[[Path, T], None] | None = None,
              load: Callable[[Path], T] | None = None) -> T:
        """The result of stage ``name``: read back from its checkpoint if a previous (interrupted)
        run of this config finished it, else ``compute()``, saved by ``save(folder, value)`` and
        read back by ``load(folder)`` (both default to JSON: `JSON`).  Names are unique per run."""
        if not _NAME.match(name) or name in self._reached:
            raise ValueError(f"stage: {name!r} is not a new stage name (letters, digits, _ . -) of this run")
        if (save is None) != (load is None):
            raise ValueError(f"stage {name}: pass both save and load, or neither (JSON)")
        save, load = (save, load) if save is not None else JSON
        raise_if_terminated()  # a SIGTERM whose exception was swallowed stops the run here
        root = self.out / STAGES
        folder, marker = root / name, root / f"{name}.done"
        self._reached.append(name)
        if marker.exists() and folder.is_dir():
            try:
                value = load(folder)
            except Exception as e:  # a damaged checkpoint: compute it again
                self.log(f"stage {name}: checkpoint unreadable ({type(e).__name__}: {e}); recomputing")
            else:
                self.log(f"stage {name}: resumed from {marker}")
                return value
        marker.unlink(missing_ok=True)
        self._forget_unreached(root)
        t0 = time.perf_counter()
        value = compute()
        tmp = root / f".{name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        save(tmp, value)
        shutil.rmtree(folder, ignore_errors=True)
        os.replace(tmp, folder)
        write_json_atomic(marker, {"stage": name, "seconds": time.perf_counter() - t0,
                                   "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
        self.log(f"stage {name}: done in {time.perf_counter() - t0:.1f} s")
        return load(folder)

    def _forget_unreached(self, root: Path) -> None:
        """Remove the checkpoints of stages not reached in this run (they depend on what follows)."""
        if not root.is_dir():
            return
        for marker in root.glob("*.done"):
            name = marker.name[: -len(".done")]
            if name not in self._reached:
                marker.unlink(missing_ok=True)
                shutil.rmtree(root / name, ignore_errors=True)
        for p in root.iterdir():
            name = p.name
            if p.is_dir() and name not in self._reached and not (root / f"{name}.done").exists():
                shutil.rmtree(p, ignore_errors=True)
