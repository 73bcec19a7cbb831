"""The native vector environment gives the transitions of N single environments with the same seeds."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from support.tracking import standing_clip, turning_clip

import zerowbc_envs
from zerowbc_envs.tasks.tracking.config import (
    DomainRandomizationConfig,
    ObservationNoiseConfig,
    TrackingEnvConfig,
)
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

NOISY = dataclasses.replace(
    TrackingEnvConfig(episode_length_s=0.6),
    domain_randomization=DomainRandomizationConfig(enabled=True, push_interval_s=(0.1, 0.3)),
    observation_noise=ObservationNoiseConfig(enabled=True),
)


@pytest.fixture(scope="module")
def clips():
    return [turning_clip(), standing_clip()]


def test_vector_env_equals_single_envs_with_autoreset(clips):
    n = 3
    native = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                          config=NOISY, motions=clips)
    reference = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=n, vectorization_mode="sync",
                             config=NOISY, motions=clips)
    assert isinstance(native.unwrapped, G1InteractiveTrackingVectorEnv)
    obs_a, info_a = native.reset(seed=11)
    obs_b, info_b = reference.reset(seed=11)
    for key in ("policy", "critic"):
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    rng = np.random.default_rng(0)
    episodes_done = 0
    for _ in range(70):  # 30-step time limit: several autoresets per sub-environment
        actions = rng.normal(0.0, 1.0, (n, 29)).astype(np.float32)
        obs_a, rew_a, term_a, trunc_a, info_a = native.step(actions)
        obs_b, rew_b, term_b, trunc_b, info_b = reference.step(actions)
        for key in ("policy", "critic"):
            np.testing.assert_array_equal(obs_a[key], obs_b[key])
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(term_a, term_b)
        np.testing.assert_array_equal(trunc_a, trunc_b)
        done = term_a | trunc_a
        if done.any():
            episodes_done += done.sum()
            for key in ("mpjpe", "length", "clip", "success"):
                np.testing.assert_array_equal(info_a["motion_episode"][key][done],
                                              info_b["motion_episode"][key][done])
            np.testing.assert_array_equal(info_a["_motion_episode"], done)
    assert episodes_done >= 4
    native.close()
    reference.close()


def test_vector_info_layout_and_reset_mask(clips):
    env = G1InteractiveTrackingVectorEnv(4, TrackingEnvConfig(), motions=clips)
    obs, info = env.reset(seed=0)
    assert obs["policy"].shape == (4, 880) and obs["critic"].shape == (4, 1149)
    assert env.single_observation_space["policy"].shape == (880,)
    _, _, _, _, info = env.step(env.reference_action())
    assert info["reward_terms"]["wrist_pos"].shape == (4,) and info["_reward_terms"].all()
    assert info["metrics"]["_mpjpe"].all()
    before = env.core.clip.copy(), env.core.frame.copy()
    _, info = env.reset(options={"reset_mask": np.array([True, False, False, False])})
    assert info["_clip"].tolist() == [True, False, False, False]
    np.testing.assert_array_equal(env.core.frame[1:], before[1][1:])


def test_vector_env_rejects_bad_actions(clips):
    env = G1InteractiveTrackingVectorEnv(2, TrackingEnvConfig(), motions=clips)
    env.reset(seed=0)
    actions = np.zeros((2, 29))
    actions[1, 5] = np.nan
    with pytest.raises(ValueError, match=r"\(1, 5\)"):
        env.step(actions)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 29)))


def test_sampling_weights_reach_the_vector_env(clips):
    env = G1InteractiveTrackingVectorEnv(3, TrackingEnvConfig(), motions=clips)
    env.set_sampling_weights(np.array([1.0, 0.0]))
    env.reset(seed=0)
    assert env.core.clip.tolist() == [0, 0, 0]


def test_disabled_autoreset_leaves_resets_to_the_caller(clips):
    from gymnasium.vector import AutoresetMode

    config = TrackingEnvConfig(episode_length_s=0.1)
    env = G1InteractiveTrackingVectorEnv(2, config, motions=clips, autoreset_mode=AutoresetMode.DISABLED)
    assert env.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(env.reference_action())
    assert (terminated | truncated).all()
    _, reward, _, _, _ = env.step(env.reference_action())  # no hidden reset: it keeps stepping
    assert np.all(reward != 0)
    env.reset(options={"reset_mask": np.array([True, False])})
    assert env.core.step_count.tolist() == [0, 6]


def test_partial_reset_leaves_other_random_streams_alone(clips):
    env = G1InteractiveTrackingVectorEnv(3, NOISY, motions=clips)
    env.reset(seed=0)
    before = [rng.bit_generator.state for rng in env._rngs]
    env.reset(options={"reset_mask": np.array([False, True, False])})
    after = [rng.bit_generator.state for rng in env._rngs]
    assert after[0] == before[0] and after[2] == before[2] and after[1] != before[1]


def test_partial_reset_recomputes_only_the_reset_rows(clips):
    env = G1InteractiveTrackingVectorEnv(8, TrackingEnvConfig(), motions=clips)
    env.reset(seed=0)
    for _ in range(3):
        last, *_ = env.step(env.reference_action())
    mask = np.zeros(8, dtype=bool)
    mask[5] = True
    obs, _ = env.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(obs["policy"][~mask], last["policy"][~mask])
    full = env.core._run_kernel(np.zeros(8, dtype=bool))[0]  # everything recomputed from the state
    np.testing.assert_allclose(obs["policy"], full[:, env.core.output_layout["policy"]], atol=1e-6)
    np.testing.assert_allclose(obs["critic"], full[:, env.core.output_layout["critic"]], atol=1e-6)


def _layout(info: dict) -> dict:
    """Every key of a vector info (nested) with its array kind: what must not change from step to step."""
    return {key: _layout(value) if isinstance(value, dict) else np.asarray(value).dtype.kind
            for key, value in info.items()}


def test_single_env_infos_stack_across_episode_ends():
    # Issue 6: Gymnasium's vector envs merge the single envs' infos; TorchRL stacks those of successive steps
    # into one TensorDict. Reset infos (also returned on next-step autoreset) and episode ends used to add
    # or drop keys (reward_terms, motion_episode), and the stack failed.
    tensordict = pytest.importorskip("tensordict")
    torch = pytest.importorskip("torch")
    from zerowbc_envs.curriculum.sampler import EpisodeResults

    env = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=4, vectorization_mode="async",
                       config=TrackingEnvConfig(episode_length_s=0.2))  # 10 steps: several ends in 30
    _, info = env.reset(seed=0)
    layout = _layout(info)
    assert info["motion_episode"]["done"].tolist() == [False] * 4
    infos, ended = [info], 0
    for _ in range(30):
        _, _, terminated, truncated, info = env.step(np.zeros((4, 29), dtype=np.float32))
        assert _layout(info) == layout
        done = terminated | truncated
        np.testing.assert_array_equal(info["motion_episode"]["done"], done)  # the flag marks the ends
        assert len(EpisodeResults.from_info(info)) == done.sum()  # and the curriculum reads only those
        ended += int(done.sum())
        infos.append(info)
    env.close()
    assert ended >= 8
    stacked = torch.stack([tensordict.TensorDict(i, batch_size=[4]) for i in infos])
    assert stacked.batch_size == (31, 4)
    assert int(stacked["motion_episode", "done"].sum()) == ended


def test_native_vector_infos_keep_their_keys(clips):
    env = G1InteractiveTrackingVectorEnv(3, TrackingEnvConfig(episode_length_s=0.1), motions=clips)
    _, info = env.reset(seed=0)
    layout = _layout(info)
    assert not info["_motion_episode"].any() and not info["motion_episode"]["done"].any()
    ends = 0
    for _ in range(12):  # 5-step episodes, then next-step autoreset
        _, _, terminated, truncated, info = env.step(env.reference_action())
        assert _layout(info) == layout
        done = terminated | truncated
        np.testing.assert_array_equal(info["_motion_episode"], done)  # the mask still marks finished episodes
        np.testing.assert_array_equal(info["motion_episode"]["done"], done)
        ends += int(done.sum())
    assert ends >= 3 and len(env.drain_episodes()["clip"]) == ends


NOISE_ONLY = dataclasses.replace(TrackingEnvConfig(), observation_noise=ObservationNoiseConfig(enabled=True))


@pytest.mark.parametrize("n_reset", [1, 2, 5], ids=["few_rows", "quarter", "most_rows"])
def test_partial_reset_keeps_the_noisy_observation_of_the_other_rows(clips, n_reset):
    # Issue 18: from a quarter of the rows on, the core recomputes every row and draws noise only for the
    # reset ones, so the others came back noise-free (up to 0.5 away from what step returned).
    env = G1InteractiveTrackingVectorEnv(8, NOISE_ONLY, motions=clips)
    env.reset(seed=0)
    for _ in range(3):
        last, *_ = env.step(env.reference_action())
    last = {key: value.copy() for key, value in last.items()}
    mask = np.zeros(8, dtype=bool)
    mask[np.arange(n_reset) * 3 % 8] = True
    obs, _ = env.reset(options={"reset_mask": mask})
    for key in ("policy", "critic"):
        np.testing.assert_array_equal(obs[key][~mask], last[key][~mask])
    clean = env.core._run_kernel(np.zeros(8, dtype=bool))[0][:, env.core.output_layout["policy"]]
    assert np.all(np.abs(obs["policy"][mask] - clean[mask]).max(axis=1) > 0)  # the reset rows got fresh noise
    again, _ = env.reset(options={"reset_mask": np.roll(mask, 1)})  # a second partial reset keeps them too
    keep = ~np.roll(mask, 1)
    np.testing.assert_array_equal(again["policy"][keep], obs["policy"][keep])


def test_partial_reset_returns_what_step_returned_even_if_edited_in_place(clips):
    env = G1InteractiveTrackingVectorEnv(4, NOISE_ONLY, motions=clips)
    env.reset(seed=0)
    obs, *_ = env.step(env.reference_action())
    expected = obs["policy"].copy()
    obs["policy"] *= 0.0  # e.g. a normalizer working in place
    again, _ = env.reset(options={"reset_mask": np.array([True, False, False, False])})
    np.testing.assert_array_equal(again["policy"][1:], expected[1:])


def test_call_get_attr_set_attr_follow_gymnasium(clips):
    # Gymnasium 1.x: call/get_attr return a tuple with one entry per sub-env; set_attr takes one value for all
    # or a list/tuple of num_envs values. The native env answers as a SyncVectorEnv of the same envs does.
    n = 3
    native = G1InteractiveTrackingVectorEnv(n, TrackingEnvConfig(), motions=clips)
    sync = gym.make_vec(zerowbc_envs.TRACKING_ENV_ID, num_envs=n, vectorization_mode="sync", motions=clips)
    native.reset(seed=4)
    sync.reset(seed=4)
    for name in ("clip_names", "render_mode"):
        ours, theirs = native.get_attr(name), sync.get_attr(name)
        assert isinstance(ours, tuple) and len(ours) == n and ours == theirs
    ours, theirs = native.call("reference_action"), sync.call("reference_action")
    assert len(ours) == n and all(a.shape == (29,) for a in ours)
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert native.get_attr("reference_action")[0].shape == (29,)  # get_attr is call(name): methods are called
    # A method of the batch runs once and reaches the env, as set_sampling_weights does directly.
    assert native.call("set_sampling_weights", np.array([0.0, 1.0])) == (None,) * n
    native.reset()
    assert native.core.clip.tolist() == [1] * n
    native.set_attr("render_fps_hint", 25)
    assert native.get_attr("render_fps_hint") == (25,) * n
    native.set_attr("render_fps_hint", [np.array([1.0]), np.array([1.0]), np.array([1.0])])
    np.testing.assert_array_equal(native.get_attr("render_fps_hint")[2], [1.0])
    with pytest.raises(ValueError, match="one batched object"):
        native.set_attr("render_fps_hint", [1, 2, 3])
    with pytest.raises(ValueError, match="length equal to the number of environments"):
        native.set_attr("render_fps_hint", [1, 1])
    with pytest.raises(ValueError, match="length equal to the number of environments"):
        sync.set_attr("render_fps_hint", [1, 1])
    with pytest.raises(AttributeError, match="no_such_method"):
        native.call("no_such_method")
    native.close()
    sync.close()
