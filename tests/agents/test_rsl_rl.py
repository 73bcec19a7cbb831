"""rsl_rl integration: the VecEnv adapter's contract, the reference config, a 2-iteration training run."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from support.tracking import standing_clip, turning_clip

pytest.importorskip("rsl_rl")
from tensordict import TensorDict  # noqa: E402

from agents.rsl_rl.train import RslRlConfig, train  # noqa: E402
from agents.rsl_rl.vec_env import RslRlVecEnv  # noqa: E402
from agents.same_step import CurriculumHook  # noqa: E402
from zerowbc_envs import TRACKING_ENV_ID  # noqa: E402
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig  # noqa: E402

SHORT = TrackingEnvConfig.for_training(episode_length_s=0.1)  # 5 control steps: several ends per rollout


@pytest.fixture(scope="module")
def clips():
    return [turning_clip(), standing_clip()]


def test_adapter_contract(clips):
    env = RslRlVecEnv.make(3, TRACKING_ENV_ID, config=TrackingEnvConfig(episode_length_s=0.1), motions=clips)
    assert env.num_actions == 29 and env.max_episode_length == 5 and env.num_envs == 3
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and obs.batch_size == (3,)
    assert obs["policy"].shape == (3, 880) and obs["critic"].shape == (3, 1149) and obs["policy"].dtype == torch.float32
    for _ in range(5):
        obs, rewards, dones, extras = env.step(torch.from_numpy(env.native.reference_action()))
        assert rewards.dtype == torch.float32 and rewards.shape == (3,) and dones.shape == (3,)
    # The 5th step reaches the time limit: done, a time-out (bootstrapped), and the next episode's first obs.
    assert dones.tolist() == [1, 1, 1] and extras["time_outs"].tolist() == [True, True, True]
    assert env.episode_length_buf.tolist() == [0, 0, 0]
    assert not torch.equal(extras["final_obs"]["policy"], obs["policy"])
    assert extras["log"]["episode/length"].tolist() == [5.0, 5.0, 5.0]
    assert extras["log"]["termination/time_limit"].tolist() == [1.0, 1.0, 1.0]
    assert "reward_terms/wrist_pos" in extras["log"] and "episode/mpjpe" in extras["log"]
    env.close()


def test_failures_are_not_time_outs(clips):
    env = RslRlVecEnv.make(2, TRACKING_ENV_ID, config=TrackingEnvConfig(episode_length_s=2.0), motions=clips)
    for _ in range(40):  # full-scale random actions: the robots fall well before the 100-step limit
        _, _, dones, extras = env.step(torch.randn(2, 29) * 3.0)
        if dones.any():
            break
    assert dones.any() and not extras["time_outs"][dones.bool()].any()
    assert extras["log"]["episode/success"].tolist() == [0.0] * int(dones.sum())
    env.close()


def test_episode_length_buf_is_writable_and_moves_the_time_limit(clips):
    env = RslRlVecEnv.make(2, TRACKING_ENV_ID, config=TrackingEnvConfig(episode_length_s=0.2), motions=clips)
    env.episode_length_buf = torch.tensor([9, 2])  # as learn(init_at_random_ep_len=True) assigns it
    assert env.episode_length_buf.tolist() == [9, 2]
    _, _, dones, extras = env.step(torch.zeros(2, 29))
    assert dones.tolist() == [1, 0] and extras["time_outs"].tolist() == [True, False]
    assert env.episode_length_buf.tolist() == [0, 3]
    with pytest.raises(ValueError, match=r"\[0, 10\)"):
        env.episode_length_buf = torch.tensor([10, 0])
    env.close()


def test_reference_config_has_the_project_ppo_values():
    torchrl_train = pytest.importorskip("agents.torchrl.train")
    ours, theirs = RslRlConfig(), torchrl_train.TrainConfig()
    for name in ("num_envs", "steps_per_env", "epochs", "minibatches", "learning_rate", "kl_target", "gamma", "lam",
                 "clip", "entropy", "value_coef", "max_grad_norm"):
        assert getattr(ours, name) == getattr(theirs, name), name
    assert ours.actor_hidden == theirs.model.actor_hidden == (512, 256, 128)
    assert ours.critic_hidden == theirs.model.critic_hidden and ours.init_std == theirs.model.init_std
    cfg = ours.train_cfg()
    assert cfg["obs_groups"] == {"actor": ["policy"], "critic": ["critic"]}
    assert cfg["algorithm"]["schedule"] == "adaptive" and cfg["algorithm"]["desired_kl"] == 0.01
    with pytest.raises(ValueError, match="divisible"):
        RslRlConfig(num_envs=3, steps_per_env=3, minibatches=4)


def test_two_iterations_train_an_asymmetric_actor_critic(clips, tmp_path):
    config = RslRlConfig(num_envs=2, steps_per_env=8, iterations=2, minibatches=2, actor_hidden=(16,),
                         critic_hidden=(16,), save_interval=1, out_dir=str(tmp_path))
    runner = train(config, SHORT, motions=clips)
    assert runner.current_learning_iteration == 1
    actor, critic = runner.alg.actor, runner.alg.critic
    assert actor.obs_groups == ["policy"] and actor.obs_dim == 880
    assert critic.obs_groups == ["critic"] and critic.obs_dim == 1149
    assert (tmp_path / "model_1.pt").is_file()
    assert all(torch.isfinite(p).all() for p in actor.parameters())
    hook = runner.env.curriculum
    assert isinstance(hook, CurriculumHook) and hook.sampler.iteration == 2 and hook.sampler.episodes >= 2
    # The normalizers saw both groups: the critic's is not the actor's.
    assert actor.obs_normalizer.mean.shape == (880,) and critic.obs_normalizer.mean.shape == (1149,)
    runner.env.close()


def test_config_validates_sizes():
    with pytest.raises(ValueError, match="iterations"):
        dataclasses.replace(RslRlConfig(), iterations=0)
    with pytest.raises(ValueError, match="layer sizes"):
        RslRlConfig(actor_hidden=())


def test_the_peer_trainers_take_the_curriculum_schedule(tmp_path):
    from agents.peer_config import parse_peer_args
    from agents.rsl_rl.train import make_runner
    from agents.skrl.train import SkrlConfig
    from agents.skrl.train import make_env as make_skrl_env

    config = parse_peer_args(RslRlConfig(), "rsl_rl", "", "iterations",
                             ["--start-level", "2", "--level-iterations", "1", "--num-envs", "2", "--steps-per-env", "8"])
    assert (config.start_level, config.level_iterations) == (2, 1)
    config = dataclasses.replace(config, minibatches=2, actor_hidden=(16,), critic_hidden=(16,), iterations=1,
                                 out_dir=str(tmp_path))
    # The built-in clips are rated 1, 2 and 3: level 2 unlocked at the start, level 3 after one iteration.
    runner = make_runner(config, SHORT)  # the default motions: the built-in clips
    progressive = runner.env.curriculum.sampler.progressive
    assert progressive.unlocked_level == 2
    runner.learn(1)
    assert progressive.unlocked_level == 3
    runner.env.close()
    skrl = SkrlConfig(num_envs=2, steps_per_env=8, start_level=3)
    env = make_skrl_env(skrl, SHORT)
    env.reset()
    assert env.curriculum.sampler.progressive.unlocked_level == 3
    env.close()
    with pytest.raises(ValueError, match="start_level"):
        RslRlConfig(start_level=0)
    with pytest.raises(ValueError, match="level_iterations"):
        SkrlConfig(level_iterations=-1)
