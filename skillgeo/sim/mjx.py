"""MJX model placement shared by robot rollouts."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

__all__ = ["put_model"]


def put_model(model: mujoco.MjModel, dtype=None):
    """``mjx.Model`` of ``model`` on the default device; floating arrays cast to ``dtype`` (None: as put)."""
    from mujoco import mjx

    mx = mjx.put_model(model)
    if dtype is not None:
        mx = jax.tree_util.tree_map(
            lambda x: x.astype(dtype) if isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating) else x, mx)
    return mx
