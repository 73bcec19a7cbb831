"""An asymmetric actor-critic policy for Stable-Baselines3's PPO on the tracking task's Dict observation.

The actor sees only the ``policy`` group (what the robot measures, 880-d); the critic sees only the
privileged ``critic`` group (1149-d). Each side has its own features extractor, a parameter-free
:class:`KeySelector`, and its own MLP (SB3's ``net_arch=dict(pi=[...], vf=[...])``)::

    from stable_baselines3 import PPO
    from agents.sb3.policy import AsymmetricActorCriticPolicy
    from agents.sb3.vec_env import NativeVecEnvAdapter

    env = NativeVecEnvAdapter.make(num_envs=8)
    model = PPO(AsymmetricActorCriticPolicy, env, policy_kwargs=dict(net_arch=dict(pi=[256, 128], vf=[256, 128])))
    model.learn(20_000)
    model.save("ppo.zip")                       # PPO.load("ppo.zip") restores it (this module must be importable)

Deployment needs only the ``policy`` key: ``model.predict({"policy": obs_policy}, deterministic=True)``
works without the critic's inputs, and :meth:`AsymmetricActorCriticPolicy.actor_network` returns a
standalone ``torch.nn.Module`` (B, 880) -> (B, 29) mean action for TorchScript or ONNX export (clip
its output to the action bounds as ``predict`` does, or let the env clip it).
"""

from __future__ import annotations

import copy
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, MlpExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

# Constructor arguments the asymmetric policy sets itself.
_FIXED_ARGUMENTS = ("features_extractor_class", "features_extractor_kwargs", "share_features_extractor")


def _key_space(observation_space: spaces.Space, key: str) -> spaces.Space:
    if not isinstance(observation_space, spaces.Dict) or key not in observation_space.spaces:
        keys = list(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else None
        raise ValueError(f"expected a Dict observation space with key {key!r} (keys: {keys}), "
                         f"got {type(observation_space).__name__}")
    return observation_space.spaces[key]


class KeySelector(BaseFeaturesExtractor):
    """Features = one entry of a Dict observation, flattened to (B, dim). No parameters.

    Args:
        observation_space: the Dict observation space.
        key: the entry to select, e.g. ``"policy"`` or ``"critic"``.
    """

    def __init__(self, observation_space: spaces.Dict, key: str = "policy") -> None:
        super().__init__(observation_space, get_flattened_obs_dim(_key_space(observation_space, key)))
        self.key = key

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return th.flatten(observations[self.key], start_dim=1)


class AsymmetricMlpExtractor(MlpExtractor):
    """SB3's ``MlpExtractor`` whose policy and value networks take inputs of different sizes.

    Args:
        pi_dim: actor feature size (the ``policy`` group).
        vf_dim: critic feature size (the ``critic`` group).
        net_arch, activation_fn, device: as for ``MlpExtractor``.
    """

    def __init__(self, pi_dim: int, vf_dim: int, net_arch: list[int] | dict[str, list[int]],
                 activation_fn: type[nn.Module], device: th.device | str = "auto") -> None:
        super().__init__(pi_dim, net_arch, activation_fn, device)
        self.value_net = MlpExtractor(vf_dim, net_arch, activation_fn, device).value_net

    def forward(self, features: tuple[th.Tensor, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:  # type: ignore[override]
        """``features`` = (actor features, critic features)."""
        pi_features, vf_features = features
        return self.forward_actor(pi_features), self.forward_critic(vf_features)


class AsymmetricActorCriticPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` with the actor on ``obs[actor_key]`` and the critic on ``obs[critic_key]``.

    Args:
        observation_space: a Dict space holding both keys (the tracking env's ``policy``/``critic``).
        action_space, lr_schedule: as for ``ActorCriticPolicy`` (PPO passes them).
        actor_key: the observation entry the actor reads (default ``"policy"``).
        critic_key: the observation entry the critic reads (default ``"critic"``, privileged).
        **kwargs: every other ``ActorCriticPolicy`` argument (``net_arch``, ``activation_fn``,
            ``log_std_init``, ``ortho_init``, ...). The features extractors are fixed by this class,
            so ``features_extractor_class``, ``features_extractor_kwargs`` and
            ``share_features_extractor`` are rejected.
    """

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Space, lr_schedule: Schedule,
                 actor_key: str = "policy", critic_key: str = "critic", **kwargs: Any) -> None:
        fixed = sorted(set(_FIXED_ARGUMENTS) & set(kwargs))
        if fixed:
            raise TypeError(f"AsymmetricActorCriticPolicy sets {fixed} itself (KeySelector on {actor_key!r} for the "
                            f"actor, on {critic_key!r} for the critic); use MultiInputPolicy for a custom extractor")
        _key_space(observation_space, actor_key)
        _key_space(observation_space, critic_key)
        self.actor_key = actor_key
        self.critic_key = critic_key
        super().__init__(observation_space, action_space, lr_schedule, features_extractor_class=KeySelector,
                         features_extractor_kwargs={"key": actor_key}, share_features_extractor=False, **kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        # ActorCriticPolicy made both extractors from features_extractor_kwargs (the actor's key).
        self.vf_features_extractor = KeySelector(self.observation_space, key=self.critic_key)
        super()._build(lr_schedule)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = AsymmetricMlpExtractor(
            self.pi_features_extractor.features_dim, self.vf_features_extractor.features_dim,
            net_arch=self.net_arch, activation_fn=self.activation_fn, device=self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for name in _FIXED_ARGUMENTS:
            data.pop(name, None)
        data.update(actor_key=self.actor_key, critic_key=self.critic_key)
        return data

    def actor_network(self) -> nn.Sequential:
        """A copy of the deterministic actor: ``obs[actor_key]`` (B, dim) -> mean action (B, action_dim).

        Independent of this policy (later training does not change it), in eval mode, and free of
        SB3 types, so ``torch.jit.trace`` / ``torch.onnx.export`` apply directly. Its output is not
        clipped to the action bounds (``predict`` clips; the tracking env clips too).
        """
        if self.squash_output:
            raise NotImplementedError("actor_network() covers the unsquashed Gaussian policy (use_sde=False)")
        actor = nn.Sequential(nn.Flatten(start_dim=1), copy.deepcopy(self.mlp_extractor.policy_net),
                              copy.deepcopy(self.action_net))
        return actor.eval()
