"""Batch-sharded geodesics over several devices equal the single-device results.

The sharded run needs several devices, so it runs in a subprocess with 4 forced host (CPU)
devices (XLA_FLAGS=--xla_force_host_platform_device_count=4), as #7 asks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import skillgeo as sg

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = textwrap.dedent("""
    import json, numpy as np, jax
    jax.config.update("jax_enable_x64", True)
    import skillgeo as sg
    from jax.sharding import NamedSharding
    assert len(jax.devices()) == 4, jax.devices()
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0.1, 1.2, 400), rng.uniform(0, 2 * np.pi, 400)
    X = np.stack([np.sin(u) * np.cos(v), np.sin(u) * np.sin(v), np.cos(u)], 1)  # sphere cap
    model = sg.fit(X, sg.neighborhood_graph(X), dim=2, n_rbf=12, key=jax.random.key(0), restarts=2)
    B = 10  # not a multiple of 4: padded and cut back
    ia, ib = rng.choice(400, B), rng.choice(400, B)
    qa, qb = X[ia], X[ib]
    obs = np.stack([X[np.argsort(((X - 0.5 * (X[a] + X[b])) ** 2).sum(1))[:6]] for a, b in zip(ia, ib)])
    geo = lambda a, b: sg.geodesic(model, a, b, n_points=16)
    con = lambda a, b, o: sg.constrained_geodesic(model, a, b, o, n_points=16)
    ref_g, ref_c = geo(qa, qb), con(qa, qb, obs)
    mesh = sg.batch_mesh()
    args, n = sg.shard_batch(mesh, qa, qb)
    spread = len(args[0].sharding.device_set)
    out_g = geo(*args)
    out_spread = len(out_g.path.sharding.device_set)
    got_g = sg.sharded(geo, qa, qb, mesh=mesh)
    got_c = sg.sharded(con, qa, qb, obs, mesh=mesh)
    diff = lambda r, s: float(max(np.max(np.abs(np.asarray(getattr(r, f)) - np.asarray(getattr(s, f)))) for f in ("path", "length")))
    same_status = bool(np.array_equal(np.asarray(ref_c.status), np.asarray(got_c.status)))
    print("RESULT" + json.dumps({"n": n, "padded": int(args[0].shape[0]), "in_devices": spread, "out_devices": out_spread,
                                 "geo": diff(ref_g, got_g), "con": diff(ref_c, got_c), "same_status": same_status,
                                 "shape": list(np.shape(got_c.path))}))
""")


@pytest.mark.timeout(400)
def test_sharded_geodesics_equal_single_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    env["JAX_COMPILATION_CACHE_DIR"] = str(ROOT / ".jax_cache")
    r = subprocess.run([sys.executable, "-c", _SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True, timeout=380)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, r.stdout[-2000:] + r.stderr[-3000:]
    res = json.loads(line[0][6:])
    assert res["n"] == 10 and res["padded"] == 12 and res["shape"] == [10, 16, 3]
    assert res["in_devices"] == 4 and res["out_devices"] == 4  # the batch really is spread
    assert res["geo"] <= 1e-9 and res["con"] <= 1e-9 and res["same_status"], res


def test_shard_batch_rejects_bad_batches():
    mesh = sg.batch_mesh()
    with pytest.raises(ValueError, match=r"arrays\[1\]"):
        sg.shard_batch(mesh, np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="empty"):
        sg.shard_batch(mesh, np.zeros((0, 2)))
    (a,), B = sg.shard_batch(mesh, np.arange(6.0).reshape(3, 2))
    assert B == 3 and a.shape[0] % mesh.size == 0
