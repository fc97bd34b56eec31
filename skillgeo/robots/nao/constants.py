"""Nao H25 V5.0 layout and figures: joint names, qpos/ctrl layout, hold pose, foot box (no MuJoCo here).

qpos layout ``[NQ = 33]``: ``[0:3]`` torso position (world), ``[3:7]`` torso quaternion (w, x, y, z),
``[7:33]`` hinges in :data:`JOINT_NAMES` order (one qpos per hinge, so ``qpos index = 7 + position
in JOINT_NAMES``; tests/test_nao_model.py checks this against the compiled model).  ctrl layout
``[NU = 26]``: :data:`ACTUATOR_NAMES` (12 leg joints, then head and arms).  ``nao.xml`` is written
from these names and figures by ``_make_xml.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "HEAD_JOINTS", "LLEG_JOINTS", "RLEG_JOINTS", "LARM_JOINTS", "RARM_JOINTS", "LEG_JOINTS", "HOLD_JOINTS",
    "JOINT_NAMES", "ACTUATOR_NAMES", "HOLD_POSE", "DEFAULT_KNEE_BEND", "NQ", "NU", "Z_JOINTS",
    "FOOT_HALF", "FOOT_X", "SOLE_Z", "FOOT_OFFSET", "qpos_indices", "LEG_QPOS_IDX", "HOLD_QPOS_IDX",
    "Z_QPOS_IDX", "ctrl_from_qpos",
]

HEAD_JOINTS = ("HeadYaw", "HeadPitch")
LLEG_JOINTS = ("LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll")
RLEG_JOINTS = ("RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll")
LARM_JOINTS = ("LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw", "LHand")
RARM_JOINTS = ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand")
#: The 12 leg/hip joints (left then right), the order of the leg actuators.
LEG_JOINTS = LLEG_JOINTS + RLEG_JOINTS
#: Head and arm joints, held at :data:`HOLD_POSE` by stiff position actuators.
HOLD_JOINTS = HEAD_JOINTS + LARM_JOINTS + RARM_JOINTS
#: All 26 hinges in qpos order (qpos[7:]).
JOINT_NAMES = HEAD_JOINTS + LLEG_JOINTS + RLEG_JOINTS + LARM_JOINTS + RARM_JOINTS
ACTUATOR_NAMES = LEG_JOINTS + HOLD_JOINTS
#: Hold pose (rad) of the head and arms (arms down along the body, elbows slightly bent, hands closed).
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
#: Leg joints that are independent unknowns (RHipYawPitch follows LHipYawPitch): 11.
Z_JOINTS = tuple(n for n in LEG_JOINTS if n != "RHipYawPitch")

#: Foot collision box (``l_foot``/``r_foot``): half sizes (m), the published sole 0.16 m x 0.088 m.
FOOT_HALF = (0.08, 0.044, 0.005)
#: Box centre x (m) ahead of the ankle (the FSR centroid, from the FSR frame offsets in the yaml).
FOOT_X = 0.02
#: Sole site z (m) in the ankle frame (LLeg_effector_fixedjoint in the yaml).
SOLE_Z = -0.04511
#: Foot box centre [3] in the sole frame (the box's bottom face lies on the sole).
FOOT_OFFSET = (FOOT_X, 0.0, FOOT_HALF[2])


def qpos_indices(names=LEG_JOINTS) -> np.ndarray:
    """qpos addresses ``[len(names)]`` (int64) of the named hinges."""
    out = []
    for n in names:
        if n not in JOINT_NAMES:
            raise ValueError(f"names: unknown joint {n!r}")
        out.append(7 + JOINT_NAMES.index(n))
    return np.asarray(out, dtype=np.int64)


LEG_QPOS_IDX = qpos_indices(LEG_JOINTS)
HOLD_QPOS_IDX = qpos_indices(HOLD_JOINTS)
#: qpos addresses [11] of the 11 independent leg angles (:data:`Z_JOINTS`).
Z_QPOS_IDX = qpos_indices(Z_JOINTS)


def ctrl_from_qpos(qpos):
    """Position targets ``[..., NU]`` reproducing the hinge angles of ``qpos [..., NQ]``.

    numpy in, numpy out; a JAX array (or tracer) in, JAX out (jit/vmap friendly).
    """
    xp = jnp if isinstance(qpos, jax.Array) else np
    qpos = xp.asarray(qpos)
    if qpos.ndim == 0 or qpos.shape[-1] != NQ:
        raise ValueError(f"qpos: expected shape [..., {NQ}], got {qpos.shape}")
    return xp.concatenate([qpos[..., LEG_QPOS_IDX], qpos[..., HOLD_QPOS_IDX]], axis=-1)
