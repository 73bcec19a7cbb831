"""Issue acceptance on the procedural task motions: retarget them and check the clips."""

from __future__ import annotations

import numpy as np
import pytest

from generation.data.procedural import generate
from generation.data.scene import sample_scene
from generation.retarget.ik import Retargeter
from zerowbc_envs.motion.kinematics import clip_body_states
from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv

TASKS = ("navigate", "avoid_obstacle", "kick_ball", "sit", "carry_box", "wave")


@pytest.fixture(scope="module")
def retargeted():
    retargeter = Retargeter()
    out = {}
    for i, task in enumerate(TASKS):
        rng = np.random.default_rng(100 + i)
        out[task] = retargeter.retarget(generate(sample_scene(task, rng), rng))
    return out


@pytest.mark.parametrize("task", TASKS)
def test_procedural_motion_retargets_within_the_acceptance_bounds(retargeted, task):
    result = retargeted[task]
    clip, report = result.clip, result.report
    states = clip_body_states(clip, list(g1.TRACKED_BODIES))
    order = [clip.body_index(name) for name in g1.TRACKED_BODIES]
    assert np.abs(states.pos_w - clip.body_pos_w[:, order]).max() < 1e-3  # FK consistency, 1 mm
    assert report["ee_error_mean"] < 0.05
    assert report["skate_max"] < 0.02
    assert report["penetration_max"] < 0.01
    assert report["joint_limit_violations"] == 0
    assert clip.fps == 50.0 and clip.text


def test_retargeted_task_clips_run_in_the_tracking_env(retargeted):
    clips = [result.clip for result in retargeted.values()]
    env = G1InteractiveTrackingEnv(TrackingEnvConfig(reset_noise=ResetNoiseConfig(scale=0.0)), motions=clips)
    for name in (clip.name for clip in clips):
        env.reset(seed=0, options={"clip": name, "start_frame": 0})
        for _ in range(5):
            _, reward, _, _, info = env.step(env.reference_action())
        assert np.isfinite(reward) and info["metrics"]["mpjpe"] < 0.1
