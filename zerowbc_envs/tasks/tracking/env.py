"""``ZeroWBC/G1InteractiveTracking-v0``: a simulated Unitree G1 tracks reference motions and interaction targets."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import StepResult, TrackingCore, termination_names
from zerowbc_envs.tasks.tracking.kernel import FLAG_NAMES, METRIC_COLUMNS
from zerowbc_envs.tasks.tracking.observations import TARGET_LAYOUT
from zerowbc_envs.tasks.tracking.rendering import HumanViewer, OffscreenRenderer, has_display
from zerowbc_envs.tasks.tracking.rewards import INTER_IN_TRACKED

RESET_OPTIONS: tuple[str, ...] = ("clip", "start_frame")


def observation_space(core: TrackingCore) -> gym.spaces.Dict:
    return gym.spaces.Dict({
        "policy": gym.spaces.Box(-np.inf, np.inf, (core.policy_dim,), np.float32),
        "critic": gym.spaces.Box(-np.inf, np.inf, (core.critic_dim,), np.float32),
    })


def action_space(core: TrackingCore) -> gym.spaces.Box:
    bound = core.action_bound.astype(np.float32)
    return gym.spaces.Box(-bound, bound, dtype=np.float32)


def observation_structure(core: TrackingCore) -> dict[str, dict[str, slice]]:
    """Every named slice of the observation groups, and of one 98-d per-frame target."""
    return {"policy": dict(core.policy_layout), "critic": dict(core.critic_layout), "target": dict(TARGET_LAYOUT)}


def episode_info(core: TrackingCore, env: int, done: bool, success: bool, termination: str) -> dict[str, Any]:
    """``info["motion_episode"]``: the episode so far (clip, start, length, success, mean metrics); ``done``
    marks the step that ended it, and ``termination`` then names why ("" before)."""
    return {"done": done, **core.episode_summary(env, success=success), "termination": termination}


def step_info(core: TrackingCore, result: StepResult, env: int) -> dict[str, Any]:
    """The per-step info of one environment (plain Python numbers)."""
    terms = result.terms[env].tolist()
    metrics = result.metric_values[env].tolist()
    flags = (result.flags[env] > 0).tolist()
    terminated = bool(result.terminated[env])
    return {
        "clip": int(core.clip[env]),
        "clip_name": core.bank.names[core.clip[env]],
        "frame": int(core.frame[env]),
        "reward_terms": {name: terms[i] for name, i in result.term_columns.items()},
        "metrics": dict(zip(METRIC_COLUMNS, metrics)),
        "termination": dict(zip(FLAG_NAMES[2:], flags[2:])),
        "motion_episode": episode_info(core, env, terminated or bool(result.truncated[env]), not terminated,
                                       str(termination_names(result)[env])),
    }


def flatten_info(info: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``info`` with nested dicts joined into dotted keys and text values left out (the ``flat`` format)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_info(value, f"{name}."))
        elif not isinstance(value, str):
            out[name] = value
    return out


def reset_info(core: TrackingCore, env: int) -> dict[str, Any]:
    """The info of a reset: the keys and types of a step's info, so that vectorized infos stack from step
    to step (TorchRL, and next-step autoreset, which returns this on the reset step), with no step's values:
    zero reward terms and metrics, no termination flag, and the new episode (length 0, not done)."""
    return {
        "clip": int(core.clip[env]),
        "clip_name": core.bank.names[core.clip[env]],
        "frame": int(core.frame[env]),
        "reward_terms": dict.fromkeys(core.active_term_columns, 0.0),
        "metrics": dict.fromkeys(METRIC_COLUMNS, 0.0),
        "termination": dict.fromkeys(FLAG_NAMES[2:], False),
        "motion_episode": episode_info(core, env, False, True, ""),
    }


class G1InteractiveTrackingEnv(gym.Env):
    """Whole-body interactive motion tracking on a simulated Unitree G1 (29 DoF) in MuJoCo.

    ## Action Space
    ``Box(-b, b, (29,))``: joint-position offsets in Unitree's joint order; the PD target is
    ``q* = q_default + scale * a`` with ``scale = 0.25 tau_max / kp`` per joint. The bound ``b``
    covers each joint's range. NaN or infinite actions raise ``ValueError``; others are clipped.

    ## Observation Space
    ``Dict(policy=Box(880), critic=Box(1149))``. ``policy`` is the actor's input: the 784-d motion
    command (current, +1/+2 and +5..+25 frame targets of 98 dims each) and 96-d proprioception.
    ``critic`` appends privileged terms. :attr:`observation_structure` names every slice.

    ## Rewards
    ``sum_i w_i * term_i * dt`` over the paper's task table (wrist/foot interaction position and
    velocity, root position, root angular velocity, reference joint position and velocity;
    world-frame interaction terms) and regularization table (action rate, joint limits, undesired
    contacts; a scene's task contacts, such as the pelvis on a seat or the forearms on a box, are not
    undesired: ``config.scene.allowed_contacts``). Raw terms are in ``info["reward_terms"]``;
    weights in ``config.rewards``.

    ## Starting State
    A clip and start frame drawn from the sampling weights (uniform by default; see
    :meth:`set_sampling_weights`), the robot placed on the reference with small noise. When the
    clip names a scene (``MotionClip.scene``), its props stand where the scene puts them (static
    ones fixed, boxes and balls free bodies at rest); the model holds a fixed pool of props sized
    from the motion library (``config.scene``), and props a clip does not use are parked far away
    (:mod:`zerowbc_envs.tasks.tracking.scenes`). Clips without scenes track on the empty floor.

    ## Episode End
    Terminated when the pelvis height error exceeds 0.25 m, the pelvis tilt differs by more than
    0.8 in projected gravity, or a wrist/ankle height error exceeds 0.25 m. Truncated at the clip's
    last frame or after ``episode_length_s``. ``info["motion_episode"]`` holds the episode's clip,
    start, length, success flag and mean MPJPE, MPJAE, MPJVE, MPIPE and MPIVE; it is in every info
    (reset included, so that vectorized infos stack) and ``info["motion_episode"]["done"]`` marks the
    step that ended the episode, whose ``termination`` names why.

    ## Arguments
    ``config``: :class:`~zerowbc_envs.tasks.tracking.config.TrackingEnvConfig`; ``motions``: a
    MotionLibrary or list of MotionClip overriding ``config.motions``; ``render_mode``:
    ``"rgb_array"`` or ``"human"`` (a MuJoCo viewer window; on a machine without a display it warns once
    and shows nothing). ``reset(options={"clip": name_or_index, "start_frame": f})`` starts a chosen
    clip. :attr:`model` and :attr:`data` are the ``MjModel`` and ``MjData`` of the simulated world.

    ## Version History
    v0: initial release; clips' scenes put props into the physics (the empty-floor task is unchanged);
    every info (reset included) has the same keys, ``motion_episode`` with its ``done`` flag;
    :meth:`replace_reference` swaps the tracked clip mid-episode (closed-loop replanning).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(self, config: TrackingEnvConfig | None = None, motions=None, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config = config or TrackingEnvConfig()
        self.render_mode = render_mode
        self.core = TrackingCore(self.config, 1, motions)
        self.observation_space = observation_space(self.core)
        self.action_space = action_space(self.core)
        self.observation_structure = observation_structure(self.core)
        self._offscreen: OffscreenRenderer | None = None
        self._viewer: HumanViewer | None = None
        self._headless_warned = False
        self._needs_reset = True

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        core = self.core
        start = self._forced_start(options) if options else None
        core.reset_envs(np.array([0]), [self.np_random], start)
        self._needs_reset = False
        obs = core.observe(rngs=[self.np_random])
        return self._single(obs), self._format(reset_info(core, 0))

    def step(self, action):
        if self._needs_reset:
            raise gym.error.ResetNeeded("the episode has ended (terminated or truncated); call reset() before step()")
        core = self.core
        result = core.step(np.asarray(action, dtype=np.float64).reshape(1, -1), rngs=[self.np_random])
        terminated, truncated = bool(result.terminated[0]), bool(result.truncated[0])
        info = step_info(core, result, 0)
        if terminated or truncated:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return self._single(result.observation), float(result.reward[0]), terminated, truncated, self._format(info)

    def _format(self, info: dict[str, Any]) -> dict[str, Any]:
        return flatten_info(info) if self.config.info_format == "flat" else info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        if self.render_mode == "human":
            if self._viewer is None:
                if not has_display():
                    # GLFW would abort the process; warn once and show nothing, so that headless checks
                    # (gymnasium's check_env builds every declared render mode) and scripts still run.
                    if not self._headless_warned:
                        gym.logger.warn("render_mode='human' needs a display (DISPLAY or WAYLAND_DISPLAY is "
                                        "unset): nothing is shown; use render_mode='rgb_array' on headless machines")
                        self._headless_warned = True
                    return None
                self._viewer = HumanViewer(self.model, self.data)
            self._viewer.render(self._target_markers())
            return None
        return self.render_camera(self.config.render_camera, markers=True)

    def render_camera(self, camera: str = "chest_camera", markers: bool = False,
                      segmentation: bool = False) -> np.ndarray:
        """An RGB image (H, W, 3) from a camera of the model, e.g. the egocentric ``chest_camera``; with
        ``segmentation``, (H, W, 2) int32 object ids and types instead (MuJoCo's segmentation render),
        e.g. to check which props the robot sees."""
        if self._offscreen is None:
            height, width = self.config.render_size
            self._offscreen = OffscreenRenderer(self.core.physics.models[0], height, width)
        return self._offscreen.render(self.core.physics.datas[0], camera,
                                      self._target_markers() if markers else None, segmentation=segmentation)

    def _target_markers(self) -> np.ndarray:
        core = self.core
        return core.bank.frames(core.bank.global_index(core.clip, core.frame)).inter_pos_w[0]

    def close(self):
        for renderer in (self._offscreen, self._viewer):
            if renderer is not None:
                renderer.close()
        self._offscreen = self._viewer = None
        self.core.close()

    @property
    def model(self) -> mujoco.MjModel:
        """The ``MjModel`` of the simulated world (as Gymnasium's MuJoCo envs expose it); with a scene, this
        environment's own copy, whose props are resized at reset."""
        return self.core.physics.models[0]

    @property
    def data(self) -> mujoco.MjData:
        """The ``MjData`` of the simulated world: the state after the last reset or step."""
        return self.core.physics.datas[0]

    # ------------------------------------------------------------------ task API
    def set_sampling_weights(self, weights: np.ndarray) -> None:
        """Reset-sampling weights per clip (n_clips,) or per clip and start-time bin (n_clips, n_bins)."""
        self.core.set_sampling_weights(weights)

    def replace_reference(self, clip, frame: int = 0) -> dict[str, np.ndarray]:
        """Track ``clip`` (a MotionClip naming the same props) from its ``frame`` on, without resetting the
        physics: for replanning mid-episode (:meth:`TrackingCore.replace_reference`). Returns the
        observation of the current state against the new reference, for the next action."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("the episode has ended (terminated or truncated); call reset() first")
        self.core.replace_reference(clip, frame)
        return self._single(self.core.observe(rngs=[self.np_random]))

    def reference_action(self) -> np.ndarray:
        """The reference-feedforward baseline's action: PD-track the next reference frame's joint angles."""
        return self.core.feedforward_action()[0].astype(np.float32)

    @property
    def clip_names(self) -> tuple[str, ...]:
        return self.core.bank.names

    @property
    def interaction_body_indices(self) -> np.ndarray:
        return INTER_IN_TRACKED

    def _forced_start(self, options: dict) -> tuple[int, int] | None:
        if not isinstance(options, dict):
            raise TypeError(f"reset options must be a dict, got {type(options).__name__}")
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; known: {list(RESET_OPTIONS)}")
        if not options:
            return None
        core = self.core
        clip = options.get("clip", 0)
        start = options.get("start_frame", 0)
        if isinstance(clip, bool) or not isinstance(clip, str | int | np.integer):
            raise TypeError(f"reset option 'clip' must be a clip name or an index, got {clip!r}")
        if isinstance(start, bool) or not isinstance(start, int | np.integer):
            raise TypeError(f"reset option 'start_frame' must be a frame index (int), got {start!r}")
        if isinstance(clip, str):
            if clip not in core.bank.names:
                raise ValueError(f"unknown clip {clip!r}; available: {list(core.bank.names)}")
            clip = core.bank.names.index(clip)
        if not 0 <= int(clip) < core.bank.num_clips:
            raise ValueError(f"clip index {clip} out of range [0, {core.bank.num_clips})")
        clip, start = int(clip), int(start)
        if not 0 <= start < core.bank.lengths[clip]:
            raise ValueError(f"start_frame {start} outside clip {core.bank.names[clip]!r} "
                             f"(0..{core.bank.lengths[clip] - 1})")
        return int(clip), start

    @staticmethod
    def _single(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {key: value[0] for key, value in obs.items()}
