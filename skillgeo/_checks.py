"""Input validation at the public API boundary (outside jit)."""

from __future__ import annotations

import numpy as np

__all__ = ["as_finite_array"]


def as_finite_array(x, name: str, *, ndim: int | None = None, shape: tuple | None = None) -> np.ndarray:
    """`x` as a float numpy array, or a ValueError naming `name`, its shape and the expectation.

    `shape` may hold None for free dimensions.
    """
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected a numeric array, got {type(x).__name__} ({e})") from None
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-D array, got shape {a.shape}")
    if shape is not None:
        ok = a.ndim == len(shape) and all(s is None or s == t for s, t in zip(shape, a.shape))
        if not ok:
            want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
            raise ValueError(f"{name}: expected shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
        raise ValueError(f"{name}: contains {bad} NaN/inf value(s) (shape {a.shape})")
    return a
