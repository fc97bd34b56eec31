"""Nao H25 V5.0 model for MuJoCo / MJX.

``nao.xml`` (written by ``_make_xml.py`` from the figures of the public Nao H25 V5.0 URDF in
``nao_h25_v50.yaml``, see its header) has a free-floating torso, 26 hinges (25 DoF: RHipYawPitch is
coupled to LHipYawPitch by a joint equality), 12 position-actuated leg joints and 14 stiffly held
arm/head joints (position actuators whose targets are :data:`HOLD_POSE`).  Only the sole boxes touch
the floor.

Modules: ``constants`` (names, qpos/ctrl layout, figures; no MuJoCo), ``model`` (MJCF, lazy
loader, limits, default pose), ``kinematics`` (full FK, leg chain, support-frame quantities),
``steps`` (training-data IK), ``data`` (datasets), ``skills`` (skill manifolds), ``generate`` (step
generation), ``rollout`` (batched MJX plays), ``plots``, ``export`` (datasets as
`skillgeo learn` demonstrations on ``nao.xml``), ``leg_geometry`` / ``leg_obstacles`` (the legs'
collision geometry and obstacles it must avoid), ``scene`` / ``scene_mjx`` (those obstacles as
colliding geoms, in C MuJoCo and MJX), ``feedforward`` (static feed-forward servo targets).  Importing this package compiles nothing.
"""

from __future__ import annotations

from skillgeo.robots.nao.constants import (
    ACTUATOR_NAMES, DEFAULT_KNEE_BEND, FOOT_HALF, FOOT_OFFSET, HEAD_JOINTS, HOLD_JOINTS, HOLD_POSE,
    HOLD_QPOS_IDX, JOINT_NAMES, LARM_JOINTS, LEG_JOINTS, LEG_QPOS_IDX, LLEG_JOINTS, NQ, NU, RARM_JOINTS,
    RLEG_JOINTS, Z_JOINTS, Z_QPOS_IDX, ctrl_from_qpos, qpos_indices,
)
from skillgeo.robots.nao.model import (
    MODEL_PATH, default_pose, joint_limits, load_model, model_xml, packaged_model,
)

__all__ = [
    "MODEL_PATH", "LEG_JOINTS", "HOLD_JOINTS", "JOINT_NAMES", "ACTUATOR_NAMES", "HOLD_POSE",
    "HEAD_JOINTS", "LARM_JOINTS", "RARM_JOINTS", "LLEG_JOINTS", "RLEG_JOINTS", "LEG_QPOS_IDX",
    "HOLD_QPOS_IDX", "Z_JOINTS", "Z_QPOS_IDX", "NQ", "NU", "DEFAULT_KNEE_BEND", "FOOT_HALF", "FOOT_OFFSET",
    "model_xml", "load_model", "packaged_model", "qpos_indices", "joint_limits", "default_pose",
    "ctrl_from_qpos",
]
