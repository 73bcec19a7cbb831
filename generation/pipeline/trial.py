"""Generation then tracking, for one trial: image + instruction -> human motion -> G1 clip -> physics -> verdict.

Stages (each timed):

1. **generate**: the generator's motion tokens from the first egocentric image and the instruction
   (or from one of them, for the modality ablation), decoded by the VQ-VAE into an SMPL motion that
   starts at the robot's pose (the origin, facing +x);
2. **retarget**: to the G1 with the pelvis translation unscaled (``root_horizontal_scale`` 1.0):
   in a scene the human's world positions are the task, and the default leg-ratio scaling (0.80)
   would stop the robot 20 % short of the sofa. The clip then names the trial's props, and its last
   pose is held for ``hold_s`` (the sit must last 2 s; a box must come to rest);
3. **track**: the tracking policy in the env with the props in the physics and the training
   terminations off (a trial ends at the clip's end; falls are judged from the robot's state, as a
   person would judge them), recording the robot and the props each control step;
4. **judge**: the reference kinematically, and the physical trial
   (:mod:`zerowbc_envs.tasks.interaction.success`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from generation.pipeline.tasks import Trial
from generation.retarget.ik import Retargeter
from generation.retarget.mapping import RetargetConfig
from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion, forward_kinematics
from generation.vlm.modality import ablate, check_modality
from zerowbc_envs.motion.clip import MotionClip, hold_last_frame
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.scene.pool import pool_body_name
from zerowbc_envs.tasks.interaction.record import TrialRecorder, clip_body_track
from zerowbc_envs.tasks.interaction.success import BodyTrack, PropTrack, Verdict, judge_kinematic, judge_physical
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TerminationConfig, TrackingEnvConfig, ablation
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv
from zerowbc_envs.tasks.tracking.rendering import OffscreenRenderer

Policy = Callable[[Any, dict], np.ndarray]  # (env, observation) -> action, as agents.policies


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of a trial run.

    modality: what the generator sees ('image_text', or 'text'/'image' only, the paper's ablation);
    max_tokens: cap on generated motion tokens (None: the generator's own limit; 4 frames each at 30 fps);
    hold_s: the clip's last pose is held this long; reset_noise_scale: the robot's start perturbation
    (0: on the reference); root_horizontal_scale: the retargeting's pelvis translation factor;
    render_size: (height, width) of the video frames.
    """

    modality: str = "image_text"
    max_tokens: int | None = None
    hold_s: float = 2.5
    reset_noise_scale: float = 0.0
    root_horizontal_scale: float = 1.0
    render_size: tuple[int, int] = (360, 480)

    def __post_init__(self) -> None:
        check_modality(self.modality)
        if self.max_tokens is not None and not (isinstance(self.max_tokens, int) and 1 <= self.max_tokens <= 1000):
            raise ValueError(f"max_tokens must be an integer in 1..1000 or None, got {self.max_tokens!r}")
        if not (np.isfinite(self.hold_s) and 0 <= self.hold_s <= 30):
            raise ValueError(f"hold_s must be in [0, 30] s, got {self.hold_s}")
        if not (np.isfinite(self.reset_noise_scale) and 0 <= self.reset_noise_scale <= 10):
            raise ValueError(f"reset_noise_scale must be in [0, 10], got {self.reset_noise_scale}")
        if not (np.isfinite(self.root_horizontal_scale) and 0.5 <= self.root_horizontal_scale <= 1.5):
            raise ValueError(f"root_horizontal_scale must be in [0.5, 1.5], got {self.root_horizontal_scale}")


@dataclass
class Generated:
    motion: SMPLMotion
    tokens: list[int]
    seconds: dict[str, float]


@dataclass
class TrackedTrial:
    """What the physics did: the robot's and props' tracks, the steps, and the video frames if asked."""

    body: BodyTrack
    props: PropTrack
    steps: int
    frames: list[np.ndarray] = field(default_factory=list)


@dataclass
class TrialResult:
    trial: Trial
    generated: Generated
    clip: MotionClip
    kinematic: Verdict
    physical: Verdict | None
    tracked: TrackedTrial | None
    seconds: dict[str, float]

    def summary(self) -> dict:
        return {"task": self.trial.task, "seed": self.trial.seed, "instruction": self.trial.instruction,
                "tokens": len(self.generated.tokens), "motion_s": round(self.generated.motion.num_frames / 30.0, 2),
                "kinematic": self.kinematic.to_dict(),
                "physical": None if self.physical is None else self.physical.to_dict(),
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()}}


GenerateFn = Callable[[np.ndarray | None, str, int | None], Generated]  # (image, instruction, max_tokens)


def local_generation(generator) -> GenerateFn:
    """Generation in this process, with a generator of either kind (:func:`generation.vlm.loading.load_generator`)."""
    return lambda image, instruction, max_tokens: generate(generator, image, instruction, max_tokens)


def generate(generator, image: np.ndarray | None, instruction: str, max_tokens: int | None = None) -> Generated:
    """The generator's motion tokens for one view (or None) and instruction, decoded to an SMPL motion."""
    t0 = time.perf_counter()
    answer = generator.generate_tokens(image, instruction, max_tokens=max_tokens)
    t1 = time.perf_counter()
    if len(answer.codes) == 0:
        raise RuntimeError("the generator answered without motion tokens")
    motion = generator.decode_codes(answer.codes, text=instruction)
    t2 = time.perf_counter()
    return Generated(motion, [int(c) for c in answer.codes], {"generation": t1 - t0, "decoding": t2 - t1})


def to_clip(motion: SMPLMotion, scene: SceneSpec | None, config: PipelineConfig,
            retargeter: Retargeter | None = None) -> MotionClip:
    """The G1 clip of a start-frame motion, naming ``scene``'s props, its last pose held."""
    retargeter = retargeter or scene_retargeter(config)
    clip = retargeter.retarget(motion).clip
    clip = dataclasses.replace(clip, scene=scene, name=motion.name or "generated", text=motion.text)
    return hold_last_frame(clip, config.hold_s)


def scene_retargeter(config: PipelineConfig) -> Retargeter:
    return Retargeter(RetargetConfig(root_horizontal_scale=config.root_horizontal_scale))


def trial_env_config(clip: MotionClip, config: PipelineConfig, variant: str = "ours") -> TrackingEnvConfig:
    """The env for executing a trial: the policy's variant, no training terminations, no pushes."""
    base = TrackingEnvConfig(reset_noise=ResetNoiseConfig(scale=config.reset_noise_scale),
                             terminations=TerminationConfig(enabled=False),
                             episode_length_s=clip.duration + 1.0, render_size=config.render_size)
    return ablation(variant, base)


def human_bones(motion: SMPLMotion, frames: int, fps: float) -> np.ndarray:
    """The SMPL skeleton's bones (frames, 21, 2, 3) resampled to the control rate (last pose held)."""
    joints, _ = forward_kinematics(motion)
    index = np.minimum(np.round(np.arange(frames) / fps * motion.fps).astype(int), motion.num_frames - 1)
    joints = joints[index]
    children = np.arange(1, skeleton.NUM_POSED_JOINTS)
    return np.stack((joints[:, skeleton.PARENTS[children]], joints[:, children]), axis=2)


def track(clip: MotionClip, policy: Policy, config: PipelineConfig, target: int, seed: int = 0, variant: str = "ours",
          video: bool = False, human: SMPLMotion | None = None, inset: Callable | None = None) -> TrackedTrial:
    """Execute ``clip`` (with its scene) under ``policy`` to the clip's end, recording every control step.

    ``target``: the index of the task's prop in ``clip.scene.props``; ``human``: the generated
    motion, drawn as a skeleton in the video; ``inset(frame, ego_view)``: composes the video frame.
    """
    if clip.scene is None or not clip.scene.props:
        raise ValueError("the clip names no scene props to interact with")
    env = G1InteractiveTrackingEnv(trial_env_config(clip, config, variant), motions=[clip],
                                   render_mode="rgb_array" if video else None)
    try:
        obs, _ = env.reset(seed=seed, options={"clip": 0, "start_frame": 0})
        core = env.core
        model, data = core.physics.models[0], core.physics.datas[0]
        slots = core.scenes.pool.assign(clip.scene)
        bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, pool_body_name(*core.scenes.pool.slots[s]))
                  for s in slots]
        recorder = TrialRecorder(model, bodies[target], bodies)
        recorder.record(data)
        bones = human_bones(human, clip.num_frames + 1, clip.fps) if (video and human is not None) else None
        if video:
            height, width = config.render_size
            renderer = OffscreenRenderer(model, height, width)
            draw = lambda step: _frame(env, renderer, bones, step, inset)  # noqa: E731
        frames = [draw(0)] if video else []
        steps = 0
        while True:
            obs, _, terminated, truncated, _ = env.step(policy(env, obs))
            steps += 1
            recorder.record(data)
            if video:
                frames.append(draw(steps))
            if terminated or truncated:
                break
        if video:
            renderer.close()
        return TrackedTrial(recorder.body_track(), recorder.prop_track(), steps, frames)
    finally:
        env.close()


def _frame(env: G1InteractiveTrackingEnv, renderer: OffscreenRenderer, bones: np.ndarray | None, step: int,
           inset: Callable | None) -> np.ndarray:
    """The tracking camera with the interaction targets (green) and the generated human (orange)."""
    core = env.core
    targets = core.bank.frames(core.bank.global_index(core.clip, core.frame)).inter_pos_w[0]
    image = renderer.render(core.physics.datas[0], env.config.render_camera, targets,
                            segments=None if bones is None else bones[min(step, len(bones) - 1)])
    return image if inset is None else inset(image, env.render_camera("chest_camera"))


def run_trial(trial: Trial, image: np.ndarray, generate_fn: GenerateFn, policy: Policy | None,
              config: PipelineConfig | None = None, retargeter: Retargeter | None = None, variant: str = "ours",
              video: bool = False, inset: Callable | None = None) -> TrialResult:
    """Generate, retarget, judge the reference, and (with a policy) track and judge the physical trial.

    ``generate_fn``: :func:`local_generation` of a generator, or a client of the generation server.
    """
    config = config or PipelineConfig()
    seen_image, seen_text = ablate(image, trial.instruction, config.modality)
    generated = generate_fn(seen_image, seen_text, config.max_tokens)
    generated.motion.text = trial.instruction
    t0 = time.perf_counter()
    clip = to_clip(generated.motion, trial.staged.spec, config, retargeter)
    seconds = {**generated.seconds, "retargeting": time.perf_counter() - t0}
    kinematic = judge_kinematic(trial.goal, clip_body_track(clip))
    physical = tracked = None
    if policy is not None:
        t1 = time.perf_counter()
        tracked = track(clip, policy, config, trial.staged.index("target"), seed=trial.seed, variant=variant, video=video,
                        human=generated.motion, inset=inset)
        seconds["tracking"] = time.perf_counter() - t1
        physical = judge_physical(trial.goal, tracked.body, tracked.props)
    return TrialResult(trial, generated, clip, kinematic, physical, tracked, seconds)
