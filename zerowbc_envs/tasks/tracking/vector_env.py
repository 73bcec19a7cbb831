"""Native batched vector version of ``ZeroWBC/G1InteractiveTracking-v0``.

Observations, rewards and terminations are computed once for the whole batch (one compiled
kernel); physics runs on a thread pool (MuJoCo releases the GIL). Autoreset follows Gymnasium
1.x's default next-step semantics: the step after an episode ends resets that sub-environment,
ignores its action and returns its first observation with zero reward. With
``autoreset_mode=AutoresetMode.DISABLED`` (what TorchRL asks for) the caller resets finished
sub-environments itself with ``reset(options={"reset_mask": mask})``. Sub-environment ``i``
seeded with ``seed + i`` produces the same transitions as a single environment seeded so.
Every info, the reset's included, has the same keys (so that infos stack from step to step);
``info["_motion_episode"]`` and ``info["motion_episode"]["done"]`` mark the episodes that ended.
Gymnasium's ``call``, ``get_attr`` and ``set_attr`` address the sub-environments, which are one
batched object here: a method runs once, for all of them. On the warp backend, ``reset_device`` and
``step_device`` step the batch on the worlds' device with torch tensors in and out (device_step.py).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import StepResult, TrackingCore, flag_termination_names, termination_names
from zerowbc_envs.tasks.tracking.env import action_space, observation_space, observation_structure
from zerowbc_envs.tasks.tracking.kernel import METRIC_COLUMNS
from zerowbc_envs.tasks.tracking.rendering import OffscreenRenderer
from zerowbc_envs.tasks.tracking.rewards import KERNEL_TERMS
from zerowbc_envs.tasks.tracking.terminations import FAILURE_NAMES, TIME_OUT_NAMES


def _masked(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """Gymnasium's vector-info layout: every key has a boolean ``_key`` mask beside it."""
    out: dict[str, np.ndarray] = {}
    for name, value in values.items():
        out[name] = value
        out[f"_{name}"] = mask
    return out


# Methods whose batched result already holds one entry per sub-environment (``call`` splits them).
_PER_ENV_RESULTS = frozenset({"render", "reference_action"})


def _same(a: Any, b: Any) -> bool:
    """Whether two per-environment values given to ``set_attr`` are one value (arrays compared by content)."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    try:
        return bool(a == b)
    except (TypeError, ValueError):  # values without a truth-valued equality count as different
        return False


class G1InteractiveTrackingVectorEnv(VectorEnv):
    """``num_envs`` G1 tracking environments stepped as one batch. See the single env for the task."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, config: TrackingEnvConfig | None = None, motions=None,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        config = config or TrackingEnvConfig()
        if max_episode_steps is not None and max_episode_steps < config.max_episode_steps:
            # As gym.make's TimeLimit on top of the single env: the shorter limit wins.
            config = dataclasses.replace(config, episode_length_s=max_episode_steps * config.control_dt)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"the vector env renders only 'rgb_array' (sub-env 0), got {render_mode!r}")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
            raise ValueError(f"autoreset_mode must be NEXT_STEP or DISABLED, got {self.autoreset_mode}")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.config = config
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.core = TrackingCore(config, num_envs, motions)
        self.single_observation_space = observation_space(self.core)
        self.single_action_space = action_space(self.core)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_structure = observation_structure(self.core)
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._episode_log: list[dict[str, np.ndarray]] = []
        self._term_sums = np.zeros(len(KERNEL_TERMS))
        self._term_steps = 0
        self._renderer: OffscreenRenderer | None = None
        # A copy of the observation last returned: rows that a partial reset leaves alone return it again.
        self._last_obs: dict[str, np.ndarray] | None = None
        self._device = None  # DeviceTracking, from the first reset_device on (the warp backend)
        self._device_term_sums = None
        self._last_device_obs = None

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every sub-environment, or those of ``options["reset_mask"]`` (num_envs,) bool.

        After a partial reset the rows outside the mask are exactly the observation they last
        returned (observation noise included), their random streams untouched.
        """
        self._refuse_host_step()
        self._seed(seed)
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
        env_ids = np.flatnonzero(mask)
        self.core.reset_envs(env_ids, self._rngs)
        self._autoreset[env_ids] = False
        obs = self.core.observe(rngs=self._rngs, env_ids=env_ids)
        keep = ~mask
        if self._last_obs is not None and keep.any():
            # The core recomputes every row when many reset, and draws noise only for the reset ones.
            for key, value in obs.items():
                value[keep] = self._last_obs[key][keep]
        self._remember(obs)
        return obs, self._reset_info(mask)

    def _seed(self, seed: int | list[int | None] | None) -> None:
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} environments")
            self._rngs = [seeding.np_random(s)[0] if s is not None else rng for s, rng in zip(seeds, self._rngs)]

    def _remember(self, obs: dict[str, np.ndarray]) -> None:
        # A copy, so that a caller editing the returned arrays in place does not change what comes back.
        self._last_obs = {key: value.copy() for key, value in obs.items()}

    def step(self, actions):
        self._refuse_host_step()
        core = self.core
        resetting = self._autoreset.copy()
        if resetting.any():
            core.reset_envs(np.flatnonzero(resetting), self._rngs)
        active = ~resetting
        result = core.step(np.asarray(actions, dtype=np.float64), active, self._rngs)
        reward = np.where(active, result.reward, 0.0)
        terminated = result.terminated & active
        truncated = result.truncated & active
        info = self._step_info(result, active, terminated, truncated)
        self._term_sums += result.terms[active].sum(axis=0)
        self._term_steps += int(active.sum())
        if resetting.any():
            info.update(self._position_info(resetting))
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = terminated | truncated
        self._remember(result.observation)
        return result.observation, reward, terminated, truncated, info

    def _position_info(self, mask: np.ndarray) -> dict[str, Any]:
        return _masked({"clip": self.core.clip.copy(), "frame": self.core.frame.copy()}, mask)

    def _reset_info(self, mask: np.ndarray) -> dict[str, Any]:
        """The keys and types of a step's info, so that infos stack from step to step (TorchRL), with no
        step's values: zero reward terms and metrics, no termination flag, no finished episode."""
        core, n = self.core, self.num_envs
        info = self._position_info(mask)
        zeros, none = np.zeros(n), np.zeros(n, dtype=bool)
        info["reward_terms"] = _masked({name: zeros.copy() for name in core.active_term_columns}, mask)
        info["metrics"] = _masked({name: zeros.copy() for name in METRIC_COLUMNS}, mask)
        info["termination"] = _masked({name: none.copy() for name in (*FAILURE_NAMES, *TIME_OUT_NAMES)}, mask)
        info["_reward_terms"] = info["_metrics"] = info["_termination"] = mask
        episodes = self._episodes(none, none, np.full(n, ""))
        info["motion_episode"], info["_motion_episode"] = _masked(episodes, none), none
        return info

    def _episodes(self, done: np.ndarray, terminated: np.ndarray, termination: np.ndarray) -> dict[str, np.ndarray]:
        """The episodes so far, as the single env's ``motion_episode``, batched; ``done`` marks those that ended."""
        core = self.core
        return {
            "done": done.copy(), "clip": core.clip.copy(), "start_bin": core.start_bin.copy(),
            "start_frame": core.start_frame.copy(), "length": core.step_count.copy(), "success": ~terminated,
            **{k: v.copy() for k, v in core.episode_metrics.means().items()}, "termination": termination,
        }

    def _step_info(self, result: StepResult, active, terminated, truncated) -> dict[str, Any]:
        info: dict[str, Any] = self._position_info(active)
        info["reward_terms"], info["_reward_terms"] = _masked(result.reward_terms, active), active
        info["metrics"], info["_metrics"] = _masked(result.metrics, active), active
        info["termination"] = _masked({**result.failures, **result.time_outs}, active)
        info["_termination"] = active
        # In every step's info (the keys stay the same); the mask marks the sub-environments that ended.
        done = terminated | truncated
        episode = self._episodes(done, terminated, termination_names(result))
        info["motion_episode"], info["_motion_episode"] = _masked(episode, done), done
        if done.any():
            self._episode_log.append({key: value[done] for key, value in episode.items() if key != "done"})
        return info

    def drain_episodes(self) -> dict[str, np.ndarray]:
        """Summaries of the episodes finished since the last call (for trainers whose env wrapper drops info)."""
        log, self._episode_log = self._episode_log, []
        if not log:
            return {}
        return {key: np.concatenate([entry[key] for entry in log]) for key in log[0]}

    def drain_reward_terms(self) -> dict[str, float]:
        """Mean raw value of every active reward term over the steps since the last call."""
        if self._device_term_sums is not None:
            self._term_sums += self._device_term_sums.cpu().numpy()
            self._device_term_sums.zero_()
        means = self._term_sums / max(self._term_steps, 1)
        self._term_sums[:] = 0.0
        self._term_steps = 0
        return {name: float(means[i]) for name, i in self.core.active_term_columns.items()}

    def set_sampling_weights(self, weights: np.ndarray) -> None:
        """Reset-sampling weights per clip (n_clips,) or per clip and start bin (n_clips, n_bins)."""
        self.core.set_sampling_weights(weights)

    @property
    def episode_steps(self) -> np.ndarray:
        """(num_envs,) int64 control steps of the running episodes (a copy); the time limit truncates at
        ``config.max_episode_steps``."""
        self._host_view()
        return self.core.step_count.copy()

    def set_episode_steps(self, steps: np.ndarray) -> None:
        """Move the running episodes' step counters, e.g. to spread the first time-outs of a batch over the
        episode length (rsl_rl's ``init_at_random_ep_len``). ``motion_episode["length"]`` counts from them."""
        steps = np.asarray(steps)
        limit = self.config.max_episode_steps
        if steps.shape != (self.num_envs,) or not np.issubdtype(steps.dtype, np.integer):
            raise ValueError(f"episode steps must be ({self.num_envs},) integers, got {steps.dtype} {steps.shape}")
        if steps.min() < 0 or steps.max() >= limit:
            raise ValueError(f"episode steps must lie in [0, {limit}) (max_episode_steps), got "
                             f"{steps.min()}..{steps.max()}")
        self.core.step_count[:] = steps
        if self._device is not None:
            self._device.cursor[:, 3] = torch.as_tensor(steps, device=self._device.device)

    def reference_action(self) -> np.ndarray:
        """(num_envs, 29) reference-feedforward baseline actions (PD-track the next reference frame)."""
        self._host_view()
        return self.core.feedforward_action().astype(np.float32)

    # ------------------------------------------------------------------ stepping on the device (warp backend)
    def reset_device(self, mask=None, seed: int | list[int | None] | None = None,
                     dtype: torch.dtype | None = None, resets: str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`reset` for :meth:`step_device`: resets every sub-environment, or those of ``mask`` (num_envs,)
        bool (a tensor or array). Returns ``(policy, critic)`` tensors on the device; the other rows are
        exactly what they last returned. From the first call on, the env steps only on the device (``step``
        and ``reset`` refuse). Fixed at the first call: ``dtype``, of the device computation (default
        float32, the worlds'), and ``resets``: "host" (default; reset on the host from the sub-environments'
        streams, as :meth:`reset`, and copied to the device) or "device" (drawn and written there; see
        device_step.py and device_reset.py)."""
        from zerowbc_envs.tasks.tracking.device_step import DeviceTracking

        if self.autoreset_mode != AutoresetMode.DISABLED:
            raise ValueError("stepping on the device needs autoreset_mode=DISABLED (the caller resets with "
                             "reset_device)")
        if self._device is not None and dtype is not None and dtype != self._device.dtype:
            raise ValueError(f"this env steps in {self._device.dtype} on the device since its first reset_device; "
                             f"got dtype {dtype}")
        current = None if self._device is None else ("host" if self._device.resets is None else "device")
        if current is not None and resets is not None and resets != current:
            raise ValueError(f"this env resets on the {current} since its first reset_device; got resets={resets!r}")
        self._seed(seed)
        # The noise generator's seed from a copy of sub-env 0's stream: its own draws stay the host's.
        noise_seed = int(copy.deepcopy(self._rngs[0]).integers(2**62))
        if self._device is None:
            self._device = DeviceTracking(self.core, seed=noise_seed, dtype=dtype, resets=resets or "host")
            self._device_term_sums = torch.zeros(len(KERNEL_TERMS), dtype=self._device.dtype,
                                                 device=self._device.device)
        elif seed is not None:
            self._device.generator.manual_seed(noise_seed)
            if self._device.resets is not None:
                self._device.resets.seed(noise_seed + 1)
        dev = self._device
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        else:
            mask = mask.detach().cpu().numpy() if isinstance(mask, torch.Tensor) else np.asarray(mask)
            mask = mask.astype(bool).reshape(self.num_envs)
        env_ids = np.flatnonzero(mask)
        if dev.resets is None:
            self.core.reset_envs(env_ids, self._rngs)
            dev.push(env_ids)
        else:
            dev.reset(env_ids)
        rows = torch.as_tensor(mask, device=dev.device)
        policy, critic = dev.observe(rows)
        if self._last_device_obs is not None:
            last_policy, last_critic = self._last_device_obs
            policy = torch.where(rows[:, None], policy, last_policy)
            critic = torch.where(rows[:, None], critic, last_critic)
        self._last_device_obs = (policy.clone(), critic.clone())  # a caller's in-place edit does not come back
        return policy, critic

    def step_device(self, actions: torch.Tensor):
        """One control step of every sub-environment on the warp device: ``(policy, critic, reward, terminated,
        truncated)`` torch tensors there (the last three (num_envs,)). Needs ``autoreset_mode=DISABLED`` and
        :meth:`reset_device` first; the caller resets finished sub-environments with ``reset_device(mask)``.

        Per step one (num_envs,) bool crosses to the host (which episodes ended, for the host's resets and
        episode summaries) and, when some did, their counters and metric sums. Reward terms and episode
        summaries reach :meth:`drain_reward_terms` and :meth:`drain_episodes` as on the host step.
        """
        if self._device is None:
            raise ValueError("call reset_device before step_device")
        dev = self._device
        result = dev.step(actions, self._rngs)
        self._device_term_sums += result.terms.sum(0)
        self._term_steps += self.num_envs
        finished = (result.terminated | result.truncated).cpu().numpy()
        if finished.any():
            env_ids = np.flatnonzero(finished)
            dev.pull(env_ids)
            flags = result.flags[torch.as_tensor(env_ids, device=dev.device)].cpu().numpy()
            names, terminated = np.full(self.num_envs, "", dtype=object), np.zeros(self.num_envs, dtype=bool)
            names[env_ids], terminated[env_ids] = flag_termination_names(flags), flags[:, 0] > 0
            episode = self._episodes(finished, terminated, names.astype(str))
            self._episode_log.append({key: value[finished] for key, value in episode.items() if key != "done"})
        self._last_device_obs = (result.policy.clone(), result.critic.clone())
        return result.policy, result.critic, result.reward, result.terminated, result.truncated

    @property
    def device_tracking(self):
        """The :class:`~zerowbc_envs.tasks.tracking.device_step.DeviceTracking` of :meth:`step_device` (its
        ``device`` is the tensors' device), or None before the first :meth:`reset_device`."""
        return self._device

    def _refuse_host_step(self) -> None:
        if self._device is not None:
            raise ValueError("this env steps on the device since reset_device: use reset_device and step_device")

    def _host_view(self) -> None:
        """After device steps: bring the host core's per-environment counters and actions up to date."""
        if self._device is not None:
            self._device.pull()

    @property
    def clip_names(self) -> tuple[str, ...]:
        return self.core.bank.names

    # ------------------------------------------------------------------ Gymnasium's sub-environment API
    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """``VectorEnv.call`` (Gymnasium 1.x): one result per sub-environment, as a tuple.

        The sub-environments are one batched object: a method runs once, on the batch (as
        ``call("set_sampling_weights", w)`` reaches :meth:`set_sampling_weights`), and its result is
        repeated for every sub-environment; a value that is not callable is returned so. Only the
        methods whose batched result is already one entry per sub-environment (``render``,
        ``reference_action``) are split into those entries, as a Sync/AsyncVectorEnv returns them.
        """
        value = getattr(self, name)  # AttributeError names the attribute, as for a single env
        result = value(*args, **kwargs) if callable(value) else value
        if name in _PER_ENV_RESULTS and result is not None:
            return tuple(result)
        return tuple(result for _ in range(self.num_envs))

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """``VectorEnv.get_attr``: the attribute of every sub-environment (as Gymnasium, ``call(name)``)."""
        return self.call(name)

    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        """``VectorEnv.set_attr``: a list or tuple gives one value per sub-environment, anything else one for all.

        The batched env holds one value for all its sub-environments, so per-environment values must
        all be the same; different ones raise ``ValueError`` instead of being silently merged.
        """
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError("Values must be a list or tuple with length equal to the number of environments. "
                             f"Got `{len(values)}` values for {self.num_envs} environments.")
        first = values[0]
        if not all(_same(value, first) for value in values[1:]):
            raise ValueError(f"set_attr({name!r}): the native vector env is one batched object and holds one value "
                             f"for all {self.num_envs} sub-environments; got different values per sub-environment")
        setattr(self, name, first)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per sub-environment (Gymnasium's vector convention), with target markers."""
        if self.render_mode != "rgb_array":
            gym.logger.warn("render() needs render_mode='rgb_array'")
            return None
        core = self.core
        self._host_view()
        if self._renderer is None:
            height, width = self.config.render_size
            self._renderer = OffscreenRenderer(core.physics.models[0], height, width)
        markers = core.bank.frames(core.bank.global_index(core.clip, core.frame)).inter_pos_w
        return tuple(self._renderer.render(data, self.config.render_camera, markers[i], core.physics.models[i])
                     for i, data in enumerate(core.physics.datas))

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.core.close()
