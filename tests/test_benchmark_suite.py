"""Cheap checks of the benchmark suite's pieces (benchmarks/run.py runs for minutes; not here)."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import run  # noqa: E402
from benchmarks.bench_core import CompileMeter, measure  # noqa: E402


def test_sines_manifold_is_a_curved_d_manifold():
    X = run.sines_manifold(3000, 12, 4)
    assert X.shape == (3000, 12) and np.all(np.isfinite(X))
    # locally 4-dimensional: small neighbourhoods have a gap after the 4th principal direction ...
    gaps = []
    for i in range(0, 3000, 300):
        nn = np.argsort(np.sum((X - X[i]) ** 2, 1))[:15]
        s = np.linalg.svd(X[nn] - X[nn].mean(0), compute_uv=False)
        gaps.append(s[3] / s[4])
    assert np.median(gaps) > 2.0
    # ... but curved: globally it spans more than 4 directions
    s = np.linalg.svd(X - X.mean(0), compute_uv=False)
    assert s[4] > 0.2 * s[3]


def test_compile_meter_counts_one_compile_then_none():
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + x.sum())
    r = measure(lambda: f(jnp.arange(7.0)), reps=2)
    assert r["n_compiles"] >= 1 and r["compile_s"] > 0
    with CompileMeter() as cm:
        jax.block_until_ready(f(jnp.arange(7.0)))
    assert cm.n_compiles == 0


def test_names_and_estimates():
    assert run.gpu_slug("NVIDIA H100 80GB HBM3") == "h100"
    assert run.gpu_slug("NVIDIA H200") == "h200"
    e = run.fit_memory_estimate(500, 12, 4, 20, 2573, 8, 4)
    assert e["edges_padded"] == 3072 and e["total_bytes"] > e["inputs_bytes"] > 0


def test_nao_mjx_summary_has_the_issue_keys():
    """The committed GPU run's metrics summarise to the keys #6 asks for, with the ratios recomputed."""
    import json

    from benchmarks.nao_mjx_summary import summary

    root = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
    m = json.loads((root / "nao_walk_gpu_h100" / "metrics.json").read_text())
    s = summary(m, device_kind="test GPU")
    for k in ("n_steps", "stable_fraction", "median_foot_error_m", "max_step_length_m", "steps_per_s", "device"):
        assert k in s, k
    assert s["device"] == "test GPU" and s["n_steps"] == m["mjx"]["n_random_steps"]
    ratio = m["cpu_agreement"]["cpu_s_per_rollout"] / m["cpu_agreement"]["mjx_s_per_rollout_batched"]
    assert abs(s["speedup_vs_cpu_serial"] - ratio) < 1e-9 * ratio
    committed = json.loads((root / "nao_mjx_gpu.json").read_text())
    assert committed["n_steps"] == s["n_steps"] and committed["stable_fraction"] == s["stable_fraction"]
