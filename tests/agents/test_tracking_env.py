"""The tracking env as a TorchRL EnvBase: TorchRL's own spec check, partial resets, equality with the Gymnasium env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from agents.torchrl.tracking_env import TrackingTorchEnv
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

BACKENDS = [pytest.param("mujoco", id="mujoco"),
            pytest.param("warp", id="warp", marks=pytest.mark.skipif(
                __import__("importlib").util.find_spec("mujoco_warp") is None, reason="mujoco_warp not installed"))]


@pytest.mark.parametrize("backend", BACKENDS)
def test_torchrl_check_env_specs(backend):
    env = TrackingTorchEnv(3, TrackingEnvConfig(backend=backend))
    env.set_seed(0)
    check_env_specs(env)
    rollout = env.rollout(5)
    assert rollout["next", "policy"].shape == (3, 5, 880) and rollout["next", "critic"].shape == (3, 5, 1149)
    assert rollout["next", "reward"].dtype == torch.float32
    env.close()


def test_steps_equal_the_gymnasium_vector_env_with_the_same_seed():
    torch_env = TrackingTorchEnv(2, TrackingEnvConfig())
    torch_env.set_seed(7)
    td = torch_env.reset()
    gym_env = G1InteractiveTrackingVectorEnv(2, TrackingEnvConfig(), autoreset_mode="Disabled")
    gym_env.reset(seed=7)
    obs, _ = gym_env.reset()  # set_seed resets once, then TorchRL's reset resets again
    np.testing.assert_array_equal(td["policy"].numpy(), obs["policy"])
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (4, 2, 29)).astype(np.float32)
    for action in actions:
        td["action"] = torch.as_tensor(action)
        td = torch_env.step(td)
        obs, reward, terminated, truncated, _ = gym_env.step(action)
        np.testing.assert_array_equal(td["next", "critic"].numpy(), obs["critic"])
        np.testing.assert_allclose(td["next", "reward"].numpy()[:, 0], reward, rtol=1e-6)
        np.testing.assert_array_equal(td["next", "terminated"].numpy()[:, 0], terminated)
        td = td["next"]
    torch_env.close()
    gym_env.close()


def test_a_partial_reset_keeps_the_other_rows():
    env = TrackingTorchEnv(3, TrackingEnvConfig())
    env.set_seed(1)
    td = env.reset()
    td["action"] = torch.zeros(3, 29)
    td = env.step(td)["next"]
    mask = torch.tensor([[False], [True], [False]])
    after = env.reset(_with_reset(td, mask))
    torch.testing.assert_close(after["policy"][[0, 2]], td["policy"][[0, 2]], rtol=0, atol=0)
    assert not torch.equal(after["policy"][1], td["policy"][1])
    env.close()


def _with_reset(td, mask):
    td = td.clone()
    td["_reset"] = mask
    return td


@pytest.mark.skipif(__import__("importlib").util.find_spec("mujoco_warp") is None, reason="mujoco_warp not installed")
def test_a_device_stepped_env_refuses_another_device():
    with pytest.raises(ValueError, match="differs from the warp worlds"):
        TrackingTorchEnv(2, TrackingEnvConfig(backend="warp"), device="cuda:1")
    env = TrackingTorchEnv(2, TrackingEnvConfig(backend="warp"), device="cpu")
    assert env.device_step and env.device == torch.device("cpu")
    env.close()
    with pytest.raises(ValueError, match="needs TrackingEnvConfig"):
        TrackingTorchEnv(2, TrackingEnvConfig(), device_step=True)
