"""jax's persistent compilation cache for the command line: a second `skillgeo plan` reads its programs from disk.

Every `skillgeo` command is a fresh process, and most of a small command's time is XLA compiling the
same programs again (`skillgeo plan` on the 7-DoF arm example: ~50 s each time on 2 CPU cores).
`use_compilation_cache` points jax's persistent cache (`jax_compilation_cache_dir`) at a directory,
by default ``$SKILLGEO_CACHE_DIR``, else ``$XDG_CACHE_HOME/skillgeo/jax`` (``~/.cache/skillgeo/jax``).
``SKILLGEO_CACHE_DIR=""`` switches it off; a cache directory the user already gave jax (the
``JAX_COMPILATION_CACHE_DIR`` variable or `jax.config`) is left as it is.  A cached program is the
compiled executable itself, so results do not change; jax keys it by the program, the jax and XLA
versions, the backend and its flags.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

__all__ = ["ENV_VAR", "MIN_COMPILE_S", "MAX_BYTES", "default_cache_dir", "use_compilation_cache"]

ENV_VAR = "SKILLGEO_CACHE_DIR"
# programs that took longer to compile are written (at jax's default, 1 s, the second plan took 17-23 s; here 16-18 s)
MIN_COMPILE_S = 0.1
MAX_BYTES = 2 * 1024**3  # jax deletes the least recently used entries past this (the 7-DoF plan writes ~1.5 MB)


def default_cache_dir() -> Path | None:
    """The cache directory the command line uses (module docstring); None when switched off."""
    if ENV_VAR in os.environ:
        value = os.environ[ENV_VAR].strip()
        return Path(value).expanduser() if value else None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "skillgeo" / "jax"


def use_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Point jax's persistent compilation cache at ``path`` (default `default_cache_dir`) unless one is
    configured already; returns the directory in use (None: off)."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    target = Path(path).expanduser() if path is not None else default_cache_dir()
    if target is None:
        return None
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:  # an unwritable location: run without the cache rather than fail the command
        return None
    jax.config.update("jax_compilation_cache_dir", str(target))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    try:  # jax's LRU eviction needs filelock (a dependency); without it a size bound switches the cache off
        importlib.import_module("filelock")
    except ImportError:
        return target
    jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    return target
