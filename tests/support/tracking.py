"""Small clips and state setters shared by the task tests."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from zerowbc_envs.motion.clip import pack_g_inter, unpack_g_inter
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.robots import g1, g1_data


def yaw_quat_wxyz(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def turning_clip(frames: int = 120, name: str = "turn", inter_offset: float = 0.0):
    """The default pose walking its pelvis along a curve while turning, arms swinging.

    ``inter_offset`` shifts the human-derived targets away from the robot's own bodies, so a test
    can tell g_inter (human) from the robot reference.
    """
    model = g1.build_g1_model()
    t = np.arange(frames) / 50.0
    joint_pos = np.tile(g1_data.default_joint_pos(), (frames, 1))
    joint_pos[:, g1.JOINT_NAMES.index("left_shoulder_pitch_joint")] += 0.4 * np.sin(2 * t)
    joint_pos[:, g1.JOINT_NAMES.index("right_elbow_joint")] += 0.3 * np.sin(3 * t)
    height = g1.standing_root_height(model, g1_data.default_joint_pos())
    yaw = 0.3 + 0.4 * t
    root_pos = np.stack((0.2 * t, 0.1 * np.sin(t), np.full(frames, height)), axis=1)
    root_quat = np.stack([yaw_quat_wxyz(y) for y in yaw])
    clip = clip_from_joint_angles(50.0, joint_pos, root_pos, root_quat, name=name, difficulty=2)
    if inter_offset:
        pos, vel, ang = unpack_g_inter(clip.g_inter)
        pos = pos + inter_offset * np.arange(1, 6)[None, :, None] * np.array([1.0, -0.5, 0.25])
        clip = clip_from_joint_angles(50.0, joint_pos, root_pos, root_quat, name=name, difficulty=2,
                                      g_inter=pack_g_inter(pos, vel + inter_offset, ang))
    return clip


def standing_clip(frames: int = 100, name: str = "still"):
    model = g1.build_g1_model()
    joint_pos = np.tile(g1_data.default_joint_pos(), (frames, 1))
    height = g1.standing_root_height(model, g1_data.default_joint_pos())
    root_pos = np.tile([0.0, 0.0, height], (frames, 1))
    root_quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    return clip_from_joint_angles(50.0, joint_pos, root_pos, root_quat, name=name, difficulty=1)


def scipy_rot(q_wxyz: np.ndarray) -> Rotation:
    q = np.asarray(q_wxyz)
    return Rotation.from_quat(np.concatenate((q[..., 1:], q[..., :1]), axis=-1))


def six_d(rotation: Rotation) -> np.ndarray:
    m = rotation.as_matrix()
    return np.concatenate((m[..., :, 0], m[..., :, 1]), axis=-1)
