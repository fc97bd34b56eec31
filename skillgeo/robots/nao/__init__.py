"""Nao H25 V5.0 model for MuJoCo / MJX.

``nao.xml`` (written from the figures of the public Nao H25 V5.0 URDF, see its header) has a
free-floating torso, 26 hinges (25 DoF: RHipYawPitch is coupled to LHipYawPitch by a joint
equality), 12 position-actuated leg joints and 14 stiffly held arm/head joints
(position actuators whose targets are :data:`HOLD_POSE`).  Only the sole boxes touch the floor.

qpos layout ``[nq = 33]``: ``[0:3]`` torso position (world), ``[3:7]`` torso quaternion (w, x, y, z),
``[7:33]`` hinges in :data:`JOINT_NAMES` order.  ctrl layout ``[nu = 26]``: :data:`ACTUATOR_NAMES`
(12 leg joints, then head and arms).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

MODEL_PATH = Path(__file__).with_name("nao.xml")

HEAD_JOINTS = ("HeadYaw", "HeadPitch")
LLEG_JOINTS = ("LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll")
RLEG_JOINTS = ("RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll")
LARM_JOINTS = ("LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw", "LHand")
RARM_JOINTS = ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand")
#: The 12 leg/hip joints (left then right), the order of the leg actuators.
LEG_JOINTS = LLEG_JOINTS + RLEG_JOINTS
HOLD_JOINTS = HEAD_JOINTS + LARM_JOINTS + RARM_JOINTS
#: All 26 hinges in qpos order (qpos[7:]).
JOINT_NAMES = HEAD_JOINTS + LLEG_JOINTS + RLEG_JOINTS + LARM_JOINTS + RARM_JOINTS
ACTUATOR_NAMES = LEG_JOINTS + HOLD_JOINTS
#: Hold pose (rad) of the head and arms (arms down, elbows slightly bent).
HOLD_POSE = {
    "HeadYaw": 0.0, "HeadPitch": 0.0,
    "LShoulderPitch": 1.45, "LShoulderRoll": 0.15, "LElbowYaw": -1.2, "LElbowRoll": -0.5,
    "LWristYaw": 0.0, "LHand": 0.0,
    "RShoulderPitch": 1.45, "RShoulderRoll": -0.15, "RElbowYaw": 1.2, "RElbowRoll": 0.5,
    "RWristYaw": 0.0, "RHand": 0.0,
}
#: Default knee bend (rad): hip pitch -a, knee 2a, ankle pitch -a keeps soles flat, torso upright.
DEFAULT_KNEE_BEND = 0.35
NQ = 33
NU = 26


def model_xml() -> str:
    """The exact MJCF text of the model."""
    return MODEL_PATH.read_text()


def load_model(xml: str | None = None) -> mujoco.MjModel:
    """Compile the Nao model (from ``xml`` text if given, else ``nao.xml``)."""
    return mujoco.MjModel.from_xml_string(model_xml() if xml is None else xml)


@lru_cache(maxsize=1)
def _model() -> mujoco.MjModel:
    return load_model()


def qpos_indices(names=LEG_JOINTS) -> np.ndarray:
    """qpos addresses ``[len(names)]`` of the named hinges."""
    m = _model()
    out = []
    for n in names:
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        if jid < 0:
            raise ValueError(f"names: unknown joint {n!r}")
        out.append(int(m.jnt_qposadr[jid]))
    return np.asarray(out, dtype=np.int64)


LEG_QPOS_IDX = qpos_indices(LEG_JOINTS)
HOLD_QPOS_IDX = qpos_indices(HOLD_JOINTS)


def joint_limits(names=LEG_JOINTS) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits ``([n], [n])`` (rad) of the named hinges (URDF figures)."""
    m = _model()
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    if min(ids) < 0:
        raise ValueError(f"names: unknown joint in {names}")
    r = m.jnt_range[ids]
    return r[:, 0].copy(), r[:, 1].copy()


def default_pose(knee_bend: float = DEFAULT_KNEE_BEND) -> np.ndarray:
    """Standing pose ``[nq]``: knees bent by ``2 * knee_bend``, both soles flat on the floor at z = 0.

    Hip pitch ``-a``, knee ``2a``, ankle pitch ``-a`` (a = knee_bend) keep soles parallel to the
    torso; the torso height is set so that the sole sites lie at z = 0.
    """
    m = _model()
    q = m.qpos0.copy()
    for n, v in HOLD_POSE.items():
        q[qpos_indices([n])[0]] = v
    for side in "LR":
        q[qpos_indices([f"{side}HipPitch"])[0]] = -knee_bend
        q[qpos_indices([f"{side}KneePitch"])[0]] = 2 * knee_bend
        q[qpos_indices([f"{side}AnklePitch"])[0]] = -knee_bend
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    q[2] -= d.site("l_sole").xpos[2]
    return q


def ctrl_from_qpos(qpos) -> np.ndarray:
    """Position targets ``[..., nu]`` reproducing the hinge angles of ``qpos [..., nq]``."""
    qpos = np.asarray(qpos)
    if qpos.shape[-1] != NQ:
        raise ValueError(f"qpos: expected shape [..., {NQ}], got {qpos.shape}")
    return np.concatenate([qpos[..., LEG_QPOS_IDX], qpos[..., HOLD_QPOS_IDX]], axis=-1)


__all__ = [
    "MODEL_PATH", "LEG_JOINTS", "HOLD_JOINTS", "JOINT_NAMES", "ACTUATOR_NAMES", "HOLD_POSE",
    "LLEG_JOINTS", "RLEG_JOINTS", "LEG_QPOS_IDX", "HOLD_QPOS_IDX", "NQ", "NU",
    "model_xml", "load_model", "qpos_indices", "joint_limits", "default_pose", "ctrl_from_qpos",
]
