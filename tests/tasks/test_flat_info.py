"""The flat info layout: numbers only under dotted keys, so that TorchRL's GymEnv reads it (issue 10, defect 6)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import zerowbc_envs
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.env import flatten_info


def test_flatten_info_by_hand():
    info = {"clip": 3, "clip_name": "wave", "reward_terms": {"a": 1.0, "b": {"c": 2}}, "ok": True}
    assert flatten_info(info) == {"clip": 3, "reward_terms.a": 1.0, "reward_terms.b.c": 2, "ok": True}


def test_flat_infos_have_the_same_numeric_keys_every_step():
    config = TrackingEnvConfig(info_format="flat", episode_length_s=0.1)
    env = gym.make(zerowbc_envs.TRACKING_ENV_ID, config=config)
    _, info = env.reset(seed=0)
    keys = set(info)
    assert "reward_terms.foot_pos" in keys and "motion_episode.done" in keys and "clip_name" not in keys
    ended = 0
    for _ in range(12):
        _, _, terminated, truncated, info = env.step(env.unwrapped.reference_action())
        assert set(info) == keys and all(isinstance(v, (bool, int, float, np.number)) for v in info.values())
        if terminated or truncated:
            ended += 1
            assert info["motion_episode.done"] is True
            env.reset()
    assert ended >= 1
    with pytest.raises(ValueError, match="info_format"):
        TrackingEnvConfig(info_format="json")


def test_torchrl_gymenv_with_four_envs_builds_checks_and_rolls_out():
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    config = TrackingEnvConfig(info_format="flat", episode_length_s=0.2)
    env = torchrl_envs.GymEnv(zerowbc_envs.TRACKING_ENV_ID, num_envs=4, config=config)
    try:
        check_env_specs(env)
        rollout = env.rollout(30, break_when_any_done=False)  # 10-step episodes: every env ends twice or more
        assert rollout.batch_size == (4, 30)
        assert int(rollout["next", "done"].sum()) >= 8
        assert rollout["next", "reward_terms.foot_pos"].shape[:2] == (4, 30)
    finally:
        env.close()
