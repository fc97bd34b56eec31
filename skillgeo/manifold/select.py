"""Model selection: held-out tangent residual and K-fold cross-validation of (dim, n_rbf, width).

A setting is scored on samples it was not fitted on.  For each fold ``k`` the model is fitted on
the samples of the other folds (their own neighbourhood graph) and scored on the *score edges*
``(i, j)`` with an end in fold ``k`` by the relative tangent residual

    e = sum_e ||(I - Q Q^T)(xbar_e) Delta_e||^2 / sum_e ||Delta_e||^2,
    xbar_e = (x_i + x_j) / 2,   Delta_e = x_j - x_i,   Q: the learnt orthonormal tangent basis,

the closed form of err_M (section II-B) on unseen differences: the part of each held-out motion
step that the learnt tangent space cannot explain.  Two rules are built on it:

* :func:`cv_rbf_width` (the arm experiment): folds over samples, scored on the full graph's edges,
  chooses the (n_rbf, width_scale) of lowest mean held-out residual;
* :func:`cv_dimension` (the Nao experiment): folds over whole trajectories, scored on their temporal
  edges, chooses the dimension by a penalised log score (below).

Dimension rule.  e(d) falls with d (a larger tangent space explains more of any difference); on
noise-free demonstrations it keeps falling down to rounding error at the dimension of the
generating parameters, so "lowest held-out error" always picks the largest d and the choice needs a
complexity price:

    score(d) = log10(max(e(d), floor)) + penalty * d,        chosen d = argmin (smallest on ties):

every dimension costs ``penalty`` decades (default 1: an extra dimension must cut the held-out
error at least tenfold, a description-length view: the residual's code length grows with log e,
the model's with its d D f parameters), and errors below ``floor`` (default 1e-6: a residual of
0.1% of an unseen motion step's norm, below the fit's own training residual) count as exact, so
the last drop to rounding error buys nothing.  Relative error and decades make the rule scale-free.
"""

from __future__ import annotations

from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.manifold.graph import neighborhood_graph
from skillgeo.manifold.lsml import FitOptions, fit
from skillgeo.manifold.model import TangentModel, tangent_basis

__all__ = [
    "Setting", "CVScores", "heldout_residual", "temporal_edges", "sample_folds", "trajectory_folds",
    "cross_validate", "cv_rbf_width", "cv_dimension",
]


class Setting(NamedTuple):
    """One model setting scored by :func:`cross_validate`: ``fit(..., dim, n_rbf, width_scale=...)``."""

    dim: int
    n_rbf: int
    width_scale: float = 2.0


class CVScores(NamedTuple):
    """Per setting and fold: ``heldout [S, K]`` relative residual (inf where the setting cannot be
    fitted: more RBFs than training samples) and ``train_residual [S, K]`` (the fit's own; nan there)."""

    heldout: np.ndarray
    train_residual: np.ndarray


def heldout_residual(model: TangentModel, X, edges) -> float:
    """Relative tangent residual of ``model`` on the differences of ``edges [E, 2]`` (indices into
    ``X [n, D]``), as in the module docstring.  Returns a float (0: every difference is tangent)."""
    edges = np.asarray(edges)
    if edges.ndim != 2 or edges.shape[1] != 2 or len(edges) == 0:
        raise ValueError(f"edges: expected a non-empty [E, 2] index array, got shape {edges.shape}")
    Xj = jnp.asarray(X)
    i, j = edges[:, 0], edges[:, 1]
    mid = 0.5 * (Xj[i] + Xj[j])
    Delta = Xj[j] - Xj[i]
    Q = jax.vmap(tangent_basis, in_axes=(None, 0))(model, mid)
    r = Delta - jnp.einsum("eDd,ed->eD", Q, jnp.einsum("eDd,eD->ed", Q, Delta))
    return float(jnp.sum(r**2) / jnp.sum(Delta**2))


def temporal_edges(traj) -> np.ndarray:
    """Edges ``[E, 2]`` between consecutive samples of the same trajectory (``traj [n]`` ids, each
    trajectory's samples stored in temporal order), in array order."""
    traj = np.asarray(traj)
    k = np.nonzero(traj[1:] == traj[:-1])[0]
    return np.stack([k, k + 1], axis=1)


def sample_folds(n: int, n_folds: int, key: jax.Array) -> np.ndarray:
    """Fold ids ``[n]`` in ``0..n_folds-1`` of single samples: a random permutation (seeded by
    ``key``) modulo ``n_folds``, so fold sizes differ by at most one."""
    if n < n_folds:
        raise ValueError(f"n_folds: {n_folds} folds need >= {n_folds} samples, got {n}")
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    return rng.permutation(n) % n_folds


def trajectory_folds(traj, n_folds: int, seed: int = 0) -> np.ndarray:
    """Fold ids ``[n]`` of whole trajectories: the ids of ``traj [n]``, permuted by
    ``default_rng(seed)``, split into ``n_folds`` near-equal groups."""
    traj = np.asarray(traj)
    ids = np.unique(traj)
    if len(ids) < n_folds:
        raise ValueError(f"n_folds: {n_folds} folds need >= {n_folds} trajectories, got {len(ids)}")
    fold = np.zeros(len(traj), int)
    for f, held in enumerate(np.array_split(np.random.default_rng(seed).permutation(ids), n_folds)):
        fold[np.isin(traj, held)] = f
    return fold


def cross_validate(X, task, settings: Sequence[Setting], folds, score_edges, *,
                   keys: Callable[[int, int], jax.Array], traj=None, restarts: int = 4,
                   options: FitOptions = FitOptions(), progress=None) -> CVScores:
    """K-fold cross-validation of model settings (module docstring).

    Args:
      X: [n, D] samples; task: [n, T] graph task space (or None: the graph is built on X).
      settings: the :class:`Setting` s to score.
      folds: [n] fold id of every sample (:func:`sample_folds`, :func:`trajectory_folds`).
      score_edges: [E, 2] edges scored; fold k scores those with an end in fold k.
      keys: ``keys(fold, setting_index)`` -> the PRNG key of that fit.
      traj: optional [n] trajectory ids (temporal edges in the training graphs).
      restarts, options: passed to :func:`skillgeo.fit`.
      progress: optional bar with ``update(1)``, called after each fit.

    Returns :class:`CVScores` ``[len(settings), n_folds]``.
    """
    X, folds, score_edges = np.asarray(X), np.asarray(folds), np.asarray(score_edges)
    if folds.shape != (len(X),):
        raise ValueError(f"folds: expected shape [{len(X)}], got {folds.shape}")
    n_folds = int(folds.max()) + 1
    heldout = np.full((len(settings), n_folds), np.inf)
    train = np.full((len(settings), n_folds), np.nan)
    for k in range(n_folds):
        tr = np.nonzero(folds != k)[0]
        held = score_edges[(folds[score_edges[:, 0]] == k) | (folds[score_edges[:, 1]] == k)]
        graph = None
        for s, (dim, n_rbf, width_scale) in enumerate(settings):
            if n_rbf > len(tr):
                continue
            if graph is None:
                graph = neighborhood_graph(X[tr], task=None if task is None else task[tr],
                                           traj=None if traj is None else traj[tr])
            m = fit(X[tr], graph, int(dim), int(n_rbf), key=keys(k, s), restarts=restarts,
                    width_scale=width_scale, options=options, store_paths=False)
            heldout[s, k] = heldout_residual(m, X, held)
            train[s, k] = float(m.diagnostics.residual)
            if progress is not None:
                progress.update(1)
    return CVScores(heldout, train)


def cv_rbf_width(X, task, dim: int, n_rbfs, widths, n_folds: int, key: jax.Array, *, restarts: int = 4,
                 max_iter: int = 100, progress=None):
    """K-fold CV (folds over samples) of (n_rbf, width_scale) at dimension ``dim``.

    ``X [n, D]``, ``task [n, T]``; fold k's fits use ``fold_in(key, k)``; scored on the edges of the
    graph of all samples with an end in fold k.  Returns ``(scores [len(n_rbfs), len(widths)]``
    (mean held-out residual), ``(n_rbf, width_scale)`` of the lowest).
    """
    X = np.asarray(X)
    settings = [Setting(dim, nr, ws) for nr in n_rbfs for ws in widths]
    r = cross_validate(X, task, settings, sample_folds(len(X), n_folds, key), neighborhood_graph(X, task=task),
                       keys=lambda k, s: jax.random.fold_in(key, k), restarts=restarts,
                       options=FitOptions(max_iter=max_iter), progress=progress)
    scores = np.array([np.mean(row) for row in r.heldout]).reshape(len(n_rbfs), len(widths))
    a, b = np.unravel_index(np.argmin(scores), scores.shape)
    return scores, (int(n_rbfs[a]), float(widths[b]))


def cv_dimension(samples: dict, dims=(1, 2, 3, 4, 5, 6), n_rbf: int = 20, *, key: jax.Array, n_folds: int = 5,
                 penalty: float = 1.0, floor: float = 1e-6, restarts: int = 4) -> dict:
    """K-fold CV (folds over whole trajectories) of the manifold dimension (module docstring).

    ``samples``: ``X [n, D]``, ``task [n, T]`` (graph task space), ``traj [n]`` (trajectory ids).
    Fold f's fit of ``dims[i]`` uses ``fold_in(key, 100 f + i)``; scored on the held-out
    trajectories' temporal edges.  Chooses the d minimising ``log10(max(e(d), floor)) + penalty * d``
    (the smallest on ties).  Returns ``{"dims", "heldout_error" [len(dims)] (mean over folds),
    "heldout_error_std", "train_residual", "score", "penalty", "floor", "rule", "chosen_dim"}``.
    """
    X, task, traj = samples["X"], samples["task"], samples["traj"]
    folds = trajectory_folds(traj, n_folds)
    if not (floor > 0 and penalty >= 0):
        raise ValueError(f"floor must be > 0 and penalty >= 0, got floor={floor}, penalty={penalty}")
    r = cross_validate(X, task, [Setting(int(d), n_rbf) for d in dims], folds, temporal_edges(traj),
                       keys=lambda f, i: jax.random.fold_in(key, 100 * f + i), traj=traj, restarts=restarts)
    mean = r.heldout.mean(1)
    score = np.log10(np.maximum(mean, floor)) + penalty * np.asarray(dims)
    i = int(np.argmin(score))
    return dict(dims=[int(d) for d in dims], heldout_error=mean.tolist(), heldout_error_std=r.heldout.std(1).tolist(),
                train_residual=r.train_residual.mean(1).tolist(), score=score.tolist(), penalty=penalty, floor=floor,
                rule=f"argmin log10(max(e, {floor:g})) + {penalty:g} d", chosen_dim=int(dims[i]))
