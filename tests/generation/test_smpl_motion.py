"""SMPLMotion and JointMotion checks, neutral forward kinematics, and the Y-up / Z-up frames."""

from __future__ import annotations

import numpy as np
import pytest

from generation.smpl import skeleton
from generation.smpl.motion import (
    Y_UP_TO_Z_UP,
    JointMotion,
    SMPLFormatError,
    SMPLMotion,
    forward_kinematics,
    rotate_world,
)
from zerowbc_envs.utils.rotations import axis_angle_to_quat, quat_to_matrix

J = skeleton.index


def rest_motion(frames: int = 1, up_axis: str = "y") -> SMPLMotion:
    return SMPLMotion(fps=30.0, pose=np.zeros((frames, 66)), trans=np.zeros((frames, 3)), up_axis=up_axis)


def random_motion(seed: int = 0, frames: int = 12) -> SMPLMotion:
    rng = np.random.default_rng(seed)
    return SMPLMotion(fps=30.0, pose=rng.uniform(-0.6, 0.6, (frames, 66)), trans=rng.normal(0.0, 0.5, (frames, 3)),
                      up_axis="z")


def rx(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_rest_pose_gives_rest_joint_positions() -> None:
    positions, orientations = forward_kinematics(rest_motion(frames=3))
    for frame in positions:
        np.testing.assert_allclose(frame, skeleton.rest_joint_positions(), atol=1e-12)
    np.testing.assert_allclose(orientations, np.broadcast_to(np.eye(3), orientations.shape), atol=1e-12)


def test_left_knee_flexion_moves_the_ankle_backwards() -> None:
    motion = rest_motion()
    motion.pose[0, 3 * J("left_knee"):3 * J("left_knee") + 3] = (np.pi / 2, 0.0, 0.0)
    positions, _ = forward_kinematics(motion)
    knee, ankle = positions[0, J("left_knee")], positions[0, J("left_ankle")]
    offset = skeleton.REST_OFFSETS[J("left_ankle")]
    np.testing.assert_allclose(ankle, knee + rx(np.pi / 2) @ offset, atol=1e-12)
    # Rx(90°) (x, y, z) = (x, -z, y): the shank now points backwards (-z, the body faces +z), level with the knee.
    assert ankle[2] - knee[2] == pytest.approx(offset[1], abs=1e-12) and ankle[2] < knee[2] - 0.35
    assert ankle[1] - knee[1] == pytest.approx(-offset[2], abs=1e-12)
    rest = skeleton.rest_joint_positions()
    np.testing.assert_allclose(positions[0, :J("left_ankle")], rest[:J("left_ankle")], atol=1e-12)  # parents unmoved
    np.testing.assert_allclose(positions[0, J("right_ankle")], rest[J("right_ankle")], atol=1e-12)


def test_y_up_to_z_up_stands_the_rest_pose_up_facing_x() -> None:
    positions, _ = forward_kinematics(rest_motion().to_z_up())
    p = positions[0]
    pelvis = p[J("pelvis")]
    assert p[J("head"), 2] > pelvis[2] + 0.4  # head above the pelvis along +z
    assert abs(p[J("head"), 0] - pelvis[0]) < 0.1 and abs(p[J("head"), 1] - pelvis[1]) < 0.05
    assert p[J("left_hip"), 1] > pelvis[1] + 0.05 and p[J("right_hip"), 1] < pelvis[1] - 0.05  # left at +y
    assert p[J("left_foot"), 0] > p[J("left_ankle"), 0] + 0.08  # toes point +x
    across = (p[J("right_hip")] - p[J("left_hip")]) + (p[J("right_shoulder")] - p[J("left_shoulder")])
    forward = np.cross([0.0, 0.0, 1.0], across)
    np.testing.assert_allclose(forward / np.linalg.norm(forward), [1.0, 0.0, 0.0], atol=0.05)
    # to_z_up is the world rotation Y_UP_TO_Z_UP of the same body, and a no-op on a Z-up motion.
    np.testing.assert_allclose(p, skeleton.rest_joint_positions() @ Y_UP_TO_Z_UP.T, atol=1e-12)
    z_up = rest_motion(up_axis="z")
    assert z_up.to_z_up() is z_up


@pytest.mark.parametrize("seed", [0, 1])
def test_rotate_world_rotates_every_joint(seed: int) -> None:
    motion = random_motion(seed)
    rotation = quat_to_matrix(axis_angle_to_quat(np.random.default_rng(seed + 10).normal(size=3)))
    positions, orientations = forward_kinematics(motion)
    rotated = rotate_world(motion, rotation)
    new_positions, new_orientations = forward_kinematics(rotated)
    np.testing.assert_allclose(new_positions, positions @ rotation.T, atol=1e-9)
    np.testing.assert_allclose(new_orientations, rotation @ orientations, atol=1e-9)
    np.testing.assert_allclose(rotated.pose[:, 3:], motion.pose[:, 3:])  # local joint rotations untouched


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"pose": np.zeros((4, 63))}, r"pose has shape \(4, 63\), expected \(T, 66\)"),
    ({"trans": np.zeros((3, 3))}, r"trans has shape \(3, 3\), expected \(4, 3\)"),
    ({"fps": 0.0}, "fps must be positive"),
    ({"up_axis": "x"}, "up_axis must be 'y' or 'z'"),
    ({"pose": np.full((4, 66), np.nan)}, "pose has non-finite values"),
])
def test_smpl_motion_rejects_bad_arrays(kwargs: dict, match: str) -> None:
    fields = {"fps": 30.0, "pose": np.zeros((4, 66)), "trans": np.zeros((4, 3)), "name": "bad"} | kwargs
    with pytest.raises(SMPLFormatError, match=match):
        SMPLMotion(**fields)


def test_joint_motion_checks_and_from_smpl() -> None:
    with pytest.raises(SMPLFormatError, match=r"clip: joints has shape \(5, 24, 3\), expected \(T, 22, 3\)"):
        JointMotion(fps=20.0, joints=np.zeros((5, 24, 3)), name="clip")
    joints = np.zeros((5, 22, 3))
    joints[2, 7, 1] = np.inf
    with pytest.raises(SMPLFormatError, match=r"non-finite value at index \(2, 7, 1\)"):
        JointMotion(fps=20.0, joints=joints)
    with pytest.raises(SMPLFormatError, match="fps must be positive"):
        JointMotion(fps=-1.0, joints=np.zeros((5, 22, 3)))
    first = JointMotion(fps=20.0, joints=np.zeros((5, 22, 3)), texts=["a person waves", "someone waves"])
    assert first.text == "a person waves" and first.num_frames == 5 and first.duration == pytest.approx(0.2)

    motion = rest_motion(frames=2)
    motion.text, motion.name = "stand", "rest"
    from_smpl = JointMotion.from_smpl(motion)  # a Y-up motion lands in the Z-up world
    assert from_smpl.joints.shape == (2, 22, 3) and from_smpl.text == "stand" and from_smpl.name == "rest"
    np.testing.assert_allclose(from_smpl.joints[0], skeleton.rest_joint_positions() @ Y_UP_TO_Z_UP.T, atol=1e-12)
