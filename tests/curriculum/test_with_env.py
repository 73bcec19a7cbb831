"""The curriculum sampler driving the real tracking environments (single, native vector, async)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import zerowbc_envs
from zerowbc_envs.curriculum.sampler import CurriculumSampler
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig


def test_sampler_feeds_on_vector_env_episodes_and_steers_its_resets():
    library = MotionLibrary.builtin()
    envs = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=4, vectorization_mode="vector_entry_point",
                        config=TrackingEnvConfig(episode_length_s=0.3))
    sampler = CurriculumSampler.from_clips(library.clips)
    sampler.push_to(envs.unwrapped)
    envs.reset(seed=0)
    unlocked = set(np.flatnonzero(sampler.probabilities().reshape(len(library), -1).sum(axis=1) > 0))
    seen = set()
    episodes = 0
    for _ in range(40):
        _, _, terminated, truncated, info = envs.step(envs.unwrapped.reference_action())
        if "motion_episode" in info:
            mask = info["_motion_episode"]
            seen |= set(info["motion_episode"]["clip"][mask].tolist())
            episodes += int(mask.sum())
        sampler.ingest_info(info)
    assert episodes >= 8
    assert seen <= unlocked  # resets only drew clips the curriculum unlocked
    stats = sampler.log_stats()
    assert any("entropy" in key for key in stats)
    restored = CurriculumSampler.from_clips(library.clips)
    restored.load_state_dict(sampler.state_dict())
    np.testing.assert_array_equal(restored.probabilities(), sampler.probabilities())


def test_weights_reach_async_workers():
    library = MotionLibrary.builtin()
    envs = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=2, vectorization_mode="async")
    try:
        weights = np.zeros(len(library))
        weights[library.index("squat")] = 1.0
        envs.call("set_sampling_weights", weights)
        _, info = envs.reset(seed=0)
        assert set(info["clip"].tolist()) == {library.index("squat")}
    finally:
        envs.close()
