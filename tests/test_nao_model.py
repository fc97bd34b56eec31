"""Nao MJCF: structure, figures from the yaml, default pose, standing in C MuJoCo."""

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

import skillgeo.robots.nao as nao

ROOT = Path(__file__).resolve().parents[1]
YAML = Path(nao.__file__).with_name("nao_h25_v50.yaml")  # the figures, committed in the package


@pytest.fixture(scope="module")
def model():
    return nao.load_model()


@pytest.fixture(scope="module")
def figures():
    d = yaml.safe_load(YAML.read_text())
    return d, {j["name"]: j for j in d["joints"]}


def test_structure(model):
    assert model.nq == 33 and model.nv == 32 and model.nu == 26
    types = [int(t) for t in model.jnt_type]
    assert types[0] == int(mujoco.mjtJoint.mjJNT_FREE) and model.jnt_bodyid[0] == 1
    assert model.body_parentid[1] == 0  # free joint on the top-level torso body
    assert types[1:] == [int(mujoco.mjtJoint.mjJNT_HINGE)] * 26
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
    assert names == ["root", *nao.JOINT_NAMES]
    # 26 hinges, one joint equality -> 25 independent DoF (Nao H25)
    assert model.neq == 1 and int(model.eq_type[0]) == int(mujoco.mjtEq.mjEQ_JOINT)
    j1, j2 = model.eq_obj1id[0], model.eq_obj2id[0]
    assert {names[j1], names[j2]} == {"LHipYawPitch", "RHipYawPitch"}
    np.testing.assert_allclose(model.eq_data[0, :5], [0, 1, 0, 0, 0])
    assert len(nao.LEG_JOINTS) == 12 and len(set(nao.JOINT_NAMES)) == 26
    for s in ("l_sole", "r_sole", "torso", "pelvis"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) >= 0
    assert model.opt.timestep == pytest.approx(0.002)


def test_figures_match_yaml(model, figures):
    d, joints = figures
    assert model.body_mass.sum() == pytest.approx(d["total_mass_kg"], abs=1e-6)
    for i, name in enumerate(nao.ACTUATOR_NAMES):
        j = joints[name]
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) == name
        np.testing.assert_allclose(model.actuator_forcerange[i], [-j["limit"]["effort"], j["limit"]["effort"]])
        assert model.actuator_forcelimited[i]
    for name in nao.JOINT_NAMES:
        j = joints[name]
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_allclose(model.jnt_range[jid], [j["limit"]["lower"], j["limit"]["upper"]])
        ax = np.asarray(j["axis"], float)
        np.testing.assert_allclose(model.jnt_axis[jid], ax / np.linalg.norm(ax), atol=1e-9)
        bid = model.jnt_bodyid[jid]
        np.testing.assert_allclose(model.body_pos[bid], j["origin_xyz_m"], atol=1e-12)
    # leg link masses (no merged children of any weight)
    for link in ("LThigh", "RTibia", "LHip"):
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
        assert model.body_mass[bid] == pytest.approx(d["links"][link]["mass_kg"], rel=1e-9)


def test_xml_is_built_from_the_committed_figures():
    r = subprocess.run([sys.executable, "-m", "skillgeo.robots.nao._make_xml", "--check"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_layout_constants_match_model(model):
    """The qpos/ctrl layout of constants.py (no MuJoCo) is the compiled model's."""
    for name in nao.JOINT_NAMES:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert nao.qpos_indices([name])[0] == model.jnt_qposadr[jid]
    assert model.nq == nao.NQ and model.nu == nao.NU
    ctrl_joints = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in model.actuator_trnid[:, 0]]
    assert ctrl_joints == list(nao.ACTUATOR_NAMES)
    q = np.random.default_rng(0).normal(size=(3, nao.NQ))
    np.testing.assert_array_equal(nao.ctrl_from_qpos(q), q[:, model.jnt_qposadr[model.actuator_trnid[:, 0]]])
    for side in "lr":  # the foot box figures are the model's
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{side}_foot")
        s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{side}_sole")
        np.testing.assert_allclose(model.geom_size[g], nao.FOOT_HALF, atol=1e-12)
        np.testing.assert_allclose(model.geom_pos[g] - model.site_pos[s], nao.FOOT_OFFSET, atol=1e-12)
    for n, v in nao.HOLD_POSE.items():  # arms/head actuators hold the hold pose in the default pose
        assert nao.default_pose()[nao.qpos_indices([n])[0]] == v


def test_import_compiles_nothing():
    code = ("import skillgeo.robots.nao as nao, skillgeo.robots.nao.kinematics, skillgeo.robots.nao.steps, "
            "skillgeo.robots.nao.skills, skillgeo.robots.nao.rollout, skillgeo.robots.nao.data\n"
            "from skillgeo.sim import jax_compat\n"
            "print('RESULT', nao.packaged_model.cache_info().currsize, jax_compat.xla_cholesky_on_cpu_in_use())")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert "RESULT 0 False" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]


def test_api(model):
    lo, hi = nao.joint_limits()
    assert lo.shape == hi.shape == (12,) and np.all(lo < hi)
    idx = nao.qpos_indices(nao.LEG_JOINTS)
    assert idx.shape == (12,) and idx.min() >= 7
    with pytest.raises(ValueError, match="names"):
        nao.qpos_indices(["NoSuchJoint"])
    with pytest.raises(ValueError, match="qpos"):
        nao.ctrl_from_qpos(np.zeros(5))
    assert nao.model_xml().lstrip().startswith("<!--")


def test_default_pose_soles_flat_on_floor(model):
    q = nao.default_pose()
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    for s in ("l_sole", "r_sole"):
        assert abs(d.site(s).xpos[2]) < 1e-12
        np.testing.assert_allclose(d.site(s).xmat.reshape(3, 3), np.eye(3), atol=1e-12)
    assert q[nao.qpos_indices(["LKneePitch"])[0]] > 0.3  # knees bent
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    assert np.all(q[7:] >= lo) and np.all(q[7:] <= hi)


def test_only_feet_touch_floor_and_robot_stands(model):
    d = mujoco.MjData(model)
    d.qpos[:] = nao.default_pose()
    d.ctrl[:] = nao.ctrl_from_qpos(d.qpos)
    for _ in range(1000):  # 2 s
        mujoco.mj_step(model, d)
    assert np.all(np.isfinite(d.qpos))
    assert d.qpos[2] > 0.3
    geoms = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for c in d.contact[: d.ncon]
             for g in (c.geom1, c.geom2)}
    assert geoms <= {"floor", "l_foot", "r_foot"} and {"l_foot", "r_foot"} <= geoms
    # coupling holds in simulation
    i, j = nao.qpos_indices(["LHipYawPitch", "RHipYawPitch"])
    assert abs(d.qpos[i] - d.qpos[j]) < 1e-3
