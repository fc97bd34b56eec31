"""Nao MJCF: structure, figures from the yaml, default pose, standing in C MuJoCo."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

import skillgeo.robots.nao as nao

YAML = Path("/work/shared/nao/nao_h25_v50.yaml")


@pytest.fixture(scope="module")
def model():
    return nao.load_model()


@pytest.fixture(scope="module")
def figures():
    if not YAML.exists():
        pytest.skip("yaml figures not available")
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
