"""A TrackingCore stepped on the warp backend's device: actions, PD targets, physics, observations,
rewards, terminations and episode metrics stay torch tensors on that device.

Each step runs :func:`torch_step.apply_actions` (the kernel's action step), ``WarpPhysics.step_device``
and :func:`torch_step.evaluate` (the kernel's evaluation), all from the numba kernel's own source, so no
term is written twice. What still runs on the host, and when:

* with ``resets="host"`` (the default): resets (reference-state initialization, the curriculum's draw,
  domain randomization, scene props): :meth:`DeviceTracking.push` copies the reset rows of the host
  core to the device afterwards; pushes: the core's host countdown and draws, the kick added on the
  device. The host's streams make the same episodes as the host step.
  With ``resets="device"`` both run on the device (:mod:`device_reset`, :meth:`DeviceTracking.reset`),
  from a torch generator: no scene props, and randomized physics from a set drawn ahead;
* the end of an episode: :meth:`DeviceTracking.pull` copies the finished rows' counters and metric
  sums to the host core, for its episode summaries.

Observation noise is drawn on the device from a torch generator, not from the sub-environments'
NumPy streams: the same distribution as the host step, another stream. Computed in the device
state's dtype (float32 on warp) by default, where the host kernel computes in float64: PD targets
then differ from the host's by float32 rounding, which contacts amplify to ~1e-3 in some
observations within 8 steps (``tests/tasks/test_device_step.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from zerowbc_envs.tasks.tracking import torch_step
from zerowbc_envs.tasks.tracking.kernel import FLAG_NAMES

_UNSTABLE = FLAG_NAMES.index("physics_unstable")


@dataclass
class DeviceStepResult:
    """One step's outputs on the device, laid out as :class:`~zerowbc_envs.tasks.tracking.core.StepResult`."""

    policy: torch.Tensor  # (B, policy_dim) float32
    critic: torch.Tensor  # (B, critic_dim) float32
    reward: torch.Tensor  # (B,)
    terminated: torch.Tensor  # (B,) bool
    truncated: torch.Tensor  # (B,) bool
    terms: torch.Tensor  # (B, len(KERNEL_TERMS))
    metrics: torch.Tensor  # (B, 5) in METRIC_COLUMNS order
    flags: torch.Tensor  # (B, len(FLAG_NAMES)) 0/1


class DeviceTracking:
    """Device mirrors of a warp-backed ``TrackingCore``'s per-environment state, and its step on them.

    ``dtype``: of the mirrors and the evaluation (default: the worlds', float32). With float64 the step
    computes what the host step does from the same float32 worlds: PD targets rounded to float32 once.
    ``resets``: "host" (:meth:`push` after the host core's resets) or "device" (:meth:`reset`).
    """

    def __init__(self, core, seed: int = 0, dtype: torch.dtype | None = None, resets: str = "host") -> None:
        from zerowbc_envs.tasks.tracking.warp_physics import WarpPhysics

        if not isinstance(core.physics, WarpPhysics):
            raise ValueError("device stepping needs the warp backend (TrackingEnvConfig(backend='warp'))")
        self.core = core
        state = core.physics.device_state()
        self.device, self.dtype = state.device, state.dtype if dtype is None else dtype
        # What the kernel evaluates, as torch_step.core_inputs builds it; copies, since on the CPU device
        # as_tensor would share the host core's arrays.
        _, table, cursor, _, action, prev_action, params, _, _ = (
            t.clone() if isinstance(t, torch.Tensor) else t
            for t in torch_step.core_inputs(core, self.device, state=state.to(self.dtype)))
        self.table, self.cursor, self.action, self.prev_action, self.params = table, cursor, action, prev_action, params
        self.ctrl = self._on(core.ctrl, self.dtype)
        self.metric_sums = self._on(core.episode_metrics.sums, self.dtype)
        self.metric_steps = self._on(core.episode_metrics.steps, torch.int64)
        self.unstable = torch.zeros(core.num_envs, dtype=torch.bool, device=self.device)
        self.noise_scale = self._on(core.obs_noise_scale, torch.float32)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self._action_consts = (core.action_bound, core.default_joint_pos, core.action_scale, core._actuator_cols)
        self.layout = core.output_layout
        if resets not in ("host", "device"):
            raise ValueError(f"resets must be 'host' or 'device', got {resets!r}")
        self.resets = None
        if resets == "device":
            from zerowbc_envs.tasks.tracking.device_reset import DeviceResets

            self.resets = DeviceResets(self, seed=seed + 1)  # its own stream beside the noise's

    def _on(self, array: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(array), dtype=dtype, device=self.device).clone()

    # ------------------------------------------------------------------ host <-> device rows
    def push(self, env_ids: np.ndarray) -> None:
        """The host core's rows ``env_ids`` (just reset) onto the device."""
        core, ids = self.core, torch.as_tensor(np.asarray(env_ids, dtype=np.int64), device=self.device)
        if not len(ids):
            return
        if self.resets is not None:
            raise ValueError("this DeviceTracking resets on the device (resets='device'): use reset")
        host = np.asarray(env_ids, dtype=np.int64)
        for mirror, array in ((self.cursor, core.cursor), (self.action, core.action),
                              (self.prev_action, core.prev_action), (self.ctrl, core.ctrl),
                              (self.params, core.params_vector), (self.metric_sums, core.episode_metrics.sums),
                              (self.metric_steps, core.episode_metrics.steps)):
            mirror[ids] = torch.as_tensor(array[host], dtype=mirror.dtype, device=self.device)
        self.unstable[ids] = False

    def pull(self, env_ids: np.ndarray | None = None) -> None:
        """The device's rows ``env_ids`` (all when None) into the host core: frame, episode step, actions,
        controls and metric sums, what its episode summaries and host steps read."""
        core = self.core
        ids = np.arange(core.num_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int64)
        index = torch.as_tensor(ids, device=self.device)
        for mirror, array in ((self.cursor, core.cursor), (self.action, core.action),
                              (self.prev_action, core.prev_action), (self.ctrl, core.ctrl),
                              (self.metric_sums, core.episode_metrics.sums),
                              (self.metric_steps, core.episode_metrics.steps)):
            array[ids] = mirror[index].cpu().numpy()
        if self.resets is not None:
            self.resets.pull(ids, index)

    def reset(self, env_ids: np.ndarray, start: tuple[int, int] | None = None) -> None:
        """Reset the environments ``env_ids`` on the device (``resets="device"``); ``start`` = (clip, frame)
        forces their start, as ``TrackingCore.reset_envs`` does."""
        if self.resets is None:
            raise ValueError("this DeviceTracking takes the host's resets (resets='host'): reset the core, then push")
        self.resets.reset(env_ids, start)

    # ------------------------------------------------------------------ step
    def _evaluate(self) -> tuple[torch.Tensor, torch.Tensor]:
        core = self.core
        return torch_step.evaluate(core.physics.device_state().to(self.dtype), self.table, self.cursor, core.kernel_offsets,
                                   self.action, self.prev_action, self.params, core._iconst, core._fconst)

    def _noisy_policy(self, obs: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
        policy = obs[:, self.layout["policy"]]
        if self.core.config.observation_noise.enabled:
            noise = torch.rand(policy.shape, generator=self.generator, device=self.device, dtype=policy.dtype)
            noise = (2.0 * noise - 1.0) * self.noise_scale
            policy = policy + (noise if rows is None else noise * rows[:, None])
        return policy

    def observe(self, env_ids: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(policy, critic)`` of the current state without stepping; noise only on the rows ``env_ids``
        (a (B,) bool tensor; all when None)."""
        obs, _ = self._evaluate()
        return self._noisy_policy(obs, env_ids), obs[:, self.layout["critic"]]

    def step(self, action: torch.Tensor, rngs: list[np.random.Generator] | None = None) -> DeviceStepResult:
        """Advance every environment by one control step with ``action`` (B, 29) on the device.

        ``rngs``: the sub-environments' generators, for the host's push draws (pushes are off without them,
        as in ``TrackingCore.step``). A non-finite action is a ``ValueError``.
        """
        core = self.core
        if action.shape != (core.num_envs, 29):
            raise ValueError(f"action must have shape ({core.num_envs}, 29), got {tuple(action.shape)}")
        action = action.to(self.device)
        torch_step.apply_actions(action, *self._action_consts, self.cursor, self.action, self.prev_action, self.ctrl)
        if self.resets is None:
            core._apply_pushes(None, rngs, kick=core.physics.add_root_velocity_device)  # drawn on the host
        else:
            self.resets.apply_pushes()
        self.unstable |= core.physics.step_device(self.ctrl)
        obs, out = self._evaluate()
        metrics = out[:, self.layout["metrics"]]
        self.metric_sums += metrics
        self.metric_steps += 1
        flags = out[:, self.layout["flags"]]
        # A diverged simulation ends the episode as a failure, as on the host step.
        flags[:, _UNSTABLE] = self.unstable.to(flags.dtype)
        flags[:, 0] = torch.where(self.unstable, 1.0, flags[:, 0])
        flags[:, 1] = torch.where(self.unstable, 0.0, flags[:, 1])
        return DeviceStepResult(self._noisy_policy(obs, None), obs[:, self.layout["critic"]],
                                out[:, self.layout["reward"].start], flags[:, 0] > 0, flags[:, 1] > 0,
                                out[:, self.layout["terms"]], metrics, flags)
