"""Resampling a :class:`MotionClip` to another frame rate.

- positions and joint angles, and ``g_inter``: linear interpolation;
- rotations (``root_quat``, ``body_quat_w``): slerp along the shorter arc;
- velocities: linear interpolation of the stored velocities. They are *not*
  re-differentiated from the resampled positions: interpolating keeps the
  source's values exactly on shared frames (a 30 -> 50 -> 30 round trip returns
  them) and does not amplify the kinks that linear interpolation puts into the
  positions at every source frame.

The new grid starts at t = 0 with ``round(duration * fps) + 1`` frames, so the last
frame lands as close to the source's last frame time as the grid allows; grid
times past the source's end repeat its last frame.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from zerowbc_envs.motion.clip import FPS_RANGE, MotionClip
from zerowbc_envs.utils.rotations import quat_continuous, quat_slerp

# Frame rates closer than this are the same rate (no resampling).
_FPS_ATOL = 1e-9
_LERP_FIELDS = (
    "joint_pos", "joint_vel", "root_pos", "root_lin_vel", "root_ang_vel",
    "body_pos_w", "body_lin_vel_w", "body_ang_vel_w", "g_inter",
)
_SLERP_FIELDS = ("root_quat", "body_quat_w")


def resample_times(num_frames: int, src_fps: float, fps: float) -> np.ndarray:
    """Times (s) of the new frames for a source of ``num_frames`` frames at ``src_fps``."""
    duration = (num_frames - 1) / src_fps
    count = max(2, int(round(duration * fps)) + 1)
    return np.minimum(np.arange(count) / fps, duration)


def interpolation_weights(times: np.ndarray, src_fps: float, num_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each time: the source frames ``i0``, ``i1 = i0 + 1`` around it and the weight ``w`` of ``i1``."""
    x = np.clip(np.asarray(times, dtype=float) * src_fps, 0.0, num_frames - 1)
    i0 = np.minimum(np.floor(x).astype(int), num_frames - 2)
    return i0, i0 + 1, x - i0


def lerp_frames(values: np.ndarray, i0: np.ndarray, i1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(T, ...) values at fractional frames; w (N,) broadcasts over the trailing axes."""
    w = w.reshape((-1,) + (1,) * (values.ndim - 1))
    return (1.0 - w) * values[i0] + w * values[i1]


def slerp_frames(quats: np.ndarray, i0: np.ndarray, i1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(T, ..., 4) unit quaternions at fractional frames."""
    w = np.broadcast_to(w.reshape((-1,) + (1,) * (quats.ndim - 2)), (len(w),) + quats.shape[1:-1])
    return quat_continuous(quat_slerp(quats[i0], quats[i1], w))


def resample(clip: MotionClip, fps: float = 50.0) -> MotionClip:
    """``clip`` at ``fps`` frames per second; the same object when its rate already matches."""
    fps = float(fps)
    if not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise ValueError(f"fps must be a frame rate of {FPS_RANGE[0]:g}-{FPS_RANGE[1]:g} Hz, got {fps}")
    if abs(clip.fps - fps) <= _FPS_ATOL:
        return clip
    times = resample_times(clip.num_frames, clip.fps, fps)
    i0, i1, w = interpolation_weights(times, clip.fps, clip.num_frames)
    arrays = {key: lerp_frames(getattr(clip, key), i0, i1, w) for key in _LERP_FIELDS}
    arrays.update({key: slerp_frames(getattr(clip, key), i0, i1, w) for key in _SLERP_FIELDS})
    return dataclasses.replace(clip, fps=fps, **arrays)
