"""Validation of the geodesic entry points' inputs at the API boundary (outside jit)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._checks import as_finite_array
from skillgeo.manifold.model import TangentModel

__all__ = ["concrete_or_traced", "in_dtype", "check_endpoints", "check_choice", "check_real", "check_number",
           "check_count", "guard_reverse_mode"]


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


def check_real(x, name: str) -> None:
    """A ValueError naming `name` unless x holds real numbers (not bool, complex or objects)."""
    dtype = np.dtype(x.dtype if hasattr(x, "dtype") else np.asarray(x).dtype)
    if dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected a real-valued array, got dtype {dtype}")


def check_number(value, name: str, *, low: float = 0.0, high: float | None = None, low_open: bool = True) -> None:
    """A ValueError naming `name` unless value is a finite real in (low, high] (or [low, high])."""
    if isinstance(value, jax.Array) and not isinstance(concrete_or_traced(value), np.ndarray):
        return  # traced (e.g. differentiated with respect to it): checked by the caller's own values
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a real number, got {value!r}") from None
    ok = np.isfinite(v) and (v > low if low_open else v >= low) and (high is None or v <= high)
    if not ok:
        rng = f"{'(' if low_open else '['}{low}, {'inf)' if high is None else f'{high}]'}"
        raise ValueError(f"{name}: expected a finite number in {rng}, got {value!r}")


def check_count(value, name: str, *, low: int = 1) -> int:
    """value as an int, or a ValueError naming `name` unless it is an integer >= low."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)


_NEEDS_FLAG = ("differentiable: reverse-mode differentiation (jax.grad, jax.vjp) of this call needs "
               "differentiable=True (fixed-length scans instead of while loops)")


@jax.custom_vjp
def _reverse_mode_guard(x):
    return x


def _guard_fwd(x):
    return x, None


def _guard_bwd(_, g):
    raise ValueError(_NEEDS_FLAG)


_reverse_mode_guard.defvjp(_guard_fwd, _guard_bwd)


def guard_reverse_mode(result, *inputs, differentiable: bool):
    """result unchanged, except that when an input is being transformed (a tracer) and the call
    runs while loops (differentiable=False), a gradient reaching its float leaves raises a
    ValueError naming `differentiable=True` instead of JAX's while-loop error."""
    if differentiable or not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(inputs)):
        return result
    floats = lambda a: _reverse_mode_guard(a) if jnp.issubdtype(a.dtype, jnp.floating) else a  # noqa: E731
    return jax.tree_util.tree_map(floats, result)


def check_endpoints(model: TangentModel, q_start, q_end, n_points: int):
    """q_start, q_end ([D] or [B, D], equal shapes) and n_points (>= 3) checked; returns the
    endpoints in the model's dtype."""
    D = model.ambient_dim
    qs, qe = concrete_or_traced(q_start), concrete_or_traced(q_end)
    for name, q in (("q_start", qs), ("q_end", qe)):
        if q.ndim not in (1, 2) or q.shape[-1] != D:
            raise ValueError(f"{name}: expected shape [{D}] or [batch, {D}], got {q.shape}")
        check_real(q, name)
        if isinstance(q, np.ndarray):
            as_finite_array(q, name)
    if qs.shape != qe.shape:
        raise ValueError(f"q_end: shape {qe.shape} must match q_start's {qs.shape}")
    if not isinstance(n_points, (int, np.integer)) or n_points < 3:
        raise ValueError(f"n_points: must be an integer >= 3, got {n_points}")
    dt = model.theta.dtype
    return in_dtype(qs, dt, raw=q_start), in_dtype(qe, dt, raw=q_end)
