from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from zerowbc_envs.motion.clip import MotionClip, pack_g_inter
from zerowbc_envs.motion.difficulty import (
    DifficultyGrade,
    GraderConfig,
    format_table,
    grade_clip,
    grade_folder,
    main,
    rating_for,
)
from zerowbc_envs.robots.g1 import INTERACTION_BODIES, JOINT_NAMES, TRACKED_BODIES
from zerowbc_envs.utils.rotations import angular_velocity_from_quats, axis_angle_to_quat, quat_to_matrix

FPS = 50.0
STAND_Z = 0.76
ANKLE_Z = 0.035
# Tracked-body positions in the pelvis frame of a standing G1 (approximate, consistent with STAND_Z).
OFFSETS = {
    "pelvis": (0.0, 0.0, 0.0), "torso_link": (0.0, 0.0, 0.2),
    "left_hip_roll_link": (0.0, 0.09, -0.05), "right_hip_roll_link": (0.0, -0.09, -0.05),
    "left_knee_link": (0.0, 0.1, -0.36), "right_knee_link": (0.0, -0.1, -0.36),
    "left_ankle_roll_link": (0.0, 0.1, ANKLE_Z - STAND_Z), "right_ankle_roll_link": (0.0, -0.1, ANKLE_Z - STAND_Z),
    "left_shoulder_roll_link": (0.0, 0.15, 0.35), "right_shoulder_roll_link": (0.0, -0.15, 0.35),
    "left_elbow_link": (0.0, 0.18, 0.15), "right_elbow_link": (0.0, -0.18, 0.15),
    "left_wrist_yaw_link": (0.1, 0.2, 0.05), "right_wrist_yaw_link": (0.1, -0.2, 0.05),
}
FEET = ("left_ankle_roll_link", "right_ankle_roll_link")
KNEES = ("left_knee_link", "right_knee_link")
WRISTS = ("left_wrist_yaw_link", "right_wrist_yaw_link")
SHOULDER_PITCH = [JOINT_NAMES.index(f"{s}_shoulder_pitch_joint") for s in ("left", "right")]


def times(duration: float) -> np.ndarray:
    return np.arange(round(duration * FPS)) / FPS


def rotation(axis: tuple[float, float, float], angle: np.ndarray) -> np.ndarray:
    return axis_angle_to_quat(np.asarray(angle)[:, None] * np.asarray(axis, dtype=float))


def synth_clip(
    root_pos: np.ndarray,
    root_quat: np.ndarray | None = None,
    joint_pos: np.ndarray | None = None,
    z: dict[str, np.ndarray] | None = None,
    name: str = "synthetic",
    difficulty: int = 0,
) -> MotionClip:
    """A kinematically consistent clip: bodies rigidly follow the pelvis; ``z`` overrides body heights
    where it is finite (NaN keeps the rigid height)."""
    t = len(root_pos)
    root_quat = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1)) if root_quat is None else root_quat
    joint_pos = np.zeros((t, len(JOINT_NAMES))) if joint_pos is None else joint_pos
    offsets = np.array([OFFSETS[b] for b in TRACKED_BODIES])
    body_pos = root_pos[:, None, :] + np.einsum("tij,bj->tbi", quat_to_matrix(root_quat), offsets)
    for body, height in (z or {}).items():
        column = body_pos[:, TRACKED_BODIES.index(body), 2]
        body_pos[:, TRACKED_BODIES.index(body), 2] = np.where(np.isfinite(height), height, column)
    dt = 1.0 / FPS
    body_vel = np.gradient(body_pos, dt, axis=0)
    ang_vel = angular_velocity_from_quats(root_quat, dt)
    inter = [TRACKED_BODIES.index(b) for b in INTERACTION_BODIES]
    return MotionClip(
        fps=FPS, joint_pos=joint_pos, joint_vel=np.gradient(joint_pos, dt, axis=0),
        root_pos=root_pos, root_quat=root_quat, root_lin_vel=np.gradient(root_pos, dt, axis=0), root_ang_vel=ang_vel,
        body_names=TRACKED_BODIES, body_pos_w=body_pos,
        body_quat_w=np.repeat(root_quat[:, None], len(TRACKED_BODIES), axis=1),
        body_lin_vel_w=body_vel, body_ang_vel_w=np.repeat(ang_vel[:, None], len(TRACKED_BODIES), axis=1),
        g_inter=pack_g_inter(body_pos[:, inter], body_vel[:, inter], ang_vel),
        difficulty=difficulty, name=name,
    )


def standing_root(t: np.ndarray) -> np.ndarray:
    return np.tile([0.0, 0.0, STAND_Z], (len(t), 1))


def gait_feet(t: np.ndarray, period: float, lift: float, overlap: float = 0.0) -> dict[str, np.ndarray]:
    """Alternating foot lifts; ``overlap`` > 0 makes both feet leave the ground around the switch (flight)."""
    phase = np.sin(2 * np.pi * t / period)
    return {
        FEET[0]: ANKLE_Z + lift * np.clip(phase + overlap, 0.0, None),
        FEET[1]: ANKLE_Z + lift * np.clip(-phase + overlap, 0.0, None),
    }


def stand() -> MotionClip:
    return synth_clip(standing_root(times(5.0)), name="stand")


def arm_raise() -> MotionClip:
    t = times(5.0)
    q = np.zeros((len(t), len(JOINT_NAMES)))
    q[:, SHOULDER_PITCH] = (-2.5 * np.sin(np.pi * t / t[-1]) ** 2)[:, None]
    return synth_clip(standing_root(t), joint_pos=q, name="arm_raise")


def walk(speed: float, duration: float = 6.0, backwards: bool = False, name: str = "walk") -> MotionClip:
    t = times(duration)
    root = standing_root(t)
    root[:, 0] = (-1.0 if backwards else 1.0) * speed * t
    q = np.zeros((len(t), len(JOINT_NAMES)))
    q[:, JOINT_NAMES.index("left_hip_pitch_joint")] = 0.4 * np.sin(2 * np.pi * t / 1.0)
    q[:, JOINT_NAMES.index("right_hip_pitch_joint")] = -0.4 * np.sin(2 * np.pi * t / 1.0)
    return synth_clip(root, joint_pos=q, z=gait_feet(t, 1.0, 0.08), name=name)


def turn_in_place(rate: float) -> MotionClip:
    t = times(5.0)
    return synth_clip(standing_root(t), rotation((0, 0, 1), rate * t), z=gait_feet(t, 1.0, 0.06), name="turn")


def run(speed: float) -> MotionClip:
    t = times(5.0)
    root = standing_root(t)
    root[:, 0] = speed * t
    return synth_clip(root, z=gait_feet(t, 0.7, 0.2, overlap=0.8), name="run")


def jump(flight: float) -> MotionClip:
    t = times(3.0)
    s = np.clip((t - 1.0) / flight, 0.0, 1.0)
    rise = 4 * 0.3 * s * (1 - s)
    root = standing_root(t)
    root[:, 2] += rise
    return synth_clip(root, z={FEET[0]: ANKLE_Z + rise, FEET[1]: ANKLE_Z + rise}, name="jump")


def kneel() -> MotionClip:
    t = times(6.0)
    down = np.clip((t - 1.0) / 1.0, 0.0, 1.0) * np.clip((5.0 - t) / 1.0, 0.0, 1.0)
    root = standing_root(t)
    root[:, 2] = STAND_Z - 0.38 * down
    knee_z = (STAND_Z - 0.36) - 0.35 * down
    return synth_clip(root, z={KNEES[0]: knee_z, KNEES[1]: knee_z, FEET[0]: np.full(len(t), ANKLE_Z),
                               FEET[1]: np.full(len(t), ANKLE_Z)}, name="kneel")


def crawl() -> MotionClip:
    t = times(5.0)
    root = np.stack((0.3 * t, np.zeros_like(t), np.full_like(t, 0.35)), axis=-1)
    quat = rotation((0, 1, 0), np.full(len(t), math.radians(80.0)))
    low = {b: np.full(len(t), 0.05) for b in KNEES + WRISTS}
    low.update({f: np.full(len(t), ANKLE_Z + 0.02) for f in FEET})
    return synth_clip(root, quat, z=low, name="crawl")


def backflip() -> MotionClip:
    t = times(3.0)
    flight = 0.7
    s = np.clip((t - 1.0) / flight, 0.0, 1.0)
    rise = 4 * 0.5 * s * (1 - s)
    root = standing_root(t)
    root[:, 2] += rise
    quat = rotation((0, 1, 0), -2 * np.pi * s)
    feet_z = np.where((s <= 0.0) | (s >= 1.0), ANKLE_Z, np.nan)  # on the stance level outside the flight
    return synth_clip(root, quat, z={FEET[0]: feet_z, FEET[1]: feet_z}, name="backflip")


def cartwheel() -> MotionClip:
    t = times(3.5)
    s = np.clip((t - 1.0) / 1.5, 0.0, 1.0)
    root = standing_root(t)
    root[:, 1] = 1.2 * s
    quat = rotation((1, 0, 0), 2 * np.pi * s)
    wrist_z = np.where((s > 0.2) & (s < 0.8), 0.05, np.nan)  # hands on the floor while inverted
    feet_z = np.where((s <= 0.0) | (s >= 1.0), ANKLE_Z, np.nan)
    return synth_clip(root, quat, z={WRISTS[0]: wrist_z, WRISTS[1]: wrist_z, FEET[0]: feet_z, FEET[1]: feet_z},
                      name="cartwheel")


@pytest.mark.parametrize(
    ("make", "expected", "keyword"),
    [
        (stand, 1, "static"),
        (arm_raise, 1, "upper-body"),
        (lambda: walk(0.4), 2, "walk"),
        (lambda: walk(1.0), 3, "walk"),
        (lambda: walk(1.5), 4, "walk"),
        (lambda: turn_in_place(1.5), 3, "turn"),
        (lambda: walk(0.6, backwards=True), 5, "backwards"),
        (lambda: run(3.0), 6, "run"),
        (lambda: jump(0.5), 6, "jump"),
        (kneel, 8, "kneel"),
        (crawl, 8, "crawl"),
        (cartwheel, 9, "inverted"),
        (backflip, 10, "airborne"),
    ],
)
def test_grader_follows_the_table(make, expected, keyword):
    grade = grade_clip(make())
    assert isinstance(grade, DifficultyGrade)
    assert grade.rating == expected, grade.reasons
    assert any(keyword in reason for reason in grade.reasons), grade.reasons


def test_intensity_orders_clips_within_a_rating():
    grades = [grade_clip(c) for c in (stand(), arm_raise(), walk(0.4))]
    assert [g.rating for g in grades] == [1, 1, 2]
    assert grades[0].intensity < grades[1].intensity
    keys = [g.sort_key for g in grades]
    assert keys == sorted(keys)


def test_features_are_measured():
    f = grade_clip(walk(1.0)).features
    assert f["travel_speed_p80"] == pytest.approx(1.0, abs=0.02)
    assert f["steps"] >= 8 and f["feet_stepping"] == 2
    assert f["airborne_time"] == 0.0
    f = grade_clip(jump(0.5)).features
    assert 0.35 < f["airborne_longest"] < 0.5
    assert grade_clip(kneel()).features["low_posture_time"] >= 2.0
    assert grade_clip(backflip()).features["aerial_rotation"] > math.pi


def test_label_wins_over_the_grader():
    labelled = dataclasses.replace(stand(), difficulty=7)
    assert rating_for(labelled) == 7
    assert rating_for(stand()) == 1


def test_builtin_motions_in_human_order():
    builtin = pytest.importorskip("zerowbc_envs.motion.builtin")
    clips = {c.name: dataclasses.replace(c, difficulty=0) for c in builtin.builtin_clips()}
    grades = {name: grade_clip(clips[name]) for name in ("stand", "arm_raise", "walk_slow")}
    assert grades["stand"].sort_key < grades["arm_raise"].sort_key < grades["walk_slow"].sort_key
    assert grades["stand"].rating == 1 and grades["walk_slow"].rating >= 2
    for grade in grades.values():
        assert grade.reasons


def test_command_lists_a_folder(tmp_path, capsys):
    stand().save(tmp_path / "stand.npz")
    dataclasses.replace(walk(1.0), difficulty=5).save(tmp_path / "walk.npz")
    (tmp_path / "notes.txt").write_text("not a motion")
    rows = grade_folder(tmp_path)
    assert [(r["name"], r["rating"], r["source"]) for r in rows] == [("stand.npz", 1, "grader"), ("walk.npz", 5, "label")]
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| stand.npz | 1 | grader |" in out and "| walk.npz | 5 | label |" in out
    assert format_table(rows).count("\n") == 3


def test_command_reports_unreadable_files(tmp_path, capsys):
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    assert main([str(tmp_path)]) == 0
    assert "| broken.npz | - | error |" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty)]) == 1


def test_config_validation():
    with pytest.raises(ValueError):
        GraderConfig(walk_speeds=(1.2, 0.6))
    with pytest.raises(ValueError):
        GraderConfig(walk_speed=2.0)
    with pytest.raises(ValueError):
        GraderConfig(low_posture_ratio=1.5)
