"""The native vector env for torch trainers that reset finished episodes inside ``step`` (rsl_rl, skrl).

Isaac Lab's convention, which both libraries' PPO expect from a batched env: where an episode
ended, the observation ``step`` returns is already the first one of the next episode, and the
trainer cuts the return there (bootstrapping time-outs). :class:`SameStepEnv` gives that on top of
the native env with autoreset disabled: after each step it resets the finished sub-envs with
``reset(options={"reset_mask": done})``, as agents/sb3/vec_env.py does, so that no step is spent on
a reset and no action is ignored; the finished episodes' last observations stay available as
``final_obs``. It also turns the native env's infos into logger entries (:func:`episode_log`) and
can feed the adaptive curriculum (:class:`CurriculumHook`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv

from zerowbc_envs import TRAINING_ENV_ID
from zerowbc_envs.curriculum.sampler import CurriculumConfig, CurriculumSampler
from zerowbc_envs.metrics import METRIC_NAMES
from zerowbc_envs.tasks.tracking.terminations import FAILURE_NAMES, TIME_OUT_NAMES

GROUPS = ("policy", "critic")  # the actor's observation and the privileged one


def make_vector_env(num_envs: int, env_id: str = TRAINING_ENV_ID, **kwargs: Any) -> VectorEnv:
    """The native vector env with autoreset disabled; ``kwargs`` go to it (``config``, ``motions``, ...).

    The default id is the training preset (``TrackingEnvConfig.for_training()``); pass
    ``env_id=TRACKING_ENV_ID`` or a ``config`` for another task.
    """
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.DISABLED, **kwargs)


@dataclass
class Transition:
    """One batched step as torch tensors (on CPU the observations share memory with the env's arrays)."""

    obs: dict[str, torch.Tensor]  # what to act on next: the next episode's first observation where one ended
    final_obs: dict[str, torch.Tensor]  # the step's own observations: the last of the finished episodes
    reward: torch.Tensor  # (N,) float32
    terminated: torch.Tensor  # (N,) bool, failures: no bootstrap
    truncated: torch.Tensor  # (N,) bool, time-outs and clip ends: bootstrap
    info: dict[str, Any]  # the native env's info of the step (numpy, before the resets)
    log: dict[str, torch.Tensor]  # per finished episode its metrics; per step the reward-term means


def episode_log(info: Mapping[str, Any]) -> dict[str, torch.Tensor]:
    """Logger entries of one native step, keyed like agents.torchrl.train's scalars.

    ``reward_terms/<term>``: the batch mean of each raw term (0-d). Where episodes ended, one value
    per finished episode (1-d, loggers average them): ``episode/length``, ``episode/success``, the
    five metrics, and ``termination/<reason>`` (1 where the episode ended so).
    """
    log: dict[str, torch.Tensor] = {}
    for name, values in info["reward_terms"].items():
        if not name.startswith("_"):
            active = np.asarray(info["reward_terms"][f"_{name}"], dtype=bool)
            if active.any():
                log[f"reward_terms/{name}"] = torch.tensor(float(np.mean(values[active])))
    episode = info["motion_episode"]
    ended = np.asarray(info["_motion_episode"], dtype=bool) & np.asarray(episode["done"], dtype=bool)
    if ended.any():
        for key in ("length", "success", *METRIC_NAMES):
            log[f"episode/{key}"] = torch.from_numpy(np.asarray(episode[key])[ended].astype(np.float32))
        reasons = np.asarray(episode["termination"])[ended]
        for name in (*FAILURE_NAMES, *TIME_OUT_NAMES):
            log[f"termination/{name}"] = torch.from_numpy((reasons == name).astype(np.float32))
    return log


class CurriculumHook:
    """Feeds a curriculum sampler the episodes that end and pushes its reset weights every ``every`` steps.

    ``every`` is one training iteration's rollout length (rsl_rl's ``num_steps_per_env``, skrl's
    ``rollouts``), so that the sampler advances once per iteration, as in agents/torchrl/train.py.
    Without a ``sampler``, one is built from the env's clips with ``config`` (adaptive scheduling and
    progressive difficulty by default) when the env starts.
    """

    def __init__(self, every: int, sampler: CurriculumSampler | None = None,
                 config: CurriculumConfig | None = None) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be a whole number of steps >= 1, got {every!r}")
        self.every = every
        self.sampler = sampler
        self.config = config
        self.steps = 0

    def start(self, native: Any) -> None:
        """Called before the first reset: the first episodes start from the sampler's weights already."""
        if self.sampler is None:
            self.sampler = CurriculumSampler.from_clips(native.core.clips, self.config)
        self.sampler.push_to(native)

    def after_step(self, info: Mapping[str, Any], native: Any) -> None:
        """Called after every step, before the finished sub-envs reset (so a push reaches those resets)."""
        if self.sampler is None:
            raise RuntimeError("CurriculumHook.after_step before start(native)")
        self.sampler.ingest_info(info)
        self.steps += 1
        if self.steps % self.every == 0:
            self.sampler.step()
            self.sampler.push_to(native)


class SameStepEnv:
    """The native vector env stepped with same-step resets, in torch tensors.

    Args:
        vec_env: the native vector env (possibly wrapped) with ``autoreset_mode=DISABLED`` and the
            Dict observation ``policy``/``critic`` (build one with :func:`make_vector_env`).
        device: where the tensors go; the env itself runs on the CPU.
        curriculum: an optional :class:`CurriculumHook`.
        seed: the first reset's seed (sub-env ``i`` gets ``seed + i``); None draws one.
    """

    def __init__(self, vec_env: VectorEnv, device: str | torch.device = "cpu",
                 curriculum: CurriculumHook | None = None, seed: int | None = None) -> None:
        mode = vec_env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.DISABLED:
            raise ValueError(f"the env must be built with autoreset_mode=AutoresetMode.DISABLED (this adapter resets "
                             f"finished episodes itself), got {mode}; use agents.same_step.make_vector_env(...)")
        space = vec_env.single_observation_space
        if not isinstance(space, gym.spaces.Dict) or not set(GROUPS) <= set(space.spaces):
            raise ValueError(f"the env must observe a Dict with groups {GROUPS}, got {space}")
        self.vec_env = vec_env
        self.native = vec_env.unwrapped
        self.num_envs = vec_env.num_envs
        self.device = torch.device(device)
        self.curriculum = curriculum
        if curriculum is not None:
            curriculum.start(self.native)
        obs, self.reset_info = vec_env.reset(seed=seed)
        self.obs = self._tensors(obs)

    def _tensors(self, obs: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {key: torch.from_numpy(obs[key]).to(self.device) for key in GROUPS}

    def step(self, actions: torch.Tensor | np.ndarray) -> Transition:
        actions = torch.as_tensor(actions).detach().to("cpu", torch.float32).numpy()
        obs, reward, terminated, truncated, info = self.vec_env.step(actions)
        done = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        if self.curriculum is not None:
            self.curriculum.after_step(info, self.native)
        log = episode_log(info)
        final = self._tensors(obs)
        if done.any():
            # Rows outside the mask come back exactly as the step returned them (the native env's contract).
            obs, _ = self.vec_env.reset(options={"reset_mask": done})
        self.obs = self._tensors(obs) if done.any() else final
        return Transition(
            obs=self.obs, final_obs=final,
            reward=torch.from_numpy(np.asarray(reward, dtype=np.float32)).to(self.device),
            terminated=torch.from_numpy(np.asarray(terminated, dtype=bool)).to(self.device),
            truncated=torch.from_numpy(np.asarray(truncated, dtype=bool)).to(self.device),
            info=info, log=log,
        )

    def close(self) -> None:
        self.vec_env.close()
