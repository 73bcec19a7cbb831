"""Frame-rate conversion of SMPL and joint motions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from generation.smpl import skeleton
from generation.smpl.motion import JointMotion, SMPLMotion
from zerowbc_envs.motion.resample import lerp_frames, resample_times, slerp_frames
from zerowbc_envs.utils import rotations as rot

_FPS_ATOL = 1e-9


def _bracket(src_times: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each time, the increasing source times ``i0 < i1`` around it and the weight of ``i1``."""
    x = np.clip(times, src_times[0], src_times[-1])
    i1 = np.clip(np.searchsorted(src_times, x, side="right"), 1, len(src_times) - 1)
    i0 = i1 - 1
    return i0, i1, (x - src_times[i0]) / (src_times[i1] - src_times[i0])


def _interpolate(motion: SMPLMotion, src_times: np.ndarray, times: np.ndarray, fps: float) -> SMPLMotion:
    i0, i1, w = _bracket(src_times, times)
    quats = rot.axis_angle_to_quat(motion.pose.reshape(motion.num_frames, skeleton.NUM_POSED_JOINTS, 3))
    pose = rot.quat_to_axis_angle(slerp_frames(quats, i0, i1, w)).reshape(len(times), skeleton.POSE_DIM)
    return replace(motion, fps=fps, pose=pose, trans=lerp_frames(motion.trans, i0, i1, w))


def _check_fps(fps: float) -> float:
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps}")
    return fps


def resample_smpl(motion: SMPLMotion, fps: float) -> SMPLMotion:
    """``motion`` at ``fps``: joint rotations slerped (as quaternions), translation lerped.

    The grid is :func:`zerowbc_envs.motion.resample.resample_times` (t = 0 first, the last frame as
    near the source's end as the grid allows). The same object when the rate already matches.
    """
    fps = _check_fps(fps)
    if abs(motion.fps - fps) <= _FPS_ATOL:
        return motion
    if motion.num_frames < 2:
        return replace(motion, fps=fps)
    src_times = np.arange(motion.num_frames) / motion.fps
    return _interpolate(motion, src_times, resample_times(motion.num_frames, motion.fps, fps), fps)


def resample_joints(motion: JointMotion, fps: float) -> JointMotion:
    """``motion`` at ``fps`` with joint positions lerped (same grid as :func:`resample_smpl`)."""
    fps = _check_fps(fps)
    if abs(motion.fps - fps) <= _FPS_ATOL:
        return motion
    if motion.num_frames < 2:
        return replace(motion, fps=fps)
    src_times = np.arange(motion.num_frames) / motion.fps
    i0, i1, w = _bracket(src_times, resample_times(motion.num_frames, motion.fps, fps))
    return replace(motion, fps=fps, joints=lerp_frames(motion.joints, i0, i1, w))
