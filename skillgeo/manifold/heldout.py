"""The held-out samples of `fit`'s early stopping (`FitOptions(stop="heldout")`,
`skillgeo.manifold.lsml`): which samples and edges the fit does not see, and the numpy seed that
`fit` derives from its key."""

from __future__ import annotations

import jax
import numpy as np

__all__ = ["heldout_split", "key_seed"]


def key_seed(key) -> int:
    """The numpy seed that `fit` derives from its key (centres, held-out samples)."""
    with jax.enable_x64(True):
        return int(jax.random.randint(key, (), 0, 2**31 - 1))


def heldout_split(edges, n: int, options, key):
    """(training edges [E_t, 2], held-out edges [E_h, 2], held-out samples [k]) of `fit` with this
    key and ``options`` (a `FitOptions`) on n samples and edges [E, 2].

    With ``options.stop == "heldout"``, k = round(holdout n) of the samples (at least 1, drawn from
    the key's numpy seed by a generator of its own, so the centres' draw is untouched) are held out,
    and every edge touching one of them is a held-out edge; otherwise (edges, None, None): all train.
    A split that leaves no training or no held-out edge is a ValueError."""
    edges = np.asarray(edges)
    seed = key_seed(key)
    if options.stop != "heldout":
        return edges, None, None
    k = max(1, int(round(options.holdout * n)))
    samples = np.sort(np.random.default_rng([seed, 1]).choice(n, size=k, replace=False))
    out = np.zeros(n, bool)
    out[samples] = True
    held = out[edges[:, 0]] | out[edges[:, 1]]
    if held.all() or not held.any():
        raise ValueError(f"options.holdout: holding out {k} of {n} samples leaves "
                         f"{'no training' if held.all() else 'no held-out'} edge of {len(edges)}; "
                         f"use more samples, a denser graph or another holdout, or stop='objective'")
    return edges[~held], edges[held], samples
