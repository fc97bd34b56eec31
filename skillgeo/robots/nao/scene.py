"""The Nao with real obstacles: an MJCF scene and C MuJoCo playback that counts obstacle contacts.

:func:`scene_model` compiles ``nao.xml`` with capsule obstacles ``[m, 7]`` (world frame: ends ``a``,
``b`` and a radius, :mod:`skillgeo.robots.nao.leg_geometry`) and boxes ``[k, 6]`` as static world
geoms that *collide* with every robot geom: the obstacles get ``contype 0, conaffinity 6`` and, in
this scene only, every robot geom but the feet (thigh, shin, torso, head and arm capsules and
spheres, ``contype 0`` in ``nao.xml``: they collide with nothing) gets ``contype 4``, so the foot
boxes (``contype 2``) and all other robot geoms make contacts with an obstacle, and nothing else
changes (the floor, ``contype 1 / conaffinity 2``, still meets only the feet; the other robot geoms
meet no robot geom: their ``conaffinity`` stays 0).  :func:`play_cpu` also measures every robot geom
by ``mj_geomDistance`` against each obstacle after every control row;
:mod:`skillgeo.robots.nao.scene_mjx` plays the same scene in MJX.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from skillgeo.robots.nao.model import MODEL_PATH
from skillgeo.sim.cpu import interpolate_ctrl
from skillgeo.sim.rotations import tilt_deg

__all__ = ["OBSTACLE_PREFIX", "LEG_CAPSULES", "scene_model", "scene_xml", "play_cpu", "to_world"]

OBSTACLE_PREFIX = "obstacle"
LEG_CAPSULES = ("LThigh_geom", "LTibia_geom", "RThigh_geom", "RTibia_geom")


def to_world(capsules, boxes, support_xy) -> tuple[np.ndarray, np.ndarray]:
    """Capsules ``[m, 7]`` and boxes ``[k, 6]`` in frame S (support sole flat at ``support_xy [2]``,
    z = 0) to world."""
    off = np.array([support_xy[0], support_xy[1], 0.0])
    cap = np.asarray(capsules, float).reshape(-1, 7).copy()
    cap[:, :3] += off
    cap[:, 3:6] += off
    box = np.asarray(boxes, float).reshape(-1, 6).copy()
    box[:, :3] += off
    return cap, box


def scene_xml(capsules_world, boxes_world=None) -> str:
    """The MJCF text of :func:`scene_model` (for the offscreen renderer)."""
    spec = _scene_spec(capsules_world, boxes_world)
    spec.compile()
    return spec.to_xml()


def scene_model(capsules_world, boxes_world=None) -> mujoco.MjModel:
    """``nao.xml`` plus colliding obstacles (module docstring): capsules ``[m, 7]`` (world; a sphere
    where ``a = b``) and axis-aligned boxes ``[k, 6]`` (centre, half sizes), named ``obstacle<i>``."""
    return _scene_spec(capsules_world, boxes_world).compile()


def _scene_spec(capsules_world, boxes_world):
    spec = mujoco.MjSpec.from_file(str(MODEL_PATH))
    for g in spec.geoms:
        if g.name not in ("floor", "l_foot", "r_foot"):
            g.contype = 4
    for i, o in enumerate(np.asarray(capsules_world, float).reshape(-1, 7)):
        a, b, r = o[:3], o[3:6], o[6]
        if np.linalg.norm(b - a) < 1e-9:
            spec.worldbody.add_geom(name=f"{OBSTACLE_PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=a,
                                    size=[r, 0, 0], contype=0, conaffinity=6, rgba=[0.9, 0.2, 0.2, 0.8])
        else:
            spec.worldbody.add_geom(name=f"{OBSTACLE_PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                                    fromto=np.r_[a, b], size=[r, 0, 0], contype=0, conaffinity=6,
                                    rgba=[0.9, 0.2, 0.2, 0.8])
    m = len(np.asarray(capsules_world).reshape(-1, 7))
    for i, bx in enumerate(np.zeros((0, 6)) if boxes_world is None else np.asarray(boxes_world, float).reshape(-1, 6)):
        spec.worldbody.add_geom(name=f"{OBSTACLE_PREFIX}{m + i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=bx[:3],
                                size=bx[3:], contype=0, conaffinity=6, rgba=[0.9, 0.5, 0.2, 0.8])
    return spec


def play_cpu(model: mujoco.MjModel, qpos0, targets, swing_leg: int, goal_xy, *, rows_per_segment: int = 5,
             n_substeps: int = 10, settle_steps: int = 250, min_height: float = 0.2,
             max_tilt_deg: float = 30.0, swing_rows=None) -> dict:
    """Play position targets ``[P, nu]`` from rest at ``qpos0`` in a :func:`scene_model` (the time scaling
    of :mod:`skillgeo.robots.nao.rollout`) and report: ``stable``, ``foot_error`` (m, swing sole x-y
    after settling vs ``goal_xy``), ``contact_steps`` (physics steps with a contact between an obstacle
    and any robot geom), ``contact_geoms`` (the robot geoms involved), ``min_distance`` (m, smallest
    ``mj_geomDistance`` between an obstacle and any robot geom after any row; negative: overlap),
    ``closest_geom``, ``max_support_slip`` (m) and ``swing_floor_force`` (N s, the swing foot's normal
    floor impulse over the control rows ``swing_rows = (lo, hi)``, default none: how hard the
    swing foot scuffs the floor) and ``sole_rows [T + 1, 3]`` (the swing sole, world, after every
    control row; NaN after a non-finite state)."""
    d = mujoco.MjData(model)
    d.qpos[:] = np.asarray(qpos0, float)
    d.qvel[:] = 0.0
    mujoco.mj_forward(model, d)
    obs = [g for g in range(model.ngeom) if (model.geom(g).name or "").startswith(OBSTACLE_PREFIX)]
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    robot = [g for g in range(model.ngeom) if g != floor and g not in obs]
    sw_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "l_foot" if swing_leg == 0 else "r_foot")
    sw_site = "l_sole" if swing_leg == 0 else "r_sole"
    su_site = "r_sole" if swing_leg == 0 else "l_sole"
    sup0 = d.site(su_site).xpos[:2].copy()
    ctrl = interpolate_ctrl(np.asarray(targets, float), rows_per_segment)
    T = len(ctrl)
    lo, hi = (0, 0) if swing_rows is None else swing_rows
    contact_steps, geoms, dmin, closest, slip, impulse = 0, set(), np.inf, None, 0.0, 0.0
    fell, finite = False, True
    f6 = np.zeros(6)
    sole_rows = np.full((T + 1, 3), np.nan)
    t0 = time.perf_counter()
    for i in range(T + 1):
        d.ctrl[:] = ctrl[min(i, T - 1)]
        n = n_substeps if i < T else settle_steps
        for _ in range(n):
            mujoco.mj_step(model, d)
            hit = False
            for c in range(d.ncon):
                con = d.contact[c]
                g1, g2 = int(con.geom1), int(con.geom2)
                if (g1 in obs) != (g2 in obs) and con.dist < 0:
                    hit = True
                    geoms.add(model.geom(g2 if g1 in obs else g1).name)
                if lo <= i < hi and {g1, g2} == {floor, sw_geom}:
                    mujoco.mj_contactForce(model, d, c, f6)
                    impulse += abs(f6[0]) * model.opt.timestep
            contact_steps += int(hit)
        if not np.all(np.isfinite(d.qpos)):
            finite = False
            break
        if d.qpos[2] < min_height or tilt_deg(d.qpos[3:7]) > max_tilt_deg:
            fell = True
        slip = max(slip, float(np.linalg.norm(d.site(su_site).xpos[:2] - sup0)))
        sole_rows[i] = d.site(sw_site).xpos
        for o in obs:
            for g in robot:
                dist = mujoco.mj_geomDistance(model, d, g, o, 1.0, None)
                if dist < dmin:
                    dmin, closest = dist, model.geom(g).name
    err = float(np.linalg.norm(d.site(sw_site).xpos[:2] - np.asarray(goal_xy))) if finite else np.nan
    return {"stable": bool(finite and not fell), "foot_error": err, "contact_steps": int(contact_steps),
            "contact_geoms": sorted(geoms), "min_distance": float(dmin), "closest_geom": closest,
            "max_support_slip": slip, "swing_floor_force": float(impulse), "sole_rows": sole_rows, "seconds": time.perf_counter() - t0}
