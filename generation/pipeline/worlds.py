"""Where a closed-loop trial runs: the physics with a tracking policy, or an ideal tracker.

Both answer the same questions, once per control step: where the robot stands (pelvis x, y, yaw
in the trial's start frame), where the props are, which reference frame is tracked; and both take
a new reference (:meth:`replace`), a prop's move, and a step.

- :class:`PhysicalWorld`: :class:`~zerowbc_envs.tasks.tracking.env.G1InteractiveTrackingEnv` with
  the trial's props, the training terminations off (as :func:`generation.pipeline.trial.track`),
  recorded each control step for the physical judge. The robot's and the props' poses come from
  the physics, so a kicked ball or a carried box is seen where it went.
- :class:`KinematicWorld`: the robot is exactly on the reference (an ideal tracker) and the props
  stay where they are put: the closed loop's planning alone, judged kinematically.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import mujoco
import numpy as np

from generation.data.scene import Pose2D
from generation.pipeline.dynamic import Displacement, moved_scene, shift_before
from generation.pipeline.trial import PipelineConfig, Policy, TrackedTrial, _frame, trial_env_config
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.robots import g1
from zerowbc_envs.scene.layout import SceneSpec
from zerowbc_envs.scene.pool import pool_body_name
from zerowbc_envs.tasks.interaction.record import TrialRecorder
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv
from zerowbc_envs.tasks.tracking.rendering import OffscreenRenderer
from zerowbc_envs.utils import rotations as rot


class KinematicWorld:
    """An ideal tracker on ``clip``: the robot's pose is the reference's at the current frame."""

    def __init__(self, clip: MotionClip) -> None:
        if clip.scene is None:
            raise ValueError("the clip names no scene props")
        self.reference, self.frame, self.steps = clip, 0, 0
        self.scene: SceneSpec = clip.scene
        self.dt = 1.0 / clip.fps

    def pose(self) -> Pose2D:
        x, y, _ = self.reference.root_pos[self.frame]
        return Pose2D(float(x), float(y), float(rot.yaw_of(self.reference.root_quat[self.frame])))

    def props(self) -> SceneSpec:
        return self.scene

    def replace(self, clip: MotionClip, frame: int) -> None:
        self.reference, self.frame = clip, frame

    def move(self, move: Displacement) -> None:
        self.scene = moved_scene(self.scene, move)

    def step(self) -> bool:
        """Advance one control step; True when the reference has ended."""
        self.frame = min(self.frame + 1, self.reference.num_frames - 1)
        self.steps += 1
        return self.frame >= self.reference.num_frames - 1

    def close(self) -> None:
        pass


class PhysicalWorld:
    """``policy`` tracking ``clip`` in the physics with the clip's props; ``target``: the task prop's index.

    ``episode_s`` bounds the episode (the references that replace ``clip`` may run longer than it).
    """

    def __init__(self, clip: MotionClip, policy: Policy, config: PipelineConfig, target: int, seed: int,
                 episode_s: float, variant: str = "ours", video: bool = False, inset: Callable | None = None) -> None:
        if clip.scene is None or not clip.scene.props:
            raise ValueError("the clip names no scene props to interact with")
        env_config = dataclasses.replace(trial_env_config(clip, config, variant), episode_length_s=episode_s)
        self.env = env = G1InteractiveTrackingEnv(env_config, motions=[clip], render_mode="rgb_array" if video else None)
        self.policy, self.inset, self.steps, self.moved_at = policy, inset, 0, None
        self.dt = env.config.control_dt
        self.obs, _ = env.reset(seed=seed, options={"clip": 0, "start_frame": 0})
        core = env.core
        self.model, self.data = core.physics.models[0], core.physics.datas[0]
        slots = core.scenes.pool.assign(clip.scene)
        self.slots = [core.scenes.layout.slots[s] for s in slots]
        self.bodies = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, pool_body_name(*core.scenes.pool.slots[s]))
                       for s in slots]
        self.pelvis = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
        self.scene = clip.scene
        self.recorder = TrialRecorder(self.model, self.bodies[target], self.bodies)
        self.recorder.record(self.data)
        self.renderer = OffscreenRenderer(self.model, *config.render_size) if video else None
        self.frames = [self._draw()] if video else []

    @property
    def reference(self) -> MotionClip:
        return self.env.core.clips[0]

    @property
    def frame(self) -> int:
        return int(self.env.core.frame[0])

    def pose(self) -> Pose2D:
        x, y, _ = self.data.xpos[self.pelvis]
        return Pose2D(float(x), float(y), float(rot.yaw_of(self.data.xquat[self.pelvis])))

    def props(self) -> SceneSpec:
        """The scene with every prop where the physics has it now (projected to the floor: x, y, yaw)."""
        props = tuple(dataclasses.replace(p, x=float(self.data.xpos[b, 0]), y=float(self.data.xpos[b, 1]),
                                          yaw=float(rot.yaw_of(self.data.xquat[b])))
                      for p, b in zip(self.scene.props, self.bodies, strict=True))
        return dataclasses.replace(self.scene, props=props)

    def replace(self, clip: MotionClip, frame: int) -> None:
        self.obs = self.env.replace_reference(clip, frame)

    def move(self, move: Displacement) -> None:
        """Displace a prop in the physics: a mocap body's position, or a free body's joint (at rest)."""
        slot, delta = self.slots[move.index], np.asarray(move.delta)
        if slot.mocap >= 0:
            self.data.mocap_pos[slot.mocap, :2] += delta
        else:
            self.data.qpos[slot.qpos:slot.qpos + 2] += delta
            self.data.qvel[slot.dof:slot.dof + 6] = 0.0
        self.env.core.physics.refresh(0)
        self.moved_at = (len(self.recorder), move)

    def step(self) -> bool:
        """One control step of the policy, recorded; True when the episode has ended."""
        self.obs, _, terminated, truncated, _ = self.env.step(self.policy(self.env, self.obs))
        self.steps += 1
        self.recorder.record(self.data)
        if self.renderer is not None:
            self.frames.append(self._draw())
        return terminated or truncated

    def tracked(self) -> TrackedTrial:
        """The recorded tracks; before a move, the prop's samples shifted to where it went (see dynamic)."""
        props = self.recorder.prop_track()
        if self.moved_at is not None:
            props = shift_before(props, *self.moved_at)
        return TrackedTrial(self.recorder.body_track(), props, self.steps, self.frames)

    def _draw(self) -> np.ndarray:
        return _frame(self.env, self.renderer, None, self.steps, self.inset)

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
        self.env.close()
