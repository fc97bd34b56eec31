"""Developer tool: write ``nao.xml`` from the Nao H25 V5.0 figures in ``nao_h25_v50.yaml``.

The yaml holds the figures (masses, COMs, inertias, joint frames, axes, limits, efforts,
velocities) of the public Nao H25 V5.0 URDF shipped in qibullet 1.4.6
(``qibullet/robot_data/nao.urdf``).  Links attached by fixed joints (sensor frames, sole
frames) and the finger links (mimic joints of LHand/RHand, taken at angle 0) are merged
into the body that carries them: mass, COM and inertia are combined exactly
(parallel-axis theorem), so the total mass equals the URDF's.

Usage: ``python -m skillgeo.robots.nao._make_xml [--check] [path/to/nao_h25_v50.yaml]`` (default: the
copy beside this script; ``--check``: compare with the committed nao.xml instead of writing it).
The generated XML is committed; this script only documents how it was made.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import yaml

from skillgeo.robots.nao.constants import (
    FOOT_HALF, FOOT_X, HEAD_JOINTS, HOLD_POSE, JOINT_NAMES, LARM_JOINTS, LLEG_JOINTS, RARM_JOINTS, RLEG_JOINTS,
    SOLE_Z,
)
from skillgeo.sim.rotations import rpy_to_mat

#: The figures, committed beside this script (a copy of the project's shared nao_h25_v50.yaml).
YAML_DEFAULT = Path(__file__).with_name("nao_h25_v50.yaml")

# Joints that become MuJoCo hinges (26 = 25 DoF of the Nao H25 + the coupled RHipYawPitch).
HEAD, LLEG, RLEG, LARM, RARM = HEAD_JOINTS, LLEG_JOINTS, RLEG_JOINTS, LARM_JOINTS, RARM_JOINTS
HINGES = JOINT_NAMES

LEG_KP = 60.0  # N m / rad (position servo gain, leg joints)
LEG_KV = 0.5  # N m s / rad
HOLD_KP = 30.0  # arm/head hold gain
HOLD_KV = 0.2
ARMATURE = 0.01
DAMPING = 0.5


def _inertia(link):
    i = link["inertia_kgm2"]
    return np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                     [i["ixz"], i["iyz"], i["izz"]]], dtype=float)


def _f(x):
    return " ".join(f"{v:.9g}" for v in x)


def build(yaml_path=YAML_DEFAULT) -> str:
    """MJCF text of the Nao from the figures in ``yaml_path``."""
    d = yaml.safe_load(Path(yaml_path).read_text())
    links, joints = d["links"], d["joints"]
    by_child = {j["child"]: j for j in joints}
    hinge_child = {j["child"]: j for j in joints if j["name"] in HINGES}
    kept = {"torso"} | set(hinge_child)

    # Merge every other link into its nearest kept ancestor (transform at zero joint angles).
    merged = {k: [] for k in kept}  # body -> list of (mass, com [3], inertia [3,3]) in body frame
    for name, link in links.items():
        m = float(link["mass_kg"])
        p, r, cur = np.zeros(3), np.eye(3), name
        while cur not in kept:
            j = by_child.get(cur)
            if j is None:  # base_link (root, mass 1e-10): attach to torso at identity
                cur = "torso"
                break
            rj = rpy_to_mat(j["origin_rpy_rad"])
            p = np.asarray(j["origin_xyz_m"], float) + rj @ p
            r = rj @ r
            cur = j["parent"]
        if m <= 0:
            continue
        rc = rpy_to_mat(link["com_rpy_rad"])
        com = p + r @ np.asarray(link["com_xyz_m"], float)
        inertia = (r @ rc) @ _inertia(link) @ (r @ rc).T
        merged[cur].append((m, com, inertia))

    def inertial(body):
        parts = merged[body]
        mass = sum(m for m, _, _ in parts)
        com = sum(m * c for m, c, _ in parts) / mass
        inertia = np.zeros((3, 3))
        for m, c, i in parts:
            dlt = c - com
            inertia += i + m * (dlt @ dlt * np.eye(3) - np.outer(dlt, dlt))
        if mass < 1e-4:  # tiny gripper bodies: keep a valid, isotropic inertia
            inertia = np.eye(3) * max(np.max(np.diag(inertia)), 1e-9)
        full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
        src = ", ".join(sorted({n for n in links if _owner(n) == body}))
        return (f'<inertial pos="{_f(com)}" mass="{mass:.9g}" fullinertia="{_f(full)}"/>'
                f"  <!-- yaml links merged: {src} -->")

    def _owner(name):
        cur = name
        while cur not in kept:
            j = by_child.get(cur)
            if j is None:
                return "torso"
            cur = j["parent"]
        return cur

    children = {}
    for j in joints:
        if j["name"] in HINGES:
            children.setdefault(j["parent"], []).append(j)
    for v in children.values():
        v.sort(key=lambda j: HINGES.index(j["name"]))

    def geoms(body, ind):
        s = []
        vis = 'contype="0" conaffinity="0" group="1"'
        if body == "torso":
            s.append(f'<geom name="torso_geom" type="capsule" fromto="-0.01 0 -0.06 -0.01 0 0.1" size="0.05" {vis} rgba="0.9 0.9 0.9 1"/>')
            s.append('<site name="torso" pos="0 0 0" size="0.01"/>')
            s.append('<site name="pelvis" pos="0 0 -0.085" size="0.01"/>')
        elif body == "Head":
            s.append(f'<geom name="head_geom" type="sphere" pos="0 0 0.055" size="0.06" {vis} rgba="0.9 0.9 0.9 1"/>')
        elif body in ("LThigh", "RThigh"):
            s.append(f'<geom name="{body}_geom" type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.03" {vis}/>')
        elif body in ("LTibia", "RTibia"):
            s.append(f'<geom name="{body}_geom" type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.025" {vis}/>')
        elif body in ("l_ankle", "r_ankle"):
            side = body[0]
            s.append(f'<geom name="{side}_foot" type="box" pos="{FOOT_X} 0 {SOLE_Z + FOOT_HALF[2]:.6g}" '
                     f'size="{_f(FOOT_HALF)}" contype="2" conaffinity="1" condim="3" friction="1.0 0.02 0.001" '
                     f'rgba="0.3 0.3 0.8 1"/>  <!-- published sole size 0.16 x 0.088 m -->')
            s.append(f'<site name="{side}_sole" pos="0 0 {SOLE_Z}" size="0.005"/>  '
                     f'<!-- URDF {side}_sole frame (LLeg/RLeg_effector_fixedjoint) -->')
        elif body in ("LBicep", "RBicep"):
            sy = 0.015 if body[0] == "L" else -0.015
            s.append(f'<geom name="{body}_geom" type="capsule" fromto="0.01 0 0 0.095 {sy} 0" size="0.02" {vis}/>')
        elif body in ("LForeArm", "RForeArm"):
            s.append(f'<geom name="{body}_geom" type="capsule" fromto="0 0 0 0.05 0 0" size="0.018" {vis}/>')
        elif body in ("l_wrist", "r_wrist"):
            s.append(f'<geom name="{body}_geom" type="capsule" fromto="0 0 0 0.05 0 -0.01" size="0.015" {vis}/>')
        return ["  " * ind + x for x in s]

    def emit(body, ind, j=None):
        out = []
        pad = "  " * ind
        if j is None:
            out.append(f'{pad}<body name="torso" pos="0 0 0.333" childclass="nao">')
            out.append(f'{pad}  <freejoint name="root"/>')
        else:
            rpy = j["origin_rpy_rad"]
            assert not any(rpy), "hinge frames of the Nao have zero rpy"
            lim = j["limit"]
            out.append(f'{pad}<body name="{body}" pos="{_f(j["origin_xyz_m"])}">')
            out.append(f'{pad}  <joint name="{j["name"]}" axis="{_f(j["axis"])}" '
                       f'range="{lim["lower"]:.9g} {lim["upper"]:.9g}" '
                       f'actuatorfrcrange="{-lim["effort"]:.9g} {lim["effort"]:.9g}"/>'
                       f'  <!-- effort {lim["effort"]} N m, velocity {lim["velocity"]} rad/s -->')
        out.append(pad + "  " + inertial(body))
        out += geoms(body, ind + 1)
        for cj in children.get(body, []):
            out += emit(cj["child"], ind + 1, cj)
        out.append(f"{pad}</body>")
        return out

    jl = {j["name"]: j for j in joints}
    acts = []
    for n in LLEG + RLEG:
        e = jl[n]["limit"]["effort"]
        acts.append(f'    <position name="{n}" joint="{n}" kp="{LEG_KP}" kv="{LEG_KV}" '
                    f'forcerange="{-e:.9g} {e:.9g}" ctrlrange="{jl[n]["limit"]["lower"]:.9g} {jl[n]["limit"]["upper"]:.9g}"/>')
    for n in HEAD + LARM + RARM:
        e = jl[n]["limit"]["effort"]
        acts.append(f'    <position name="{n}" joint="{n}" kp="{HOLD_KP}" kv="{HOLD_KV}" '
                    f'forcerange="{-e:.9g} {e:.9g}" ctrlrange="{jl[n]["limit"]["lower"]:.9g} {jl[n]["limit"]["upper"]:.9g}"/>')

    body_lines = emit("torso", 2)
    hold = " ".join(f"{HOLD_POSE[n]:g}" for n in HEAD + LARM + RARM)
    xml = f"""<!--
  Nao H25 V5.0 for MuJoCo / MJX (skillgeo).  Generated by skillgeo/robots/nao/_make_xml.py.
  Figures from skillgeo's nao_h25_v50.yaml, which holds the figures of the public Nao H25 V5.0
  URDF in PyPI package qibullet 1.4.6 (qibullet/robot_data/nao.urdf):
    - body pos        = URDF joint origin_xyz (all hinge frames have zero rpy)
    - joint axis/range, actuator forcerange = URDF axis, limit lower/upper, limit effort
    - inertial        = URDF link mass / COM / inertia; sensor, sole, gaze, base_link and finger
                        links (fixed or mimic joints, at angle 0) merged into their carrier body
    - foot boxes      = published sole size 0.16 x 0.088 m (yaml notes); sole site = URDF l_sole/r_sole
  Not from the URDF (choices of this model): collision primitives, gains (leg kp {LEG_KP}, hold kp {HOLD_KP}),
  armature {ARMATURE}, damping {DAMPING}, solver options, hold pose of arms/head (listed at the end).
  Joints: 26 hinges = 25 DoF + RHipYawPitch, coupled to LHipYawPitch by a joint equality (one motor
  on the real robot).  Leg joints (12) have position actuators; arms/head (14) have stiffer hold
  actuators whose targets are the hold pose.  Only the foot boxes collide, and only with the floor.
-->
<mujoco model="nao_h25_v50">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" iterations="4" ls_iterations="8" solver="Newton" cone="pyramidal"/>
  <default>
    <default class="nao">
      <joint type="hinge" armature="{ARMATURE}" damping="{DAMPING}" limited="true"/>
      <geom rgba="0.8 0.8 0.8 1" density="0"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="5 5 0.1" contype="1" conaffinity="2" rgba="0.5 0.6 0.5 1"/>
{chr(10).join(body_lines)}
  </worldbody>
  <equality>
    <joint name="hip_yaw_pitch_coupling" joint1="RHipYawPitch" joint2="LHipYawPitch" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
{chr(10).join(acts)}
  </actuator>
  <!-- hold pose (rad) of HeadYaw HeadPitch, L arm (6), R arm (6): {hold} -->
</mujoco>
"""
    return xml


def main(argv) -> int:
    """``[yaml]``: write nao.xml; ``--check [yaml]``: exit 1 unless the built XML equals the committed one."""
    check = "--check" in argv
    args = [a for a in argv if a != "--check"]
    xml = build(args[0] if args else YAML_DEFAULT)
    out = Path(__file__).with_name("nao.xml")
    if check:
        same = xml == out.read_text()
        print(f"{out} {'matches' if same else 'DIFFERS FROM'} the figures")
        return 0 if same else 1
    out.write_text(xml)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
