"""One fresh process: fit a tiny model and run a small geodesic with jax's persistent compilation
cache in ``--cache-dir``; print one ``CACHE_PROBE {json}`` line with what was compiled.

    python -m benchmarks.cache_probe --cache-dir /tmp/jc

Run it twice with the same directory: the second process should read every program from the cache
(``cache_misses == 0``, ``cache_hits`` = the first process's misses).  Entries are written however
small or quick to compile (both thresholds set to 0).  Used by ``tests/test_compile_cache.py`` and by
the suite (``python -m benchmarks.run``, section ``compile_cache``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache-dir", required=True)
    ap.add_argument("--n-points", type=int, default=8)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    import jax

    jax.config.update("jax_compilation_cache_dir", a.cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    import numpy as np

    sys.path.insert(0, str(ROOT))
    import skillgeo as sg
    from benchmarks.bench_core import CompileMeter, sample_cap

    X = sample_cap(np.random.default_rng(0), 80, 60.0)
    t_import = time.perf_counter() - t0
    with CompileMeter() as cm:
        t = time.perf_counter()
        m = sg.fit(X, sg.neighborhood_graph(X), 2, 4, key=jax.random.key(0), restarts=1)
        r = sg.geodesic(m, X[0], X[1], n_points=a.n_points, max_iter=20)
        jax.block_until_ready(r.path)
        wall = time.perf_counter() - t
    out = {**cm.as_dict(), "wall_s": wall, "import_s": t_import, "length": float(r.length), "jax": jax.__version__}
    print("CACHE_PROBE " + json.dumps(out), flush=True)
    return out


def run_probe(cache_dir, env=None, timeout=300) -> dict:
    """Run :func:`main` in a fresh subprocess (cwd = the repository root); its result dict."""
    import os

    env = dict(os.environ if env is None else env)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    r = subprocess.run([sys.executable, "-m", "benchmarks.cache_probe", "--cache-dir", str(cache_dir)], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=timeout)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("CACHE_PROBE ")]
    if r.returncode != 0 or not line:
        raise RuntimeError(f"cache probe failed (rc {r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}")
    return json.loads(line[0][len("CACHE_PROBE "):])


def two_processes(cache_dir, env=None) -> dict:
    """The probe in two fresh processes sharing ``cache_dir``: {"first": ..., "second": ...}."""
    return {"first": run_probe(cache_dir, env), "second": run_probe(cache_dir, env)}


if __name__ == "__main__":
    main()
