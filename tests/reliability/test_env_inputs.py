"""Impossible configs, bad reset options, stepping a finished episode and diverging physics: each a
clear error or a named termination, never a silent wrong result."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import zerowbc_envs  # noqa: F401  (registers the env)
from zerowbc_envs.tasks.tracking.config import (
    DomainRandomizationConfig,
    ObservationNoiseConfig,
    ResetNoiseConfig,
    TerminationConfig,
    TrackingEnvConfig,
)

ENV_ID = "ZeroWBC/G1InteractiveTracking-v0"


@pytest.mark.parametrize("build, message", [
    (lambda: DomainRandomizationConfig(friction=(-0.5, 1.0)), "friction must be > 0"),
    (lambda: DomainRandomizationConfig(kp_scale=(-1.0, 1.0)), "kp_scale must be > 0"),
    (lambda: DomainRandomizationConfig(push_interval_s=(0.0, 1.0)), "push_interval_s must be > 0"),
    (lambda: DomainRandomizationConfig(friction=(1.6, 0.3)), "low <= high"),
    (lambda: DomainRandomizationConfig(torso_added_mass=(-100.0, -90.0)), "torso_added_mass"),
    (lambda: TerminationConfig(anchor_height=float("nan")), "anchor_height must be > 0"),
    (lambda: TerminationConfig(end_effector_height=-1.0), "end_effector_height must be > 0"),
    (lambda: ResetNoiseConfig(scale=1e6), "scale must be at most"),
    (lambda: ResetNoiseConfig(joint_pos=-0.1), "joint_pos must be >= 0"),
    (lambda: ObservationNoiseConfig(joint_vel=float("inf")), "joint_vel must be >= 0"),
    (lambda: TrackingEnvConfig(render_size=(-5, 10)), "render_size"),
    (lambda: TrackingEnvConfig(episode_length_s=float("inf")), "episode_length_s"),
    (lambda: TrackingEnvConfig(num_threads=0), "num_threads"),
])
def test_impossible_configs_are_refused_where_built(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_default_configs_and_ablations_still_build():
    from zerowbc_envs.tasks.tracking.config import ablation

    for name in ("ours", "wo_curr", "wo_fc", "wo_interact", "general"):
        ablation(name)
    dataclasses.replace(TrackingEnvConfig(), domain_randomization=DomainRandomizationConfig(enabled=True))


@pytest.fixture(scope="module")
def env():
    env = gym.make(ENV_ID)
    yield env
    env.close()


@pytest.mark.parametrize("options, error, message", [
    ({"clip": 2.7}, TypeError, "'clip' must be a clip name or an index"),
    ({"clip": None}, TypeError, "'clip' must be a clip name or an index"),
    ({"start_frame": "abc"}, TypeError, "'start_frame' must be a frame index"),
    ({"clip": "stand", "start": 3}, ValueError, r"unknown reset options \['start'\]"),
    ({"clip": "no_such_clip"}, ValueError, "unknown clip 'no_such_clip'"),
    ({"clip": 10_000}, ValueError, "out of range"),
    ({"clip": "stand", "start_frame": -1}, ValueError, "outside clip"),
])
def test_bad_reset_options(env, options, error, message):
    with pytest.raises(error, match=message):
        env.reset(seed=0, options=options)


@pytest.fixture
def fresh_env():
    env = gym.make(ENV_ID)
    yield env
    env.close()


def test_step_after_the_end_needs_reset(fresh_env):
    env = fresh_env
    env.reset(seed=0, options={"clip": "stand", "start_frame": 0})
    unwrapped = env.unwrapped
    last = unwrapped.core.bank.lengths[unwrapped.core.clip[0]] - 1
    env.reset(seed=0, options={"clip": "stand", "start_frame": int(last) - 1})
    done = False
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(unwrapped.reference_action())
        if terminated or truncated:
            done = True
            break
    assert done and info["motion_episode"]["termination"] in ("clip_end", "time_limit", "anchor_height",
                                                              "anchor_orientation", "end_effector_height")
    with pytest.raises(gym.error.ResetNeeded):
        env.unwrapped.step(unwrapped.reference_action())
    env.reset(seed=0)
    env.step(unwrapped.reference_action())  # fine again


def test_diverging_physics_terminates_with_its_reason(fresh_env, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT in the working directory
    env = fresh_env
    env.reset(seed=0, options={"clip": "stand", "start_frame": 0})
    data = env.unwrapped.core.physics.datas[0]
    data.qvel[:] = 1e12  # MuJoCo will flag a bad state and reset its data mid-step
    _, _, terminated, truncated, info = env.step(env.unwrapped.reference_action())
    assert terminated and not truncated
    assert info["motion_episode"]["termination"] == "physics_unstable"
    assert info["motion_episode"]["success"] is False
    env.reset(seed=0)
    _, _, terminated, _, _ = env.step(env.unwrapped.reference_action())
    assert not terminated  # cleared by the reset


def test_vector_env_reports_unstable_physics(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    try:
        envs.reset(seed=0)
        envs.unwrapped.core.physics.datas[1].qvel[:] = 1e12
        actions = np.zeros((2, 29), dtype=np.float32)
        _, _, terminated, _, info = envs.step(actions)
        assert terminated.tolist() == [False, True]
        assert info["termination"]["physics_unstable"].tolist() == [False, True]
    finally:
        envs.close()


def test_a_20_s_episode_is_truncated_by_the_env_not_a_500_step_time_limit():
    # Issue 10, defect 3: gym.make wrapped the env in a TimeLimit of 500 steps whatever the config said.
    from zerowbc_envs.motion.kinematics import clip_from_joint_angles
    from zerowbc_envs.robots.g1_data import default_joint_pos
    from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig

    frames = 30 * 50 + 1  # a 30 s standing clip at 50 fps
    clip = clip_from_joint_angles(50.0, np.tile(default_joint_pos(), (frames, 1)),
                                  np.tile([0.0, 0.0, 0.79], (frames, 1)), np.tile([1.0, 0, 0, 0], (frames, 1)),
                                  name="long_stand")
    config = TrackingEnvConfig(episode_length_s=20.0, terminations=TerminationConfig(enabled=False),
                               reset_noise=ResetNoiseConfig(scale=0.0))
    env = gym.make(ENV_ID, config=config, motions=[clip])
    try:
        assert env.spec.max_episode_steps is None
        env.reset(seed=0, options={"clip": 0, "start_frame": 0})
        steps = 0
        while steps < 1200:
            _, _, terminated, truncated, info = env.step(env.unwrapped.reference_action())
            steps += 1
            if terminated or truncated:
                break
        assert truncated and not terminated and steps == 1000  # 20 s at 50 Hz
        assert info["motion_episode"]["termination"] == "time_limit"
    finally:
        env.close()
