"""A new plan into the tracked reference: put where the robot stands, and joined without a jump.

- :func:`canonical_start` / :func:`place_motion`: a generated SMPL motion starts at the origin facing
  +x (the dataset's start frame); a replan is generated from where the robot stands now, so it is
  turned about z by the robot's yaw and moved to its pelvis (the inverse of
  :func:`generation.data.samples.to_start_frame`). A continued answer's new part starts wherever
  the decoded code stream had got to, so it is first brought back to the origin facing +x.
- :func:`splice`: the tracked reference up to the splice frame, then a short blend from its own
  continuation into the plan (joint angles and root position linearly, root orientation by slerp,
  with a smoothstep weight so that the velocities are continuous at both ends too), then the
  plan. Velocities and body poses are recomputed by the clip's forward kinematics
  (:func:`zerowbc_envs.motion.kinematics.clip_from_joint_angles`) around and after the splice only.
  The human-derived interaction targets (``g_inter``) are blended the same way, their velocities
  by the derivative of the blend.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from generation.data.samples import to_start_frame
from generation.data.scene import Pose2D
from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion, forward_kinematics
from zerowbc_envs.motion.clip import G_INTER_LAYOUT, MotionClip
from zerowbc_envs.motion.kinematics import clip_from_joint_angles
from zerowbc_envs.robots.g1 import TRACKED_BODIES
from zerowbc_envs.utils import rotations as rot

_HIPS = (skeleton.index("left_hip"), skeleton.index("right_hip"))


def motion_heading(motion: SMPLMotion, frame: int = 0) -> float:
    """The way a person faces at ``frame`` (rad about z): perpendicular to the hip line, to the front."""
    joints, _ = forward_kinematics(dataclasses.replace(motion, pose=motion.pose[frame:frame + 1],
                                                       trans=motion.trans[frame:frame + 1]))
    across = joints[0, _HIPS[0]] - joints[0, _HIPS[1]]  # right hip to left hip: the person's +y
    return float(np.arctan2(-across[0], across[1]))


def pelvis_xy(motion: SMPLMotion, frame: int = 0) -> np.ndarray:
    """The pelvis joint's (x, y) at ``frame`` (SMPL's pelvis is trans + its rest offset, unrotated)."""
    return motion.trans[frame, :2] + skeleton.REST_OFFSETS[0][:2]


def canonical_start(motion: SMPLMotion) -> SMPLMotion:
    """``motion`` moved so that its first frame's pelvis is at the origin, facing +x."""
    x, y = pelvis_xy(motion)
    return to_start_frame(motion, Pose2D(float(x), float(y), motion_heading(motion)))


def place_motion(motion: SMPLMotion, pose: Pose2D) -> SMPLMotion:
    """A start-frame motion (at the origin facing +x) put at ``pose``: turned by its yaw about the
    origin, then moved to its (x, y). Exactly undone by ``to_start_frame(·, pose)``."""
    turn = rot.yaw_quat(np.array(pose.yaw))
    body = motion.pose.copy()
    body[:, :3] = rot.quat_to_axis_angle(rot.quat_mul(turn, rot.axis_angle_to_quat(motion.pose[:, :3])))
    j0 = skeleton.REST_OFFSETS[0]
    pelvis = rot.rotate_z(motion.trans + j0, np.array(pose.yaw)) + np.array([pose.x, pose.y, 0.0])
    return dataclasses.replace(motion, pose=body, trans=pelvis - j0)


def blend_weights(frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Smoothstep weights (frames,) from 0 (the old reference) towards 1, and their time derivative (1/s)."""
    u = np.arange(frames) / max(frames, 1)
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) * fps / max(frames, 1)


def splice(current: MotionClip, frame: int, plan: MotionClip, plan_start: int = 0,
           blend_frames: int = 15) -> MotionClip:
    """``current`` up to ``frame``, then ``plan`` from its ``plan_start``, blended over ``blend_frames``.

    Frame ``frame`` of the result is ``current``'s frame exactly (the blend's weight is 0 there); the
    blend runs ``current``'s continuation (its last frame held) into the plan; after it, the result is
    the plan. The result has ``frame + plan.num_frames - plan_start`` frames, ``current``'s scene and name.
    """
    if abs(plan.fps - current.fps) > 1e-9:
        raise ValueError(f"the plan is at {plan.fps} fps, the reference at {current.fps}; resample it first")
    if not 0 <= frame < current.num_frames:
        raise ValueError(f"splice frame {frame} outside the reference (0..{current.num_frames - 1})")
    tail = plan.num_frames - plan_start
    if not (0 <= plan_start and tail >= 2):
        raise ValueError(f"plan start {plan_start} leaves fewer than 2 of the plan's {plan.num_frames} frames")
    n = min(max(int(blend_frames), 0), tail - 1)
    old = np.minimum(frame + np.arange(n), current.num_frames - 1)  # current's continuation, last frame held
    new = plan_start + np.arange(n)
    w, dw = blend_weights(n, current.fps)

    def joined(name: str, blended: np.ndarray) -> np.ndarray:
        return np.concatenate((getattr(current, name)[:frame], blended, getattr(plan, name)[plan_start + n:]))

    lerp = lambda a, b: (1.0 - w)[:, None] * a + w[:, None] * b  # noqa: E731
    joint_pos = joined("joint_pos", lerp(current.joint_pos[old], plan.joint_pos[new]))
    root_pos = joined("root_pos", lerp(current.root_pos[old], plan.root_pos[new]))
    root_quat = joined("root_quat", rot.quat_slerp(current.root_quat[old], plan.root_quat[new], w))
    g_inter = joined("g_inter", _blend_g_inter(current.g_inter[old], plan.g_inter[new], w, dw))
    # Velocities are central differences: only the frames from frame - 1 on change (start 2 before it).
    start = max(frame - 2, 0) if tuple(current.body_names) == TRACKED_BODIES else 0
    rebuilt = clip_from_joint_angles(current.fps, joint_pos[start:], root_pos[start:], root_quat[start:],
                                     g_inter=g_inter[start:], name=current.name, text=plan.text or current.text,
                                     source=current.source, difficulty=current.difficulty)
    if start == 0:
        return dataclasses.replace(rebuilt, scene=current.scene)
    keep = start + 1
    arrays = {key: np.concatenate((getattr(current, key)[:keep], getattr(rebuilt, key)[1:]))
              for key in ("joint_pos", "joint_vel", "root_pos", "root_quat", "root_lin_vel", "root_ang_vel",
                          "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "g_inter")}
    return dataclasses.replace(rebuilt, **arrays, scene=current.scene)


def _blend_g_inter(old: np.ndarray, new: np.ndarray, w: np.ndarray, dw: np.ndarray) -> np.ndarray:
    """(n, 33) interaction targets blended with weights ``w``; the linear velocities are the blend's own
    derivative (including the weight's rate times the gap), the root angular velocity a plain blend."""
    out = (1.0 - w)[:, None] * old + w[:, None] * new
    pos, vel = G_INTER_LAYOUT["pos"], G_INTER_LAYOUT["lin_vel"]
    out[:, vel] += dw[:, None] * (new[:, pos] - old[:, pos])
    return out
