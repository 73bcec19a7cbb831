"""The native batched tracking env as a TorchRL ``EnvBase``: tensors in and out, no Gymnasium wrapper.

Batch size ``[num_envs]``; observation keys ``policy`` and ``critic`` (the asymmetric pair), ``reward``
(num_envs, 1), and ``done`` / ``terminated`` / ``truncated`` (num_envs, 1) bool. Finished sub-envs
are reset through TorchRL's ``"_reset"`` mask (the native env's partial reset, so that the other rows
keep their observation exactly). Episode summaries and reward terms are read from ``native``
(``drain_episodes``, ``drain_reward_terms``), as the trainer does. Works on either physics backend.
With ``TrackingEnvConfig(backend="warp")`` it steps on the warp device by default (``device_step``:
the native env's ``step_device`` / ``reset_device``, tensors kept where the worlds are; a ``device``
other than theirs is refused), and resets there too (``resets="device"``; "host" draws them from the
sub-environments' streams, as the host env does, and copies them over). Otherwise, and with
``device_step=False``, the observation and reward kernel runs on the host, so each step moves the
action to the host and the observation to ``device``.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

DONE_KEYS = ("done", "terminated", "truncated")


def _same_device(a: torch.device, b: torch.device) -> bool:
    def index(d: torch.device) -> int:  # "cuda" is the current CUDA device
        if d.index is not None:
            return d.index
        return torch.cuda.current_device() if d.type == "cuda" else 0

    return a.type == b.type and index(a) == index(b)


class TrackingTorchEnv(EnvBase):
    """``num_envs`` G1 tracking environments as one TorchRL env (see the module doc)."""

    def __init__(self, num_envs: int, config: TrackingEnvConfig | None = None, motions=None,
                 device: str | torch.device | None = None, device_step: bool | None = None,
                 resets: str = "device") -> None:
        config = config or TrackingEnvConfig()
        if resets not in ("host", "device"):
            raise ValueError(f"resets must be 'host' or 'device', got {resets!r}")
        on_device = config.backend == "warp" if device_step is None else bool(device_step)
        if on_device and config.backend != "warp":
            raise ValueError("device_step needs TrackingEnvConfig(backend='warp')")
        if on_device:  # the worlds' device ("cpu" or "cuda:N"), as torch names it
            worlds = torch.device(config.warp_device if config.warp_device.startswith("cuda") else "cpu")
            if device is not None and not _same_device(torch.device(device), worlds):
                raise ValueError(f"device {device} differs from the warp worlds' ({config.warp_device}), where a "
                                 f"device-stepped env's tensors live; pass device_step=False to copy them")
            device = worlds
        super().__init__(device="cpu" if device is None else device, batch_size=torch.Size([num_envs]))
        self.device_step = on_device
        self.resets = resets  # where a device-stepped env resets (vector_env.reset_device)
        self.native = G1InteractiveTrackingVectorEnv(num_envs, config, motions, autoreset_mode=AutoresetMode.DISABLED)
        spaces = self.native.single_observation_space
        n = num_envs
        self.observation_spec = Composite(
            {key: Unbounded(shape=(n, *spaces[key].shape), dtype=torch.float32, device=self.device)
             for key in ("policy", "critic")}, shape=(n,), device=self.device)
        action = self.native.single_action_space
        self.action_spec = Bounded(low=torch.tensor(np.broadcast_to(action.low, (n, *action.shape))),
                                   high=torch.tensor(np.broadcast_to(action.high, (n, *action.shape))),
                                   shape=(n, *action.shape), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32, device=self.device)
        self.done_spec = Composite({key: Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device)
                                    for key in DONE_KEYS}, shape=(n,), device=self.device)

    @property
    def observation_structure(self) -> dict:
        return self.native.observation_structure

    def _observation(self, obs: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {key: torch.as_tensor(obs[key], device=self.device) for key in ("policy", "critic")}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(-1)
        if self.device_step:
            policy, critic = self.native.reset_device(mask, resets=self.resets)
            observation = {"policy": policy, "critic": critic}
        else:
            options = None if mask is None else {"reset_mask": mask.cpu().numpy()}
            observation = self._observation(self.native.reset(options=options)[0])
        false = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict({**observation, **{key: false.clone() for key in DONE_KEYS}},
                          batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        column = (-1, 1)
        if self.device_step:
            policy, critic, reward, terminated, truncated = self.native.step_device(tensordict["action"].detach())
            out = {"policy": policy, "critic": critic, "reward": reward.to(torch.float32).reshape(column),
                   "terminated": terminated.reshape(column), "truncated": truncated.reshape(column)}
            out["done"] = out["terminated"] | out["truncated"]
            return TensorDict(out, batch_size=self.batch_size, device=self.device)
        action = tensordict["action"].detach().to("cpu", torch.float64).numpy()
        obs, reward, terminated, truncated, _ = self.native.step(action)
        out = {
            **self._observation(obs),
            "reward": torch.as_tensor(reward, dtype=torch.float32, device=self.device).reshape(column),
            "terminated": torch.as_tensor(terminated, device=self.device).reshape(column),
            "truncated": torch.as_tensor(truncated, device=self.device).reshape(column),
        }
        out["done"] = out["terminated"] | out["truncated"]
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        # Sub-env i draws from seed + i, as the Gymnasium vector env seeded with ``seed``.
        if self.device_step:
            self.native.reset_device(seed=seed, resets=self.resets)
        else:
            self.native.reset(seed=seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.native.close()
        super().close(raise_if_closed=raise_if_closed)
