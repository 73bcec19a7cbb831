from __future__ import annotations

import mujoco
import numpy as np
import pytest

from zerowbc_envs.motion.clip import MotionFormatError, unpack_g_inter
from zerowbc_envs.motion.kinematics import (
    body_ids,
    clip_body_states,
    clip_from_joint_angles,
    default_model,
    generalized_coordinates,
)
from zerowbc_envs.robots import g1_data
from zerowbc_envs.robots.g1 import INTERACTION_BODIES, TRACKED_BODIES, G1Indices, joint_limits
from zerowbc_envs.utils.rotations import axis_angle_to_quat, quat_mul, yaw_quat

FPS = 50.0


def random_motion(frames: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth random joint angles inside the limits, a drifting root and a tumbling orientation."""
    rng = np.random.default_rng(seed)
    limits = joint_limits(default_model())
    t = np.arange(frames)[:, None] / FPS
    centre = limits.mean(axis=1)
    half = 0.4 * (limits[:, 1] - limits[:, 0]) / 2
    joint_pos = centre + half * np.sin(2 * np.pi * rng.uniform(0.2, 1.0, 29) * t + rng.uniform(0, 6, 29))
    root_pos = np.array([0.1, -0.2, 0.75]) + t * rng.normal(size=3) * 0.3
    rotvec = rng.normal(size=3) * 0.1 + t * rng.normal(size=3) * 0.5
    return joint_pos, root_pos, axis_angle_to_quat(rotvec)


def reference_fk(joint_pos: np.ndarray, root_pos: np.ndarray, root_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    model = default_model()
    data = mujoco.MjData(model)
    idx = G1Indices.from_model(model)
    ids = body_ids(model, TRACKED_BODIES)
    pos, quat = [], []
    for k in range(len(joint_pos)):
        data.qpos[idx.root_qpos] = np.concatenate((root_pos[k], root_quat[k]))
        data.qpos[idx.joint_qpos] = joint_pos[k]
        mujoco.mj_forward(model, data)
        pos.append(data.sensordata[idx.body_pos].copy())
        quat.append(data.xquat[ids].copy())
        np.testing.assert_allclose(data.xpos[ids], pos[-1], atol=1e-12)
    return np.array(pos), np.array(quat)


def test_body_poses_equal_g1_forward_kinematics() -> None:
    joint_pos, root_pos, root_quat = random_motion()
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat)
    pos, quat = reference_fk(joint_pos, root_pos, root_quat)
    assert clip.body_names == TRACKED_BODIES
    np.testing.assert_allclose(clip.body_pos_w, pos, atol=1e-9)
    # Same rotation up to the sign of the quaternion.
    dots = np.abs(np.sum(clip.body_quat_w * quat, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    np.testing.assert_allclose(clip.body_pos_w[:, 0], root_pos, atol=1e-12)


def test_velocities_are_central_differences() -> None:
    joint_pos, root_pos, root_quat = random_motion()
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat)
    np.testing.assert_allclose(clip.joint_vel, np.gradient(joint_pos, 1 / FPS, axis=0), atol=1e-12)
    np.testing.assert_allclose(clip.root_lin_vel, np.gradient(root_pos, 1 / FPS, axis=0), atol=1e-12)
    # Central difference of positions interior: (p[k+1] - p[k-1]) / 2dt.
    np.testing.assert_allclose(clip.joint_vel[5], (joint_pos[6] - joint_pos[4]) * FPS / 2, atol=1e-12)


def test_constant_velocity_root_moves_every_body_with_it() -> None:
    frames, velocity = 30, np.array([0.4, -0.1, 0.05])
    t = np.arange(frames)[:, None] / FPS
    joint_pos = np.tile(g1_data.default_joint_pos(), (frames, 1))
    root_pos = np.array([0.0, 0.0, 0.76]) + velocity * t
    root_quat = np.tile(yaw_quat(0.3), (frames, 1))
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat)
    np.testing.assert_allclose(clip.joint_vel, 0.0, atol=1e-12)
    np.testing.assert_allclose(clip.root_lin_vel, np.tile(velocity, (frames, 1)), atol=1e-12)
    np.testing.assert_allclose(clip.root_ang_vel, 0.0, atol=1e-12)
    np.testing.assert_allclose(clip.body_lin_vel_w, np.broadcast_to(velocity, clip.body_lin_vel_w.shape), atol=1e-12)
    np.testing.assert_allclose(clip.body_ang_vel_w, 0.0, atol=1e-12)
    pos, vel, ang = unpack_g_inter(clip.g_inter)
    np.testing.assert_allclose(vel, np.broadcast_to(velocity, vel.shape), atol=1e-12)
    np.testing.assert_allclose(ang, 0.0, atol=1e-12)


def test_constant_yaw_rate_gives_omega_cross_r() -> None:
    frames, omega, velocity = 30, 0.8, np.array([0.3, 0.0, 0.0])
    t = np.arange(frames) / FPS
    joint_pos = np.tile(g1_data.default_joint_pos(), (frames, 1))
    root_pos = np.array([0.0, 0.0, 0.76]) + velocity * t[:, None]
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, yaw_quat(omega * t))
    w = np.array([0.0, 0.0, omega])
    np.testing.assert_allclose(clip.root_ang_vel, np.tile(w, (frames, 1)), atol=1e-9)
    expected = velocity + np.cross(w, clip.body_pos_w - clip.root_pos[:, None])
    np.testing.assert_allclose(clip.body_lin_vel_w, expected, atol=1e-9)
    np.testing.assert_allclose(clip.body_ang_vel_w, np.broadcast_to(w, clip.body_ang_vel_w.shape), atol=1e-9)


def test_body_velocities_match_mujoco_object_velocity_and_sensors() -> None:
    joint_pos, root_pos, root_quat = random_motion(seed=3)
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat)
    model = default_model()
    data = mujoco.MjData(model)
    idx = G1Indices.from_model(model)
    qpos, qvel = generalized_coordinates(model, clip.joint_pos, clip.root_pos, clip.root_quat,
                                         clip.joint_vel, clip.root_lin_vel, clip.root_ang_vel)
    velocity = np.zeros(6)
    for k in (0, 17, len(qpos) - 1):
        data.qpos[:], data.qvel[:] = qpos[k], qvel[k]
        mujoco.mj_forward(model, data)
        for j, body in enumerate(body_ids(model, TRACKED_BODIES)):
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, body, velocity, 0)
            np.testing.assert_allclose(clip.body_ang_vel_w[k, j], velocity[:3], atol=1e-9)
            np.testing.assert_allclose(clip.body_lin_vel_w[k, j], velocity[3:], atol=1e-9)
        np.testing.assert_allclose(clip.body_lin_vel_w[k], data.sensordata[idx.body_linvel], atol=1e-9)
        np.testing.assert_allclose(clip.body_ang_vel_w[k], data.sensordata[idx.body_angvel], atol=1e-9)


def test_default_g_inter_is_the_robots_own_interaction_bodies() -> None:
    joint_pos, root_pos, root_quat = random_motion(seed=1)
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat)
    pos, vel, ang = unpack_g_inter(clip.g_inter)
    rows = [clip.body_index(name) for name in INTERACTION_BODIES]
    np.testing.assert_allclose(pos, clip.body_pos_w[:, rows], atol=0)
    np.testing.assert_allclose(vel, clip.body_lin_vel_w[:, rows], atol=0)
    np.testing.assert_allclose(ang, clip.root_ang_vel, atol=0)


def test_given_g_inter_is_kept_and_checked() -> None:
    joint_pos, root_pos, root_quat = random_motion(frames=10)
    g_inter = np.random.default_rng(0).normal(size=(10, 33))
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat, g_inter=g_inter, name="human")
    np.testing.assert_array_equal(clip.g_inter, g_inter)
    with pytest.raises(MotionFormatError, match=r"human.*'g_inter'.*\(10, 33\)"):
        clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat, g_inter=g_inter[:, :30], name="human")


def test_metadata_and_other_bodies() -> None:
    joint_pos, root_pos, root_quat = random_motion(frames=10)
    clip = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat, name="a", text="b", source="c", difficulty=4)
    assert (clip.name, clip.text, clip.source, clip.difficulty, clip.fps) == ("a", "b", "c", 4, FPS)
    states = clip_body_states(clip, ["left_hip_pitch_link", "pelvis"])
    np.testing.assert_allclose(states.pos_w[:, 1], clip.root_pos, atol=1e-12)


@pytest.mark.parametrize(
    ("field", "change", "pattern"),
    [
        ("joint_pos", lambda a: a[:, :28], r"'joint_pos' has shape \(10, 28\), expected \(10, 29\)"),
        ("root_pos", lambda a: a[:, :2], r"'root_pos' has shape \(10, 2\), expected \(10, 3\)"),
        ("root_quat", lambda a: a * 1.1, r"'root_quat' holds a quaternion of norm 1\.1"),
        ("root_pos", lambda a: np.where(np.arange(10)[:, None] == 4, np.nan, a), r"'root_pos' has a non-finite value at index \(4, 0\)"),
    ],
)
def test_bad_inputs_name_the_argument(field: str, change, pattern: str) -> None:
    inputs = dict(zip(("joint_pos", "root_pos", "root_quat"), random_motion(frames=10), strict=True))
    inputs[field] = change(inputs[field])
    with pytest.raises(MotionFormatError, match=pattern):
        clip_from_joint_angles(FPS, **inputs)


def test_too_few_frames_and_bad_fps() -> None:
    joint_pos, root_pos, root_quat = random_motion(frames=10)
    with pytest.raises(MotionFormatError, match="at least 2 frames"):
        clip_from_joint_angles(FPS, joint_pos[:1], root_pos[:1], root_quat[:1])
    with pytest.raises(MotionFormatError, match="'fps'"):
        clip_from_joint_angles(0.0, joint_pos, root_pos, root_quat)


def test_quaternion_sign_flips_and_small_norm_errors_are_repaired() -> None:
    joint_pos, root_pos, root_quat = random_motion(frames=20)
    flipped = root_quat * np.where(np.arange(20) % 3 == 0, -1.0, 1.0)[:, None] * (1 + 1e-4)
    clean = clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat)
    repaired = clip_from_joint_angles(FPS, joint_pos, root_pos, flipped)
    np.testing.assert_allclose(repaired.root_ang_vel, clean.root_ang_vel, atol=1e-9)
    assert np.all(np.sum(repaired.root_quat[1:] * repaired.root_quat[:-1], axis=-1) > 0)
    np.testing.assert_allclose(np.linalg.norm(repaired.root_quat, axis=-1), 1.0, atol=1e-12)


def test_root_angular_velocity_is_world_frame() -> None:
    # Pitch about the body's own y axis while yawed by 90 deg: world axis is -x.
    frames, rate = 20, 0.5
    t = np.arange(frames) / FPS
    base = yaw_quat(np.pi / 2)
    pitch = axis_angle_to_quat(np.stack((0 * t, rate * t, 0 * t), axis=-1))
    root_quat = quat_mul(np.broadcast_to(base, pitch.shape), pitch)
    clip = clip_from_joint_angles(FPS, np.tile(g1_data.default_joint_pos(), (frames, 1)),
                                  np.tile([0.0, 0.0, 0.8], (frames, 1)), root_quat)
    np.testing.assert_allclose(clip.root_ang_vel, np.tile([-rate, 0.0, 0.0], (frames, 1)), atol=1e-9)
