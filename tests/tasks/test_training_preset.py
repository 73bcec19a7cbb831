"""The training preset: TrackingEnvConfig.for_training() and ZeroWBC/G1InteractiveTracking-Train-v0."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import zerowbc_envs
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig


def random_policy_reward_per_step(env_id: str, num_envs: int = 8, steps: int = 60, seed: int = 0) -> float:
    """Mean reward per step of a fresh Gaussian policy (mean 0, std 1) on the registered env."""
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       autoreset_mode=AutoresetMode.DISABLED)  # no reset steps with their zero reward
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    total = 0.0
    for _ in range(steps):
        _, reward, terminated, truncated, _ = env.step(rng.normal(0.0, 1.0, (num_envs, 29)).astype(np.float32))
        total += float(reward.sum())
        done = terminated | truncated
        if done.any():
            env.reset(options={"reset_mask": done})
    env.close()
    return total / (num_envs * steps)


def test_random_policy_does_not_lose_reward_with_the_training_preset():
    # Issue 18: on the plain env a std-1 policy earns -0.118 per step (the action-rate penalty dominates),
    # so falling early pays. Measured here (8 envs x 60 steps): plain -0.098, preset +0.0005.
    plain = random_policy_reward_per_step(zerowbc_envs.TRACKING_ENV_ID)
    preset = random_policy_reward_per_step(zerowbc_envs.TRAINING_ENV_ID)
    assert plain < -0.05
    assert preset >= 0.0


def test_training_preset_is_what_the_trainer_trains_on():
    train = pytest.importorskip("agents.torchrl.train")
    assert train.TrainConfig().env_config() == TrackingEnvConfig.for_training()
    preset = TrackingEnvConfig.for_training()
    assert preset.rewards.clip_negative and preset.domain_randomization.enabled and preset.observation_noise.enabled
    assert preset.rewards.terms == TrackingEnvConfig().rewards.terms  # the paper's weights are kept
    assert TrackingEnvConfig.for_training(episode_length_s=2.0).episode_length_s == 2.0


def test_training_id_uses_the_preset_unless_a_config_is_given():
    env = gym.make(zerowbc_envs.TRAINING_ENV_ID)
    assert env.unwrapped.config == TrackingEnvConfig.for_training()
    env.close()
    own = TrackingEnvConfig(episode_length_s=1.0)
    vec = gym.make_vec(zerowbc_envs.TRAINING_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=own)
    assert vec.unwrapped.config == own
    vec.close()
