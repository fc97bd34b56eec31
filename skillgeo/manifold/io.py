"""Saving and loading a `TangentModel` as a versioned .npz file.

Format (version 1): an uncompressed npz holding `format` ("skillgeo.TangentModel"),
`version` (1), the model arrays, its static fields and its diagnostics.  Files are
written atomically (temporary file in the same folder, then rename).
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from skillgeo.manifold.model import FitDiagnostics, TangentModel

__all__ = ["save", "load", "FORMAT", "VERSION"]

FORMAT = "skillgeo.TangentModel"
VERSION = 1
_ARRAYS = ("theta", "centres", "width", "samples", "edges", "support")
_DIAG = ("err_history", "restart_errors", "n_iter", "residual")


def save(path, model: TangentModel) -> Path:
    """Write `model` to `path` (.npz is appended when missing); returns the path."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    data = {k: np.asarray(getattr(model, k)) for k in _ARRAYS}
    data.update({f"diag_{k}": np.asarray(getattr(model.diagnostics, k)) for k in _DIAG})
    data["has_pred"] = np.asarray(model.pred is not None)
    if model.pred is not None:
        data["pred"] = np.asarray(model.pred)
    data["normalized"] = np.asarray(model.normalized)
    data["max_hops"] = np.asarray(model.max_hops)
    data["format"] = np.asarray(FORMAT)
    data["version"] = np.asarray(VERSION)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load(path) -> TangentModel:
    """Read a model written by `save`; a corrupt, foreign or newer file raises ValueError."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise ValueError(f"{path}: not a readable skillgeo model file ({e})") from None
    fmt = str(data.get("format", ""))
    if fmt != FORMAT:
        raise ValueError(f"{path}: not a skillgeo model file (format {fmt!r}, expected {FORMAT!r})")
    version = int(data.get("version", -1))
    if version != VERSION:
        raise ValueError(f"{path}: model file version {version}, this skillgeo reads version {VERSION}")
    missing = [k for k in (*_ARRAYS, *(f"diag_{k}" for k in _DIAG), "normalized", "max_hops") if k not in data]
    if missing:
        raise ValueError(f"{path}: corrupt model file, missing {missing}")
    has_pred = bool(data.get("has_pred", False))
    if has_pred and "pred" not in data:
        raise ValueError(f"{path}: corrupt model file, missing 'pred'")
    diag = FitDiagnostics(**{k: jnp.asarray(data[f"diag_{k}"]) for k in _DIAG})
    theta = data["theta"]
    if theta.ndim != 3 or data["centres"].ndim != 2 or data["centres"].shape[1] != theta.shape[1]:
        raise ValueError(f"{path}: corrupt model file, inconsistent shapes")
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
