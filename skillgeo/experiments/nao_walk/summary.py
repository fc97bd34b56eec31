"""Summary statistics of the Nao walking experiment's metrics."""

from __future__ import annotations

import numpy as np

__all__ = ["stats"]


def stats(x) -> dict:
    """``{n, median, p90, max, mean}`` of the finite values of ``x`` (``{"n": 0}`` if none)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0}
    return {"n": int(len(x)), "median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "max": float(x.max()), "mean": float(x.mean())}
