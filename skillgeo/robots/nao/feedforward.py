"""Static feed-forward for the Nao's position servos: targets that make the planned poses *held* poses.

A position servo (``nao.xml``: force ``kp (ctrl - q) - kv qdot``, leg kp 60 N m / rad) given the
planned angles as targets settles where its force balances the load, ``q = ctrl - tau / kp``: under
the swing leg's own weight and the robot's on the support leg the swing foot sags (measured on free
swings in C MuJoCo: 12-14 mm toward the support side, about 10 mm low mid-swing).  This module
computes, for each planned pose ``qpos [nq]`` at rest, the joint torques ``tau`` that hold it
statically, and returns the targets ``ctrl = q + tau / kp``:

* gravity: ``qfrc_bias`` of ``mj_forward`` at ``qvel = 0``;
* the floor: a wrench ``w [6]`` at the support sole (single support: the 6 free-joint rows
  ``J_free^T w = qfrc_bias_free`` determine it) or two wrenches at both soles (double support:
  the same 6 rows, the smallest ``|w|`` of the 12 unknowns, a least-squares split);
* the hip yaw-pitch coupling (a joint equality, one motor on the real robot): the two coupled
  actuators share their summed torque equally, the equality's force takes up the difference.

The torques of the arm and head hold actuators are compensated too.  Targets are clipped to the
actuators' ``ctrlrange``.  Pure numpy + C MuJoCo (one ``mj_forward`` and two ``mj_jacSite`` per pose);
:func:`feedforward_targets` is what the obstacle scene plays (:mod:`skillgeo.experiments.nao_walk.obstacle_scene`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from skillgeo.robots.nao.constants import ctrl_from_qpos

__all__ = ["static_torques", "feedforward_targets"]


def _actuated(model: mujoco.MjModel):
    dof = model.jnt_dofadr[model.actuator_trnid[:, 0]]
    kp = model.actuator_gainprm[:, 0]
    names = [model.actuator(i).name for i in range(model.nu)]
    pair = (names.index("LHipYawPitch"), names.index("RHipYawPitch"))
    return dof, kp, pair


def static_torques(model: mujoco.MjModel, qpos, support) -> np.ndarray:
    """Actuator torques ``[nu]`` that hold ``qpos [nq]`` at rest on ``support``: ``"l"`` / ``"r"`` (that
    sole alone) or ``"lr"`` (both, least-squares split; module docstring)."""
    d = mujoco.MjData(model)
    d.qpos[:] = np.asarray(qpos, float)
    d.qvel[:] = 0.0
    mujoco.mj_forward(model, d)
    bias = d.qfrc_bias.copy()
    J = []
    for s in support:
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, d, jp, jr, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{s}_sole"))
        J.append(np.vstack([jp, jr]))
    A = np.vstack(J)  # [6 k, nv]
    w = np.linalg.lstsq(A[:, :6].T, bias[:6], rcond=None)[0]
    r = bias - A.T @ w
    dof, _, (il, ir) = _actuated(model)
    tau = r[dof]
    tau[il] = tau[ir] = 0.5 * (tau[il] + tau[ir])
    return tau


def feedforward_targets(model: mujoco.MjModel, qpos, supports) -> np.ndarray:
    """Position targets ``[P, nu]`` holding the planned poses ``qpos [P, nq]``, ``supports [P]`` the
    support of each pose (``"l"``, ``"r"``, ``"lr"``; :func:`static_torques`)."""
    qpos = np.asarray(qpos, float)
    _, kp, _ = _actuated(model)
    base = np.asarray(ctrl_from_qpos(qpos))
    tau = np.stack([static_torques(model, q, s) for q, s in zip(qpos, supports)])
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    return np.clip(base + tau / kp, lo, hi)
