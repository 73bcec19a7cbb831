"""Reward wrappers: re-weight the reward terms, and report each term's share of the episode return.

Every step of the tracking env reports the raw (unweighted) value of each active term in
``info["reward_terms"]``; the reward is ``sum_i w_i * term_i`` times ``control_dt`` when
``config.rewards.scale_by_dt`` (the default). These wrappers use the same convention:

* :class:`RewardWeights` replaces some weights (a quick sweep without rebuilding the config);
  only terms that the env computes can be re-weighted. It adds ``info["reward_weights"]``.
* :class:`RewardTermStatistics` sums ``w_i * term_i * dt`` (and the raw ``term_i``) over an
  episode and reports them in ``info["episode_reward_terms"]`` when it ends; the weighted sums
  add up to the episode return. Stack it *above* :class:`RewardWeights` so it sees the new weights.

``RewardWeightsVector`` and ``RewardTermStatisticsVector`` do the same for the native vector env
(Gymnasium's vector-info layout with ``_key`` masks, next-step autoreset).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.rewards import KERNEL_TERMS

RAW_PREFIX = "raw_"


def tracking_config(env: gym.Env | VectorEnv) -> TrackingEnvConfig:
    """The :class:`TrackingEnvConfig` of a (wrapped, single or vector) tracking environment."""
    base = env.unwrapped
    config = getattr(base, "config", None)
    if config is None and hasattr(base, "get_attr"):  # a Sync/AsyncVectorEnv of single envs
        config = base.get_attr("config")[0]
    if not isinstance(config, TrackingEnvConfig):
        raise TypeError(f"{env} is not a ZeroWBC tracking environment (no TrackingEnvConfig at env.unwrapped.config)")
    return config


def dt_scale(config: TrackingEnvConfig) -> float:
    """The factor the env multiplies the weighted sum of terms by: ``control_dt`` or 1."""
    return config.control_dt if config.rewards.scale_by_dt else 1.0


def resolve_weights(config: TrackingEnvConfig, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """Weights of the env's active terms (KERNEL_TERMS order), with ``overrides`` applied.

    Raises ``ValueError`` for unknown term names, for terms the env does not compute and for
    non-finite weights.
    """
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(KERNEL_TERMS))
    if unknown:
        raise ValueError(f"unknown reward terms {unknown}; known terms: {list(KERNEL_TERMS)}")
    active = config.rewards.active()
    inactive = sorted(set(overrides) - set(active))
    if inactive:
        raise ValueError(f"reward terms {inactive} are not active in this env (active: {list(active)}); a wrapper "
                         f"cannot enable a term: enable it in TrackingEnvConfig.rewards, e.g. "
                         f"dataclasses.replace(config.rewards, terms={{..., {inactive[0]!r}: RewardTerm(weight, sigma)}})")
    weights = {}
    for name in KERNEL_TERMS:
        if name in active:
            weight = float(overrides.get(name, active[name].weight))
            if not math.isfinite(weight):
                raise ValueError(f"reward weight of {name!r} must be finite, got {weight}")
            weights[name] = weight
    return weights


def _check_autoreset(env: VectorEnv) -> None:
    mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
        raise ValueError(f"expected autoreset_mode NEXT_STEP or DISABLED, got {mode} (SAME_STEP moves the last "
                         f"step's info to info['final_info'], which these wrappers do not read)")


def _step_terms(info: dict[str, Any]) -> dict[str, Any]:
    if "reward_terms" not in info:
        raise KeyError("info has no 'reward_terms'; wrap the ZeroWBC tracking env directly or under wrappers that "
                       "keep its info")
    return info["reward_terms"]


class RewardWeights(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Reward recomputed from ``info["reward_terms"]`` with some term weights replaced.

    ``reward = sum_i w_i * term_i * (control_dt if config.rewards.scale_by_dt else 1)`` over the
    env's active terms, ``w_i`` from ``weights`` where given and from ``config.rewards`` otherwise.
    ``info["reward_terms"]`` is left unchanged; ``info["reward_weights"]`` holds every ``w_i``.

    Args:
        env: the tracking env (possibly wrapped; the config is read from ``env.unwrapped``).
        weights: ``{term: weight}``; names from ``rewards.KERNEL_TERMS``, active in the env.
    """

    def __init__(self, env: gym.Env, weights: Mapping[str, float]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, weights=dict(weights))
        gym.Wrapper.__init__(self, env)
        config = tracking_config(env)
        self.weights = resolve_weights(config, weights)
        self.dt_scale = dt_scale(config)
        self._scaled = {name: w * self.dt_scale for name, w in self.weights.items()}
        self.clip_negative = config.rewards.clip_negative

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        info["reward_weights"] = dict(self.weights)
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        terms = _step_terms(info)
        reward = 0.0
        for name, weight in self._scaled.items():
            reward += weight * terms[name]
        if self.clip_negative:  # the env's own convention (RewardConfig.clip_negative)
            reward = max(reward, 0.0)
        info["reward_weights"] = dict(self.weights)
        return obs, float(reward), terminated, truncated, info


class RewardTermStatistics(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Per-term episode sums in ``info["episode_reward_terms"]`` at the end of each episode.

    The dict maps each active term to ``sum_t w * term_t * dt`` (its share of the return, with the
    weights of ``info["reward_weights"]`` when a :class:`RewardWeights` sits below, else the
    config's) and ``"raw_<term>"`` to ``sum_t term_t``. Values are Python floats. Works with
    Gymnasium's ``RecordEpisodeStatistics`` above or below it.
    """

    def __init__(self, env: gym.Env, info_key: str = "episode_reward_terms") -> None:
        gym.utils.RecordConstructorArgs.__init__(self, info_key=info_key)
        gym.Wrapper.__init__(self, env)
        config = tracking_config(env)
        self.info_key = info_key
        self.dt_scale = dt_scale(config)
        self._config_weights = resolve_weights(config)
        self._weighted: dict[str, float] = {}
        self._raw: dict[str, float] = {}

    def reset(self, **kwargs):
        self._weighted, self._raw = {}, {}
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        weights = info.get("reward_weights", self._config_weights)
        for name, value in _step_terms(info).items():
            self._weighted[name] = self._weighted.get(name, 0.0) + weights[name] * self.dt_scale * value
            self._raw[name] = self._raw.get(name, 0.0) + value
        if terminated or truncated:
            if self.info_key in info:
                raise ValueError(f"info already has a key {self.info_key!r}: {list(info)}")
            info[self.info_key] = {**{n: float(v) for n, v in self._weighted.items()},
                                   **{RAW_PREFIX + n: float(v) for n, v in self._raw.items()}}
            self._weighted, self._raw = {}, {}
        return obs, reward, terminated, truncated, info


class RewardWeightsVector(gym.vector.VectorWrapper):
    """Vector counterpart of :class:`RewardWeights` for the native (or a Sync/Async) vector env.

    Sub-environments without reward terms this step (``info["_reward_terms"]`` False: those being
    autoreset) keep the env's reward (0). ``info["reward_weights"]`` follows the vector-info layout:
    ``{term: (num_envs,) array, "_term": mask}`` and ``info["_reward_weights"]``.
    """

    def __init__(self, env: VectorEnv, weights: Mapping[str, float]) -> None:
        super().__init__(env)
        _check_autoreset(env)
        config = tracking_config(env)
        self.weights = resolve_weights(config, weights)
        self.dt_scale = dt_scale(config)
        self._scaled = {name: w * self.dt_scale for name, w in self.weights.items()}
        self.clip_negative = config.rewards.clip_negative

    def step(self, actions):
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        terms = _step_terms(info)
        mask = np.asarray(info.get("_reward_terms", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        total = np.zeros(self.num_envs)
        for name, weight in self._scaled.items():
            total += weight * np.asarray(terms[name], dtype=np.float64)
        if self.clip_negative:
            total = np.maximum(total, 0.0)
        rewards = np.where(mask, total, rewards)
        weights: dict[str, np.ndarray] = {}
        for name, weight in self.weights.items():
            weights[name] = np.full(self.num_envs, weight)
            weights[f"_{name}"] = mask
        info["reward_weights"], info["_reward_weights"] = weights, mask
        return obs, rewards, terminated, truncated, info


class RewardTermStatisticsVector(gym.vector.VectorWrapper):
    """Vector counterpart of :class:`RewardTermStatistics`.

    When sub-environment ``i`` ends at step t, ``info["episode_reward_terms"][term][i]`` holds its
    sums (``"_term"`` masks and ``info["_episode_reward_terms"]`` mark the finished ones; other
    entries are 0). At step t + 1 the env resets it (no reward terms) and its sums restart.
    """

    def __init__(self, env: VectorEnv, info_key: str = "episode_reward_terms") -> None:
        super().__init__(env)
        _check_autoreset(env)
        config = tracking_config(env)
        self.info_key = info_key
        self.dt_scale = dt_scale(config)
        self._config_weights = resolve_weights(config)
        self._names = list(self._config_weights)
        self._weighted = np.zeros((self.num_envs, len(self._names)))
        self._raw = np.zeros((self.num_envs, len(self._names)))
        self._prev_done = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:  # read first: RecordEpisodeStatistics below pops it
            mask = np.asarray(options["reset_mask"], dtype=bool)
        obs, info = self.env.reset(seed=seed, options=options)
        self._weighted[mask] = 0.0
        self._raw[mask] = 0.0
        self._prev_done[mask] = False
        return obs, info

    def step(self, actions):
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        self._weighted[self._prev_done] = 0.0
        self._raw[self._prev_done] = 0.0
        terms = _step_terms(info)
        mask = np.asarray(info.get("_reward_terms", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        weights = info.get("reward_weights")
        for k, name in enumerate(self._names):
            value = np.where(mask, np.asarray(terms[name], dtype=np.float64), 0.0)
            weight = self._config_weights[name] if weights is None else np.asarray(weights[name], dtype=np.float64)
            self._weighted[:, k] += weight * self.dt_scale * value
            self._raw[:, k] += value
        done = np.logical_or(terminated, truncated)
        if done.any():
            if self.info_key in info:
                raise ValueError(f"info already has a key {self.info_key!r}: {list(info)}")
            stats: dict[str, np.ndarray] = {}
            for k, name in enumerate(self._names):
                for key, sums in ((name, self._weighted), (RAW_PREFIX + name, self._raw)):
                    stats[key] = np.where(done, sums[:, k], 0.0)
                    stats[f"_{key}"] = done
            info[self.info_key], info[f"_{self.info_key}"] = stats, done
        self._prev_done = done
        return obs, rewards, terminated, truncated, info
