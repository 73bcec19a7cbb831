"""RewardWeights / RewardTermStatistics and their vector versions."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import RecordEpisodeStatistics
from gymnasium.wrappers.vector import RecordEpisodeStatistics as RecordEpisodeStatisticsVector

from zerowbc_envs import TRACKING_ENV_ID, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.config import ablation
from zerowbc_envs.wrappers import RewardTermStatistics, RewardTermStatisticsVector, RewardWeights, RewardWeightsVector

DT = TrackingEnvConfig().control_dt
NEW_WEIGHTS = {"wrist_pos": 3.0, "joint_limit": -1.0, "root_pos": 0.0}


class KeepEnvReward(gym.Wrapper):
    """Copies the env's own reward and reward terms into info (to compare against)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["env_reward"] = reward
        info["env_reward_terms"] = dict(info["reward_terms"])
        return obs, reward, terminated, truncated, info


class KeepEnvRewardVector(gym.vector.VectorWrapper):
    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        info["env_reward"] = reward.copy()
        return obs, reward, terminated, truncated, info


def make(config: TrackingEnvConfig | None = None) -> gym.Env:
    return gym.make(TRACKING_ENV_ID) if config is None else gym.make(TRACKING_ENV_ID, config=config)


def make_vec(num_envs: int = 3, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(TRACKING_ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def run_episode(env: gym.Env, seed: int = 0, max_steps: int = 200) -> list[tuple[float, bool, bool, dict]]:
    env.reset(seed=seed)
    steps = []
    for _ in range(max_steps):
        _, reward, terminated, truncated, info = env.step(env.unwrapped.reference_action())
        steps.append((reward, terminated, truncated, info))
        if terminated or truncated:
            break
    assert steps[-1][1] or steps[-1][2], "episode did not end"
    return steps


# ---------------------------------------------------------------------------------------------- RewardWeights
def test_default_weights_reproduce_env_reward():
    env = RewardWeights(KeepEnvReward(make()), {})
    for reward, _, _, info in run_episode(env):
        assert reward == pytest.approx(info["env_reward"], rel=1e-12, abs=1e-12)


def test_overridden_weights_are_the_weighted_sum_of_info_terms():
    env = RewardWeights(KeepEnvReward(make()), NEW_WEIGHTS)
    active = env.unwrapped.config.rewards.active()
    expected_weights = {name: NEW_WEIGHTS.get(name, term.weight) for name, term in active.items()}
    assert env.weights == expected_weights
    steps = run_episode(env)
    assert any(info["reward_terms"]["joint_limit"] > 0 for *_, info in steps)
    for reward, _, _, info in steps:
        terms = info["reward_terms"]
        assert terms == info["env_reward_terms"]  # left unchanged
        assert set(terms) == set(active)
        assert info["reward_weights"] == expected_weights
        assert reward == pytest.approx(DT * sum(expected_weights[n] * terms[n] for n in terms), rel=1e-12, abs=1e-12)
    assert env.reset(seed=0)[1]["reward_weights"] == expected_weights


def test_weights_without_dt_scaling():
    base = TrackingEnvConfig()
    config = dataclasses.replace(base, rewards=dataclasses.replace(base.rewards, scale_by_dt=False))
    env = RewardWeights(KeepEnvReward(make(config)), {"wrist_pos": 2.0})
    weights = {n: t.weight for n, t in config.rewards.active().items()} | {"wrist_pos": 2.0}
    for reward, _, _, info in run_episode(env)[:5]:
        assert reward == pytest.approx(sum(weights[n] * v for n, v in info["reward_terms"].items()), rel=1e-12)
    env = RewardWeights(KeepEnvReward(make(config)), {})
    for reward, _, _, info in run_episode(env)[:5]:
        assert reward == pytest.approx(info["env_reward"], rel=1e-12)


def test_weight_errors():
    env = make()
    with pytest.raises(ValueError, match="unknown reward terms \\['wrist'\\]; known terms: .*'wrist_pos'"):
        RewardWeights(env, {"wrist": 1.0})
    with pytest.raises(ValueError, match="\\['body_pos'\\] are not active.*TrackingEnvConfig.rewards"):
        RewardWeights(env, {"body_pos": 1.0})
    with pytest.raises(ValueError, match="finite"):
        RewardWeights(env, {"wrist_pos": float("nan")})
    with pytest.raises(TypeError, match="not a ZeroWBC tracking environment"):
        RewardWeights(gym.make("Pendulum-v1"), {})
    with pytest.raises(ValueError, match="known terms"):
        RewardWeightsVector(make_vec(2), {"wrist": 1.0})


def test_general_ablation_terms():
    env = RewardWeights(make(ablation("general")), {"body_pos": 2.0})
    assert env.weights["body_pos"] == 2.0 and "wrist_pos" not in env.weights
    with pytest.raises(ValueError, match="not active"):
        RewardWeights(make(ablation("general")), {"wrist_pos": 2.0})


# ------------------------------------------------------------------------------------- RewardTermStatistics
def manual_sums(steps, weights):
    weighted = {n: 0.0 for n in weights}
    raw = {n: 0.0 for n in weights}
    for *_, info in steps:
        for name, value in info["reward_terms"].items():
            weighted[name] += weights[name] * DT * value
            raw[name] += value
    return weighted, raw


def check_statistics(steps, weights):
    for *_, info in steps[:-1]:
        assert "episode_reward_terms" not in info
    stats = steps[-1][3]["episode_reward_terms"]
    weighted, raw = manual_sums(steps, weights)
    assert set(stats) == set(weighted) | {f"raw_{n}" for n in raw}
    assert all(type(v) is float for v in stats.values())
    for name in weights:
        assert stats[name] == pytest.approx(weighted[name], rel=1e-12, abs=1e-15)
        assert stats[f"raw_{name}"] == pytest.approx(raw[name], rel=1e-12, abs=1e-15)
    episode_return = sum(step[0] for step in steps)
    assert sum(stats[n] for n in weights) == pytest.approx(episode_return, rel=1e-9, abs=1e-12)
    return stats


def test_term_statistics_over_episodes():
    env = RewardTermStatistics(make())
    weights = {n: t.weight for n, t in env.unwrapped.config.rewards.active().items()}
    first = check_statistics(run_episode(env, seed=0), weights)
    second = check_statistics(run_episode(env, seed=1), weights)  # accumulators restart on reset
    assert first != second


@pytest.mark.parametrize("order", ["stats_on_top", "stats_below"])
def test_term_statistics_with_record_episode_statistics(order):
    if order == "stats_on_top":
        env = RecordEpisodeStatistics(RewardTermStatistics(make()))
    else:
        env = RewardTermStatistics(RecordEpisodeStatistics(make()))
    weights = {n: t.weight for n, t in env.unwrapped.config.rewards.active().items()}
    steps = run_episode(env)
    stats = check_statistics(steps, weights)
    episode = steps[-1][3]["episode"]
    assert episode["l"] == len(steps)
    assert sum(stats[n] for n in weights) == pytest.approx(episode["r"], rel=1e-9, abs=1e-12)


def test_term_statistics_use_overridden_weights():
    env = RecordEpisodeStatistics(RewardTermStatistics(RewardWeights(make(), NEW_WEIGHTS)))
    weights = env.get_wrapper_attr("weights")
    steps = run_episode(env)
    stats = check_statistics(steps, weights)
    assert stats["root_pos"] == 0.0 and stats["raw_root_pos"] > 0.0
    assert sum(stats[n] for n in weights) == pytest.approx(steps[-1][3]["episode"]["r"], rel=1e-9)


# ------------------------------------------------------------------------------------------- vector versions
def run_vector(env, steps: int = 40, seed: int = 0):
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.unwrapped.reference_action())
        out.append((reward.copy(), terminated.copy(), truncated.copy(), info))
    return out


def test_vector_reward_weights():
    env = RewardWeightsVector(KeepEnvRewardVector(make_vec()), NEW_WEIGHTS)
    weights = env.weights
    saw_autoreset = False
    for reward, _, _, info in run_vector(env):
        mask = info["_reward_terms"]
        saw_autoreset |= not mask.all()
        terms = info["reward_terms"]
        expected = DT * sum(weights[n] * terms[n] for n in weights)
        np.testing.assert_allclose(reward[mask], expected[mask], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(reward[~mask], 0.0)  # the autoreset step
        np.testing.assert_array_equal(info["env_reward"][~mask], 0.0)
        np.testing.assert_array_equal(info["_reward_weights"], mask)
        for name, weight in weights.items():
            np.testing.assert_array_equal(info["reward_weights"][name], weight)
            np.testing.assert_array_equal(info["reward_weights"][f"_{name}"], mask)
    assert saw_autoreset


def test_vector_default_weights_reproduce_env_reward():
    env = RewardWeightsVector(KeepEnvRewardVector(make_vec()), {})
    for reward, *_, info in run_vector(env):
        np.testing.assert_allclose(reward, info["env_reward"], rtol=1e-12, atol=1e-12)


def manual_vector_sums(steps, weights, num_envs):
    """Per-env sums with next-step autoreset: an env done at step t restarts at t + 1."""
    weighted = np.zeros((num_envs, len(weights)))
    raw = np.zeros_like(weighted)
    prev_done = np.zeros(num_envs, dtype=bool)
    expected = []
    for _, terminated, truncated, info in steps:
        weighted[prev_done] = 0.0
        raw[prev_done] = 0.0
        for i in range(num_envs):
            if info["_reward_terms"][i]:
                for k, name in enumerate(weights):
                    value = info["reward_terms"][name][i]
                    weighted[i, k] += weights[name] * DT * value
                    raw[i, k] += value
        done = terminated | truncated
        expected.append({i: (weighted[i].copy(), raw[i].copy()) for i in np.flatnonzero(done)})
        prev_done = done
    return expected


@pytest.mark.parametrize("with_weights", [False, True])
def test_vector_term_statistics(with_weights):
    env = make_vec()
    if with_weights:
        env = RewardWeightsVector(env, NEW_WEIGHTS)
    env = RecordEpisodeStatisticsVector(RewardTermStatisticsVector(env))
    weights = NEW_WEIGHTS if with_weights else {}
    weights = {n: weights.get(n, t.weight) for n, t in env.unwrapped.config.rewards.active().items()}
    steps = run_vector(env, steps=60)
    expected = manual_vector_sums(steps, weights, env.num_envs)
    episodes = 0
    for (_, terminated, truncated, info), ends in zip(steps, expected):
        done = terminated | truncated
        if not done.any():
            assert "episode_reward_terms" not in info
            continue
        stats = info["episode_reward_terms"]
        np.testing.assert_array_equal(info["_episode_reward_terms"], done)
        for i, (weighted, raw) in ends.items():
            episodes += 1
            for k, name in enumerate(weights):
                assert stats[f"_{name}"][i] and stats[f"_raw_{name}"][i]
                assert stats[name][i] == pytest.approx(weighted[k], rel=1e-12, abs=1e-15)
                assert stats[f"raw_{name}"][i] == pytest.approx(raw[k], rel=1e-12, abs=1e-15)
            total = sum(stats[n][i] for n in weights)
            assert total == pytest.approx(info["episode"]["r"][i], rel=1e-9, abs=1e-12)
        for name in weights:
            np.testing.assert_array_equal(stats[name][~done], 0.0)
    assert episodes >= 4  # several episodes per sub-env, so restarts after autoreset are exercised


def test_vector_term_statistics_with_disabled_autoreset():
    env = RecordEpisodeStatisticsVector(RewardTermStatisticsVector(
        make_vec(autoreset_mode=gym.vector.AutoresetMode.DISABLED)))
    weights = {n: t.weight for n, t in env.unwrapped.config.rewards.active().items()}
    env.reset(seed=0)
    steps = []
    for _ in range(60):
        _, reward, terminated, truncated, info = env.step(env.unwrapped.reference_action())
        steps.append((reward, terminated, truncated, info))
        assert info["_reward_terms"].all()  # no autoreset steps: the caller resets
        done = terminated | truncated
        if done.any():
            env.reset(options={"reset_mask": done})
    expected = manual_vector_sums(steps, weights, env.num_envs)
    episodes = 0
    for (_, _, _, info), ends in zip(steps, expected):
        for i, (weighted, raw) in ends.items():
            episodes += 1
            stats = info["episode_reward_terms"]
            for k, name in enumerate(weights):
                assert stats[name][i] == pytest.approx(weighted[k], rel=1e-12, abs=1e-15)
                assert stats[f"raw_{name}"][i] == pytest.approx(raw[k], rel=1e-12, abs=1e-15)
            assert sum(stats[n][i] for n in weights) == pytest.approx(info["episode"]["r"][i], rel=1e-9, abs=1e-12)
    assert episodes >= 4


def test_vector_statistics_partial_reset():
    env = RewardTermStatisticsVector(make_vec())
    env.reset(seed=0)
    env.step(env.unwrapped.reference_action())
    before = env._weighted.copy()
    env.reset(options={"reset_mask": np.array([True, False, False])})
    assert np.all(env._weighted[0] == 0.0)
    np.testing.assert_array_equal(env._weighted[1:], before[1:])


def test_vector_wrappers_on_sync_vector_env():
    reweighted = RewardWeightsVector(gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="sync"), NEW_WEIGHTS)
    env = RewardTermStatisticsVector(reweighted)
    weights = reweighted.weights
    for reward, *_, info in run_vector_sync(env):
        mask = info["_reward_terms"]
        expected = DT * sum(weights[n] * info["reward_terms"][n] for n in weights)
        np.testing.assert_allclose(reward[mask], expected[mask], rtol=1e-12, atol=1e-12)


def run_vector_sync(env, steps: int = 25):
    env.reset(seed=0)
    out = []
    for _ in range(steps):
        actions = np.stack(env.unwrapped.call("reference_action"))
        _, reward, terminated, truncated, info = env.step(actions)
        out.append((reward.copy(), terminated, truncated, info))
    return out


def test_vector_wrappers_reject_same_step_autoreset():
    env = gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="sync",
                       vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    with pytest.raises(ValueError, match="NEXT_STEP or DISABLED"):
        RewardWeightsVector(env, {})
    with pytest.raises(ValueError, match="NEXT_STEP or DISABLED"):
        RewardTermStatisticsVector(env)
