"""The batched tracking task: B robots, one code path for the single and the vector environment.

Order of a step: action -> PD targets -> (pushes) -> physics substeps -> terminations ->
rewards -> metrics -> observations. Resets are requested by the caller (the Gymnasium
wrappers decide when, following their autoreset semantics).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from zerowbc_envs.metrics import METRIC_NAMES, EpisodeMetrics
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.motion.formats import load_motion
from zerowbc_envs.motion.library import MotionLibrary
from zerowbc_envs.motion.resample import resample
from zerowbc_envs.robots import g1
from zerowbc_envs.robots.g1_data import DEFAULT_JOINT_POS
from zerowbc_envs.tasks.tracking import observations as obs_terms
from zerowbc_envs.tasks.tracking import randomization as dr
from zerowbc_envs.tasks.tracking import rewards as reward_terms
from zerowbc_envs.tasks.tracking import terminations as term_terms
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.kernel import (
    FLAG_NAMES,
    METRIC_COLUMNS,
    StateIndex,
    evaluate_batch,
    evaluate_batch_parallel,
    evaluate_range,
    output_layout,
    pack_float_constants,
    pack_int_constants,
    prepare_step,
)
from zerowbc_envs.tasks.tracking.physics import BatchedPhysics
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS, ReferenceBank
from zerowbc_envs.tasks.tracking.reset import NOISE_DIM, WORK_DIM, reference_state
from zerowbc_envs.tasks.tracking.scenes import TaskScenes

logger = logging.getLogger(__name__)
_UNSTABLE_FLAG = FLAG_NAMES.index("physics_unstable")

FOOT_CONTACT_BODIES = g1.FOOT_BODIES
# Below this batch size waking numba's worker threads costs more than it saves.
PARALLEL_KERNEL_MIN_ENVS = 16


@dataclass
class StepResult:
    """Outputs of one batched step, as views of the kernel's output; named dicts are built on demand."""

    observation: dict[str, np.ndarray]
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    terms: np.ndarray  # (B, len(KERNEL_TERMS)) raw term values
    metric_values: np.ndarray  # (B, 5) in METRIC_COLUMNS order
    flags: np.ndarray  # (B, 7) 0/1 in FLAG_NAMES order
    term_columns: dict[str, int]

    @property
    def reward_terms(self) -> dict[str, np.ndarray]:
        return {name: self.terms[:, i] for name, i in self.term_columns.items()}

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        return {name: self.metric_values[:, i] for i, name in enumerate(METRIC_COLUMNS)}

    @property
    def failures(self) -> dict[str, np.ndarray]:
        return {name: self.flags[:, FLAG_NAMES.index(name)] > 0 for name in term_terms.FAILURE_NAMES}

    @property
    def time_outs(self) -> dict[str, np.ndarray]:
        return {name: self.flags[:, FLAG_NAMES.index(name)] > 0 for name in term_terms.TIME_OUT_NAMES}


def load_motions(config: TrackingEnvConfig, motions=None) -> list[MotionClip]:
    """The clips the task tracks (``motions`` overrides ``config.motions``), resampled to the control rate."""
    if motions is None:
        source = config.motions
        if source == "builtin":
            motions = MotionLibrary.builtin().clips
        elif Path(source).is_dir():
            motions = MotionLibrary.from_folder(source, skip_invalid=not config.strict_motions).clips
        else:
            motions = [load_motion(source)]
    elif isinstance(motions, MotionLibrary):
        motions = motions.clips
    fps = 1.0 / config.control_dt
    return [clip if abs(clip.fps - fps) < 1e-9 else resample(clip, fps) for clip in motions]


def termination_names(result: StepResult) -> np.ndarray:
    """(B,) str: why each episode ended (the first failure, else the time-out), "" while it runs."""
    return flag_termination_names(result.flags)


def flag_termination_names(flags: np.ndarray) -> np.ndarray:
    """:func:`termination_names` of (B, len(FLAG_NAMES)) 0/1 flags."""
    names = np.full(len(flags), "", dtype=object)
    for name in reversed((*term_terms.FAILURE_NAMES, *term_terms.TIME_OUT_NAMES)):
        names[flags[:, FLAG_NAMES.index(name)] > 0] = name
    return names.astype(str)


class TrackingCore:
    """State and logic of B tracking environments. Not a Gymnasium object itself."""

    def __init__(self, config: TrackingEnvConfig, num_envs: int, motions=None) -> None:
        self.config = config
        self.num_envs = num_envs
        self.clips = load_motions(config, motions)
        self.bank = ReferenceBank(self.clips, config.control_dt)
        # The G1, plus the prop pool when some clip names a scene (the empty-floor model otherwise).
        self.scenes = TaskScenes(config, self.clips)
        self.model = self.scenes.model
        if config.backend == "warp":
            if self.scenes.active:
                raise ValueError("backend='warp' runs clips without scenes only: these clips name props, whose "
                                 "per-environment geometry the warp backend does not batch; use backend='mujoco'")
            from zerowbc_envs.tasks.tracking.warp_physics import WarpPhysics  # imports warp: only when asked for

            self.physics = WarpPhysics(self.model, num_envs, config.decimation, config.num_threads,
                                       device=config.warp_device)
        else:
            self.physics = BatchedPhysics(self.model, num_envs, config.decimation, config.num_threads)
        if self.scenes.active:
            for i in range(num_envs):  # each sub-environment resizes its own props; made once, kept for good
                self.physics.own_model(i)
        self._scene_key = np.full(num_envs, -1, dtype=np.int64)  # the clip scene each model copy holds
        self.indices = self.physics.indices
        self._init_robot_constants()
        self._init_command()
        self._init_buffers()
        self._sampling_weights = np.ones((self.bank.num_clips, 1))
        self._sampling_cdf = self._cdf(self._sampling_weights)

    # ------------------------------------------------------------------ setup
    def _init_robot_constants(self) -> None:
        gains = g1.actuator_gains()
        self.default_joint_pos = np.array([DEFAULT_JOINT_POS.get(n, 0.0) for n in g1.JOINT_NAMES])
        self.action_scale = gains.action_scale
        self.joint_limits = self.model.jnt_range[self.indices.joint_ids].copy()
        bound = np.maximum(np.abs(self.joint_limits[:, 0] - self.default_joint_pos),
                           np.abs(self.joint_limits[:, 1] - self.default_joint_pos)) / self.action_scale
        self.action_bound = bound if self.config.action_clip is None else np.full(29, self.config.action_clip)
        self._action_shape = (self.num_envs, 29)
        self.soft_joint_limits = reward_terms.soft_limits(self.joint_limits, self.config.rewards.soft_limit_factor)
        names = self.indices.contact_body_names
        self.undesired_contact_bodies = np.array(
            [i for i, n in enumerate(names) if n not in g1.CONTACT_ALLOWED_BODIES])
        self.foot_contact_bodies = np.array([names.index(n) for n in FOOT_CONTACT_BODIES])
        active = self.config.rewards.active()
        dt_scale = self.config.control_dt if self.config.rewards.scale_by_dt else 1.0
        self.term_weights, self.term_sigmas, self.term_enabled = reward_terms.weight_vector(active, dt_scale)
        self.active_term_columns = {name: reward_terms.KERNEL_TERMS.index(name) for name in active}
        t = self.config.terminations
        self.termination_thresholds = term_terms.threshold_vector(t)
        self.max_episode_steps = self.config.max_episode_steps
        self.state_index = StateIndex.from_indices(self.indices, self.model.nq, self.model.nv)
        self.prop_contact_pairs = self.scenes.prop_contact_pairs(self.indices, self.model.nq + self.model.nv)
        self.nominal_params = dr.nominal_params(self.model)
        self._fconst = pack_float_constants(self.default_joint_pos, self.soft_joint_limits, self.term_sigmas,
                                            self.term_weights, self.term_enabled, self.termination_thresholds,
                                            self.config.rewards.contact_force_threshold)
        self._actuator_cols = np.asarray(self.indices.actuators, dtype=np.int64)

    def _init_command(self) -> None:
        c = self.config.command
        self.offsets = np.array(c.offsets, dtype=np.int64)
        self.kernel_offsets = np.concatenate(([0], self.offsets))  # the current frame, then the command frames
        self.n_current, self.n_short, self.n_long = len(c.current), len(c.short_horizon), len(c.long_horizon)
        self.policy_layout = obs_terms.policy_layout(self.n_current, self.n_short, self.n_long)
        self.policy_dim = self.policy_layout["prev_actions"].stop
        self.critic_layout = obs_terms.critic_layout(self.policy_dim)
        self.critic_dim = self.critic_layout["physics_params"].stop
        noise = self.config.observation_noise
        scale = np.zeros(self.policy_dim)
        if noise.enabled:
            for name, value in (("motion_anchor_ori_b", noise.anchor_ori), ("base_ang_vel", noise.base_ang_vel),
                                ("joint_pos", noise.joint_pos), ("joint_vel", noise.joint_vel)):
                scale[self.policy_layout[name]] = value
        self.obs_noise_scale = scale
        reset = self.config.reset_noise
        self._reset_noise_scale = reset.scale * np.concatenate(
            (reset.root_pos, reset.root_rpy, reset.root_lin_vel, reset.root_ang_vel, np.full(29, reset.joint_pos)))
        self._reset_limits = reward_terms.soft_limits(self.joint_limits, reset.joint_limit_fraction)
        self._iconst = pack_int_constants(
            self.state_index, self.undesired_contact_bodies, self.foot_contact_bodies, reward_terms.INTER_IN_TRACKED,
            self.n_current, self.n_short, c.include_current, c.include_long_horizon, c.include_interaction,
            self.config.terminations.enabled, self.max_episode_steps, self.config.rewards.clip_negative,
            self.prop_contact_pairs)
        self.output_layout = output_layout(self.policy_dim, self.critic_dim)

    def _init_buffers(self) -> None:
        b = self.num_envs
        self.clip = np.zeros(b, dtype=np.int64)
        self.start_frame = np.zeros(b, dtype=np.int64)
        self.start_bin = np.zeros(b, dtype=np.int64)
        # Per-env integers the kernel reads: first table row of the clip, its last row, frame, episode step.
        self.cursor = np.zeros((b, 4), dtype=np.int64)
        self.row_start, self.last_row, self.frame, self.step_count = (self.cursor[:, i] for i in range(4))
        self.action = np.zeros((b, 29))
        self.prev_action = np.zeros((b, 29))
        self.ctrl = np.zeros((b, self.model.nu))
        self.push_countdown = np.full(b, -1, dtype=np.int64)
        self.params = [self.nominal_params] * b
        self.params_vector = np.tile(self.nominal_params.vector(), (b, 1))
        self.episode_metrics = EpisodeMetrics(b)
        self._all_active = np.ones(b, dtype=bool)
        self._last_obs: np.ndarray | None = None

    # ------------------------------------------------------------------ sampling
    @staticmethod
    def _cdf(weights: np.ndarray) -> np.ndarray:
        flat = weights.reshape(-1)
        total = flat.sum()
        return np.cumsum(flat) / total

    def set_sampling_weights(self, weights: np.ndarray) -> None:
        """Clip (n_clips,) or clip x start-bin (n_clips, n_bins) weights for reset sampling."""
        weights = np.asarray(weights, dtype=float)
        if weights.ndim == 1:
            weights = weights[:, None]
        if weights.ndim != 2 or weights.shape[0] != self.bank.num_clips:
            raise ValueError(f"sampling weights must have shape ({self.bank.num_clips},) or "
                             f"({self.bank.num_clips}, n_bins), got {weights.shape}")
        if not np.all(np.isfinite(weights)) or np.any(weights < 0) or weights.sum() <= 0:
            raise ValueError("sampling weights must be finite, non-negative and not all zero")
        self._sampling_weights = weights
        self._sampling_cdf = self._cdf(weights)

    def sample_start(self, rng: np.random.Generator) -> tuple[int, int, int]:
        """(clip, start bin, start frame) drawn from the sampling weights."""
        n_bins = self._sampling_weights.shape[1]
        flat = int(np.searchsorted(self._sampling_cdf, rng.random(), side="right"))
        flat = min(flat, self._sampling_cdf.size - 1)
        clip, start_bin = divmod(flat, n_bins)
        last_start = max(int(self.bank.lengths[clip]) - 1 - self.config.min_remaining_frames, 0)
        lo = int(np.floor(start_bin / n_bins * (last_start + 1)))
        hi = max(int(np.floor((start_bin + 1) / n_bins * (last_start + 1))), lo + 1)
        return clip, start_bin, int(rng.integers(lo, hi))

    # ------------------------------------------------------------------ reset
    def reset_envs(self, env_ids: np.ndarray, rngs: list[np.random.Generator],
                   start: tuple[int, int] | None = None) -> None:
        """Reset the given environments, each with its own generator (reference state initialization).

        ``start`` = (clip, frame) forces the start instead of drawing it from the sampling weights.
        """
        cfg = self.config
        for i in env_ids:
            rng = rngs[i]
            clip, start_bin, frame = (start[0], 0, start[1]) if start is not None else self.sample_start(rng)
            self.clip[i], self.start_bin[i], self.start_frame[i], self.frame[i] = clip, start_bin, frame, frame
            changed = False
            if cfg.domain_randomization.enabled:
                params = dr.sample_params(rng, cfg.domain_randomization, self.model.nu)
                dr.apply_params(self.physics.own_model(i), self.model, params)
                changed = True
                self.params[i] = params
                self.params_vector[i] = params.vector()
                self.push_countdown[i] = (dr.sample_push_interval(rng, cfg.domain_randomization, cfg.control_dt)
                                          if cfg.domain_randomization.pushes else -1)
            # Props: resize only when the scene changes (or the randomization rewrote every friction).
            if self.scenes.active and (changed or self._scene_key[i] != self.scenes.clip_key[clip]):
                self.scenes.apply(self.physics.models[i], clip)
                self._scene_key[i] = self.scenes.clip_key[clip]
                changed = True
            if changed:  # masses changed (randomization, free props): MuJoCo's derived constants follow
                mujoco.mj_setConst(self.physics.models[i], self.physics.const_data(i))
            qpos, qvel = self._reference_state(clip, frame, rng)
            mocap = self.scenes.place(clip, qpos, qvel)
            self.ctrl[i, self.indices.actuators] = self.default_joint_pos
            self.physics.set_state(i, qpos, qvel, self.ctrl[i], mocap)
        env_ids = np.asarray(env_ids, dtype=np.int64)
        self.row_start[env_ids] = self.bank.offsets[self.clip[env_ids]]
        self.last_row[env_ids] = self.row_start[env_ids] + self.bank.lengths[self.clip[env_ids]] - 1
        self.step_count[env_ids] = 0
        self.action[env_ids] = 0.0
        self.prev_action[env_ids] = 0.0
        self.episode_metrics.reset(env_ids)

    def _reference_state(self, clip: int, frame: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """qpos, qvel of the reference frame with the configured reset noise (one draw of 41 uniforms)."""
        row = self.bank.table[self.bank.offsets[clip] + min(frame, self.bank.lengths[clip] - 1)]
        noise = rng.uniform(-1.0, 1.0, NOISE_DIM) * self._reset_noise_scale
        qpos, qvel = np.empty(self.model.nq), np.empty(self.model.nv)
        idx = self.indices
        reference_state(row, noise, self._reset_limits, idx.root_qpos, idx.root_qvel, idx.joint_qpos,
                        idx.joint_qvel, np.empty(WORK_DIM), qpos, qvel)
        return qpos, qvel

    # ------------------------------------------------------------------ reference swap
    def replace_reference(self, clip: MotionClip, frame: int = 0) -> None:
        """Track ``clip`` from its ``frame`` on (control-rate frames) in the single environment, mid-episode.

        For replanning: the physics (robot, props), the episode step, its metric sums and the start
        bookkeeping are kept; only the reference rows change, so the next observation, reward and
        clip-end check read ``clip``. The props are placed at reset only, so ``clip`` must name the
        same props (in the same poses) as the clip it replaces. A clip at another frame rate is
        resampled to the control rate first.
        """
        if self.num_envs != 1:
            raise ValueError(f"replace_reference swaps the reference of the single environment, "
                             f"this core holds {self.num_envs}")
        current = int(self.clip[0])
        (clip,) = load_motions(self.config, [clip])
        scene = clip.scene if self.config.scene.enabled else None
        where = f"replacement clip {clip.name!r}'s scene"
        if self.scenes.pool.slot_props(scene, where) != self.scenes.clip_props[current]:
            raise ValueError(f"{where} names other props than the clip it replaces "
                             f"({self.bank.names[current]!r}); props are placed at reset, so a replacement "
                             f"must name the same props in the same poses")
        if isinstance(frame, bool) or not isinstance(frame, int | np.integer) or not 0 <= frame < clip.num_frames:
            raise ValueError(f"frame must be an index into the replacement clip (0..{clip.num_frames - 1}), "
                             f"got {frame!r}")
        clips = list(self.clips)
        clips[current] = clip
        bank = ReferenceBank(clips, self.config.control_dt)  # checks the clip before anything changes
        self.clips, self.bank = clips, bank
        self.row_start[0] = bank.offsets[current]
        self.last_row[0] = bank.offsets[current] + bank.lengths[current] - 1
        self.frame[0] = int(frame)

    # ------------------------------------------------------------------ step
    def step(self, action: np.ndarray, active: np.ndarray | None = None,
             rngs: list[np.random.Generator] | None = None) -> StepResult:
        """Advance the ``active`` environments (all when None) by one control step.

        ``action`` (B, 29): NaN or infinite entries raise ``ValueError`` naming them; other values are
        clipped to the action bounds.
        """
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self._action_shape:
            raise ValueError(f"action must have shape ({self.num_envs}, 29) (one offset per G1 joint), "
                             f"got {action.shape}")
        mask = self._all_active if active is None else active
        if prepare_step(action, self.action_bound, self.default_joint_pos, self.action_scale, self._actuator_cols,
                        mask, self.cursor, self.action, self.prev_action, self.ctrl) >= 0:
            where = [tuple(int(v) for v in idx) for idx in np.argwhere(~np.isfinite(action))][:10]
            raise ValueError(f"action has NaN or infinite values at (env, joint) indices {where}; "
                             f"check the policy output (joint order: zerowbc_envs.robots.g1.JOINT_NAMES)")
        self._apply_pushes(active, rngs)
        obs, out, kernel_args = self._kernel_buffers(active)
        # Each physics thread evaluates its own chunk right after stepping it.
        self.physics.step(self.ctrl, active, lambda lo, hi: evaluate_range(lo, hi, *kernel_args))
        self._count_metric_steps(active)
        return self._result(obs, out, rngs)

    def _apply_pushes(self, active: np.ndarray | None, rngs, kick=None) -> None:
        """The due pushes, each a ``kick(env, delta)`` (default: the physics' ``add_root_velocity``)."""
        cfg = self.config.domain_randomization
        if not (cfg.enabled and cfg.pushes) or rngs is None:
            return
        kick = self.physics.add_root_velocity if kick is None else kick
        active = np.ones(self.num_envs, dtype=bool) if active is None else active
        due = active & (self.push_countdown == 0)
        for i in np.flatnonzero(due):
            kick(i, dr.sample_push(rngs[i], cfg))
            self.push_countdown[i] = dr.sample_push_interval(rngs[i], cfg, self.config.control_dt)
        self.push_countdown = np.where(active & (self.push_countdown > 0), self.push_countdown - 1,
                                       self.push_countdown)

    def _evaluate(self, active: np.ndarray | None, rngs: list[np.random.Generator] | None) -> StepResult:
        """Evaluate the current state without stepping (the kernel on the calling thread)."""
        return self._result(*self._run_kernel(active), rngs)

    def _result(self, obs: np.ndarray, out: np.ndarray, rngs) -> StepResult:
        layout = self.output_layout
        flags = out[:, layout["flags"]]
        # A diverged simulation ends the episode as a failure, whatever the kernel saw after MuJoCo's reset.
        unstable = self.physics.unstable
        flags[:, _UNSTABLE_FLAG] = unstable
        if unstable.any():
            flags[unstable, 0], flags[unstable, 1] = 1.0, 0.0
            logger.warning("physics unstable in environments %s: episode terminated", np.flatnonzero(unstable).tolist())
        return StepResult(
            self._observation(obs, rngs), out[:, layout["reward"].start], flags[:, 0] > 0, flags[:, 1] > 0,
            out[:, layout["terms"]], out[:, layout["metrics"]], flags, self.active_term_columns)

    # ------------------------------------------------------------------ observations
    def observe(self, rngs: list[np.random.Generator] | None = None,
                env_ids: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Observations of the current state of every environment (metrics are not accumulated).

        Observation noise is drawn only for ``env_ids`` (all when None), so that a partial reset
        does not consume the random streams of the environments it leaves alone. After a partial
        reset of a few environments only their rows are recomputed; the others repeat their last
        observation (their state has not changed since).
        """
        inactive = np.zeros(self.num_envs, dtype=bool)
        if env_ids is not None and self._last_obs is not None and 4 * len(env_ids) < self.num_envs:
            obs, _, args = self._kernel_buffers(inactive)
            obs[:] = self._last_obs
            for i in env_ids:
                evaluate_range(int(i), int(i) + 1, *args)
        else:
            obs = self._run_kernel(inactive)[0]
        return self._observation(obs, rngs, env_ids)

    def _observation(self, obs: np.ndarray, rngs, env_ids: np.ndarray | None = None) -> dict[str, np.ndarray]:
        policy = obs[:, self.output_layout["policy"]]
        if rngs is not None and self.config.observation_noise.enabled:
            ids = range(self.num_envs) if env_ids is None else env_ids
            for i in ids:
                policy[i] += (rngs[i].uniform(-1.0, 1.0, self.policy_dim) * self.obs_noise_scale).astype(np.float32)
        self._last_obs = obs  # never written again: the next observation is a new array
        return {"policy": policy, "critic": obs[:, self.output_layout["critic"]]}

    def evaluation_inputs(self) -> tuple:
        """What the step kernel evaluates: (state rows, reference table, cursors, command offsets, action,
        previous action, physics parameters, packed int and float constants); ``torch_step.evaluate``
        takes the same, as tensors (``torch_step.core_inputs``)."""
        return (self.physics.buffer, self.bank.table, self.cursor, self.kernel_offsets, self.action,
                self.prev_action, self.params_vector, self._iconst, self._fconst)

    def _kernel_buffers(self, active: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Fresh output arrays and the kernel's arguments (after ``lo, hi``) for this state."""
        obs = np.empty((self.num_envs, self.policy_dim + self.critic_dim), dtype=np.float32)
        out = np.empty((self.num_envs, self.output_layout["flags"].stop))
        *state, iconst, fconst = self.evaluation_inputs()
        args = (*state, self._all_active if active is None else active, iconst, fconst, obs, out,
                self.episode_metrics.sums)
        return obs, out, args

    def _count_metric_steps(self, active: np.ndarray | None) -> None:
        if active is None:
            self.episode_metrics.steps += 1
        else:
            self.episode_metrics.steps += active

    def _run_kernel(self, active: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        obs, out, args = self._kernel_buffers(active)
        if self.num_envs >= PARALLEL_KERNEL_MIN_ENVS and self.physics.num_threads > 1:
            evaluate_batch_parallel(*args, self.physics.num_threads)
        else:
            evaluate_batch(*args)
        self._count_metric_steps(active)
        return obs, out

    def feedforward_action(self) -> np.ndarray:
        """(B, 29) action whose PD target is the next reference frame's joint angles (the baseline)."""
        rows = self.bank.table[np.minimum(self.row_start + self.frame + 1, self.last_row)]
        q_ref = rows[:, REF_COLUMNS["joint_pos"]]
        return np.clip((q_ref - self.default_joint_pos) / self.action_scale, -self.action_bound, self.action_bound)

    # ------------------------------------------------------------------ episode summaries
    def worst_end_effector(self, env: int) -> tuple[str, float]:
        """The end effector farthest off its reference height in environment ``env``'s present state, with its
        error [m], as the ``end_effector_height`` failure reads them (which body ended an episode on it)."""
        body_pos = self.physics.buffer[env][self.state_index.body_pos]
        ref = self.bank.table[min(self.row_start[env] + self.frame[env], self.last_row[env])]
        return term_terms.worst_end_effector(body_pos, ref)

    def episode_summary(self, env: int, success: bool) -> dict[str, float | int | bool]:
        means = self.episode_metrics.means()
        summary: dict[str, float | int | bool] = {
            "clip": int(self.clip[env]), "start_bin": int(self.start_bin[env]),
            "start_frame": int(self.start_frame[env]), "length": int(self.step_count[env]), "success": bool(success),
        }
        summary.update({name: float(means[name][env]) for name in METRIC_NAMES})
        return summary

    def close(self) -> None:
        self.physics.close()
