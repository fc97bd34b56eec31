"""A second process with the same persistent compilation cache directory compiles nothing.

Two fresh subprocesses (``benchmarks/cache_probe.py``: fit a tiny sphere-cap model, one small
geodesic) share ``tmp_path`` as jax's cache directory, with the size and compile-time thresholds at 0
so that every program is written.  Counted from jax's monitoring events, not from timings: the first
process misses the cache for every program it compiles, the second reads each of them from it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmarks package (also under plain `pytest`)
from benchmarks.cache_probe import two_processes  # noqa: E402


@pytest.mark.timeout(120)
def test_second_process_reads_every_program_from_cache(tmp_path):
    r = two_processes(tmp_path / "jax_cache")
    first, second = r["first"], r["second"]
    # (a program whose HLO a process compiles twice, e.g. an eager op under two precision contexts,
    # is a hit the second time even in the first process)
    assert first["cache_misses"] > 0, first
    assert second["cache_misses"] == 0, second
    assert second["cache_hits"] == first["n_compiles"], r
    assert second["length"] == first["length"]  # same programs, same result


# the settings after `use_compilation_cache`, then one program written (threshold 0 for it): the number of
# entries in the directory (a cache that jax switched off, e.g. for a missing dependency, writes none)
_PROBE = ("import jax, json, pathlib; from skillgeo.compile_cache import use_compilation_cache; d = use_compilation_cache(); "
          "s = [jax.config.jax_persistent_cache_min_compile_time_secs, jax.config.jax_compilation_cache_max_size]; "
          "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0); jax.jit(lambda x: 3 * x + 1)(2.0); "
          "n = len(list(pathlib.Path(d).glob('*-cache'))) if d else 0; "
          "print(json.dumps([None if d is None else str(d), jax.config.jax_compilation_cache_dir, *s, n]))")


def _probe(env_changes: dict) -> list:
    import json
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("SKILLGEO_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR")}
    env.update(env_changes)
    r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_command_line_cache_location_and_switches(tmp_path):
    """What `skillgeo` (cli.main) sets up: the XDG default, SKILLGEO_CACHE_DIR, "" for off, and a cache the
    user gave jax left alone (each in a fresh process, as a command runs)."""
    from skillgeo.compile_cache import MAX_BYTES, MIN_COMPILE_S

    xdg = tmp_path / "xdg"
    assert _probe({"XDG_CACHE_HOME": str(xdg)}) == [str(xdg / "skillgeo" / "jax"), str(xdg / "skillgeo" / "jax"),
                                                    MIN_COMPILE_S, MAX_BYTES, 1]  # and the program was written
    mine = tmp_path / "mine"
    assert _probe({"SKILLGEO_CACHE_DIR": str(mine)})[:2] == [str(mine), str(mine)]
    off = _probe({"SKILLGEO_CACHE_DIR": "", "XDG_CACHE_HOME": str(xdg)})
    assert off[0] is None and not off[1]
    # without filelock (jax's LRU eviction needs it, and a size bound would switch the cache off): unbounded
    block = tmp_path / "block"
    block.mkdir()
    (block / "sitecustomize.py").write_text(
        "import sys\nclass B:\n    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'filelock':\n            raise ImportError(name)\nsys.meta_path.insert(0, B())\n")
    assert _probe({"SKILLGEO_CACHE_DIR": str(tmp_path / "nolock"), "PYTHONPATH": str(block)})[3:] == [-1, 1]
    users = tmp_path / "users"
    kept = _probe({"JAX_COMPILATION_CACHE_DIR": str(users), "SKILLGEO_CACHE_DIR": str(mine)})
    assert kept[:2] == [str(users), str(users)] and kept[2:4] == [1.0, -1]  # jax's own settings, untouched


def test_every_command_sets_up_the_cache(monkeypatch, tmp_path):
    import skillgeo.compile_cache as cc
    from skillgeo.cli import main

    calls = []
    monkeypatch.setattr(cc, "use_compilation_cache", lambda *a: calls.append(a))
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2  # a config error, after the set-up
    assert calls == [()]
