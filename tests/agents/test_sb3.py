"""Stable-Baselines3 integration: the asymmetric policy, the native vector-env adapter, the example script."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor

from agents.sb3 import example
from agents.sb3.policy import AsymmetricActorCriticPolicy, KeySelector
from agents.sb3.vec_env import NativeVecEnvAdapter
from zerowbc_envs import TRACKING_ENV_ID
from zerowbc_envs.curriculum.sampler import CurriculumSampler
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.wrappers.observation import ActorObservationVector

SHORT = TrackingEnvConfig(episode_length_s=0.2)  # 10 control steps: frequent truncations
TINY = dict(timesteps=256, num_envs=4, n_steps=32, batch_size=64, epochs=2, hidden=(16,))
# Per-env action scales: tiny offsets run into the time limit, large ones make the robot fall.
ACTION_SCALES = np.array([0.02, 3.0, 1.0])[:, None]


@pytest.fixture(scope="module")
def asymmetric(tmp_path_factory):
    args = example.Args(**TINY, asymmetric=True, out=str(tmp_path_factory.mktemp("sb3")))
    return example.train(args, SHORT)


@pytest.fixture
def env():
    adapter = NativeVecEnvAdapter.make(3, config=SHORT)
    yield adapter
    adapter.close()


def _dict_obs(model: PPO, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {key: rng.normal(size=(n, *space.shape)).astype(np.float32)
            for key, space in model.observation_space.spaces.items()}


def _values(model: PPO, obs: dict[str, np.ndarray]) -> np.ndarray:
    with torch.no_grad():
        return model.policy.predict_values(model.policy.obs_to_tensor(obs)[0]).numpy()


# ---------------------------------------------------------------------- training
def test_asymmetric_training_is_finite_and_logs_episodes(asymmetric):
    model, path = asymmetric
    assert path.is_file() and isinstance(model.policy, AsymmetricActorCriticPolicy)
    logged = model.logger.name_to_value
    for key in ("train/value_loss", "train/policy_gradient_loss", "train/approx_kl", "train/loss"):
        assert np.isfinite(logged[key]), key
    assert model.ep_info_buffer and all(np.isfinite(ep["r"]) and ep["l"] >= 1 for ep in model.ep_info_buffer)
    assert np.all(np.isfinite(_values(model, _dict_obs(model, 5))))
    policy = model.policy
    assert isinstance(policy.pi_features_extractor, KeySelector) and policy.pi_features_extractor.key == "policy"
    assert isinstance(policy.vf_features_extractor, KeySelector) and policy.vf_features_extractor.key == "critic"
    assert policy.mlp_extractor.policy_net[0].in_features == 880
    assert policy.mlp_extractor.value_net[0].in_features == 1149


def test_actor_only_example_trains_saves_and_evaluates(tmp_path, caplog):
    argv = ["--actor-only", "--timesteps", "128", "--num-envs", "2", "--n-steps", "64", "--batch-size", "64",
            "--epochs", "1", "--hidden", "16", "--out", str(tmp_path), "--eval-clips", "stand"]
    with caplog.at_level("INFO"):
        assert example.main(argv) == 0
    assert (tmp_path / "ppo_actor_only.zip").is_file() and (tmp_path / "evaluation_actor_only.json").is_file()
    assert "mean episode length" in caplog.text and "MPJPE" in caplog.text
    model = PPO.load(tmp_path / "ppo_actor_only.zip")
    assert model.observation_space.shape == (880,)
    obs = np.zeros((3, 880), dtype=np.float32)
    assert model.predict(obs, deterministic=True)[0].shape == (3, 29)
    assert np.all(np.isfinite(model.predict(obs[0], deterministic=True)[0]))


def test_args_are_validated():
    with pytest.raises(ValueError, match="num_envs"):
        example.Args(num_envs=0)
    assert example.parse_args(["--actor-only"]).asymmetric is False
    assert example.parse_args([]).asymmetric is True


# ---------------------------------------------------------------------- the asymmetric policy
def test_predict_on_dict_single_batch_and_policy_key_only(asymmetric):
    model, _ = asymmetric
    obs = _dict_obs(model, 4)
    batch = model.predict(obs, deterministic=True)[0]
    single = model.predict({key: value[0] for key, value in obs.items()}, deterministic=True)[0]
    actor_only = model.predict({"policy": obs["policy"]}, deterministic=True)[0]
    assert batch.shape == (4, 29) and single.shape == (29,)
    np.testing.assert_allclose(single, batch[0], rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(actor_only, batch)
    with torch.no_grad():
        mean = model.policy.actor_network()(torch.as_tensor(obs["policy"])).numpy()
    space = model.action_space
    np.testing.assert_allclose(np.clip(mean, space.low, space.high), batch, rtol=1e-6, atol=1e-6)


def test_actor_reads_only_policy_and_critic_only_critic(asymmetric):
    model, _ = asymmetric
    obs = _dict_obs(model, 6)
    other_critic = {**obs, "critic": obs["critic"] + 5.0}
    other_policy = {**obs, "policy": obs["policy"] + 5.0}
    action = model.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(model.predict(other_critic, deterministic=True)[0], action)
    assert not np.allclose(model.predict(other_policy, deterministic=True)[0], action)
    value = _values(model, obs)
    np.testing.assert_array_equal(_values(model, other_policy), value)
    assert not np.allclose(_values(model, other_critic), value)


def test_save_load_round_trip_gives_identical_actions(asymmetric, tmp_path):
    model, path = asymmetric
    obs = _dict_obs(model, 5, seed=3)
    loaded = PPO.load(path)
    assert type(loaded.policy) is AsymmetricActorCriticPolicy
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(_values(loaded, obs), _values(model, obs))
    model.policy.save(tmp_path / "policy.pt")  # the policy alone, without the algorithm
    policy = AsymmetricActorCriticPolicy.load(tmp_path / "policy.pt")
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])


def test_policy_rejects_what_it_sets_itself(asymmetric):
    model, _ = asymmetric
    with pytest.raises(TypeError, match="share_features_extractor"):
        AsymmetricActorCriticPolicy(model.observation_space, model.action_space, lambda _: 1e-3,
                                    share_features_extractor=True)
    with pytest.raises(ValueError, match="'critic'"):
        AsymmetricActorCriticPolicy(gym.spaces.Dict({"policy": model.observation_space["policy"]}),
                                    model.action_space, lambda _: 1e-3)


# ---------------------------------------------------------------------- the vector-env adapter
def test_adapter_matches_single_envs_with_same_seeds(env):
    n = env.num_envs
    singles = [gym.make(TRACKING_ENV_ID, config=SHORT) for _ in range(n)]
    env.seed(7)
    obs = env.reset()
    single_obs = [single.reset(seed=7 + i)[0] for i, single in enumerate(singles)]
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(40):
        for i in range(n):
            for key in ("policy", "critic"):
                np.testing.assert_array_equal(obs[key][i], single_obs[i][key])
        actions = (ACTION_SCALES * rng.normal(size=(n, 29))).astype(np.float32)
        obs, rewards, dones, infos = env.step(actions)
        assert rewards.dtype == np.float32 and dones.dtype == bool and len(infos) == n
        for i, single in enumerate(singles):
            step_obs, reward, terminated, truncated, info = single.step(actions[i])
            assert rewards[i] == np.float32(reward) and dones[i] == (terminated or truncated)
            assert infos[i]["TimeLimit.truncated"] == (truncated and not terminated)
            assert infos[i]["frame"] == info["frame"] and infos[i]["clip"] == info["clip"]
            assert infos[i]["metrics"] == pytest.approx(info["metrics"])
            single_obs[i] = step_obs
            if not dones[i]:
                assert "terminal_observation" not in infos[i] and "motion_episode" not in infos[i]
                continue
            ends["terminated" if terminated else "truncated"] += 1
            for key in ("policy", "critic"):
                np.testing.assert_array_equal(infos[i]["terminal_observation"][key], step_obs[key])
            episode = infos[i]["motion_episode"]
            assert isinstance(episode["mpjpe"], float) and isinstance(episode["success"], bool)
            assert episode == info["motion_episode"]
            assert infos[i]["is_success"] == (not terminated)
            assert infos[i]["episode"]["l"] == episode["length"]
            single_obs[i] = single.reset()[0]  # continues the sub-env's generator, as the adapter's reset does
    assert ends["terminated"] > 0 and ends["truncated"] > 0, ends
    for single in singles:
        single.close()


def test_adapter_equals_native_next_step_env_without_its_reset_steps():
    native = gym.make_vec(TRACKING_ENV_ID, num_envs=1, vectorization_mode="vector_entry_point", config=SHORT)
    adapter = NativeVecEnvAdapter.make(1, config=SHORT)
    native_obs, _ = native.reset(seed=5)
    adapter.seed(5)
    obs = adapter.reset()
    rng = np.random.default_rng(1)
    episodes = 0
    for _ in range(30):
        np.testing.assert_array_equal(obs["policy"], native_obs["policy"])
        np.testing.assert_array_equal(obs["critic"], native_obs["critic"])
        action = (1.5 * rng.normal(size=(1, 29))).astype(np.float32)
        native_obs, reward, terminated, truncated, _ = native.step(action)
        obs, rewards, dones, infos = adapter.step(action)
        np.testing.assert_array_equal(rewards, reward.astype(np.float32))
        np.testing.assert_array_equal(dones, terminated | truncated)
        if dones[0]:
            episodes += 1
            np.testing.assert_array_equal(infos[0]["terminal_observation"]["critic"], native_obs["critic"][0])
            assert infos[0]["TimeLimit.truncated"] == bool(truncated[0] and not terminated[0])
            native_obs, reward, _, _, _ = native.step(np.zeros((1, 29), np.float32))  # NEXT_STEP's reset step
            assert reward[0] == 0.0
    assert episodes >= 2
    native.close()
    adapter.close()


def test_adapter_vec_env_api_and_curriculum_feed(env):
    assert env.env_is_wrapped(Monitor) == [True] * env.num_envs
    assert env.get_attr("clip_names") == [env.native.clip_names] * env.num_envs
    assert set(env.observation_structure) >= {"policy", "critic"}
    weights = np.zeros(len(env.native.clip_names))
    weights[2] = 1.0
    env.env_method("set_sampling_weights", weights)
    env.reset()
    assert all(info["clip"] == 2 for info in env.reset_infos)
    with pytest.raises(ValueError, match="all envs"):
        env.env_method("set_sampling_weights", weights, indices=[0])
    sampler = CurriculumSampler.from_clips(env.native.core.clips)
    assert sampler.push_to(env) == "set_sampling_weights"
    finished = 0
    for _ in range(12):
        _, _, dones, infos = env.step(np.zeros((env.num_envs, 29), np.float32))
        finished += int(dones.sum())
        assert sampler.ingest_info(infos) == int(dones.sum())
    assert finished > 0 and sampler.episodes == finished
    env.set_options({"clip": 0})
    with pytest.raises(ValueError, match="options"):
        env.reset()
    env.set_options(None)


def test_adapter_rejects_next_step_autoreset_and_wraps_box_observations():
    next_step = gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=SHORT)
    with pytest.raises(ValueError, match="DISABLED"):
        NativeVecEnvAdapter(next_step)
    next_step.close()
    disabled = gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=SHORT,
                            autoreset_mode=AutoresetMode.DISABLED)
    adapter = NativeVecEnvAdapter(ActorObservationVector(disabled))
    assert adapter.observation_space.shape == (880,)
    assert adapter.reset().shape == (2, 880)
    assert set(adapter.observation_structure) == set(disabled.observation_structure["policy"])
    for _ in range(15):
        obs, _, dones, infos = adapter.step(np.zeros((2, 29), np.float32))
        assert obs.shape == (2, 880)
        for i in np.flatnonzero(dones):
            assert infos[i]["terminal_observation"].shape == (880,)
    adapter.close()
