"""Retargeting that is smooth and honest: jitter, time at joint limits and floating, on the
procedural task motions and on a deliberately deep crouch, and the report's suspect flags."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from generation.data.procedural import generate
from generation.data.scene import sample_scene
from generation.retarget.ik import Retargeter
from generation.retarget.mapping import KEYS, RetargetConfig
from generation.retarget.report import (
    SUSPECT_THRESHOLDS,
    foot_lowest_points,
    format_markdown,
    joint_jitter,
    quality_report,
    suspect_reasons,
)
from generation.smpl.motion import SMPLMotion
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.robots.g1_data import JOINT_NAMES, default_joint_pos


def _task_motion(task: str, seed: int, **scene_changes) -> SMPLMotion:
    rng = np.random.default_rng(seed)
    scene = sample_scene(task, rng)
    return generate(dataclasses.replace(scene, **scene_changes) if scene_changes else scene, rng)


@pytest.fixture(scope="module")
def retargeter() -> Retargeter:
    return Retargeter()


@pytest.fixture(scope="module")
def results(retargeter):
    motions = {
        "carry_box": _task_motion("carry_box", 0),
        "sit": _task_motion("sit", 1),
        "kick_ball": _task_motion("kick_ball", 2),
        # A 6 cm box: the person squats with the hands near the floor.
        "deep_crouch": _task_motion("carry_box", 3, object_size=(0.3, 0.3, 0.06)),
    }
    return {name: retargeter.retarget(motion) for name, motion in motions.items()}


def test_jitter_is_computed_as_documented():
    t = np.arange(50) / 50.0
    q = np.tile(default_joint_pos(), (50, 1))
    q[:, 0] += 0.5 * t**2  # constant acceleration 1 rad/s^2: second difference 1/2500 per frame
    q[::2, JOINT_NAMES.index("left_elbow_joint")] += 0.01  # alternating: second differences of +-0.02
    clip = clip_from_joint_angles(50.0, q, np.tile([0, 0, 0.75], (50, 1)), np.tile([1.0, 0, 0, 0], (50, 1)))
    jitter = joint_jitter(clip)
    legs = [n for n in JOINT_NAMES if any(k in n for k in ("hip", "knee", "ankle"))]
    arms = [n for n in JOINT_NAMES if any(k in n for k in ("shoulder", "elbow"))]
    assert jitter["legs"] == pytest.approx(np.sqrt((1 / 2500) ** 2 / len(legs)), rel=1e-9)
    assert jitter["arms"] == pytest.approx(np.sqrt(0.02**2 / len(arms)), rel=1e-9)
    # The same motion sampled at 100 fps reports the 50-fps value.
    t2 = np.arange(100) / 100.0
    q2 = np.tile(default_joint_pos(), (100, 1))
    q2[:, 0] += 0.5 * t2**2
    clip2 = clip_from_joint_angles(100.0, q2, np.tile([0, 0, 0.75], (100, 1)), np.tile([1.0, 0, 0, 0], (100, 1)))
    assert joint_jitter(clip2)["legs"] == pytest.approx(jitter["legs"], rel=1e-6)


def test_deep_crouch_reaches_the_floor(results):
    crouch = results["deep_crouch"].targets
    wrists = crouch.positions[:, [i for i, k in enumerate(KEYS) if k.endswith("wrist")]]
    assert wrists[..., 2].min() < 0.2  # the G1 wrists within 20 cm of the floor: the hands touch it


@pytest.mark.parametrize("name", ["carry_box", "sit", "kick_ball", "deep_crouch"])
def test_task_motions_are_smooth_and_off_the_limits(results, name):
    report = results[name].report
    assert report["jitter"]["all"] <= 0.01, report["jitter"]
    assert max(report["limit_time"].values()) <= 0.2, report["limit_time"]
    assert report["floating_share"] <= SUSPECT_THRESHOLDS["floating_share"]
    assert report["suspect"] == []
    assert report["ee_error_mean"] < 0.012  # the regularization costs little accuracy


def test_temporal_regularization_is_what_smooths(results):
    plain = Retargeter(RetargetConfig(temporal_cost=0.0)).retarget(_task_motion("kick_ball", 2))
    assert plain.report["jitter"]["all"] > 1.2 * results["kick_ball"].report["jitter"]["all"]


def test_a_floating_motion_is_flagged(retargeter):
    motion = _task_motion("idle", 4)
    trans = motion.trans.copy()
    step_up = np.arange(len(trans)) >= len(trans) // 3
    trans[step_up, 2] += 0.35  # the person steps onto a box the scene does not have
    floating = dataclasses.replace(motion, trans=trans)
    result = retargeter.retarget(floating)
    assert result.report["floating_share"] > 0.5
    assert any("floating" in reason for reason in result.report["suspect"])
    quality = quality_report([result])
    assert list(quality["suspect_clips"]) == [result.clip.name]
    assert "Suspect clips: 1" in format_markdown(quality)

    # With that box in the scene, under the feet where the robot stands on it, nothing floats.
    up = np.arange(result.clip.num_frames) / result.clip.fps > step_up.argmax() / motion.fps + 0.2
    top = float(np.median(foot_lowest_points(result.clip, retargeter.calibration)[up].min(axis=1)))

    def box(xy: np.ndarray) -> np.ndarray:
        return np.full(len(xy), top)

    supported = retargeter.retarget(floating, support_height=box)
    assert supported.report["floating_share"] < result.report["floating_share"]


def test_suspect_reasons_name_each_metric():
    jitter = {"legs": 0.03, "waist": 0.0, "arms": 0.0, "wrists": 0.0, "all": 0.012}
    limits = {name: 0.0 for name in JOINT_NAMES} | {"left_elbow_joint": 0.9}
    reasons = suspect_reasons(jitter, limits, 0.4)
    assert any("over all joints" in r for r in reasons) and any("legs 0.0300" in r for r in reasons)
    assert any("left_elbow 90 %" in r for r in reasons) and any("floating in 40 %" in r for r in reasons)
    assert suspect_reasons({**jitter, "legs": 0.0, "all": 0.0}, {n: 0.0 for n in JOINT_NAMES}, 0.0) == []
