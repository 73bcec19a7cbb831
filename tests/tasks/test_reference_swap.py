"""Swapping the tracked reference mid-episode (closed-loop replanning) without touching the physics."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from support.scenes import sofa, still_clip
from support.tracking import standing_clip, turning_clip

from zerowbc_envs.robots import g1_data
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import TrackingCore
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv
from zerowbc_envs.tasks.tracking.observations import TARGET_LAYOUT

EXACT = TrackingEnvConfig(reset_noise=ResetNoiseConfig(scale=0.0))


def _state(env: G1InteractiveTrackingEnv) -> dict[str, np.ndarray]:
    data = env.data
    return {"qpos": data.qpos.copy(), "qvel": data.qvel.copy(), "sensordata": data.sensordata.copy(),
            "time": np.array(data.time), "buffer": env.core.physics.buffer.copy(), "ctrl": data.ctrl.copy()}


def test_a_swap_keeps_the_physics_and_the_next_observation_reads_the_new_clip():
    old, new = turning_clip(120, name="old"), turning_clip(150, name="new", inter_offset=0.05)
    new = dataclasses.replace(new, joint_pos=new.joint_pos + 0.02, root_pos=new.root_pos + [0.3, -0.2, 0.0])
    env = G1InteractiveTrackingEnv(EXACT, motions=[old])
    env.reset(seed=0, options={"clip": 0, "start_frame": 0})
    for _ in range(10):
        env.step(env.reference_action())
    before, steps, metric_steps = _state(env), int(env.core.step_count[0]), env.core.episode_metrics.steps.copy()
    frame = 40
    obs = env.replace_reference(new, frame=frame)
    after = _state(env)
    for key in before:  # the swap itself moves nothing in the simulation
        np.testing.assert_array_equal(after[key], before[key], err_msg=key)
    assert env.core.step_count[0] == steps and np.array_equal(env.core.episode_metrics.steps, metric_steps)
    assert env.core.frame[0] == frame and env.clip_names == ("new",)

    # A fresh env on the new clip, put in the same robot state, observes the same command.
    fresh = G1InteractiveTrackingEnv(EXACT, motions=[new])
    fresh.reset(seed=0, options={"clip": 0, "start_frame": frame})
    core = fresh.core
    core.physics.set_state(0, before["qpos"], before["qvel"], before["ctrl"])
    core.action[:] = env.core.action
    expected = core.observe()["policy"][0]
    command = env.observation_structure["policy"]["command"]
    np.testing.assert_allclose(obs["policy"][command], expected[command], atol=1e-5)
    np.testing.assert_allclose(obs["policy"], expected, atol=1e-5)

    # The next step tracks the new clip's next frame, and the episode's step count goes on.
    obs, _, terminated, truncated, info = env.step(env.reference_action())
    current = env.observation_structure["policy"]["current_target"]
    target = obs["policy"][current]
    np.testing.assert_allclose(target[TARGET_LAYOUT["joint_pos_ref"]], new.joint_pos[frame + 1], atol=1e-6)
    np.testing.assert_allclose(target[TARGET_LAYOUT["joint_vel_ref"]], new.joint_vel[frame + 1], atol=1e-4)
    assert info["frame"] == frame + 1 and info["clip_name"] == "new" and env.core.step_count[0] == steps + 1
    assert not (terminated or truncated)
    fresh.close()
    env.close()


def test_the_episode_ends_at_the_new_clip_end():
    env = G1InteractiveTrackingEnv(EXACT, motions=[standing_clip(100)])
    env.reset(seed=0, options={"clip": 0, "start_frame": 0})
    env.step(env.reference_action())
    env.replace_reference(standing_clip(20, name="short"), frame=17)
    truncated = [env.step(env.reference_action())[3] for _ in range(2)]
    assert truncated == [False, True]
    with pytest.raises(gym.error.ResetNeeded):
        env.replace_reference(standing_clip(20), frame=0)
    env.close()


def test_a_replacement_must_name_the_same_props_and_a_frame_inside_it():
    height = 0.8
    pose = g1_data.default_joint_pos()
    scene = SceneSpec(props=(sofa(2.0),))
    env = G1InteractiveTrackingEnv(EXACT, motions=[still_clip(pose, [0, 0, height], "a", scene)])
    env.reset(seed=0, options={"clip": 0, "start_frame": 0})
    same = still_clip(pose, [0.1, 0, height], "b", scene, frames=60)
    env.replace_reference(same, frame=59)
    for other in (still_clip(pose, [0, 0, height], "moved", SceneSpec(props=(sofa(2.5),))),
                  still_clip(pose, [0, 0, height], "bare")):
        with pytest.raises(ValueError, match="other props"):
            env.replace_reference(other)
    for frame in (60, -1, 1.5):
        with pytest.raises(ValueError, match="frame must be an index"):
            env.replace_reference(same, frame=frame)
    assert env.clip_names == ("b",)  # refusals change nothing
    env.close()
    core = TrackingCore(EXACT, 2, [standing_clip()])
    with pytest.raises(ValueError, match="single environment"):
        core.replace_reference(standing_clip())
    core.close()
