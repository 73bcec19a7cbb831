"""Conformance of the tracking env with Gymnasium's, Stable-Baselines3's and TorchRL's checkers."""

from __future__ import annotations

import copy
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker

from zerowbc_envs import TRACKING_ENV_ID, TrackingEnvConfig
from zerowbc_envs.wrappers import ActorObservation

SMALL_RENDER = TrackingEnvConfig(render_size=(96, 128))


@pytest.fixture
def env():
    env = gym.make(TRACKING_ENV_ID, render_mode="rgb_array")
    yield env
    env.close()


def test_gymnasium_check_env(env):
    # check_env's render check also builds the env in every declared render mode, 'human' included,
    # which needs a display (MuJoCo's GLFW exits the process when there is none); the rgb_array
    # mode is checked on its own below.
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    env_render_passive_checker(env.unwrapped)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (*TrackingEnvConfig().render_size, 3)


def test_gymnasium_check_env_with_its_render_check_on_a_headless_machine(monkeypatch):
    # The full check, every declared render mode included: 'human' has no display to open here and
    # falls back to showing nothing, with one warning per env, instead of failing the checker.
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = gym.make(TRACKING_ENV_ID, config=SMALL_RENDER, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert len([w for w in caught if "needs a display" in str(w.message)]) == 1  # the one 'human' env it built
    env.close()


def test_model_and_data_are_the_simulated_worlds():
    import mujoco

    env = gym.make(TRACKING_ENV_ID)
    base = env.unwrapped
    assert isinstance(base.model, mujoco.MjModel) and isinstance(base.data, mujoco.MjData)
    assert base.model.opt.timestep == pytest.approx(base.config.physics_dt)
    assert base.data.qpos.shape == (base.model.nq,)
    env.reset(seed=0)
    assert base.data.time == 0.0
    qpos = base.data.qpos.copy()
    env.step(base.reference_action())
    assert base.data.time == pytest.approx(base.config.control_dt)  # the data the env steps, one control step on
    assert not np.array_equal(base.data.qpos, qpos)
    env.close()


def test_gymnasium_check_env_actor_observation(env):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version.*")
        check_env(ActorObservation(env), skip_render_check=True)


def test_check_env_with_config_kwarg():
    import pickle

    assert pickle.loads(pickle.dumps(TrackingEnvConfig())) == TrackingEnvConfig()
    copy.deepcopy(TrackingEnvConfig())
    env = gym.make(TRACKING_ENV_ID, config=SMALL_RENDER)
    check_env(env.unwrapped, skip_render_check=True)


def test_sb3_check_env():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = ActorObservation(gym.make(TRACKING_ENV_ID))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the non-normalized action Box is a warning, not a failure
        sb3_checker.check_env(env, warn=True)
    env.close()


def test_sb3_ppo_trains_on_actor_observation():
    sb3 = pytest.importorskip("stable_baselines3")
    env = ActorObservation(gym.make(TRACKING_ENV_ID))
    model = sb3.PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [32]})
    model.learn(total_timesteps=64)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (29,) and np.all(np.isfinite(action))
    env.close()


def test_torchrl_gym_wrapper():
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    env = torchrl_envs.GymWrapper(gym.make(TRACKING_ENV_ID))
    assert set(env.observation_spec.keys()) == {"policy", "critic"}
    assert env.observation_spec["policy"].shape == (880,) and env.observation_spec["critic"].shape == (1149,)
    assert env.action_spec.shape == (29,)
    check_env_specs(env, seed=0)
    rollout = env.rollout(5, break_when_any_done=False)
    assert rollout.batch_size == (5,)
    assert rollout["next", "policy"].shape == (5, 880)
    assert rollout["next", "reward"].isfinite().all()
    env.close()


def test_torchrl_gym_env_by_id():
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    env = torchrl_envs.GymEnv(TRACKING_ENV_ID)
    check_env_specs(env, seed=0)
    env.close()


def test_torchrl_reads_reward_terms():
    """TorchRL's default info reader needs arrays; a small reader puts the nested reward terms in the TensorDict."""
    torch = pytest.importorskip("torch")
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.data import Composite, Unbounded
    from torchrl.envs.gym_like import BaseInfoDictReader
    from torchrl.envs.utils import check_env_specs

    base = gym.make(TRACKING_ENV_ID)
    names = list(base.unwrapped.config.rewards.active())

    class RewardTermsReader(BaseInfoDictReader):
        def __init__(self):
            self._spec = Composite({"reward_terms": Composite({n: Unbounded((), dtype=torch.float64) for n in names})})

        def __call__(self, info_dict, tensordict):
            terms = info_dict.get("reward_terms", {})  # reset infos have none
            for name in names:
                tensordict.set(("reward_terms", name), torch.tensor(terms.get(name, 0.0), dtype=torch.float64))
            return tensordict

        @property
        def info_spec(self):
            return self._spec

    env = torchrl_envs.GymWrapper(base).set_info_dict_reader(RewardTermsReader())
    check_env_specs(env, seed=0)
    rollout = env.rollout(5, break_when_any_done=False)
    assert rollout["next", "reward_terms", "wrist_pos"].shape == (5,)
    assert ((rollout["next", "reward_terms", "wrist_pos"] >= 0) & (rollout["next", "reward_terms", "wrist_pos"] <= 1)).all()
    env.close()


def test_torchrl_native_vector_env():
    """TorchRL takes Gymnasium vector envs with autoreset DISABLED (it resets with ``reset_mask`` itself)."""
    torchrl_envs = pytest.importorskip("torchrl.envs")
    from torchrl.envs.utils import check_env_specs

    with pytest.raises(RuntimeError, match="auto-reset mode"):
        torchrl_envs.GymWrapper(gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point"))
    vec = gym.make_vec(TRACKING_ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    env = torchrl_envs.GymWrapper(vec)
    assert env.batch_size == (3,)
    check_env_specs(env, seed=0)
    rollout = env.rollout(30, break_when_any_done=False)  # long enough for sub-envs to end and be reset
    assert rollout["next", "policy"].shape == (3, 30, 880)
    assert rollout["next", "done"].any() and rollout["next", "reward"].isfinite().all()
    env.close()
