"""The project's native vector env as an skrl environment wrapper (skrl 2.x, torch).

skrl's agents read two inputs: ``observations`` (the ``observation_space``) and ``states`` (the
``state_space``, from the wrapper's ``state()`` after every reset and step). This wrapper gives
the actor's ``policy`` group as the observation and the privileged ``critic`` group as the
state, so a PPO whose value model reads ``inputs["states"]`` is asymmetric
(:mod:`agents.skrl.train` has such models and a reference config).

skrl's trainers leave resets to a vectorized env, as Isaac Lab does them: where an episode ended,
``step`` returns the next episode's first observation (:class:`agents.same_step.SameStepEnv`).
``truncated`` carries the time-outs and clip ends, which skrl's PPO bootstraps with
``time_limit_bootstrap=True``; as with Isaac Lab it takes the value of the observation ``step``
returned, the next episode's first. ``info["episode"]`` holds 0-d tensors that skrl's trainer
writes to TensorBoard: each reward term's batch mean per step, and where episodes ended their
mean length, success, MPJPE ... MPIVE and termination shares. ``reset()`` resets once; later calls
return the current observation (the batch is never reset as a whole during training).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from gymnasium.vector import VectorEnv
from skrl import config as skrl_config
from skrl.envs.wrappers.torch.base import Wrapper

from agents.same_step import CurriculumHook, SameStepEnv, make_vector_env
from zerowbc_envs import TRAINING_ENV_ID


class SkrlVecEnv(Wrapper):
    """skrl wrapper over a native vector env with autoreset disabled (build one with :meth:`make`).

    Args:
        vec_env: the native vector env (``autoreset_mode=AutoresetMode.DISABLED``).
        device: where skrl's tensors live.
        curriculum: feeds the adaptive sampler (:class:`agents.same_step.CurriculumHook`, ``every=rollouts``).
        seed: the first reset's seed (sub-env ``i`` gets ``seed + i``).
    """

    def __init__(self, vec_env: VectorEnv, device: str = "cpu", curriculum: CurriculumHook | None = None,
                 seed: int | None = 0) -> None:
        super().__init__(vec_env)
        self._device = skrl_config.torch.parse_device(device)  # the base picks CUDA when it is present
        self._vec_env = vec_env
        self._curriculum = curriculum
        self._seed = seed
        self._same_step: SameStepEnv | None = None

    @classmethod
    def make(cls, num_envs: int, env_id: str = TRAINING_ENV_ID, device: str = "cpu",
             curriculum: CurriculumHook | None = None, seed: int | None = 0, **kwargs: Any) -> SkrlVecEnv:
        """The wrapper over ``gym.make_vec(env_id, num_envs, "vector_entry_point", autoreset_mode=DISABLED,
        **kwargs)``; the default id is the training preset (only-positive rewards, randomization, noise)."""
        return cls(make_vector_env(num_envs, env_id, **kwargs), device, curriculum, seed)

    @property
    def observation_space(self) -> gym.Space:
        return self._unwrapped.single_observation_space["policy"]

    @property
    def state_space(self) -> gym.Space:
        return self._unwrapped.single_observation_space["critic"]

    @property
    def action_space(self) -> gym.Space:
        return self._unwrapped.single_action_space

    @property
    def curriculum(self) -> CurriculumHook | None:
        return self._curriculum

    def _started(self) -> SameStepEnv:
        if self._same_step is None:
            self._same_step = SameStepEnv(self._vec_env, self._device, self._curriculum, self._seed)
        return self._same_step

    def reset(self) -> tuple[torch.Tensor, dict[str, Any]]:
        env = self._started()
        return env.obs["policy"], {}

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, Any]:
        t = self._started().step(actions)
        info = {**t.info, "episode": {key: value.mean() for key, value in t.log.items()}}
        return t.obs["policy"], t.reward.view(-1, 1), t.terminated.view(-1, 1), t.truncated.view(-1, 1), info

    def state(self) -> torch.Tensor:
        return self._started().obs["critic"]

    def render(self, *args: Any, **kwargs: Any) -> Any:
        # skrl's trainers call render() every step unless headless: only render when the env was made to.
        return self._unwrapped.render() if self._unwrapped.render_mode is not None else None

    def close(self) -> None:
        self._vec_env.close()
