"""Procedural task motions: durations, foot contacts, floor, joint limits, jerk, task goals, gait, determinism."""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from generation.data import quality
from generation.data.instructions import TEMPLATES, instruction, paraphrases
from generation.data.paths import hermite_path, plan_detour, two_link_ik
from generation.data.procedural import (
    ARM_LENGTH,
    LEG_LENGTH,
    ProceduralMotion,
    generate,
    generate_with_info,
)
from generation.data.scene import TASKS, Pose2D, Scene, sample_scene
from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion, forward_kinematics

SEEDS = (0, 1, 2, 3)
WALKING = ("navigate", "avoid_obstacle", "kick_ball", "sit", "carry_box")
JERK_MAX = 4000.0  # m/s^3; a min-jerk 1.2 m foot swing in 0.4 s peaks near 1300, a 5 cm one-frame pop ~4000
JERK_MEAN = 120.0


@cache
def case(task: str, seed: int, kind: str | None = None) -> tuple[Scene, ProceduralMotion, np.ndarray, dict]:
    scene = sample_scene(task, np.random.default_rng(seed), object_kind=kind)
    result = generate_with_info(scene, np.random.default_rng(1000 + seed))
    positions = quality.positions_of(result.motion)
    return scene, result, positions, quality.quality_report(result.motion)


def all_cases():
    for task in TASKS:
        for seed in SEEDS:
            yield task, seed


def box_distance(points: np.ndarray, center: np.ndarray, yaw: float, size: np.ndarray) -> np.ndarray:
    """Distance (m) from points (..., 3) to an oriented box (0 inside)."""
    d = points - center
    c, s = np.cos(yaw), np.sin(yaw)  # yaw broadcasts against points[..., 0]
    local = np.stack((c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]), axis=-1)
    return np.linalg.norm(np.maximum(np.abs(local) - 0.5 * np.asarray(size), 0.0), axis=-1)


def heading_of(motion: SMPLMotion) -> np.ndarray:
    """(T, 2) unit forward direction of the pelvis in the ground plane."""
    forward = motion.local_rotations()[:, 0] @ np.array([0.0, 0.0, 1.0])
    return forward[:, :2] / np.linalg.norm(forward[:, :2], axis=1, keepdims=True)


@pytest.mark.parametrize(("task", "seed"), list(all_cases()))
def test_motion_quality(task: str, seed: int) -> None:
    scene, result, positions, report = case(task, seed)
    motion = result.motion
    assert motion.fps == 30.0 and motion.up_axis == "z"
    assert motion.pose.shape == (motion.num_frames, 66) and motion.trans.shape == (motion.num_frames, 3)
    assert 5.0 <= motion.duration <= 15.0
    assert report["max_skating"] < 0.02, report
    assert report["floor_penetration"] <= 0.01, report
    assert report["max_stance_height"] <= 0.01, report  # stance feet actually reach the floor
    assert report["contact_phases"] >= 2
    assert report["joint_limit_violations"] == {}, report["joint_limit_violations"]
    assert report["jerk_max"] < JERK_MAX and report["jerk_mean"] < JERK_MEAN, report
    # The analytic limb IK met every planned ankle and (reachable) wrist target.
    assert result.ankle_error < 0.005 and result.wrist_error < 0.005


@pytest.mark.parametrize("seed", SEEDS)
def test_navigation_reaches_target(seed: int) -> None:
    for task in ("navigate", "avoid_obstacle"):
        scene, _, positions, _ = case(task, seed)
        assert np.linalg.norm(positions[-1, 0, :2] - scene.target_xy) < 0.3


@pytest.mark.parametrize("seed", SEEDS)
def test_detour_keeps_clear_of_obstacle(seed: int) -> None:
    scene, _, positions, _ = case("avoid_obstacle", seed)
    pose = scene.object_pose
    centre = np.array([pose.x, pose.y, 0.5 * scene.object_size[2]])
    gap = box_distance(positions, centre, pose.yaw, np.array(scene.object_size))
    assert gap.min() > 0.1  # no joint within 10 cm of the obstacle
    pelvis_gap = np.linalg.norm(positions[:, 0, :2] - pose.xy, axis=1) - scene.object_radius
    assert pelvis_gap.min() > 0.3


@pytest.mark.parametrize("seed", SEEDS)
def test_kick_swing_foot_passes_the_ball(seed: int) -> None:
    scene, result, positions, _ = case("kick_ball", seed)
    ball = np.array([scene.object_pose.x, scene.object_pose.y, scene.object_radius])
    side = 0 if scene.side == "left" else 1
    foot = positions[:, [quality.FOOT_JOINTS[side][0], quality.FOOT_JOINTS[side][1]]]
    distance = np.linalg.norm(foot - ball, axis=-1).min(axis=1)
    contact = result.events["kick_contact"]
    assert distance[contact - 3:contact + 4].min() < 0.15
    other = positions[:, list(quality.FOOT_JOINTS[1 - side])]
    assert np.linalg.norm(other - ball, axis=-1).min() > scene.object_radius  # the support foot stays off it
    # The kicking foot is fast at contact (the swing accelerates through the ball).
    speed = np.linalg.norm(np.gradient(foot[:, 1], 1 / 30, axis=0), axis=-1)
    assert speed[contact - 2:contact + 3].max() > 2.5


@pytest.mark.parametrize(("seed", "kind"), [(0, "sofa"), (1, "chair"), (2, "sofa"), (3, "chair")])
def test_sit_ends_on_the_seat_facing_away(seed: int, kind: str) -> None:
    scene, result, positions, _ = case("sit", seed, kind)
    assert scene.object_kind == kind
    pelvis = positions[-1, 0]
    assert abs(pelvis[2] - scene.seated_pelvis_height) < 0.05
    assert scene.in_footprint(pelvis[:2])
    centre, half = scene.seat_surface()
    local = pelvis[:2] - centre
    fwd, left = scene.object_pose.forward, scene.object_pose.left
    assert abs(local @ fwd) <= half[0] and abs(local @ left) <= half[1]
    heading = heading_of(result.motion)[-1]
    assert heading @ fwd > np.cos(np.deg2rad(20.0))  # backrest behind
    # Hips and knees flex to about 90 degrees once seated.
    knee = np.rad2deg(np.linalg.norm(result.motion.pose[-1].reshape(22, 3)[[4, 5]], axis=1))
    assert np.all((knee > 60) & (knee < 120))
    hips = Rotation.from_matrix(result.motion.local_rotations()[-1, [1, 2]]).as_euler("XZY", degrees=True)
    assert np.all((hips[:, 0] < -60) & (hips[:, 0] > -120))  # hip flexion is negative x
    seated = result.events["seated"]
    assert np.all(np.abs(positions[seated:, 0, 2] - scene.seated_pelvis_height) < 0.05)


@pytest.mark.parametrize("seed", SEEDS)
def test_carry_wrists_on_box_at_lift_and_put_down(seed: int) -> None:
    scene, result, positions, _ = case("carry_box", seed)
    size = np.array(scene.object_size)
    wrists = positions[:, [skeleton.index("left_wrist"), skeleton.index("right_wrist")]]
    lift = result.events["lift"]
    start = np.array([scene.object_pose.x, scene.object_pose.y, 0.5 * size[2]])
    assert np.all(box_distance(wrists[lift], start, scene.object_pose.yaw, size) < 0.15)
    put = result.events["put_down"]
    placed = result.box_center[put]
    np.testing.assert_allclose(placed[:2], scene.target_xy, atol=0.02)
    assert abs(placed[2] - 0.5 * size[2]) < 1e-6
    assert np.all(box_distance(wrists[put], placed, result.box_yaw[put], size) < 0.15)
    # Carried between lift and put-down: the box rides off the floor, the hands stay on it.
    carried = result.box_center[lift + 45:put - 45]
    assert carried[:, 2].min() > 0.5
    gap = box_distance(wrists[lift:put], result.box_center[lift:put, None], result.box_yaw[lift:put, None], size)
    assert gap.max() < 0.1


@pytest.mark.parametrize("seed", SEEDS)
def test_approach_does_not_step_into_the_prop(seed: int) -> None:
    for task in ("navigate", "sit", "carry_box"):
        scene, result, positions, _ = case(task, seed)
        if scene.object_pose is None:
            continue
        # Until the interaction (sitting down, grasping) no foot joint is inside the prop's footprint.
        sitting_down = int(2.2 * 30) if task == "sit" else 0  # sit_down lasts at most 2.1 s before "seated"
        end = result.events.get("seated", result.events.get("grasp", len(positions))) - sitting_down
        feet = positions[:end][:, [7, 8, 10, 11], :2]
        assert not scene.in_footprint(feet).any(), task


def test_gait_stride_and_cadence_are_consistent() -> None:
    measured = 0
    for task in WALKING:
        for seed in SEEDS:
            _, result, positions, _ = case(task, seed)
            gait = quality.gait_statistics(positions, 30.0)
            if len(gait["step_lengths"]) < 2:
                continue
            measured += 1
            for key in ("step_lengths", "step_times", "stride_lengths"):
                values = gait[key]
                if len(values) >= 2:
                    assert values.std() / values.mean() < 0.15, (task, seed, key, values)
            assert 0.5 < gait["step_lengths"].mean() < 0.8
            cadence = 1.0 / gait["step_times"].mean()
            assert 1.7 < cadence < 2.1
    assert measured >= 8


def test_generation_is_deterministic() -> None:
    for task in TASKS:
        scene = sample_scene(task, np.random.default_rng(7))
        assert sample_scene(task, np.random.default_rng(7)) == scene
        a = generate(scene, np.random.default_rng(3))
        b = generate(scene, np.random.default_rng(3))
        np.testing.assert_array_equal(a.pose, b.pose)
        np.testing.assert_array_equal(a.trans, b.trans)
        assert a.text == b.text
        c = generate(scene, np.random.default_rng(4))
        assert c.num_frames != a.num_frames or not np.allclose(c.pose, a.pose)


def test_instructions_are_templated_and_filled() -> None:
    for task in TASKS:
        for seed in range(6):
            scene = sample_scene(task, np.random.default_rng(seed))
            options = paraphrases(scene)
            assert len(options) >= 4 and len(set(options)) >= 3
            for text in options:
                assert text and "{" not in text and "}" not in text and "  " not in text
            assert instruction(scene, np.random.default_rng(seed)) in options
    motion = case("kick_ball", 0)[1].motion
    assert motion.text in motion.texts
    ball = sample_scene("kick_ball", np.random.default_rng(0))
    assert any(ball.color in text for text in paraphrases(ball))
    assert any(ball.side in text for text in paraphrases(ball))
    assert all(len(v) >= 4 for v in TEMPLATES.values())


def test_scene_sampling_keeps_props_in_view() -> None:
    for task in ("navigate", "avoid_obstacle", "kick_ball", "sit", "carry_box"):
        for seed in range(10):
            scene = sample_scene(task, np.random.default_rng(seed))
            if scene.object_pose is None:
                continue
            d = scene.object_pose.xy - scene.start.xy
            bearing = np.arctan2(d[1], d[0]) - scene.start.yaw
            bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
            assert 1.5 <= np.linalg.norm(d) <= 4.0 + 1e-9
            assert abs(bearing) <= np.deg2rad(40.0) + 1e-9
    with pytest.raises(ValueError):
        Scene(task="sit", start=Pose2D(0, 0), object_kind="ball", object_pose=Pose2D(1, 0), object_size=(0.2,) * 3)
    with pytest.raises(ValueError):
        replace(sample_scene("wave", np.random.default_rng(0)), side="both")
    with pytest.raises(ValueError):
        sample_scene("dance", np.random.default_rng(0))


def test_two_link_ik_reaches_targets_and_points_the_knee() -> None:
    rng = np.random.default_rng(0)
    upper, lower = skeleton.REST_OFFSETS[4], skeleton.REST_OFFSETS[7]
    hinge = np.array([1.0, 0.0, 0.0])
    direction = rng.normal(size=(200, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    target = direction * rng.uniform(0.3, 0.95 * LEG_LENGTH[0], size=(200, 1))
    pole = np.cross(direction, rng.normal(size=(200, 3)))
    rotation, theta = two_link_ik(upper, lower, hinge, target, pole)
    c, s = np.cos(theta), np.sin(theta)
    knee = np.zeros((200, 3, 3))
    knee[:, 0, 0], knee[:, 1, 1], knee[:, 1, 2], knee[:, 2, 1], knee[:, 2, 2] = 1, c, -s, s, c
    end = np.einsum("tij,tj->ti", rotation, upper + np.einsum("tij,j->ti", knee, lower))
    np.testing.assert_allclose(end, target, atol=1e-9)
    assert np.all(theta >= 0)
    # The bend happens towards the pole side.
    mid = np.einsum("tij,j->ti", rotation, upper)
    off_line = mid - np.sum(mid * direction, axis=1, keepdims=True) * direction
    assert np.mean(np.sum(off_line * pole, axis=1) > 0) > 0.95
    assert ARM_LENGTH.min() > 0.45 and LEG_LENGTH.min() > 0.7


def test_detour_planner_clears_the_disc() -> None:
    path = plan_detour(np.zeros(2), 0.0, np.array([4.0, 0.0]), np.array([2.0, 0.05]), 0.3, 0.4, side=-1.0)
    assert path.distance_to(np.array([2.0, 0.05])) >= 0.3 + 0.4 - 1e-3
    np.testing.assert_allclose(path.xy[-1], [4.0, 0.0], atol=1e-9)
    straight = hermite_path([np.zeros(2), np.array([3.0, 0.0])], [0.0, 0.0])
    assert abs(straight.length - 3.0) < 1e-6


def test_quality_checks_flag_bad_motions() -> None:
    _, result, _, _ = case("navigate", 0)
    motion = result.motion
    # Sliding the whole body sideways while standing shows up as skating on every stance foot.
    slid = replace(motion, trans=motion.trans + np.linspace(0, 0.2, motion.num_frames)[:, None] * [0, 1, 0])
    assert quality.quality_report(slid)["max_skating"] > 0.02
    sunk = replace(motion, trans=motion.trans - [0, 0, 0.05])
    assert quality.floor_penetration(forward_kinematics(sunk)[0]) > 0.04
    bent = motion.pose.copy()
    bent[:, 3 * skeleton.index("left_knee")] = -0.5  # hyperextended knee
    assert "left_knee" in quality.joint_limit_violations(replace(motion, pose=bent))
    popped = motion.trans.copy()
    popped[100:] += [0.0, 0.0, 0.08]
    assert quality.jerk(forward_kinematics(replace(motion, trans=popped))[0], 30.0)["max"] > JERK_MAX


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_many_layouts(task: str) -> None:
    """The per-motion checks over 25 more layouts per task (about 5 s)."""
    for seed in range(10, 35):
        test_motion_quality(task, seed)
        if task in ("navigate", "avoid_obstacle"):
            scene, _, positions, _ = case(task, seed)
            assert np.linalg.norm(positions[-1, 0, :2] - scene.target_xy) < 0.3
        if task == "kick_ball":
            test_kick_swing_foot_passes_the_ball(seed)
        if task == "carry_box":
            test_carry_wrists_on_box_at_lift_and_put_down(seed)
        if task == "avoid_obstacle":
            test_detour_keeps_clear_of_obstacle(seed)
        if task == "sit":
            test_sit_ends_on_the_seat_facing_away(seed, ("sofa", "chair")[seed % 2])
