"""The G1 model: names, inertial totals, gains, standing kinematics and physics, the external-MJCF option."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from zerowbc_envs.robots import g1, g1_data


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return g1.build_g1_model()


def test_29_actuated_joints_in_unitree_order(model):
    assert model.nu == 29
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[i, 0]) for i in range(29)]
    assert tuple(names) == g1.JOINT_NAMES
    assert names[0] == "left_hip_pitch_joint" and names[-1] == "right_wrist_yaw_joint"
    assert model.nq == 7 + 29 and model.nv == 6 + 29


def test_total_mass_within_5_percent_of_published(model):
    mass = model.body_subtreemass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")]
    assert abs(mass - g1_data.PUBLISHED_MASS_KG) / g1_data.PUBLISHED_MASS_KG < 0.05
    # The link table itself sums to the URDF's 33.34 kg.
    assert mass == pytest.approx(33.341, abs=1e-3)


def test_gains_follow_rotor_armature():
    gains = g1.actuator_gains()
    kp = dict(zip(g1.JOINT_NAMES, gains.kp))
    kd = dict(zip(g1.JOINT_NAMES, gains.kd))
    # REFERENCES.md: 5020 -> 14.25/0.91, 7520-14 -> 40.18/2.56, 7520-22 -> 99.10/6.31, 4010 -> 16.78/1.07.
    for joint, (p, d) in {
        "left_shoulder_pitch_joint": (14.25, 0.91), "left_hip_pitch_joint": (40.18, 2.56),
        "left_knee_joint": (99.10, 6.31), "right_wrist_yaw_joint": (16.78, 1.07),
        "left_ankle_pitch_joint": (28.50, 1.81),
    }.items():
        assert kp[joint] == pytest.approx(p, abs=0.01)
        assert kd[joint] == pytest.approx(d, abs=0.01)
    scale = dict(zip(g1.JOINT_NAMES, gains.action_scale))
    assert scale["left_knee_joint"] == pytest.approx(0.25 * 139.0 / kp["left_knee_joint"])


def test_joint_ranges_and_mirror_symmetry(model):
    limits = dict(zip(g1.JOINT_NAMES, g1.joint_limits(model)))
    assert tuple(limits["left_knee_joint"]) == pytest.approx((-0.087267, 2.8798))
    assert tuple(limits["right_hip_roll_joint"]) == pytest.approx((-2.9671, 0.5236))  # mirrored roll
    assert tuple(limits["right_shoulder_pitch_joint"]) == pytest.approx(tuple(limits["left_shoulder_pitch_joint"]))


def _standing_data(model, joint_pos):
    data = mujoco.MjData(model)
    indices = g1.G1Indices.from_model(model)
    data.qpos[indices.root_qpos] = (0.0, 0.0, g1.standing_root_height(model, joint_pos), 1.0, 0.0, 0.0, 0.0)
    data.qpos[indices.joint_qpos] = joint_pos
    data.ctrl[indices.actuators] = joint_pos
    mujoco.mj_forward(model, data)
    return data, indices


def test_forward_kinematics_matches_published_standing_heights(model):
    # All joints at zero with the soles on the floor: the pelvis at the published 0.793 m.
    assert g1.standing_root_height(model, np.zeros(29)) == pytest.approx(g1_data.PUBLISHED_PELVIS_HEIGHT_M, abs=0.005)
    # The bent-knee default pose: the field's initial root height of 0.76 m.
    assert g1.standing_root_height(model, g1_data.default_joint_pos()) == pytest.approx(0.76, abs=0.01)
    data, _ = _standing_data(model, np.zeros(29))
    head = data.geom_xpos[[g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
                           and model.geom_size[g, 0] > 0.05][0]]
    assert 1.25 < head[2] + 0.075 < 1.40  # the G1 stands about 1.32 m tall


def test_default_pose_has_no_self_contact(model):
    data, _ = _standing_data(model, g1_data.default_joint_pos())
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    robot_contacts = [c for c in data.contact[:data.ncon] if floor not in (c.geom1, c.geom2)]
    assert robot_contacts == []


def test_default_pose_held_under_pd_for_5_seconds():
    """Pure joint PD holds the default pose when stiff enough to beat the ankle's inverted pendulum.

    With the RL gains (10 Hz) the ankles give 2 x 28.5 N m/rad against m g h = 33 kg x 9.81 x 0.67 m
    = 219 N m/rad, so standing needs a policy; at 8x kp (28 Hz) PD alone holds the pose.
    """
    model = g1.build_g1_model()
    g1.scale_pd_gains(model, 8.0, np.sqrt(8.0))
    data, indices = _standing_data(model, g1_data.default_joint_pos())
    heights = []
    for _ in range(int(5.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        heights.append(data.qpos[indices.root_qpos[2]])
    heights = np.array(heights)
    assert np.ptp(heights[int(0.5 / model.opt.timestep):]) < 0.02  # drift after the initial settling
    assert abs(heights[-1] - heights[0]) < 0.02
    up = data.xmat[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso_link")].reshape(3, 3)[:, 2]
    assert up[2] > 0.99


def test_sensors_report_body_poses(model):
    data, indices = _standing_data(model, g1_data.default_joint_pos())
    pelvis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    np.testing.assert_allclose(data.sensordata[indices.body_pos[0]], data.xpos[pelvis], atol=1e-12)
    np.testing.assert_allclose(data.sensordata[indices.body_quat[0]], data.xquat[pelvis], atol=1e-12)
    # Each foot carries about half the weight once the robot has settled on its soles.
    for _ in range(100):
        mujoco.mj_step(model, data)
    feet = [indices.contact_body_names.index(n) for n in g1.FOOT_BODIES]
    forces = np.linalg.norm(data.sensordata[indices.contact_force[feet]], axis=-1)
    weight = model.body_subtreemass[pelvis] * 9.81
    assert forces.sum() == pytest.approx(weight, rel=0.1)


def test_chest_camera_at_robot_camera_height(model):
    data, _ = _standing_data(model, np.zeros(29))
    camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, g1.CHEST_CAMERA)
    assert 0.95 < data.cam_xpos[camera, 2] < 1.15
    forward = -data.cam_xmat[camera].reshape(3, 3)[:, 2]  # cameras look along -z
    assert forward[0] > 0.9 and forward[2] < 0  # looking ahead and slightly down


def test_external_mjcf_is_instrumented_and_checked(tmp_path):
    path = tmp_path / "g1.xml"
    path.write_text(g1.build_bare_g1_spec().to_xml())
    model = g1.build_g1_model(path)
    assert model.nu == 29 and model.nsensordata == g1.build_g1_model().nsensordata

    legacy = tmp_path / "old_g1.xml"
    legacy.write_text(path.read_text().replace('"left_elbow_joint"', '"left_elbow_pitch_joint"'))
    with pytest.raises(ValueError, match="left_elbow_pitch_joint.*old G1 naming"):
        g1.build_g1_model(legacy)
    missing = tmp_path / "broken_g1.xml"
    missing.write_text(path.read_text().replace('"waist_roll_joint"', '"some_other_joint"'))
    with pytest.raises(ValueError, match="missing G1 joints.*waist_roll_joint"):
        g1.build_g1_model(missing)
    with pytest.raises(FileNotFoundError, match="G1 MJCF not found"):
        g1.build_g1_model(tmp_path / "nope.xml")
