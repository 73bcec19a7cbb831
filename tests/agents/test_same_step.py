"""agents.same_step: same-step resets over the native env, logger entries, the curriculum hook."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from support.tracking import standing_clip, turning_clip

from agents.same_step import CurriculumHook, SameStepEnv, make_vector_env
from zerowbc_envs import TRACKING_ENV_ID
from zerowbc_envs.tasks.tracking.config import ObservationNoiseConfig, TrackingEnvConfig

# 5-step episodes with observation noise: partial resets every few steps, where issue 18's bug showed.
SHORT_NOISY = dataclasses.replace(TrackingEnvConfig(episode_length_s=0.1),
                                  observation_noise=ObservationNoiseConfig(enabled=True))


@pytest.fixture(scope="module")
def clips():
    return [turning_clip(), standing_clip()]


def test_same_step_resets_match_gymnasiums_same_step_autoreset():
    # Gymnasium's SAME_STEP: a finished sub-env's returned observation is its next episode's first,
    # the last one is info["final_obs"]. The single envs seeded seed + i are the reference. Short clips
    # started anywhere end at their last frame after 1..18 steps: some sub-envs reset while others run.
    n, seed = 3, 5
    config = dataclasses.replace(SHORT_NOISY, episode_length_s=10.0, min_remaining_frames=2)
    clips = [turning_clip(frames=20), standing_clip(frames=20)]
    ours = SameStepEnv(make_vector_env(n, TRACKING_ENV_ID, config=config, motions=clips), seed=seed)
    sync = gym.make_vec(TRACKING_ENV_ID, num_envs=n, vectorization_mode="sync", config=config, motions=clips,
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
    obs, _ = sync.reset(seed=seed)
    np.testing.assert_array_equal(ours.obs["policy"].numpy(), obs["policy"])
    rng = np.random.default_rng(0)
    ends, partial = 0, 0
    for _ in range(24):
        actions = rng.normal(0.0, 0.3, (n, 29)).astype(np.float32)
        t = ours.step(torch.from_numpy(actions))
        obs, reward, terminated, truncated, info = sync.step(actions)
        assert t.reward.dtype == torch.float32
        np.testing.assert_allclose(t.reward.numpy(), reward, rtol=1e-6)
        np.testing.assert_array_equal(t.terminated.numpy(), terminated)
        np.testing.assert_array_equal(t.truncated.numpy(), truncated)
        for key in ("policy", "critic"):
            np.testing.assert_array_equal(t.obs[key].numpy(), obs[key])
        done = terminated | truncated
        for i in np.flatnonzero(done):
            np.testing.assert_array_equal(t.final_obs["policy"][i].numpy(), info["final_obs"][i]["policy"])
        np.testing.assert_array_equal(t.final_obs["policy"][~done].numpy(), obs["policy"][~done])
        ends += int(done.sum())
        partial += int(0 < done.sum() < n)
    assert ends >= n and partial >= 2
    ours.close()
    sync.close()


def test_episode_log_holds_finished_episodes_and_reward_terms(clips):
    env = SameStepEnv(make_vector_env(2, TRACKING_ENV_ID, config=SHORT_NOISY, motions=clips), seed=0)
    for _ in range(5):  # the 5th step ends both (time limit)
        t = env.step(torch.zeros(2, 29))
    episode = t.info["motion_episode"]
    assert episode["done"].all()
    np.testing.assert_allclose(t.log["episode/mpjpe"].numpy(), episode["mpjpe"], rtol=1e-6)
    assert t.log["episode/length"].tolist() == [5.0, 5.0]
    assert t.log["termination/time_limit"].tolist() == [1.0, 1.0] and t.log["termination/clip_end"].sum() == 0
    np.testing.assert_allclose(float(t.log["reward_terms/wrist_pos"]), t.info["reward_terms"]["wrist_pos"].mean())
    t = env.step(torch.zeros(2, 29))  # a new episode: only the reward terms
    assert not any(key.startswith("episode/") for key in t.log) and "reward_terms/action_rate" in t.log
    env.close()


class RecordingSampler:
    """Stands in for a CurriculumSampler and records what the hook calls."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def ingest_info(self, info) -> int:
        self.calls.append("ingest")
        return 0

    def step(self) -> None:
        self.calls.append("step")

    def push_to(self, env) -> str:
        self.calls.append("push")
        return "set_sampling_weights"


def test_curriculum_hook_feeds_every_step_and_pushes_once_per_iteration(clips):
    recorder = RecordingSampler()
    env = SameStepEnv(make_vector_env(2, TRACKING_ENV_ID, config=SHORT_NOISY, motions=clips),
                      curriculum=CurriculumHook(every=3, sampler=recorder), seed=0)
    for _ in range(6):
        env.step(torch.zeros(2, 29))
    iteration = ["ingest"] * 3 + ["step", "push"]
    assert recorder.calls == ["push"] + iteration * 2  # the first push precedes the first reset
    env.close()
    with pytest.raises(ValueError, match="every"):
        CurriculumHook(every=0)


def test_curriculum_hook_with_the_real_sampler(clips):
    hook = CurriculumHook(every=3)
    env = SameStepEnv(make_vector_env(2, TRACKING_ENV_ID, config=SHORT_NOISY, motions=clips), curriculum=hook, seed=0)
    ended = 0
    for _ in range(9):
        t = env.step(torch.zeros(2, 29))
        ended += int((t.terminated | t.truncated).sum())
    assert hook.sampler is not None and hook.sampler.episodes == ended >= 2 and hook.sampler.iteration == 3
    pushed = env.native.core._sampling_weights
    np.testing.assert_allclose(np.asarray(hook.sampler.weights()).reshape(pushed.shape), pushed)
    env.close()


def test_same_step_env_refuses_autoresetting_envs(clips):
    env = gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", motions=clips)
    with pytest.raises(ValueError, match="DISABLED"):
        SameStepEnv(env)
    env.close()
