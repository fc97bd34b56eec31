"""The compiled Nao model: MJCF text, loaders (the packaged model compiled once, on first use), joint
limits and the default standing pose."""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

from skillgeo.robots.nao.constants import DEFAULT_KNEE_BEND, HOLD_POSE, LEG_JOINTS, qpos_indices

__all__ = ["MODEL_PATH", "model_xml", "load_model", "packaged_model", "joint_limits", "default_pose"]

MODEL_PATH = Path(__file__).with_name("nao.xml")


def model_xml() -> str:
    """The exact MJCF text of the model."""
    return MODEL_PATH.read_text()


def load_model(xml: str | None = None) -> mujoco.MjModel:
    """Compile the Nao model (from ``xml`` text if given, else ``nao.xml``): a fresh ``MjModel``."""
    return mujoco.MjModel.from_xml_string(model_xml() if xml is None else xml)


@functools.cache
def packaged_model() -> mujoco.MjModel:
    """The packaged model, compiled on the first call and shared (read it, do not modify it)."""
    return load_model()


def joint_limits(names=LEG_JOINTS) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits ``([n], [n])`` (rad) of the named hinges (URDF figures)."""
    m = packaged_model()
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
    m = packaged_model()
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
