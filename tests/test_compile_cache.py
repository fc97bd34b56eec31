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
