"""ActorObservation(Vector): the Dict observation reduced to the actor's flat vector."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from zerowbc_envs import TRACKING_ENV_ID
from zerowbc_envs.wrappers import ActorObservation, ActorObservationVector


def test_policy_group_is_a_box():
    env = ActorObservation(gym.make(TRACKING_ENV_ID))
    reference = gym.make(TRACKING_ENV_ID)
    assert isinstance(env.observation_space, gym.spaces.Box) and env.observation_space.shape == (880,)
    obs, _ = env.reset(seed=3)
    full, _ = reference.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, full["policy"])
    action = env.unwrapped.reference_action()
    obs, *_ = env.step(action)
    full, *_ = reference.step(action)
    np.testing.assert_array_equal(obs, full["policy"])
    assert env.observation_structure["prev_actions"].stop == 880
    env.close()
    reference.close()


def test_critic_group_and_unknown_group():
    env = gym.make(TRACKING_ENV_ID)
    critic = ActorObservation(env, group="critic")
    assert critic.observation_space.shape == (1149,)
    assert critic.reset(seed=0)[0].shape == (1149,)
    with pytest.raises(ValueError, match="no observation group 'image' \\(groups: \\['critic', 'policy'\\]\\)"):
        ActorObservation(env, group="image")
    env.close()


def test_vector_actor_observation():
    vec = ActorObservationVector(gym.make_vec(TRACKING_ENV_ID, num_envs=3, vectorization_mode="vector_entry_point"))
    assert vec.single_observation_space.shape == (880,)
    assert vec.observation_space.shape == (3, 880)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, 880) and vec.observation_space.contains(obs)
    for _ in range(15):  # long enough for some sub-environments to end and autoreset
        obs, reward, *_ = vec.step(vec.unwrapped.reference_action())
        assert obs.shape == (3, 880) and np.all(np.isfinite(obs)) and reward.shape == (3,)
    assert vec.observation_structure["prev_actions"].stop == 880
    vec.close()
