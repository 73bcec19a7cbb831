"""The field's G1 motion files as they come: full-qpos NPZ, Isaac Lab joint order, scalar-first CSVs.

Each case here is a file that loaded wrongly or was refused before joint-order detection and the
orientation check existed; the round trip covers every format in both directions.
"""

from __future__ import annotations

import numpy as np
import pytest

from zerowbc_envs.motion.clip import MotionClip, MotionFormatError
from zerowbc_envs.motion.formats import (
    load_motion,
    load_unitree_csv,
    save_beyondmimic_npz,
    save_gmr_pickle,
    save_unitree_csv,
)
from zerowbc_envs.motion.joint_order import ISAACLAB_BODY_NAMES, ISAACLAB_JOINT_NAMES, detect_joint_order
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.robots import g1_data
from zerowbc_envs.robots.g1_data import JOINT_NAMES
from zerowbc_envs.utils.rotations import axis_angle_to_quat, quat_angle_error

FPS = 30.0
FRAMES = 31

# Isaac Lab's G1 29-DoF joint order as BeyondMimic's configs list it (a published fact, typed in
# here to check the breadth-first derivation).
PUBLISHED_ISAACLAB_ORDER = (
    "left_hip_pitch_joint", "right_hip_pitch_joint", "waist_yaw_joint", "left_hip_roll_joint",
    "right_hip_roll_joint", "waist_roll_joint", "left_hip_yaw_joint", "right_hip_yaw_joint", "waist_pitch_joint",
    "left_knee_joint", "right_knee_joint", "left_shoulder_pitch_joint", "right_shoulder_pitch_joint",
    "left_ankle_pitch_joint", "right_ankle_pitch_joint", "left_shoulder_roll_joint", "right_shoulder_roll_joint",
    "left_ankle_roll_joint", "right_ankle_roll_joint", "left_shoulder_yaw_joint", "right_shoulder_yaw_joint",
    "left_elbow_joint", "right_elbow_joint", "left_wrist_roll_joint", "right_wrist_roll_joint",
    "left_wrist_pitch_joint", "right_wrist_pitch_joint", "left_wrist_yaw_joint", "right_wrist_yaw_joint",
)


def _clip(yaw_rate: float = 0.6, pitch: float = 0.0) -> MotionClip:
    t = np.arange(FRAMES) / FPS
    joint_pos = g1_data.default_joint_pos() + 0.25 * np.sin(2 * np.pi * 0.7 * t[:, None] + np.arange(29) / 4)
    root_pos = np.stack((0.4 * t, 0.05 * t, 0.75 + 0.01 * np.sin(6 * t)), axis=-1)
    rotvec = np.stack((0.05 * np.sin(5 * t), pitch + 0.03 * t, yaw_rate * t), axis=-1)
    return clip_from_joint_angles(FPS, joint_pos, root_pos, axis_angle_to_quat(rotvec), name="walk_turn")


@pytest.fixture(scope="module")
def clip() -> MotionClip:
    return _clip()


def assert_same(a: MotionClip, b: MotionClip, atol: float = 1e-6) -> None:
    assert a.fps == b.fps and a.num_frames == b.num_frames
    np.testing.assert_allclose(a.joint_pos, b.joint_pos, atol=atol)
    np.testing.assert_allclose(a.root_pos, b.root_pos, atol=atol)
    assert np.max(quat_angle_error(a.root_quat, b.root_quat)) < 10 * atol
    np.testing.assert_allclose(a.body_pos_w, b.body_pos_w, atol=atol)


def test_isaaclab_order_is_the_published_one():
    assert ISAACLAB_JOINT_NAMES == PUBLISHED_ISAACLAB_ORDER
    assert ISAACLAB_BODY_NAMES[0] == "pelvis" and len(ISAACLAB_BODY_NAMES) == 30
    assert sorted(ISAACLAB_JOINT_NAMES) == sorted(JOINT_NAMES)


@pytest.mark.parametrize("free_joint_named", [False, True])
def test_full_qpos_npz_with_names(clip, tmp_path, free_joint_named):
    # joint_pos (T, 36) = qpos, joint_vel (T, 35) = qvel, as public G1 whole-body-tracking pipelines write.
    path = save_beyondmimic_npz(clip, tmp_path / "qpos.npz", full_qpos=True, with_names=True)
    arrays = dict(np.load(path))
    assert arrays["joint_pos"].shape == (FRAMES, 36) and arrays["joint_vel"].shape == (FRAMES, 35)
    if free_joint_named:
        arrays["joint_names"] = np.array(["floating_base_joint", *JOINT_NAMES])
        np.savez(path, **arrays)
    assert_same(load_motion(path), clip)


def test_full_qpos_without_names_or_bodies_needs_the_order(clip, tmp_path):
    path = save_beyondmimic_npz(clip, tmp_path / "bare.npz", full_qpos=True)
    arrays = dict(np.load(path))
    np.savez(path, fps=arrays["fps"], joint_pos=arrays["joint_pos"], joint_vel=arrays["joint_vel"])
    with pytest.raises(MotionFormatError, match="no 'joint_names' and no 'body_pos_w'.*joint_order="):
        load_motion(path)
    assert_same(load_motion(path, joint_order="unitree"), clip)


def test_beyondmimic_isaaclab_order_is_detected(clip, tmp_path):
    path = save_beyondmimic_npz(clip, tmp_path / "bm.npz", joint_order="isaaclab")
    with np.load(path) as data:
        assert "joint_names" not in data.files
        np.testing.assert_allclose(data["joint_pos"][:, 1], clip.joint_pos[:, JOINT_NAMES.index("right_hip_pitch_joint")],
                                   atol=1e-6)
    assert_same(load_motion(path), clip)  # read in Unitree order this clip would be scrambled
    with pytest.raises(MotionFormatError, match="joint_order='unitree' contradicts 'body_pos_w'.*'isaaclab' order"):
        load_motion(path, joint_order="unitree")
    assert_same(load_motion(path, joint_order="isaaclab"), clip)


def test_detection_residuals(clip):
    wrong = clip.joint_pos[:, [JOINT_NAMES.index(n) for n in ISAACLAB_JOINT_NAMES]]  # Isaac-ordered columns
    from zerowbc_envs.motion.formats import robot_body_names
    from zerowbc_envs.motion.kinematics import clip_body_states, default_model

    bodies = clip_body_states(clip, robot_body_names(default_model()), default_model()).pos_w
    match = detect_joint_order(wrong, clip.root_pos, clip.root_quat, bodies)
    # Isaac-ordered joints with MuJoCo-ordered bodies: neither hypothesis fits exactly, the nearest-
    # body pairing does not apply (counts agree) and the order is refused.
    assert match.order is None and min(match.residuals.values()) > 0.01


def test_unknown_robot_names_each_residual(clip, tmp_path):
    path = save_beyondmimic_npz(clip, tmp_path / "other.npz")
    arrays = dict(np.load(path))
    arrays["body_pos_w"] = arrays["body_pos_w"] * 1.3  # another robot's proportions
    np.savez(path, **arrays)
    with pytest.raises(MotionFormatError, match=r"no known joint order \(best residual per order: unitree .* mm, "
                                                r"isaaclab .* mm"):
        load_motion(path)


def test_csv_written_wxyz_by_mistake_is_refused(clip, tmp_path):
    path = save_unitree_csv(clip, tmp_path / "mistake.csv")
    table = np.loadtxt(path, delimiter=",")
    table[:, 3:7] = np.roll(table[:, 3:7], 1, axis=-1)  # xyzw -> wxyz on disk
    np.savetxt(path, table, delimiter=",")
    with pytest.raises(MotionFormatError, match="upside down.*pass quat_order='wxyz'"):
        load_unitree_csv(path)
    assert_same(load_motion(path, csv_quat_order="wxyz"), clip, atol=1e-8)


def test_csv_wxyz_facing_sideways_is_refused(tmp_path):
    sideways = _clip(yaw_rate=0.0, pitch=0.0)
    sideways = clip_from_joint_angles(FPS, sideways.joint_pos, sideways.root_pos,
                                      axis_angle_to_quat(np.tile([0, 0, np.pi / 2], (FRAMES, 1))), name="s")
    path = save_unitree_csv(sideways, tmp_path / "side.csv")
    table = np.loadtxt(path, delimiter=",")
    table[:, 3:7] = np.roll(table[:, 3:7], 1, axis=-1)
    np.savetxt(path, table, delimiter=",")
    with pytest.raises(MotionFormatError, match="far from upright in every frame"):
        load_unitree_csv(path)


def test_crawl_in_the_right_order_still_loads(tmp_path):
    crawl = _clip(yaw_rate=0.0, pitch=1.4)  # pelvis pitched 80 deg the whole clip: lying, correctly stored
    path = save_unitree_csv(crawl, tmp_path / "crawl.csv")
    assert_same(load_unitree_csv(path), crawl, atol=1e-8)


@pytest.mark.parametrize("fmt", ["zerowbc", "beyondmimic_unitree", "beyondmimic_isaaclab", "beyondmimic_named",
                                 "full_qpos", "unitree_csv", "gmr"])
def test_round_trip_every_format(clip, tmp_path, fmt):
    writers = {
        "zerowbc": lambda p: clip.save(p.with_suffix(".npz")),
        "beyondmimic_unitree": lambda p: save_beyondmimic_npz(clip, p.with_suffix(".npz")),
        "beyondmimic_isaaclab": lambda p: save_beyondmimic_npz(clip, p.with_suffix(".npz"), joint_order="isaaclab"),
        "beyondmimic_named": lambda p: save_beyondmimic_npz(clip, p.with_suffix(".npz"), joint_order="isaaclab",
                                                            with_names=True),
        "full_qpos": lambda p: save_beyondmimic_npz(clip, p.with_suffix(".npz"), full_qpos=True),
        "unitree_csv": lambda p: save_unitree_csv(clip, p.with_suffix(".csv")),
        "gmr": lambda p: save_gmr_pickle(clip, p.with_suffix(".pkl")),
    }
    path = writers[fmt](tmp_path / "clip")
    assert_same(load_motion(path), clip, atol=1e-6)
