"""A small library of G1 reference motions generated in code, so the env and the tests work out of the box.

=============  ==========  ===========================================================
clip           difficulty  motion
=============  ==========  ===========================================================
stand          1           quiet standing, pelvis sways by about a centimetre
arm_raise      1           both arms raised forward and overhead, then lowered
wave_left      1           left arm raised to the side, forearm up, waving
wave_right     1           the mirror image of ``wave_left``
squat          2           one slow squat, knees to about 1.2 rad, feet flat
step_in_place  2           eight alternating foot lifts of 7 cm, weight shifting
walk_slow      3           forward walk, 0.4 m/s cruise, 0.24 m steps, 1.9 m in 5.4 s
=============  ==========  ===========================================================

Every clip is at 50 fps, starts and ends in the default pose
(:func:`g1_data.default_joint_pos`, pelvis at :func:`standing_root_height`) and at
rest. Upper-body joints are set directly from smooth (minimum-jerk) joint
profiles. Legs come from differential IK with ``mink``: the pelvis pose is
prescribed exactly (the floating base is frozen in the QP), and each foot
(``*_ankle_roll_link``) follows a target that keeps the default pose's flat
orientation; a stance foot's target does not move, so it neither slides nor
leaves the floor. A swing foot lifts first, travels on a minimum-jerk path and
comes down vertically.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import mink
import mujoco
import numpy as np

from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.motion.kinematics import body_ids, clip_from_joint_angles, default_model
from zerowbc_envs.robots.g1 import FOOT_BODIES, G1Indices, standing_root_height
from zerowbc_envs.robots.g1_data import JOINT_NAMES, JOINTS, default_joint_pos

FPS = 50.0
SOURCE = "zerowbc builtin"
LEG_JOINTS: tuple[str, ...] = tuple(name for name in JOINT_NAMES if "hip" in name or "knee" in name or "ankle" in name)
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])

# Differential IK: a full Gauss-Newton step per iteration (dt = 1, unit gains), warm
# started from the previous frame; a tiny posture cost only matters near singularities.
_IK_SOLVER = "daqp"
_IK_MAX_ITERATIONS = 20
_IK_TOLERANCE = 1e-7  # norm of the 6-d foot pose error (m, rad)
_IK_POSTURE_COST = 1e-6
_IK_DAMPING = 1e-9
# Foot targets reached worse than this mean an unreachable design, not a numerical detail.
_IK_ACCEPT = 1e-4


@dataclass(frozen=True)
class _Rig:
    """The G1 with name-resolved indices and its default standing pose."""

    model: mujoco.MjModel
    indices: G1Indices
    default_q: np.ndarray  # (29,)
    root_height: float  # pelvis height of the default pose with the feet on the floor
    foot_pos: np.ndarray  # (2, 3) ankle_roll_link origins in the default pose (left, right)
    foot_quat: np.ndarray  # (2, 4)

    def joint(self, name: str) -> int:
        return JOINT_NAMES.index(name)


@functools.lru_cache(maxsize=1)
def _rig() -> _Rig:
    model = default_model()
    indices = G1Indices.from_model(model)
    q0 = default_joint_pos()
    height = standing_root_height(model, q0)
    data = mujoco.MjData(model)
    data.qpos[indices.root_qpos] = (0.0, 0.0, height, *_IDENTITY)
    data.qpos[indices.joint_qpos] = q0
    mujoco.mj_kinematics(model, data)
    feet = body_ids(model, FOOT_BODIES)
    return _Rig(model, indices, q0, height, data.xpos[feet].copy(), data.xquat[feet].copy())


# ---------------------------------------------------------------------------- time profiles
def frame_times(duration: float) -> np.ndarray:
    return np.arange(int(round(duration * FPS)) + 1) / FPS


def smoothstep(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk 0 -> 1 on s in [0, 1] (zero velocity and acceleration at both ends)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def ramp(t: np.ndarray, start: float, end: float) -> np.ndarray:
    return smoothstep((np.asarray(t, dtype=float) - start) / (end - start))


def ramp_integral(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """Closed-form integral of :func:`ramp` from -inf to t (for positions under a velocity ramp)."""
    span = end - start
    s = (np.asarray(t, dtype=float) - start) / span
    inside = np.clip(s, 0.0, 1.0)
    return span * (2.5 * inside**4 - 3.0 * inside**5 + inside**6 + np.maximum(s - 1.0, 0.0))


def hold(t: np.ndarray, rise: tuple[float, float], fall: tuple[float, float]) -> np.ndarray:
    """0 -> 1 over ``rise``, 1 until ``fall``, back to 0 over ``fall``."""
    return ramp(t, *rise) * (1.0 - ramp(t, *fall))


def lift(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """A 0 -> 1 -> 0 bump, 64 u^3 (1 - u)^3, smooth to the second derivative at both ends."""
    u = np.clip((np.asarray(t, dtype=float) - start) / (end - start), 0.0, 1.0)
    return 64.0 * u**3 * (1.0 - u) ** 3


def sway(t: np.ndarray, keys: list[tuple[float, float]]) -> np.ndarray:
    """Minimum-jerk segments through (time, value) keys; constant before the first and after the last."""
    if any(t1 <= t0 for (t0, _), (t1, _) in zip(keys[:-1], keys[1:], strict=True)):
        raise ValueError(f"sway keys must be increasing in time: {keys}")
    out = np.full(np.shape(t), float(keys[0][1]))
    for (t0, v0), (t1, v1) in zip(keys[:-1], keys[1:], strict=True):
        out = out + (v1 - v0) * ramp(t, t0, t1)
    return out


# ---------------------------------------------------------------------------- postures
def pose(rig: _Rig, t: np.ndarray, offsets: Mapping[str, np.ndarray | float]) -> np.ndarray:
    """(T, 29) default pose plus per-joint offsets (by joint name)."""
    q = np.tile(rig.default_q, (len(t), 1))
    for name, offset in offsets.items():
        q[:, rig.joint(name)] += offset
    return q


def mirror(offsets: Mapping[str, np.ndarray | float]) -> dict[str, np.ndarray | float]:
    """Left-side joint offsets as the right side's: roll (x) and yaw (z) joints change sign."""
    out: dict[str, np.ndarray | float] = {}
    for name, offset in offsets.items():
        twin = name.replace("left_", "right_", 1)
        out[twin] = offset if JOINTS[twin].axis[1] != 0 else -np.asarray(offset)
    return out


def arm_offsets(rig: _Rig, target: Mapping[str, float], weight: np.ndarray) -> dict[str, np.ndarray]:
    """Offsets that blend the left arm from the default pose to ``target`` angles by ``weight`` (T,)."""
    return {f"left_{joint}_joint": weight * (angle - rig.default_q[rig.joint(f"left_{joint}_joint")])
            for joint, angle in target.items()}


# ---------------------------------------------------------------------------- leg IK
@dataclass(frozen=True)
class LegTargets:
    """World-frame targets over T frames: pelvis pose and foot (ankle_roll_link) positions."""

    pelvis_pos: np.ndarray  # (T, 3)
    pelvis_quat: np.ndarray  # (T, 4)
    foot_pos: np.ndarray  # (T, 2, 3) left, right; orientations stay the default pose's


def solve_legs(rig: _Rig, targets: LegTargets, joint_pos: np.ndarray) -> np.ndarray:
    """``joint_pos`` (T, 29) with the 12 leg joints replaced by IK solutions that reach the foot targets.

    Only the leg joints are free in the QP: the floating base sits exactly on the
    pelvis target and the upper body on ``joint_pos``; both are frozen. Each frame
    starts from the previous solution, so a few Gauss-Newton steps suffice.
    """
    model, idx = rig.model, rig.indices
    legs = np.array([rig.joint(name) for name in LEG_JOINTS])
    upper = np.setdiff1d(np.arange(len(JOINT_NAMES)), legs)
    frozen = sorted(set(range(model.nv)) - set(idx.joint_qvel[legs].tolist()))
    feet = [mink.FrameTask(name, "body", position_cost=1.0, orientation_cost=1.0) for name in FOOT_BODIES]
    posture = mink.PostureTask(model, cost=_IK_POSTURE_COST)
    limits = [mink.ConfigurationLimit(model)]
    constraints = [mink.DofFreezingTask(model, dof_indices=frozen)]

    q = np.zeros(model.nq)
    q[idx.joint_qpos] = rig.default_q
    q[idx.root_qpos] = (0.0, 0.0, rig.root_height, *_IDENTITY)
    posture.set_target(q)
    configuration = mink.Configuration(model, q)
    out = joint_pos.copy()
    for k in range(len(joint_pos)):
        q = configuration.q.copy()
        q[idx.root_qpos] = (*targets.pelvis_pos[k], *targets.pelvis_quat[k])
        q[idx.joint_qpos[upper]] = joint_pos[k, upper]
        configuration.update(q)
        for side, task in enumerate(feet):
            task.set_target(mink.SE3.from_rotation_and_translation(
                mink.SO3(rig.foot_quat[side]), targets.foot_pos[k, side]))
        error = _solve_frame(configuration, feet, posture, limits, constraints)
        if error > _IK_ACCEPT:
            raise RuntimeError(f"leg IK missed its foot targets by {error:.2e} at frame {k}: unreachable design")
        out[k, legs] = configuration.q[idx.joint_qpos[legs]]
    return out


def _solve_frame(configuration: mink.Configuration, feet: list[mink.FrameTask], posture: mink.PostureTask,
                 limits: list, constraints: list) -> float:
    error = np.inf
    for _ in range(_IK_MAX_ITERATIONS):
        velocity = mink.solve_ik(configuration, [*feet, posture], 1.0, _IK_SOLVER, damping=_IK_DAMPING,
                                 limits=limits, constraints=constraints)
        configuration.integrate_inplace(velocity, 1.0)
        error = max(float(np.linalg.norm(task.compute_error(configuration))) for task in feet)
        if error < _IK_TOLERANCE:
            break
    return error


def standing_targets(rig: _Rig, t: np.ndarray, pelvis_offset: np.ndarray,
                     pelvis_quat: np.ndarray | None = None) -> LegTargets:
    """Both feet fixed at the default stance; the pelvis moved by ``pelvis_offset`` (T, 3)."""
    pelvis = np.array([0.0, 0.0, rig.root_height]) + pelvis_offset
    quat = np.tile(_IDENTITY, (len(t), 1)) if pelvis_quat is None else pelvis_quat
    return LegTargets(pelvis, quat, np.tile(rig.foot_pos, (len(t), 1, 1)))


# ---------------------------------------------------------------------------- gait
@dataclass(frozen=True)
class Gait:
    """An alternating gait. Step k lifts a foot at ``first_liftoff + k * step_period`` for ``swing_time``.

    The pelvis accelerates to ``speed`` over ``ramp_time`` from the first lift-off and
    stops when the last step (which closes the feet side by side) is half way.
    A foot lands where the pelvis will be at the middle of that foot's stance, so the
    stance leg sweeps symmetrically under the body.
    """

    duration: float
    num_steps: int
    speed: float = 0.0  # m/s, forward (+x)
    step_period: float = 0.6  # s between successive lift-offs
    swing_time: float = 0.45  # s
    lift_height: float = 0.07  # m
    sway: float = 0.04  # m, pelvis shift towards the stance foot
    pelvis_drop: float = 0.015  # m, lower pelvis while stepping (knee margin)
    first_liftoff: float = 1.0  # s
    ramp_time: float = 1.0  # s
    first_swing: int = 1  # 0 = left foot, 1 = right foot
    travel_phase: tuple[float, float] = (0.1, 0.9)  # part of the swing that moves the foot forward

    def liftoffs(self) -> np.ndarray:
        return self.first_liftoff + self.step_period * np.arange(self.num_steps)

    def swing_foot(self, step: int) -> int:
        return (self.first_swing + step) % 2


def gait_pelvis_x(gait: Gait, t: np.ndarray) -> np.ndarray:
    stop = gait.liftoffs()[-1] + 0.5 * gait.swing_time
    start = gait.first_liftoff
    return gait.speed * (ramp_integral(t, start, start + gait.ramp_time) - ramp_integral(t, stop - gait.ramp_time, stop))


def gait_targets(rig: _Rig, gait: Gait, t: np.ndarray) -> LegTargets:
    """Pelvis and foot targets of ``gait`` at times ``t``."""
    liftoffs = gait.liftoffs()
    pelvis_x = gait_pelvis_x(gait, t)
    foot = np.tile(rig.foot_pos, (len(t), 1, 1))
    landed = rig.foot_pos[:, 0].copy()  # current x of each foot
    side = np.array([1.0, -1.0])  # +y for the left foot
    keys = [(0.0, 0.0), (gait.first_liftoff - 0.5, 0.0)]
    for step, start in enumerate(liftoffs):
        f = gait.swing_foot(step)
        end = start + gait.swing_time
        mid_stance = start + gait.step_period + 0.5 * gait.swing_time
        land = rig.foot_pos[f, 0] + float(gait_pelvis_x(gait, np.array([mid_stance]))[0])
        a, b = gait.travel_phase
        travel = ramp(t, start + a * gait.swing_time, start + b * gait.swing_time)
        moving = (t >= start) & (t <= end)
        foot[:, f, 0] = np.where(t < start, foot[:, f, 0], landed[f] + (land - landed[f]) * travel)
        foot[moving, f, 2] += gait.lift_height * lift(t[moving], start, end)
        landed[f] = land
        keys.append((start + 0.5 * gait.swing_time, gait.sway * side[1 - f]))
    settle = liftoffs[-1] + gait.swing_time + 0.4
    keys.append((min(settle, gait.duration), 0.0))
    if abs(landed[0] - landed[1] - (rig.foot_pos[0, 0] - rig.foot_pos[1, 0])) > 1e-6:
        raise ValueError(f"gait {gait} does not end with the feet side by side: {landed}")
    drop = gait.pelvis_drop * hold(t, (0.2, gait.first_liftoff), (liftoffs[-1] + gait.swing_time, settle))
    pelvis = np.stack((pelvis_x, sway(t, keys), rig.root_height - drop), axis=-1)
    return LegTargets(pelvis, np.tile(_IDENTITY, (len(t), 1)), foot)


# ---------------------------------------------------------------------------- the clips
def _clip(name: str, text: str, difficulty: int, joint_pos: np.ndarray, root_pos: np.ndarray,
          root_quat: np.ndarray) -> MotionClip:
    return clip_from_joint_angles(FPS, joint_pos, root_pos, root_quat, name=name, text=text,
                                  source=SOURCE, difficulty=difficulty)


def _standing_clip(rig: _Rig, name: str, text: str, difficulty: int, joint_pos: np.ndarray) -> MotionClip:
    t = len(joint_pos)
    return _clip(name, text, difficulty, joint_pos, np.tile([0.0, 0.0, rig.root_height], (t, 1)),
                 np.tile(_IDENTITY, (t, 1)))


def make_stand(rig: _Rig) -> MotionClip:
    t = frame_times(6.0)
    envelope = np.sin(np.pi * t / t[-1]) ** 2  # at rest at both ends
    offset = np.stack((0.006 * np.sin(2 * np.pi * t / 3.0), 0.012 * np.sin(2 * np.pi * t / 6.0),
                       0.003 * np.sin(2 * np.pi * t / 1.5)), axis=-1) * envelope[:, None]
    breathing = 0.04 * np.sin(2 * np.pi * t / 3.0) * envelope
    arms = {"left_shoulder_pitch_joint": breathing, "left_elbow_joint": -breathing}
    q = pose(rig, t, {**arms, **mirror(arms)})
    targets = standing_targets(rig, t, offset)
    return _clip("stand", "stand quietly, swaying slightly", 1, solve_legs(rig, targets, q),
                 targets.pelvis_pos, targets.pelvis_quat)


def make_arm_raise(rig: _Rig) -> MotionClip:
    t = frame_times(6.0)
    weight = hold(t, (0.6, 2.4), (3.4, 5.2))
    arms = arm_offsets(rig, {"shoulder_pitch": -2.6, "shoulder_roll": 0.5, "elbow": 1.3}, weight)
    return _standing_clip(rig, "arm_raise", "raise both arms forward and overhead, then lower them", 1,
                          pose(rig, t, {**arms, **mirror(arms)}))


def _wave_offsets(rig: _Rig, t: np.ndarray) -> dict[str, np.ndarray]:
    weight = hold(t, (0.4, 1.6), (3.8, 5.0))
    arm = arm_offsets(rig, {"shoulder_pitch": -0.2, "shoulder_roll": 1.4, "shoulder_yaw": 1.57, "elbow": 0.0},
                      weight)
    # Forearm up, swung in the frontal plane by the elbow: three waves while the arm is up.
    waving = hold(t, (1.4, 1.9), (3.5, 4.0))
    arm["left_elbow_joint"] = arm["left_elbow_joint"] + 0.35 * np.sin(2 * np.pi * 1.25 * (t - 1.4)) * waving
    return arm


def make_wave(rig: _Rig, side: str) -> MotionClip:
    t = frame_times(5.4)
    arm = _wave_offsets(rig, t)
    offsets = arm if side == "left" else mirror(arm)
    return _standing_clip(rig, f"wave_{side}", f"raise the {side} hand and wave", 1, pose(rig, t, offsets))


def make_squat(rig: _Rig) -> MotionClip:
    t = frame_times(7.0)
    depth = hold(t, (1.0, 3.0), (4.0, 6.0))
    # Knees to about 1.2 rad; the pelvis moves back and tips forward a little (keeps the
    # knees over the feet), and the arms reach forward as a counterweight.
    offset = np.stack((-0.03 * depth, np.zeros_like(t), -0.095 * depth), axis=-1)
    pitch = 0.25 * depth
    quat = np.stack((np.cos(pitch / 2), np.zeros_like(t), np.sin(pitch / 2), np.zeros_like(t)), axis=-1)
    arms = arm_offsets(rig, {"shoulder_pitch": -1.2, "elbow": 1.2}, depth)
    waist = {"waist_pitch_joint": -0.1 * depth}
    q = pose(rig, t, {**arms, **mirror(arms), **waist})
    targets = standing_targets(rig, t, offset, quat)
    return _clip("squat", "squat down slowly and stand back up", 2, solve_legs(rig, targets, q),
                 targets.pelvis_pos, targets.pelvis_quat)


STEP_IN_PLACE = Gait(duration=6.6, num_steps=8, speed=0.0, lift_height=0.07, sway=0.045)
WALK_SLOW = Gait(duration=7.4, num_steps=10, speed=0.4, swing_time=0.5, ramp_time=0.8, lift_height=0.06, sway=0.04)
# Arm swing against the legs: shoulder pitch per metre of foot lead over the pelvis.
_ARM_SWING_GAIN = 1.2


def _gait_clip(rig: _Rig, gait: Gait, name: str, text: str, difficulty: int) -> MotionClip:
    t = frame_times(gait.duration)
    targets = gait_targets(rig, gait, t)
    lead = targets.foot_pos[:, 0, 0] - targets.pelvis_pos[:, 0] - rig.foot_pos[0, 0]
    arm = {"left_shoulder_pitch_joint": _ARM_SWING_GAIN * lead}
    right_lead = targets.foot_pos[:, 1, 0] - targets.pelvis_pos[:, 0] - rig.foot_pos[1, 0]
    arms = {**arm, "right_shoulder_pitch_joint": _ARM_SWING_GAIN * right_lead}
    q = pose(rig, t, arms)
    return _clip(name, text, difficulty, solve_legs(rig, targets, q), targets.pelvis_pos, targets.pelvis_quat)


def make_step_in_place(rig: _Rig) -> MotionClip:
    return _gait_clip(rig, STEP_IN_PLACE, "step_in_place", "step in place, lifting the feet in turn", 2)


def make_walk_slow(rig: _Rig) -> MotionClip:
    return _gait_clip(rig, WALK_SLOW, "walk_slow", "walk forward slowly", 3)


def _read_only(clip: MotionClip) -> MotionClip:
    for value in vars(clip).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return clip


@functools.lru_cache(maxsize=1)
def _builtin() -> tuple[MotionClip, ...]:
    rig = _rig()
    clips = (
        make_stand(rig), make_arm_raise(rig), make_wave(rig, "left"), make_wave(rig, "right"),
        make_squat(rig), make_step_in_place(rig), make_walk_slow(rig),
    )
    return tuple(_read_only(clip) for clip in clips)


def builtin_clips() -> list[MotionClip]:
    """The built-in clips (generated once per process; their arrays are read-only)."""
    return list(_builtin())


def builtin_names() -> tuple[str, ...]:
    return tuple(clip.name for clip in _builtin())


def save_builtin_library(folder: str | os.PathLike) -> list[Path]:
    """Write every built-in clip as ``<folder>/<name>.npz``; returns the paths."""
    folder = Path(folder)
    return [clip.save(folder / f"{clip.name}.npz") for clip in _builtin()]


__all__ = ["FPS", "Gait", "LegTargets", "builtin_clips", "builtin_names", "save_builtin_library"]
