"""Learn a skill manifold from a user's robot and demonstrations (`skillgeo learn`).

Pipeline: the demonstrations' task-space positions through the robot's own kinematics; a
neighbourhood graph in task space with temporal neighbours (`skillgeo.neighborhood_graph`);
when asked (``"auto"``) the dimension by cross-validation over whole held-out trajectories
(`skillgeo.manifold.select.cv_dimension`, its penalised rule) and then the number of RBFs by the
lowest mean held-out residual at that dimension; the fit on all samples; a report with the
held-out tangent residual and the *off-manifold certificate of held-out demonstrations* (a model
fitted without one fold of trajectories, its data anchor evaluated at that fold's samples: how far
an unseen demonstration of the skill lies from the learnt manifold, against the manifold tolerance).
The model file records the robot file's hash, the joints and the task site (`skillgeo.save`'s
metadata), so `plan` can refuse a different robot.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._jit import jit
from skillgeo.geodesics.anchor import anchor_field, anchor_residual, cached_anchor_field, default_manifold_tol
from skillgeo.manifold.graph import neighborhood_graph
from skillgeo.manifold.options import FitOptions
from skillgeo.manifold.lsml import fit
from skillgeo.manifold.model import TangentModel
from skillgeo.manifold.select import Setting, cross_validate, cv_dimension, heldout_residual, temporal_edges, trajectory_folds

__all__ = ["LearnOptions", "LearnReport", "learn", "task_positions", "skill_metadata", "AUTO_DIMS", "AUTO_N_RBF"]

AUTO_DIMS = (1, 2, 3, 4, 5, 6)
AUTO_N_RBF = (10, 20, 40)


@dataclasses.dataclass(frozen=True)
class LearnOptions:
    """dim, n_rbf: an int or "auto" (cross-validated over `dims` / `n_rbfs`); n_folds: trajectory folds
    of the cross-validation; restarts: of every fit; seed: of every fit."""

    dim: int | str = "auto"
    n_rbf: int | str = "auto"
    dims: Sequence[int] = AUTO_DIMS
    n_rbfs: Sequence[int] = AUTO_N_RBF
    n_folds: int = 5
    restarts: int = 4
    seed: int = 0

    def __post_init__(self):
        for name in ("dim", "n_rbf"):
            v = getattr(self, name)
            if not (v == "auto" or (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1)):
                raise ValueError(f"{name}: expected a positive integer or 'auto', got {v!r}")
        for name in ("dims", "n_rbfs"):
            v = tuple(getattr(self, name))
            if not v or not all(isinstance(x, (int, np.integer)) and x >= 1 for x in v):
                raise ValueError(f"{name}: expected a non-empty list of positive integers, got {list(v)}")
        if not (isinstance(self.n_folds, int) and self.n_folds >= 2):
            raise ValueError(f"n_folds: expected an integer >= 2, got {self.n_folds!r}")


@dataclasses.dataclass(frozen=True)
class LearnReport:
    """What `learn` chose and measured (all JSON-friendly): dim, n_rbf, dim_cv (the dimension CV
    table, or None when given), n_rbf_cv, heldout_residual (mean over folds at the chosen setting),
    train_residual, heldout_off_manifold (max and median |r| of held-out demonstration samples, in
    joint units), manifold_tol (the default certificate threshold), n_samples, n_trajectories,
    graph_edges, centre_residual_max / centre_residual_median (`FitDiagnostics.centre_residuals` of the
    final fit: where the model is weak) and weakest_centre (that centre's index), frame_condition_min /
    frame_condition_median (`FitDiagnostics.frame_condition`: where the learnt frame degenerates, which
    residuals can miss) and weakest_frame_centre, restart_frame_conditions (per restart, its smallest
    frame condition: below min_frame_condition it has a vortex, `FitOptions.min_frame_condition`) and
    kept_restart."""

    dim: int
    n_rbf: int
    dim_cv: dict | None
    n_rbf_cv: dict | None
    heldout_residual: float
    train_residual: float
    heldout_off_manifold_max: float
    heldout_off_manifold_median: float
    manifold_tol: float
    n_samples: int
    n_trajectories: int
    graph_edges: int
    centre_residual_max: float = float("nan")
    centre_residual_median: float = float("nan")
    weakest_centre: int = -1
    frame_condition_min: float = float("nan")
    frame_condition_median: float = float("nan")
    weakest_frame_centre: int = -1
    restart_frame_conditions: list = dataclasses.field(default_factory=list)
    min_frame_condition: float = float("nan")
    kept_restart: int = -1

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@partial(jit, static_argnames=("task_fn",))
def _task_batch(task_fn, q):
    return jax.vmap(task_fn)(q)


def task_positions(task_fn: Callable, qpos: np.ndarray) -> np.ndarray:
    """[N, 3] task-space positions of the poses qpos [N, D] (task_fn: q [D] -> x [3], a hashable JAX
    function: one compile per function and shape)."""
    return np.asarray(_task_batch(task_fn, jnp.asarray(qpos)))


def skill_metadata(robot, report: LearnReport | None = None) -> dict:
    """The metadata `learn` stores in the model file: the robot file's name and sha256, joints, task site."""
    meta = {"kind": "skillgeo.skill", "robot_file": str(getattr(robot, "path", "")), "robot_sha256": robot.sha256,
            "joints": list(robot.joint_names), "task_site": robot.task_site, "task_frame": robot.task_frame}
    if report is not None:
        meta["report"] = report.as_dict()
    return meta


def _pick_n_rbf(X, task, traj, dim, n_rbfs, folds, opts, progress) -> tuple[int, dict]:
    settings = [Setting(int(dim), int(k)) for k in n_rbfs]
    r = cross_validate(X, task, settings, folds, temporal_edges(traj), traj=traj, restarts=opts.restarts,
                       keys=lambda f, s: jax.random.fold_in(jax.random.key(opts.seed), 1000 + 100 * f + s), progress=progress)
    mean = r.heldout.mean(1)
    i = int(np.argmin(mean))
    return int(n_rbfs[i]), {"n_rbfs": [int(k) for k in n_rbfs], "heldout_error": mean.tolist(),
                            "rule": "argmin mean held-out residual", "chosen_n_rbf": int(n_rbfs[i])}


@jit
def _off_manifold_each(model: TangentModel, points: jax.Array) -> jax.Array:
    """[m] |r(p)| of the model's anchor at points [m, D] (one program; op by op it was ~50 tiny ones)."""
    return jnp.linalg.norm(anchor_residual(model, anchor_field(model), points), axis=1)


def _heldout_certificates(X, task, traj, dim, n_rbf, folds, opts) -> tuple[float, float, float, float]:
    """(held-out residual, train residual, max and median off-manifold |r| of held-out samples) over the folds."""
    held_res, train_res, offs = [], [], []
    edges_t = temporal_edges(traj)
    for k in range(int(folds.max()) + 1):
        tr, te = folds != k, folds == k
        g = neighborhood_graph(X[tr], task=task[tr], traj=traj[tr])
        m = fit(X[tr], g, dim, min(n_rbf, int(tr.sum())), key=jax.random.fold_in(jax.random.key(opts.seed), 7 + k),
                restarts=opts.restarts, store_paths=False)
        held = edges_t[te[edges_t[:, 0]] | te[edges_t[:, 1]]]
        held_res.append(heldout_residual(m, X, held))
        train_res.append(float(m.diagnostics.residual))
        offs.append(np.asarray(_off_manifold_each(m, jnp.asarray(X[te], m.theta.dtype))))
    offs = np.concatenate(offs)
    return float(np.mean(held_res)), float(np.mean(train_res)), float(np.max(offs)), float(np.median(offs))


def learn(qpos, traj, task_fn: Callable, options: LearnOptions = LearnOptions(), *, progress=None,
          log=lambda msg: None) -> tuple[TangentModel, LearnReport]:
    """Learn the skill manifold of demonstrations qpos [N, D] (trajectory ids traj [N], each
    trajectory's samples in temporal order) of a robot whose task map is task_fn (q [D] -> x [3]).

    Returns (model, `LearnReport`).  Raises ValueError naming the argument for too few trajectories
    for the cross-validation or a dimension >= D."""
    X = np.asarray(qpos, np.float64)
    traj = np.asarray(traj)
    N, D = X.shape
    n_traj = len(np.unique(traj))
    if n_traj < options.n_folds:
        raise ValueError(f"demos: {n_traj} trajectories; the cross-validation needs >= n_folds = {options.n_folds}")
    task = task_positions(task_fn, X)
    folds = trajectory_folds(traj, options.n_folds, options.seed)
    dim_cv = n_rbf_cv = None
    if options.dim == "auto":
        dims = [d for d in options.dims if d < D]
        n_rbf0 = options.n_rbf if options.n_rbf != "auto" else int(np.median(options.n_rbfs))
        log(f"cross-validating the dimension over {dims} ({options.n_folds} trajectory folds, {n_rbf0} RBFs)")
        dim_cv = cv_dimension({"X": X, "task": task, "traj": traj}, dims, n_rbf0, key=jax.random.key(options.seed),
                              n_folds=options.n_folds, restarts=options.restarts)
        dim = int(dim_cv["chosen_dim"])
    else:
        dim = int(options.dim)
    if dim >= D:
        raise ValueError(f"dim: the manifold dimension must be < the number of joints {D}, got {dim}")
    if options.n_rbf == "auto":
        log(f"cross-validating the number of RBFs over {list(options.n_rbfs)} at dim {dim}")
        n_rbf, n_rbf_cv = _pick_n_rbf(X, task, traj, dim, options.n_rbfs, folds, options, progress)
    else:
        n_rbf = int(options.n_rbf)
    log(f"fitting dim {dim}, {n_rbf} RBFs on {N} samples; held-out certificates over {options.n_folds} folds")
    held, train, off_max, off_med = _heldout_certificates(X, task, traj, dim, n_rbf, folds, options)
    graph = neighborhood_graph(X, task=task, traj=traj)
    model = fit(X, graph, dim, n_rbf, key=jax.random.key(options.seed), restarts=options.restarts)
    tol = float(default_manifold_tol(cached_anchor_field(model)))  # the solvers' own field
    cr, fc = np.asarray(model.diagnostics.centre_residuals), np.asarray(model.diagnostics.frame_condition)
    report = LearnReport(dim, n_rbf, dim_cv, n_rbf_cv, held, train, off_max, off_med, tol, N, n_traj, int(len(graph)),
                         float(cr.max()), float(np.median(cr)), int(np.argmax(cr)),
                         float(fc.min()), float(np.median(fc)), int(np.argmin(fc)),
                         np.asarray(model.diagnostics.restart_frame_condition).tolist(),
                         FitOptions().min_frame_condition, model.diagnostics.kept_restart)
    return model, report
