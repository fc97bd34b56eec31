"""Saving and loading a `TangentModel` as a versioned .npz file.

Format (version 1): an uncompressed npz holding `format` ("skillgeo.TangentModel"),
`version` (1), the model arrays, its static fields and its diagnostics.  Files are
written atomically (temporary file `.tmp-<host>-<pid>-*.npz` in the same folder, then
rename) with the permissions the umask gives a new file; a save also removes temporary
files that killed saves left in that folder (those of dead processes on this host, and
unattributable ones older than `STALE_TMP_S`).  Optional keys (`OPTIONAL_DIAG`, added
within version 1) load as NaN when absent.  Models with non-finite parameters are refused
both ways (`save` and `load` raise ValueError).
"""

from __future__ import annotations

import json
import os
import re
import socket
import tempfile
import time
import zipfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from skillgeo.manifold.model import FitDiagnostics, TangentModel

__all__ = ["save", "load", "load_metadata", "FORMAT", "VERSION", "OPTIONAL_DIAG", "STALE_TMP_S"]

FORMAT = "skillgeo.TangentModel"
VERSION = 1
_ARRAYS = ("theta", "centres", "width", "samples", "edges", "support")
_FINITE = ("theta", "centres", "width", "samples", "support")  # parameters that must be finite
_DIAG = ("err_history", "restart_errors", "n_iter", "residual")
# diagnostics written since they were recorded; older version-1 files lack them: NaN, shaped like
# err_history [max_iter], like the features [f] (theta's first axis) or like restart_errors [restarts]
OPTIONAL_DIAG = ("objective_history", "centre_residuals", "heldout_history", "frame_condition",
                 "restart_frame_condition")
STALE_TMP_S = 3600.0  # a temporary file with no live owner we can identify is stale after this long
_TMP = re.compile(r"^\.tmp-(?:(?P<host>[A-Za-z0-9_.]+)-(?P<pid>\d+)-)?[A-Za-z0-9_]*\.npz$")


def _non_finite(arrays: dict) -> list[str]:
    """'name (k of n)' for each parameter array holding NaN/inf."""
    bad = []
    for k in _FINITE:
        a = np.asarray(arrays[k])
        if not np.issubdtype(a.dtype, np.number):
            bad.append(f"{k} (dtype {a.dtype})")
            continue
        k_bad = int(a.size - np.count_nonzero(np.isfinite(a)))
        if k_bad:
            bad.append(f"{k} ({k_bad} of {a.size})")
    return bad


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname())


def _umask() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # no os.getumask before Python 3.13: read by setting, then restore
    os.umask(mask)
    return mask


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. PermissionError: it exists, owned by someone else
        return True
    return True


def _clean_stale_tmp(folder: Path) -> None:
    """Remove temporary files of killed saves in `folder` (module docstring); never raises."""
    host, now = _host(), time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for e in entries:
        m = _TMP.match(e.name)
        if m is None or not e.is_file(follow_symlinks=False):
            continue
        try:
            if m.group("pid") is not None and m.group("host") == host:
                stale = int(m.group("pid")) != os.getpid() and not _pid_alive(int(m.group("pid")))
            else:
                stale = now - e.stat(follow_symlinks=False).st_mtime > STALE_TMP_S
            if stale:
                os.unlink(e.path)
        except OSError:
            pass


def save(path, model: TangentModel, metadata: dict | None = None) -> Path:
    """Write `model` to `path` (.npz is appended when missing); returns the path.

    metadata: an optional JSON-serialisable mapping stored beside the model (e.g. the robot file's
    hash, joints and task site of a learnt skill); read it back with `load_metadata`.
    Raises ValueError (naming `model`) when the model's parameters are not finite."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    data = {k: np.asarray(getattr(model, k)) for k in _ARRAYS}
    bad = _non_finite(data)
    if bad:
        raise ValueError(f"model: refusing to save a model with non-finite parameters: {', '.join(bad)}")
    data.update({f"diag_{k}": np.asarray(getattr(model.diagnostics, k)) for k in (*_DIAG, *OPTIONAL_DIAG)})
    data["has_pred"] = np.asarray(model.pred is not None)
    if model.pred is not None:
        data["pred"] = np.asarray(model.pred)
    data["normalized"] = np.asarray(model.normalized)
    data["max_hops"] = np.asarray(model.max_hops)
    data["format"] = np.asarray(FORMAT)
    data["version"] = np.asarray(VERSION)
    if metadata is not None:
        try:
            data["metadata"] = np.asarray(json.dumps(dict(metadata), sort_keys=True))
        except (TypeError, ValueError) as e:
            raise ValueError(f"metadata: expected a JSON-serialisable mapping ({e})") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    _clean_stale_tmp(path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".tmp-{_host()}-{os.getpid()}-", suffix=".npz")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; a saved model gets the umask's mode
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _resolve(path: Path) -> Path:
    """`path`, or `path` + ".npz" when only that exists (what `save(path)` wrote)."""
    if not path.exists() and path.suffix != ".npz":
        alt = path.with_name(path.name + ".npz")
        if alt.exists():
            return alt
    return path


def load_metadata(path) -> dict:
    """The metadata mapping `save(path, model, metadata)` stored ({} when none); ValueError naming
    the file when it is not a readable skillgeo model file."""
    path = _resolve(Path(path))
    load(path)  # the same checks as the model itself
    with np.load(path, allow_pickle=False) as z:
        if "metadata" not in z.files:
            return {}
        try:
            return json.loads(str(z["metadata"].item()))
        except ValueError as e:
            raise ValueError(f"{path}: corrupt model metadata ({e})") from None


def load(path) -> TangentModel:
    """Read a model written by `save` (`load("m")` reads m.npz when m does not exist).

    A corrupt, foreign or newer file, or one with non-finite parameters, raises ValueError
    naming the file; a missing one FileNotFoundError."""
    path = _resolve(Path(path))
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not a skillgeo model file") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise ValueError(f"{path}: not a readable skillgeo model file ({e})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: not a skillgeo model file (a single .npy array, expected the .npz "
                         f"archive that skillgeo.save writes)")
    try:
        with z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise ValueError(f"{path}: not a readable skillgeo model file ({e})") from None
    fmt = str(data.get("format", ""))
    if fmt != FORMAT:
        raise ValueError(f"{path}: not a skillgeo model file (format {fmt!r}, expected {FORMAT!r})")
    if "version" not in data:
        raise ValueError(f"{path}: corrupt model file, missing 'version'")
    raw = data["version"]
    try:
        version = int(str(raw.item())) if raw.ndim == 0 else None
    except ValueError:
        version = None
    if version is None:
        raise ValueError(f"{path}: invalid model file version {raw!r} (expected the integer {VERSION})")
    if version != VERSION:
        raise ValueError(f"{path}: model file version {version}, this skillgeo reads version {VERSION}")
    missing = [k for k in (*_ARRAYS, *(f"diag_{k}" for k in _DIAG), "normalized", "max_hops") if k not in data]
    if missing:
        raise ValueError(f"{path}: corrupt model file, missing {missing}")
    has_pred = bool(data.get("has_pred", False))
    if has_pred and "pred" not in data:
        raise ValueError(f"{path}: corrupt model file, missing 'pred'")
    theta = data["theta"]
    if theta.ndim != 3 or data["centres"].ndim != 2 or data["centres"].shape[1] != theta.shape[1]:
        raise ValueError(f"{path}: corrupt model file, inconsistent shapes")
    bad = _non_finite(data)
    if bad:
        raise ValueError(f"{path}: model has non-finite parameters: {', '.join(bad)}")
    diag = {k: jnp.asarray(data[f"diag_{k}"]) for k in _DIAG}
    for k in OPTIONAL_DIAG:
        key = f"diag_{k}"
        like = {"centre_residuals": data["theta"][:, 0, 0], "frame_condition": data["theta"][:, 0, 0],
                "restart_frame_condition": diag["restart_errors"]}.get(k, diag["err_history"])
        diag[k] = jnp.asarray(data[key]) if key in data else jnp.full(np.shape(like), jnp.nan, diag["err_history"].dtype)
    diag = FitDiagnostics(**diag)
    return TangentModel(
        theta=jnp.asarray(theta),
        centres=jnp.asarray(data["centres"]),
        width=jnp.asarray(data["width"]),
        samples=jnp.asarray(data["samples"]),
        edges=jnp.asarray(data["edges"]),
        pred=jnp.asarray(data["pred"]) if has_pred else None,
        support=jnp.asarray(data["support"]),
        diagnostics=diag,
        normalized=bool(data["normalized"]),
        max_hops=int(data["max_hops"]),
    )
