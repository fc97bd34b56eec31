"""C MuJoCo reference rollouts (CPU): play position targets and report whether the robot stays up.

This is the reference that batched MJX rollouts are compared against, so it is one plain
function with array outcomes: :func:`rollout_cpu`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from skillgeo.sim.rotations import tilt_deg


def rollout_cpu(model: mujoco.MjModel, qpos0, ctrl_seq, n_substeps: int = 10, settle_steps: int = 500,
                min_height: float = 0.2, max_tilt_deg: float = 30.0, root_body: int = 1) -> dict:
    """Play ``ctrl_seq`` on ``model`` from rest at ``qpos0`` and report the outcome.

    Each row of ``ctrl_seq [T, nu]`` is held for ``n_substeps`` physics steps, then the last row is
    held for ``settle_steps`` more steps.  The robot "stands" while the root body is higher than
    ``min_height`` (m) and tilted less than ``max_tilt_deg`` from upright.

    Returns a dict of arrays: ``height [T + 1]`` and ``tilt_deg [T + 1]`` of the root after each
    ctrl row (last entry: after settling), ``qpos [T + 1, nq]``, ``standing`` (bool: never fell),
    ``fell_at`` (first row index at which it fell, -1 if never), ``final_height``, ``final_tilt_deg``,
    ``finite`` (no NaN in the state).
    """
    qpos0 = np.asarray(qpos0, dtype=np.float64)
    ctrl_seq = np.asarray(ctrl_seq, dtype=np.float64)
    if qpos0.shape != (model.nq,):
        raise ValueError(f"qpos0: expected shape [{model.nq}], got {qpos0.shape}")
    if ctrl_seq.ndim != 2 or ctrl_seq.shape[1] != model.nu:
        raise ValueError(f"ctrl_seq: expected shape [T, {model.nu}], got {ctrl_seq.shape}")
    if n_substeps < 1:
        raise ValueError(f"n_substeps: need >= 1, got {n_substeps}")
    d = mujoco.MjData(model)
    d.qpos[:] = qpos0
    d.qvel[:] = 0.0
    mujoco.mj_forward(model, d)
    adr = model.jnt_qposadr[model.body_jntadr[root_body]]
    t = ctrl_seq.shape[0]
    height = np.empty(t + 1)
    tilt = np.empty(t + 1)
    qpos = np.empty((t + 1, model.nq))
    fell_at, finite = -1, True
    for i in range(t + 1):
        d.ctrl[:] = ctrl_seq[min(i, t - 1)]
        n = n_substeps if i < t else settle_steps
        for _ in range(n):
            mujoco.mj_step(model, d)
        finite = finite and bool(np.all(np.isfinite(d.qpos)))
        height[i] = d.qpos[adr + 2]
        tilt[i] = float(tilt_deg(d.qpos[adr + 3:adr + 7])) if finite else np.inf
        qpos[i] = d.qpos
        if fell_at < 0 and (not finite or height[i] < min_height or tilt[i] > max_tilt_deg):
            fell_at = i
        if not finite:
            height[i + 1:], tilt[i + 1:], qpos[i + 1:] = np.nan, np.inf, np.nan
            break
    return dict(height=height, tilt_deg=tilt, qpos=qpos, standing=fell_at < 0, fell_at=fell_at,
                final_height=height[-1], final_tilt_deg=tilt[-1], finite=finite)


def interpolate_ctrl(targets, rows_per_segment: int = 10) -> np.ndarray:
    """Linearly interpolate ``targets [P, nu]`` into ``[(P - 1) rows_per_segment + 1, nu]`` rows."""
    targets = np.asarray(targets, dtype=np.float64)
    if targets.ndim != 2 or targets.shape[0] < 1:
        raise ValueError(f"targets: expected shape [P, nu], got {targets.shape}")
    if targets.shape[0] == 1:
        return targets.copy()
    s = np.linspace(0.0, 1.0, rows_per_segment + 1)[:-1]
    seg = targets[:-1, None] + s[None, :, None] * (targets[1:] - targets[:-1])[:, None]
    return np.concatenate([seg.reshape(-1, targets.shape[1]), targets[-1:]], 0)


__all__ = ["rollout_cpu", "interpolate_ctrl"]
