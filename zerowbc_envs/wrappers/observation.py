"""Observation wrappers: expose one observation group as a flat ``Box`` for off-the-shelf algorithms.

The task observes ``Dict(policy=Box(880), critic=Box(1149))``. Libraries whose default policies
expect a single vector (e.g. Stable-Baselines3's ``MlpPolicy``) train on the actor's group::

    env = ActorObservation(gym.make("ZeroWBC/G1InteractiveTracking-v0"))

The named slices of the kept group stay available as ``env.observation_structure``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv


def _group_space(space: gym.Space, group: str) -> gym.spaces.Box:
    if not isinstance(space, gym.spaces.Dict) or group not in space.spaces:
        keys = list(space.spaces) if isinstance(space, gym.spaces.Dict) else None
        raise ValueError(f"no observation group {group!r} (groups: {keys}); expected a Dict observation space, "
                         f"got {type(space).__name__}")
    sub = space.spaces[group]
    if not isinstance(sub, gym.spaces.Box):
        raise ValueError(f"observation group {group!r} must be a Box, got {sub}")
    return sub


def _group_structure(env: gym.Env | VectorEnv, group: str) -> dict[str, slice]:
    structure = getattr(env.unwrapped, "observation_structure", None)
    return dict(structure[group]) if structure and group in structure else {}


class ActorObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Observations reduced to one group of the Dict, by default the actor's ``policy`` vector (880,).

    Args:
        env: an environment with a ``Dict`` observation space (the tracking env, possibly wrapped).
        group: which group to keep; ``"critic"`` gives the privileged vector instead.
    """

    def __init__(self, env: gym.Env, group: str = "policy") -> None:
        gym.utils.RecordConstructorArgs.__init__(self, group=group)
        gym.ObservationWrapper.__init__(self, env)
        self.group = group
        self.observation_space = _group_space(env.observation_space, group)
        self.observation_structure = _group_structure(env, group)

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return observation[self.group]


class ActorObservationVector(gym.vector.VectorObservationWrapper):
    """Vector counterpart of :class:`ActorObservation`: batched observations (num_envs, 880)."""

    def __init__(self, env: VectorEnv, group: str = "policy") -> None:
        super().__init__(env)
        self.group = group
        self.single_observation_space = _group_space(env.single_observation_space, group)
        self.observation_space = _group_space(env.observation_space, group)
        self.observation_structure = _group_structure(env, group)

    def observations(self, observations: dict[str, Any]) -> np.ndarray:
        return observations[self.group]
