"""Validation of the geodesic entry points' inputs at the API boundary (outside jit)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._checks import as_finite_array
from skillgeo.manifold.model import TangentModel

__all__ = ["concrete_or_traced", "in_dtype", "check_endpoints", "check_choice"]


def concrete_or_traced(x):
    """x as a numpy array when concrete, unchanged when traced (under grad/jit/vmap)."""
    try:
        return np.asarray(x)
    except jax.errors.TracerArrayConversionError:
        return x


def in_dtype(x, dtype, raw=None):
    """x in the model's dtype: a numpy array when concrete (the jitted call transfers it in its
    fast path; a jnp conversion here costs a dispatch per argument), else a jnp array.

    raw: the caller's argument that x was validated from; a jax array of x's shape is used as it
    is, so a batch-sharded input (`skillgeo.sharded`) stays sharded."""
    if isinstance(raw, jax.Array) and raw.shape == np.shape(x):
        x = raw
    if isinstance(x, np.ndarray):
        return np.asarray(x, dtype)
    return jnp.asarray(x, dtype)


def check_choice(value, name: str, choices: tuple) -> None:
    """A ValueError naming `name` unless value is one of choices."""
    if value not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, choices))}, got {value!r}")


def check_endpoints(model: TangentModel, q_start, q_end, n_points: int):
    """q_start, q_end ([D] or [B, D], equal shapes) and n_points (>= 3) checked; returns the
    endpoints in the model's dtype."""
    D = model.ambient_dim
    qs, qe = concrete_or_traced(q_start), concrete_or_traced(q_end)
    for name, q in (("q_start", qs), ("q_end", qe)):
        if q.ndim not in (1, 2) or q.shape[-1] != D:
            raise ValueError(f"{name}: expected shape [{D}] or [batch, {D}], got {q.shape}")
        if isinstance(q, np.ndarray):
            as_finite_array(q, name)
    if qs.shape != qe.shape:
        raise ValueError(f"q_end: shape {qe.shape} must match q_start's {qs.shape}")
    if not isinstance(n_points, (int, np.integer)) or n_points < 3:
        raise ValueError(f"n_points: must be an integer >= 3, got {n_points}")
    dt = model.theta.dtype
    return in_dtype(qs, dt, raw=q_start), in_dtype(qe, dt, raw=q_end)
