"""Walking training data of the Nao (paper section IV-A): random steps per leg, solved pose by pose.

``generate(cfg) -> (datasets, metrics)``; datasets are saved/loaded as versioned ``.npz`` files
(:func:`save_dataset`, :func:`load_dataset`).  Dataset contract (other tools read it):

* ``qpos [n_traj, n_points, 33]``: full MuJoCo qpos (free joint included), support sole flat at z = 0
* ``swing_target [n_traj, n_points, 3]``: swing-sole target (world)
* ``swing_leg [n_traj]`` (0 left, 1 right), ``phase [n_traj, n_points]`` (0 swing, 1 weight shift)
* ``joint_names [26]``, ``model_xml`` (exact MJCF text), ``version``, ``format``
* ``residual``/``status [n_traj, n_points]``, ``com_target [n_traj, n_points, 2]``,
  ``support_pos [n_traj, 3]``, ``apex [n_traj]``; ``n_points = 2 points_per_phase``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from skillgeo.robots import nao
from skillgeo.robots.nao import steps as st
from skillgeo.sim.rotations import rotation_angle_deg
from skillgeo.status import Status

FORMAT = "skillgeo.nao_steps"
VERSION = 1
_ARRAY_KEYS = ("qpos", "swing_target", "swing_leg", "phase", "residual", "status", "com_target",
               "support_pos", "apex")


@dataclass(frozen=True)
class NaoDataConfig:
    """Configuration of the training-data generation.

    Step geometry (m) relative to the support sole at ``(0, -+foot_y)``: step length
    ``L ~ U(step_length)`` forward (``start_x = -L/2 + U(step_offset)``, ``goal_x = start_x + L``);
    lateral sole separations at start and goal ``~ U(step_width)`` independently; apex ``~ U(apex)``.
    """

    seed: int = 0
    n_traj_per_leg: int = 50
    points_per_phase: int = 10
    step_length: tuple[float, float] = (0.0, 0.12)
    step_width: tuple[float, float] = (0.09, 0.105)
    step_offset: tuple[float, float] = (-0.01, 0.01)
    apex: tuple[float, float] = (0.015, 0.025)
    foot_y: float = 0.05
    solver: str = "jax"  # "jax" | "scipy"
    n_iter: int = 10
    n_warm: int = 4
    tol_pos: float = 1e-4
    tol_rot_deg: float = 0.05
    tol_com: float = 1e-3
    oversample: float = 1.4  # candidates per kept trajectory (unreachable ones are dropped)
    include_failed: bool = False
    playback: bool = True

    def __post_init__(self):
        if self.solver not in ("jax", "scipy"):
            raise ValueError(f"solver: expected 'jax' or 'scipy', got {self.solver!r}")
        if self.n_traj_per_leg < 1 or self.points_per_phase < 2:
            raise ValueError("n_traj_per_leg must be >= 1 and points_per_phase >= 2")
        for name in ("step_length", "step_width", "step_offset", "apex"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: lower bound {lo} > upper bound {hi}")
        if self.oversample < 1.0:
            raise ValueError(f"oversample: need >= 1, got {self.oversample}")

    @property
    def tolerances(self) -> st.Tolerances:
        return st.Tolerances(pos=self.tol_pos, rot_deg=self.tol_rot_deg, com=self.tol_com)


@dataclass(frozen=True)
class NaoDataset:
    """Stepping trajectories of one or both legs (shapes in the module docstring)."""

    qpos: np.ndarray
    swing_target: np.ndarray
    swing_leg: np.ndarray
    phase: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    com_target: np.ndarray
    support_pos: np.ndarray
    apex: np.ndarray
    joint_names: tuple
    model_xml: str
    version: int = VERSION

    @property
    def n_traj(self) -> int:
        return self.qpos.shape[0]


def sample_steps(cfg: NaoDataConfig, swing_leg: int, n: int, rng: np.random.Generator) -> st.StepTargets:
    """Random step targets ``[n]`` for one leg (0 left, 1 right), see :class:`NaoDataConfig`."""
    side = 1.0 if swing_leg == 0 else -1.0  # +y for the left foot
    length = rng.uniform(*cfg.step_length, n)
    sx = -length / 2 + rng.uniform(*cfg.step_offset, n)
    sup_y = -side * cfg.foot_y
    start = np.stack([sx, sup_y + side * rng.uniform(*cfg.step_width, n)], 1)
    goal = np.stack([sx + length, sup_y + side * rng.uniform(*cfg.step_width, n)], 1)
    support = np.stack([np.zeros(n), np.full(n, sup_y)], 1)
    return st.step_targets(np.full(n, swing_leg), start, goal, rng.uniform(*cfg.apex, n), support,
                           cfg.points_per_phase)


def _solve(cfg: NaoDataConfig, targets: st.StepTargets) -> st.StepSolution:
    if cfg.solver == "jax":
        return st.solve_jax(targets, n_iter=cfg.n_iter, n_warm=cfg.n_warm, tol=cfg.tolerances)
    return st.solve_scipy(targets, tol=cfg.tolerances)


def dataset_from_solution(targets: st.StepTargets, sol: st.StepSolution, keep) -> NaoDataset:
    """The :class:`NaoDataset` of the kept trajectories (``keep [B]`` bool) of solved ``targets``."""
    b = int(keep.sum())
    p = targets.phase.shape[0]
    return NaoDataset(
        qpos=sol.qpos[keep], swing_target=targets.swing_pos[keep], swing_leg=targets.swing_leg[keep],
        phase=np.broadcast_to(targets.phase, (b, p)).copy(), residual=sol.residual[keep],
        status=sol.status[keep], com_target=targets.com_xy[keep], support_pos=targets.support_pos[keep],
        apex=targets.swing_pos[keep][:, : p // 2, 2].max(1) if b else np.zeros(0),
        joint_names=tuple(nao.JOINT_NAMES), model_xml=nao.model_xml())


def pose_metrics(ds: NaoDataset) -> dict:
    """Constraint checks of every pose of ``ds`` by FK of its qpos (C MuJoCo, float64)."""
    import mujoco

    model = nao.load_model(ds.model_xml)
    d = mujoco.MjData(model)
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    sw_err, flat, lim_ok, pelvis = [], [], [], []
    for i in range(ds.n_traj):
        leg = int(ds.swing_leg[i])
        sw, su = ("l_sole", "r_sole") if leg == 0 else ("r_sole", "l_sole")
        for k in range(ds.qpos.shape[1]):
            d.qpos[:] = ds.qpos[i, k]
            mujoco.mj_kinematics(model, d)
            sw_err.append(np.linalg.norm(d.site(sw).xpos - ds.swing_target[i, k]))
            for s in (sw, su):
                flat.append(rotation_angle_deg(d.site(s).xmat.reshape(3, 3)))
            q = ds.qpos[i, k, 7:]
            lim_ok.append(bool(np.all(q >= lo - 1e-9) & np.all(q <= hi + 1e-9)))
            if ds.phase[i, k] == 0:
                pelvis.append(np.linalg.norm(d.site("pelvis").xpos[:2] - ds.support_pos[i, :2]))
    sw_err, flat, pelvis = np.asarray(sw_err), np.asarray(flat), np.asarray(pelvis)
    n = max(len(sw_err), 1)
    return {
        "n_poses": int(len(sw_err)),
        "frac_swing_within_1mm": float((sw_err <= 1e-3).sum() / n),
        "max_swing_err_mm": float(sw_err.max() * 1e3) if len(sw_err) else 0.0,
        "frac_within_limits": float(np.sum(lim_ok) / n),
        "frac_feet_flat_within_1deg": float((flat <= 1.0).sum() / max(len(flat), 1)),
        "max_foot_rot_deg": float(flat.max()) if len(flat) else 0.0,
        "pelvis_xy_offset_from_support_mm_mean": float(pelvis.mean() * 1e3) if len(pelvis) else 0.0,
        "pelvis_xy_offset_from_support_mm_max": float(pelvis.max() * 1e3) if len(pelvis) else 0.0,
    }


def playback(ds: NaoDataset, rows_per_segment: int = 10, n_substeps: int = 10, settle_steps: int = 500,
             indices=None) -> dict:
    """Quasi-static C MuJoCo playback of trajectories of ``ds`` (see ``skillgeo.sim.cpu.rollout_cpu``).

    Targets are the leg (and hold) angles of each pose, linearly interpolated with
    ``rows_per_segment`` rows per pose-to-pose segment, each held ``n_substeps`` steps (0.02 s):
    0.2 s per segment.  Returns ``standing [n]`` and ``standing_fraction``.
    """
    from skillgeo.sim.cpu import interpolate_ctrl, rollout_cpu

    model = nao.load_model(ds.model_xml)
    idx = range(ds.n_traj) if indices is None else indices
    standing, heights, tilts = [], [], []
    for i in idx:
        ctrl = interpolate_ctrl(nao.ctrl_from_qpos(ds.qpos[i]), rows_per_segment)
        out = rollout_cpu(model, ds.qpos[i, 0], ctrl, n_substeps=n_substeps, settle_steps=settle_steps)
        standing.append(out["standing"])
        heights.append(out["final_height"])
        tilts.append(out["final_tilt_deg"])
    standing = np.asarray(standing, bool)
    return {"standing": standing, "standing_fraction": float(standing.mean()) if len(standing) else 0.0,
            "final_height": np.asarray(heights), "final_tilt_deg": np.asarray(tilts)}


def generate(cfg: NaoDataConfig = NaoDataConfig(), progress: bool = True) -> tuple[dict, dict]:
    """Generate stepping data for both legs.

    Returns ``({"left": NaoDataset, "right": NaoDataset}, metrics)``.  ``n_traj_per_leg *
    oversample`` candidates are solved per leg; the first ``n_traj_per_leg`` with every pose SUCCESS are
    kept (all candidates, failed included, if ``cfg.include_failed``).
    """
    if not isinstance(cfg, NaoDataConfig):
        raise ValueError(f"cfg: expected NaoDataConfig, got {type(cfg).__name__}")
    rng = np.random.default_rng(cfg.seed)
    n_cand = int(np.ceil(cfg.n_traj_per_leg * cfg.oversample))
    targets = [sample_steps(cfg, leg, n_cand, rng) for leg in (0, 1)]
    t0 = time.perf_counter()
    both = st.StepTargets(*(np.concatenate([a, b]) if i != 4 else a for i, (a, b) in enumerate(zip(*targets))))
    if progress:
        print(f"[nao data] solving {2 * n_cand} candidate steps x {both.phase.size} poses with {cfg.solver}",
              flush=True)
    sol = _solve(cfg, both)
    wall = time.perf_counter() - t0
    traj_ok = (sol.status == Status.SUCCESS).all(1)
    datasets, metrics = {}, {"config": asdict(cfg), "solver": cfg.solver,
                             "solve_seconds": sol.seconds, "compile_seconds": sol.compile_seconds,
                             "solve_wall_seconds_incl_compile": wall,
                             "seconds_per_trajectory": sol.seconds / (2 * n_cand)}
    for leg, name in ((0, "left"), (1, "right")):
        sl = slice(leg * n_cand, (leg + 1) * n_cand)
        ok = traj_ok[sl]
        if cfg.include_failed:
            keep = np.ones(n_cand, bool)
        else:
            keep = ok & (np.cumsum(ok) <= cfg.n_traj_per_leg)
        tg = st.StepTargets(*(a[sl] if i != 4 else a for i, a in enumerate(both)))
        sub = st.StepSolution(*(a[sl] if isinstance(a, np.ndarray) else a for a in sol))
        ds = dataset_from_solution(tg, sub, keep)
        datasets[name] = ds
        m = {"n_candidates": n_cand, "n_candidates_ok": int(ok.sum()), "n_kept": ds.n_traj,
             "frac_poses_ok": float((sub.status == Status.SUCCESS).mean()),
             "max_residual": float(ds.residual.max()) if ds.n_traj else 0.0,
             "max_com_err_mm": float(sub.com_err[keep].max() * 1e3) if ds.n_traj else 0.0,
             "step_length_range_m": [float(np.ptp(tg.swing_pos[keep][:, [0, -1], 0], 1).min()),
                                     float(np.ptp(tg.swing_pos[keep][:, [0, -1], 0], 1).max())] if ds.n_traj else []}
        m.update(pose_metrics(ds))
        if cfg.playback and ds.n_traj:
            t1 = time.perf_counter()
            pb = playback(ds)
            m["standing_fraction"] = pb["standing_fraction"]
            m["playback_seconds"] = time.perf_counter() - t1
        metrics[name] = m
        if progress:
            print(f"[nao data] {name}: kept {ds.n_traj}/{n_cand} ({int(ok.sum())} fully solved)", flush=True)
    metrics["total_wall_seconds"] = time.perf_counter() - t0
    return datasets, metrics


# ----------------------------------------------------------------------------------------------
# Storage


def save_dataset(path, dataset: NaoDataset) -> Path:
    """Write ``dataset`` to ``path`` (.npz, compressed); returns the path."""
    if not isinstance(dataset, NaoDataset):
        raise ValueError(f"dataset: expected NaoDataset, got {type(dataset).__name__}")
    path = Path(path)
    arrays = {k: np.asarray(getattr(dataset, k)) for k in _ARRAY_KEYS}
    np.savez_compressed(path, format=np.str_(FORMAT), version=np.int64(dataset.version),
                        joint_names=np.asarray(dataset.joint_names, dtype=str),
                        model_xml=np.str_(dataset.model_xml), **arrays)
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def load_dataset(path) -> NaoDataset:
    """Read a dataset written by :func:`save_dataset`.

    Raises ValueError naming the file if it is unreadable/corrupt, not a Nao stepping dataset
    (foreign), of another version, or has inconsistent shapes.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any read failure means a corrupt file
        raise ValueError(f"path: {path} is not a readable .npz dataset ({type(e).__name__}: {e})") from e
    if "format" not in data or str(data["format"]) != FORMAT:
        raise ValueError(f"path: {path} is not a {FORMAT} dataset (foreign file)")
    version = int(data.get("version", -1))
    if version != VERSION:
        raise ValueError(f"path: {path} has dataset version {version}, this code reads version {VERSION}")
    missing = [k for k in (*_ARRAY_KEYS, "joint_names", "model_xml") if k not in data]
    if missing:
        raise ValueError(f"path: {path} lacks keys {missing}")
    q = data["qpos"]
    n, p = q.shape[:2] if q.ndim == 3 else (None, None)
    if q.ndim != 3 or q.shape[2] != nao.NQ or data["swing_target"].shape != (n, p, 3) \
            or data["phase"].shape != (n, p) or data["swing_leg"].shape != (n,):
        raise ValueError(f"path: {path} has inconsistent shapes (qpos {q.shape})")
    kw = {f.name: data[f.name] for f in fields(NaoDataset) if f.name in _ARRAY_KEYS}
    return NaoDataset(**kw, joint_names=tuple(str(s) for s in data["joint_names"]),
                      model_xml=str(data["model_xml"]), version=version)


def concat(*datasets: NaoDataset) -> NaoDataset:
    """Concatenate datasets along trajectories (same model and points)."""
    if not datasets:
        raise ValueError("datasets: need at least one")
    if len({d.model_xml for d in datasets}) != 1:
        raise ValueError("datasets: different models")
    kw = {k: np.concatenate([getattr(d, k) for d in datasets]) for k in _ARRAY_KEYS}
    return NaoDataset(**kw, joint_names=datasets[0].joint_names, model_xml=datasets[0].model_xml)


__all__ = ["NaoDataConfig", "NaoDataset", "FORMAT", "VERSION", "generate", "sample_steps",
           "dataset_from_solution",
           "pose_metrics", "playback", "save_dataset", "load_dataset", "concat"]
