"""Data-parallel batches over the local devices (``jax.sharding``).

Every batched entry point (``geodesic``, ``constrained_geodesic``, ``reach``, ...) is one
jitted program that vmaps a per-path function over a leading batch axis, with no
communication between paths.  Sharding that axis over a ``Mesh`` of the local devices is then
all it takes: XLA partitions the program along the batch ("computation follows data"), each
device runs its share of the paths, and the results are the single-device results (a vmapped
``while_loop`` only adds one all-reduce of the loop predicate per iteration).

    mesh = skillgeo.batch_mesh()                       # all local devices, axis "batch"
    res = skillgeo.sharded(lambda a, b: skillgeo.geodesic(model, a, b, n_points=20), qa, qb)

The batch is padded to a multiple of the device count by repeating its last element, and the
padding is cut off the results.  Models and other unbatched arguments are closed over: they are
replicated.  Across hosts, start every process with ``jax.distributed.initialize()`` and use a
mesh over ``jax.devices()`` (see ``benchmarks/README.md``).
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["batch_mesh", "shard_batch", "sharded"]


def batch_mesh(devices=None) -> Mesh:
    """A 1-D ``Mesh`` with axis ``"batch"`` over ``devices`` (default: all local devices)."""
    devs = list(jax.local_devices() if devices is None else devices)
    if not devs:
        raise ValueError("devices: need at least one device")
    return Mesh(np.asarray(devs), ("batch",))


def shard_batch(mesh: Mesh, *arrays):
    """Pad each ``[B, ...]`` array to a multiple of the mesh size (repeating its last row) and
    place it with its leading axis sharded over ``mesh``.  Returns ``(sharded arrays, B)``."""
    if not arrays:
        raise ValueError("arrays: need at least one batched array")
    arrs = [np.asarray(a) for a in arrays]
    B = arrs[0].shape[0] if arrs[0].ndim else 0
    for i, a in enumerate(arrs):
        if a.ndim == 0 or a.shape[0] != B:
            raise ValueError(f"arrays[{i}]: expected a leading batch axis of {B}, got shape {a.shape}")
    if B == 0:
        raise ValueError("arrays: the batch is empty")
    pad = (-B) % mesh.size
    out = []
    for a in arrs:
        if pad:
            a = np.concatenate([a, np.repeat(a[-1:], pad, axis=0)])
        spec = PartitionSpec("batch", *([None] * (a.ndim - 1)))
        out.append(jax.device_put(a, NamedSharding(mesh, spec)))
    return out, B


def sharded(fn, *batched, mesh: Mesh | None = None):
    """``fn(*batched)`` with the leading axis of every array in ``batched`` sharded over ``mesh``
    (default :func:`batch_mesh`); every leaf of the result is cut back to the batch size.

    ``fn`` must treat the leading axis as a batch (as the batched skillgeo entry points do) and
    return a pytree of ``[B_padded, ...]`` arrays.
    """
    mesh = batch_mesh() if mesh is None else mesh
    args, B = shard_batch(mesh, *batched)
    out = fn(*args)
    return jax.tree_util.tree_map(lambda a: a[:B], out)
