"""The project's native vector env as an rsl_rl ``VecEnv`` (rsl-rl-lib 3.x and later: TensorDict observations).

rsl_rl's PPO reads observation *groups* from a TensorDict and picks them per model with the
runner's ``obs_groups``; the adapter returns both of the env's groups, so
``obs_groups={"actor": ["policy"], "critic": ["critic"]}`` gives the asymmetric actor-critic
(the critic on the privileged group). What rsl_rl needs from the env:

- **Same-step resets** (Isaac Lab's convention): a finished sub-env's next observation is its new
  episode's first (:class:`agents.same_step.SameStepEnv`); ``dones`` marks those steps.
- ``extras["time_outs"]``: the truncations (clip end, time limit), which rsl_rl bootstraps;
  failures do not. ``extras["final_obs"]``: the finished episodes' last observations (SAC needs them).
- ``extras["log"]``: per finished episode its length, success, MPJPE ... MPIVE and termination
  reason, and every reward term's batch mean each step; rsl_rl averages them per iteration and
  writes them under their own names (``episode/mpjpe``, ``reward_terms/wrist_pos``, ...).
- ``episode_length_buf``, readable and writable, so that ``learn(init_at_random_ep_len=True)``
  spreads the first time-outs over the episode length; ``max_episode_length`` is the time limit.
- Rewards float32 (rsl_rl's rollout storage); actions are clipped by the env.

A :class:`agents.same_step.CurriculumHook` with ``every=num_steps_per_env`` feeds the adaptive
sampler from the finished episodes and pushes its reset weights once per iteration::

    env = RslRlVecEnv.make(64, curriculum=CurriculumHook(every=24))
    runner = OnPolicyRunner(env, RslRlConfig().train_cfg(), log_dir="runs/rsl_rl")
    runner.learn(1000, init_at_random_ep_len=True)
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium.vector import VectorEnv
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from agents.same_step import CurriculumHook, SameStepEnv, make_vector_env
from zerowbc_envs import TRAINING_ENV_ID


class RslRlVecEnv(VecEnv):
    """rsl_rl ``VecEnv`` over a native vector env with autoreset disabled (build one with :meth:`make`).

    Args:
        vec_env: the native vector env (``autoreset_mode=AutoresetMode.DISABLED``).
        device: rsl_rl's device; observations, rewards and flags are moved there.
        curriculum: feeds the adaptive sampler (see :class:`agents.same_step.CurriculumHook`).
        seed: the first reset's seed (sub-env ``i`` gets ``seed + i``).
    """

    def __init__(self, vec_env: VectorEnv, device: str = "cpu", curriculum: CurriculumHook | None = None,
                 seed: int | None = 0) -> None:
        self.env = SameStepEnv(vec_env, device, curriculum, seed)
        self.native = self.env.native
        self.num_envs = vec_env.num_envs
        self.num_actions = int(vec_env.single_action_space.shape[0])
        self.max_episode_length = int(self.native.config.max_episode_steps)
        self.device = device
        self.cfg = self.native.config  # rsl_rl's loggers record it with the run (W&B, Neptune)

    @classmethod
    def make(cls, num_envs: int, env_id: str = TRAINING_ENV_ID, device: str = "cpu",
             curriculum: CurriculumHook | None = None, seed: int | None = 0, **kwargs: Any) -> RslRlVecEnv:
        """The adapter over ``gym.make_vec(env_id, num_envs, "vector_entry_point", autoreset_mode=DISABLED,
        **kwargs)``; the default id is the training preset (only-positive rewards, randomization, noise)."""
        return cls(make_vector_env(num_envs, env_id, **kwargs), device, curriculum, seed)

    @property
    def curriculum(self) -> CurriculumHook | None:
        return self.env.curriculum

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """(num_envs,) int64 steps of the running episodes (a copy; assign to change them)."""
        return torch.from_numpy(self.native.episode_steps).to(self.device)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.native.set_episode_steps(torch.as_tensor(value).detach().cpu().numpy())

    def _group(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict(obs, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._group(self.env.obs)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        t = self.env.step(actions)
        dones = (t.terminated | t.truncated).to(torch.long)  # Isaac Lab's dtype, what rsl_rl is tested on
        extras = {"time_outs": t.truncated, "final_obs": self._group(t.final_obs), "log": t.log}
        return self._group(t.obs), t.reward, dones, extras

    def close(self) -> None:
        self.env.close()
