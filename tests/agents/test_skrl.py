"""skrl integration: the wrapper's observation/state split (asymmetric PPO) and a 2-update training run."""

from __future__ import annotations

import pytest
import torch
from support.tracking import standing_clip, turning_clip

pytest.importorskip("skrl")
from agents.skrl.train import SkrlConfig, make_agent, train  # noqa: E402
from agents.skrl.vec_env import SkrlVecEnv  # noqa: E402
from zerowbc_envs import TRACKING_ENV_ID  # noqa: E402
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig  # noqa: E402
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv  # noqa: E402

SHORT = TrackingEnvConfig.for_training(episode_length_s=0.1)  # 5 control steps: several ends per rollout
TINY = dict(num_envs=2, steps_per_env=8, minibatches=2, actor_hidden=(16,), critic_hidden=(16,), out_dir=None)


@pytest.fixture(scope="module")
def clips():
    return [turning_clip(), standing_clip()]


def test_wrapper_gives_policy_observations_and_critic_states(clips):
    config = TrackingEnvConfig(episode_length_s=0.1)
    env = SkrlVecEnv.make(3, TRACKING_ENV_ID, config=config, motions=clips, seed=7)
    assert env.observation_space.shape == (880,) and env.state_space.shape == (1149,)
    assert env.action_space.shape == (29,) and env.num_envs == 3 and env.device == torch.device("cpu")
    obs, _ = env.reset()
    reference = G1InteractiveTrackingVectorEnv(3, config, motions=clips)
    expected, _ = reference.reset(seed=7)
    torch.testing.assert_close(obs, torch.from_numpy(expected["policy"]))
    torch.testing.assert_close(env.state(), torch.from_numpy(expected["critic"]))
    reference.close()
    assert env.reset()[0] is obs  # reset once: later calls return the current observation
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(torch.zeros(3, 29))
    assert obs.shape == (3, 880) and env.state().shape == (3, 1149)
    assert reward.shape == terminated.shape == truncated.shape == (3, 1) and reward.dtype == torch.float32
    assert truncated.all() and not terminated.any()  # the time limit: bootstrapped, not a failure
    episode = info["episode"]  # what skrl's trainer logs: 0-d tensors
    assert all(value.numel() == 1 for value in episode.values())
    assert float(episode["episode/length"]) == 5.0 and float(episode["termination/time_limit"]) == 1.0
    assert env.render() is None  # no render_mode: skrl's per-step render() call does nothing
    env.close()


def test_ppo_is_asymmetric_and_trains_two_updates(clips):
    config = SkrlConfig(**TINY, timesteps=16)
    agent, env = train(config, SHORT, motions=clips)
    assert agent.policy.net[0].in_features == 880 and agent.value.net[0].in_features == 1149
    states = agent.memory.get_tensor_by_name("states")
    assert states.shape[-1] == 1149 and torch.isfinite(states).all() and states.abs().sum() > 0
    assert all(torch.isfinite(p).all() for p in (*agent.policy.parameters(), *agent.value.parameters()))
    assert env.curriculum.sampler.iteration == 2 and env.curriculum.sampler.episodes >= 2
    assert "episode/mpjpe" in agent.tracking_data and "reward_terms/action_rate" in agent.tracking_data  # logged
    env.close()


def test_value_reads_states_only(clips):
    env = SkrlVecEnv.make(2, TRACKING_ENV_ID, config=SHORT, motions=clips)
    agent = make_agent(SkrlConfig(**TINY), env)
    states = torch.randn(4, 1149)
    with torch.no_grad():
        a = agent.value.act({"observations": torch.randn(4, 880), "states": states})[0]
        b = agent.value.act({"observations": torch.randn(4, 880), "states": states})[0]
        c = agent.value.act({"observations": torch.randn(4, 880), "states": states + 1.0})[0]
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a, c)
    env.close()
