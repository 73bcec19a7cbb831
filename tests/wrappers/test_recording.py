"""Gymnasium's RecordVideo and RecordEpisodeStatistics on the tracking env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import RecordEpisodeStatistics, RecordVideo

from zerowbc_envs import TRACKING_ENV_ID, TrackingEnvConfig
from zerowbc_envs.wrappers import ActorObservation, RewardTermStatistics

SMALL = TrackingEnvConfig(render_size=(96, 128))


def test_record_video_and_episode_statistics(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.make(TRACKING_ENV_ID, config=SMALL, render_mode="rgb_array")
    env = RecordEpisodeStatistics(RewardTermStatistics(ActorObservation(env)))
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: episode == 0, name_prefix="g1")
    env.reset(seed=0)
    length, done = 0, False
    while not done:
        _, _, terminated, truncated, info = env.step(env.unwrapped.reference_action())
        length, done = length + 1, terminated or truncated
    assert info["episode"]["l"] == length and np.isfinite(info["episode"]["r"])
    assert "episode_reward_terms" in info
    env.close()
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["g1-episode-0.mp4"]
    assert videos[0].stat().st_size > 0


def test_record_video_step_trigger_with_length(tmp_path):
    pytest.importorskip("moviepy")
    env = RecordVideo(gym.make(TRACKING_ENV_ID, config=SMALL, render_mode="rgb_array"), str(tmp_path / "videos"),
                      step_trigger=lambda step: step == 0, video_length=5, name_prefix="clip")
    env.reset(seed=1)
    for _ in range(5):
        env.step(env.unwrapped.reference_action())
    env.close()
    video = tmp_path / "videos" / "clip-step-0.mp4"
    assert video.is_file() and video.stat().st_size > 0


def test_render_frames_match_render_size():
    env = gym.make(TRACKING_ENV_ID, config=SMALL, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (96, 128, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_vector_record_video(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers.vector import RecordVideo as RecordVideoVector

    vec = gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                       config=SMALL, render_mode="rgb_array")
    env = RecordVideoVector(vec, str(tmp_path / "videos"), episode_trigger=lambda episode: episode == 0)
    env.reset(seed=0)
    for _ in range(3):
        env.step(vec.reference_action())
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0
