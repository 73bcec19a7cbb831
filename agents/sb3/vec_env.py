"""The project's native batched vector env as a Stable-Baselines3 ``VecEnv``.

Gymnasium 1.x vector envs and SB3 disagree on two conventions:

- **Autoreset.** SB3 resets a finished sub-env within the same ``step``: the returned observation is
  the new episode's first one and the last one is in ``infos[i]["terminal_observation"]``. The native
  env's default (``NEXT_STEP``) resets on the *following* step instead. The adapter therefore runs
  the native env with ``autoreset_mode=AutoresetMode.DISABLED`` and resets the finished sub-envs
  itself, right after the step, with ``reset(options={"reset_mask": done})``; no step is spent on
  a reset and no action is ignored.
- **Infos.** SB3 wants a list of per-env dicts; Gymnasium gives one dict of batched arrays with
  ``_key`` masks. The adapter splits it into plain Python values per env (every key the native env
  reports: ``clip``, ``frame``, ``reward_terms``, ``metrics``, ``termination`` and, at episode ends,
  ``motion_episode``), adds ``TimeLimit.truncated`` (time-outs and clip ends bootstrap),
  ``is_success`` (the episode ended without a failure) and Monitor's ``episode`` = {r, l, t}.

Because it records Monitor's statistics itself, ``env_is_wrapped(Monitor)`` is True and no
``VecMonitor`` is needed (one on top would only recompute them). A curriculum reads the finished
episodes from the infos (``CurriculumSampler.ingest_info(infos)`` accepts SB3's list) and pushes its
weights back with ``sampler.push_to(adapter)`` (:meth:`NativeVecEnvAdapter.set_sampling_weights`).

    env = NativeVecEnvAdapter.make(num_envs=8, config=TrackingEnvConfig(episode_length_s=5.0))
    obs = env.reset()                       # {"policy": (8, 880), "critic": (8, 1149)}
    obs, rewards, dones, infos = env.step(actions)

The native env can also be wrapped first, e.g. ``ActorObservationVector`` for a ``Box`` observation,
as long as the wrapped env still has ``autoreset_mode=DISABLED`` in its metadata.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from zerowbc_envs import TRACKING_ENV_ID


def _per_env(value: Any, num_envs: int) -> list[Any]:
    """A batched info leaf as one plain Python value (a number, or an array copy) per sub-env."""
    if isinstance(value, np.ndarray):
        return value.tolist() if value.ndim == 1 else [row.copy() for row in value]
    return [value[i] for i in range(num_envs)]


def unbatch_info(info: dict[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """A Gymnasium vector info as one dict per sub-env; keys whose ``_key`` mask is False are left out."""
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        values = unbatch_info(value, num_envs) if isinstance(value, dict) else _per_env(value, num_envs)
        mask = info.get(f"_{key}")
        present = [True] * num_envs if mask is None else np.asarray(mask, dtype=bool).tolist()
        for env_info, keep, item in zip(out, present, values):
            if keep:
                env_info[key] = item
    return out


def _row(obs: VecEnvObs, index: int) -> VecEnvObs:
    if isinstance(obs, dict):
        return {key: value[index].copy() for key, value in obs.items()}
    return obs[index].copy()


def _merge(obs: VecEnvObs, reset_obs: VecEnvObs, mask: np.ndarray) -> VecEnvObs:
    """``reset_obs`` where ``mask`` (num_envs,) is True, ``obs`` elsewhere."""
    if isinstance(obs, dict):
        return {key: _merge(value, reset_obs[key], mask) for key, value in obs.items()}
    return np.where(mask.reshape(-1, *([1] * (obs.ndim - 1))), reset_obs, obs)


class NativeVecEnvAdapter(VecEnv):
    """SB3 ``VecEnv`` over a Gymnasium vector env with autoreset disabled (the project's native one).

    Args:
        vec_env: a ``VectorEnv`` whose ``metadata["autoreset_mode"]`` is ``AutoresetMode.DISABLED`` and
            whose ``reset`` accepts ``options={"reset_mask": mask}`` (build one with :meth:`make`).

    Attributes and methods are looked up on ``vec_env``, then on the native env (Gymnasium vector
    wrappers do not forward them): ``get_attr`` returns the one batched env's value for every index;
    ``env_method`` calls it once and, like ``set_attr``, only addresses all envs at a time.
    """

    def __init__(self, vec_env: VectorEnv) -> None:
        mode = vec_env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.DISABLED:
            raise ValueError(f"NativeVecEnvAdapter resets finished envs itself and needs a vector env built with "
                             f"autoreset_mode=AutoresetMode.DISABLED, got {mode}; use NativeVecEnvAdapter.make(...) "
                             f"or gym.make_vec(..., vectorization_mode='vector_entry_point', "
                             f"autoreset_mode=AutoresetMode.DISABLED)")
        self.vec_env = vec_env
        super().__init__(vec_env.num_envs, vec_env.single_observation_space, vec_env.single_action_space)
        self.metadata = {**self.metadata, "render_fps": vec_env.metadata.get("render_fps")}
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._t_start = time.time()

    @classmethod
    def make(cls, num_envs: int, env_id: str = TRACKING_ENV_ID, **kwargs: Any) -> NativeVecEnvAdapter:
        """``gym.make_vec(env_id, num_envs, "vector_entry_point", autoreset_mode=DISABLED, **kwargs)``, adapted.

        ``kwargs`` go to the native env (``config``, ``motions``, ``max_episode_steps``, ...).
        """
        vec_env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                               autoreset_mode=AutoresetMode.DISABLED, **kwargs)
        return cls(vec_env)

    @property
    def native(self) -> VectorEnv:
        """The innermost Gymnasium vector env (``G1InteractiveTrackingVectorEnv``)."""
        return self.vec_env.unwrapped

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        """Reset every sub-env; seeds from :meth:`seed` (sub-env ``i`` gets ``seed + i``) apply once."""
        if any(self._options):
            raise ValueError("per-env reset options are not supported by the batched env (set_options)")
        seeds = list(self._seeds) if any(seed is not None for seed in self._seeds) else None
        obs, info = self.vec_env.reset(seed=seeds)
        self.reset_infos = unbatch_info(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(actions)")
        obs, reward, terminated, truncated, info = self.vec_env.step(self._actions)
        self._actions = None
        terminated, truncated = np.asarray(terminated, dtype=bool), np.asarray(truncated, dtype=bool)
        done = terminated | truncated
        self._returns += reward
        self._lengths += 1
        infos = unbatch_info(info, self.num_envs)
        for i, env_info in enumerate(infos):
            env_info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if done.any():
            reset_obs, reset_info = self.vec_env.reset(options={"reset_mask": done})
            reset_infos = unbatch_info(reset_info, self.num_envs)
            elapsed = round(time.time() - self._t_start, 6)
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = _row(obs, i)
                infos[i]["is_success"] = not bool(terminated[i])
                infos[i]["episode"] = {"r": float(self._returns[i]), "l": int(self._lengths[i]), "t": elapsed}
                self.reset_infos[i] = reset_infos[i]
            obs = _merge(obs, reset_obs, done)
            self._returns[done] = 0.0
            self._lengths[done] = 0
        return obs, np.asarray(reward, dtype=np.float32), done, infos

    def close(self) -> None:
        self.vec_env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.vec_env.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = self._lookup(attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._require_all(indices, f"set_attr({attr_name!r})")
        setattr(self.native, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        self._require_all(indices, f"env_method({method_name!r})")
        result = self._lookup(method_name)(*method_args, **method_kwargs)
        return [result for _ in range(self.num_envs)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # The adapter writes Monitor's info["episode"] itself; no other single-env wrapper exists here.
        return [wrapper_class is Monitor for _ in self._get_indices(indices)]

    # ------------------------------------------------------------------ task API
    def set_sampling_weights(self, weights: np.ndarray) -> None:
        """Reset-sampling weights per clip or per clip and start bin (``CurriculumSampler.push_to`` calls it)."""
        self.native.set_sampling_weights(weights)

    @property
    def observation_structure(self) -> dict:
        """Named observation slices (of the wrapper's observation when the native env is wrapped)."""
        return self._lookup("observation_structure")

    def _lookup(self, name: str) -> Any:
        """An attribute of the outermost Gymnasium env that has it (vector wrappers do not forward)."""
        for env in (self.vec_env, self.native):
            if hasattr(env, name):
                return getattr(env, name)
        raise AttributeError(f"neither {type(self.vec_env).__name__} nor {type(self.native).__name__} has {name!r}")

    def _require_all(self, indices: VecEnvIndices, what: str) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"{what}: the native env is one batched object; address all envs (indices=None)")
