"""Physical sanity of the built-in clips: feet on the floor, no skating, no self-penetration, limits."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytest

from zerowbc_envs.motion.builtin import builtin_clips, builtin_names, save_builtin_library
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.motion.kinematics import body_ids, default_model
from zerowbc_envs.robots import g1_data
from zerowbc_envs.robots.g1 import FOOT_BODIES, G1Indices, joint_limits, standing_root_height

NAMES = ("stand", "arm_raise", "wave_left", "wave_right", "squat", "step_in_place", "walk_slow")
DIFFICULTY = {"stand": 1, "arm_raise": 1, "wave_left": 1, "wave_right": 1, "squat": 2, "step_in_place": 2,
              "walk_slow": 3}
FLOOR_TOL = 0.01  # m: lowest contact point within 1 cm of the floor, no penetration beyond it
STANCE_Z = 0.002  # m: a foot whose lowest point is this close to the floor is in stance
SLIDE_TOL = 0.01  # m per stance phase
SELF_PENETRATION_TOL = 0.005  # m
MAX_JOINT_SPEED = 6.0  # rad/s


@dataclass(frozen=True)
class Contacts:
    """Per-frame kinematic contact geometry of one clip."""

    foot_points: np.ndarray  # (T, 2, 4) heights of the lowest points of each foot's contact spheres
    self_distance: np.ndarray  # (T,) most negative robot-robot contact distance (0 when none)


def contact_geometry(clip: MotionClip) -> Contacts:
    model = default_model()
    data = mujoco.MjData(model)
    idx = G1Indices.from_model(model)
    feet = body_ids(model, FOOT_BODIES)
    spheres = [[g for g in range(model.ngeom) if model.geom_bodyid[g] == foot and model.geom_contype[g]]
               for foot in feet]
    world = 0
    points = np.zeros((clip.num_frames, 2, 4))
    distance = np.zeros(clip.num_frames)
    for k in range(clip.num_frames):
        data.qpos[idx.root_qpos] = np.concatenate((clip.root_pos[k], clip.root_quat[k]))
        data.qpos[idx.joint_qpos] = clip.joint_pos[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        for side, geoms in enumerate(spheres):
            points[k, side] = data.geom_xpos[geoms, 2] - model.geom_size[geoms, 0]
        robot = [c.dist for c in data.contact[: data.ncon]
                 if model.geom_bodyid[c.geom1] != world and model.geom_bodyid[c.geom2] != world]
        distance[k] = min(robot, default=0.0)
    return Contacts(points, distance)


def stance_phases(in_stance: np.ndarray) -> list[slice]:
    edges = np.flatnonzero(np.diff(np.concatenate(([0], in_stance.astype(int), [0]))))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@pytest.fixture(scope="module")
def clips() -> dict[str, MotionClip]:
    return {clip.name: clip for clip in builtin_clips()}


@pytest.fixture(scope="module")
def contacts(clips: dict[str, MotionClip]) -> dict[str, Contacts]:
    return {name: contact_geometry(clip) for name, clip in clips.items()}


def test_library_contents(clips: dict[str, MotionClip]) -> None:
    assert builtin_names() == NAMES and tuple(clips) == NAMES
    for name, clip in clips.items():
        assert clip.fps == 50.0
        assert 4.0 <= clip.duration <= 8.0, name
        assert clip.difficulty == DIFFICULTY[name]
        assert clip.text and clip.source


def test_clips_are_cached_and_read_only(clips: dict[str, MotionClip]) -> None:
    again = builtin_clips()
    assert all(a is b for a, b in zip(again, clips.values(), strict=True))
    with pytest.raises(ValueError, match="read-only"):
        again[0].joint_pos[0, 0] = 1.0


@pytest.mark.parametrize("name", NAMES)
def test_starts_and_ends_at_rest_in_the_default_pose(clips: dict[str, MotionClip], name: str) -> None:
    clip = clips[name]
    height = standing_root_height(default_model(), g1_data.default_joint_pos())
    for frame in (0, -1):
        np.testing.assert_allclose(clip.joint_pos[frame], g1_data.default_joint_pos(), atol=0.02)
        assert abs(clip.root_pos[frame, 2] - height) < 0.005
        assert np.max(np.abs(clip.joint_vel[frame])) < 0.05
        assert np.max(np.abs(clip.root_lin_vel[frame])) < 0.01


@pytest.mark.parametrize("name", NAMES)
def test_feet_on_the_floor(contacts: dict[str, Contacts], name: str) -> None:
    points = contacts[name].foot_points
    assert points.min() > -FLOOR_TOL, f"{name}: a foot goes {-points.min():.4f} m into the floor"
    lowest = points.min(axis=(1, 2))
    assert np.max(np.abs(lowest)) < FLOOR_TOL, f"{name}: no foot on the floor in some frame"


@pytest.mark.parametrize("name", NAMES)
def test_stance_feet_are_flat_and_do_not_slide(clips: dict[str, MotionClip], contacts: dict[str, Contacts],
                                               name: str) -> None:
    clip, points = clips[name], contacts[name].foot_points
    for side, foot in enumerate(FOOT_BODIES):
        lowest = points[:, side].min(axis=-1)
        for phase in stance_phases(lowest < STANCE_Z):
            xy = clip.body_pos_w[phase, clip.body_index(foot), :2]
            slide = np.max(np.ptp(xy, axis=0))
            assert slide < SLIDE_TOL, f"{name}: {foot} slides {slide:.4f} m in stance frames {phase}"
            assert np.max(points[phase, side]) < FLOOR_TOL, f"{name}: {foot} not flat in stance"


@pytest.mark.parametrize("name", NAMES)
def test_no_self_penetration(contacts: dict[str, Contacts], name: str) -> None:
    worst = contacts[name].self_distance.min()
    assert worst > -SELF_PENETRATION_TOL, f"{name}: robot geoms overlap by {-worst:.4f} m"


@pytest.mark.parametrize("name", NAMES)
def test_within_joint_limits_and_smooth(clips: dict[str, MotionClip], name: str) -> None:
    clip = clips[name]
    limits = joint_limits(default_model())
    assert np.all(clip.joint_pos >= limits[:, 0] - 1e-9) and np.all(clip.joint_pos <= limits[:, 1] + 1e-9)
    assert np.max(np.abs(clip.joint_vel)) < MAX_JOINT_SPEED


def test_motion_specific_features(clips: dict[str, MotionClip], contacts: dict[str, Contacts]) -> None:
    knees = [g1_data.JOINT_NAMES.index(f"{side}_knee_joint") for side in ("left", "right")]
    assert 1.0 < clips["squat"].joint_pos[:, knees].max() < 1.4
    assert np.all(contacts["squat"].foot_points.max(axis=-1) < FLOOR_TOL)  # both feet flat throughout
    lift = contacts["step_in_place"].foot_points.min(axis=-1).max(axis=0)
    assert np.all((0.05 < lift) & (lift < 0.08)), lift
    assert np.max(np.abs(clips["step_in_place"].root_pos[:, 0])) < 0.01  # in place
    shoulders = [g1_data.JOINT_NAMES.index(f"{side}_shoulder_pitch_joint") for side in ("left", "right")]
    assert np.all(clips["arm_raise"].joint_pos[:, shoulders].min(axis=0) < -2.0)  # both arms overhead
    wrists = {side: clips[f"wave_{side}"].body_index(f"{side}_wrist_yaw_link") for side in ("left", "right")}
    for side, other in (("left", "right"), ("right", "left")):
        clip = clips[f"wave_{side}"]
        assert clip.body_pos_w[:, wrists[side], 2].max() > 1.15  # hand above the shoulder
        assert np.ptp(clip.body_pos_w[:, wrists[other], 2]) < 1e-9  # the other hand stays put


def test_walk_has_a_steady_stride(clips: dict[str, MotionClip], contacts: dict[str, Contacts]) -> None:
    clip = clips["walk_slow"]
    distance = clip.root_pos[-1, 0] - clip.root_pos[0, 0]
    walking = np.abs(clip.root_lin_vel[:, 0]) > 0.01
    walk_time = walking.sum() / clip.fps
    assert 0.3 <= distance / walk_time <= 0.5 and 5.0 <= walk_time <= 6.5
    cruise = clip.root_lin_vel[:, 0].max()
    assert 0.3 <= cruise <= 0.5
    np.testing.assert_allclose(clip.root_pos[:, 1], 0.0, atol=0.05)  # straight ahead, swaying
    # Footholds: stance positions of both feet in order; middle steps are all the same length.
    holds = []
    for side, foot in enumerate(FOOT_BODIES):
        for phase in stance_phases(contacts["walk_slow"].foot_points[:, side].min(axis=-1) < STANCE_Z):
            holds.append((phase.start, clip.body_pos_w[phase.start, clip.body_index(foot), 0]))
    xs = np.array([x for _, x in sorted(holds)])
    steps = np.diff(xs)
    assert np.all(steps > -1e-6)  # never a step backwards
    middle = steps[3:-3]
    assert len(middle) >= 3 and np.ptp(middle) < 0.01 and 0.15 < middle.mean() < 0.3


def test_save_builtin_library(tmp_path: Path, clips: dict[str, MotionClip]) -> None:
    paths = save_builtin_library(tmp_path)
    assert [p.name for p in paths] == [f"{name}.npz" for name in NAMES]
    loaded = MotionClip.load(paths[-1])
    assert loaded.name == "walk_slow" and loaded.difficulty == 3
    np.testing.assert_array_equal(loaded.body_pos_w, clips["walk_slow"].body_pos_w)
