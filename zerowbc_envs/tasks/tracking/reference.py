"""Reference motions precomputed for the tracking task: all clips concatenated into flat arrays.

Everything that depends only on the reference is computed once here, so that a step
only gathers rows by global frame index and transforms them into the robot's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zerowbc_envs.motion.clip import MotionClip, MotionFormatError, unpack_g_inter
from zerowbc_envs.robots.g1 import TRACKED_BODIES

N_BODIES = len(TRACKED_BODIES)
N_INTER = 5

# Columns of one reference row: (name, per-frame shape). The kernels index these slices.
REF_FIELDS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("joint_pos", (29,)), ("joint_vel", (29,)),
    ("root_pos", (3,)), ("root_quat", (4,)), ("root_lin_vel", (3,)), ("root_ang_vel", (3,)),
    ("body_pos_w", (N_BODIES, 3)), ("body_quat_w", (N_BODIES, 4)),
    ("body_lin_vel_w", (N_BODIES, 3)), ("body_ang_vel_w", (N_BODIES, 3)),
    ("inter_pos_w", (N_INTER, 3)), ("inter_vel_w", (N_INTER, 3)), ("inter_root_ang_vel_w", (3,)),
)


def _columns() -> dict[str, slice]:
    out, start = {}, 0
    for name, shape in REF_FIELDS:
        size = int(np.prod(shape))
        out[name] = slice(start, start + size)
        start += size
    return out


REF_COLUMNS = _columns()
REF_DIM = REF_COLUMNS["inter_root_ang_vel_w"].stop


@dataclass(frozen=True)
class ReferenceFrames:
    """Named views of reference rows; leading dims are those of the index used to gather them."""

    joint_pos: np.ndarray
    joint_vel: np.ndarray
    root_pos: np.ndarray
    root_quat: np.ndarray
    root_lin_vel: np.ndarray
    root_ang_vel: np.ndarray
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray
    body_lin_vel_w: np.ndarray
    body_ang_vel_w: np.ndarray
    inter_pos_w: np.ndarray
    inter_vel_w: np.ndarray
    inter_root_ang_vel_w: np.ndarray

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> ReferenceFrames:
        lead = rows.shape[:-1]
        return cls(**{name: rows[..., REF_COLUMNS[name]].reshape(*lead, *shape) for name, shape in REF_FIELDS})


class ReferenceBank:
    """The motion library as one flat (total_frames, REF_DIM) table plus per-clip offsets and lengths."""

    def __init__(self, clips: list[MotionClip], control_dt: float) -> None:
        if not clips:
            raise ValueError("the motion library is empty; give at least one clip")
        for clip in clips:
            if abs(clip.fps * control_dt - 1.0) > 1e-6:
                raise MotionFormatError(
                    f"clip {clip.name!r} is at {clip.fps} fps but the policy runs at {1 / control_dt:g} Hz; "
                    f"resample it with zerowbc_envs.motion.resample.resample(clip, fps={1 / control_dt:g})"
                )
        self.names = tuple(clip.name for clip in clips)
        self.lengths = np.array([clip.num_frames for clip in clips], dtype=np.int64)
        self.offsets = np.concatenate(([0], np.cumsum(self.lengths)[:-1])).astype(np.int64)
        self.difficulties = np.array([clip.difficulty for clip in clips], dtype=np.int64)
        self.table = np.concatenate([_clip_rows(clip) for clip in clips], axis=0)

    @property
    def num_clips(self) -> int:
        return len(self.names)

    def global_index(self, clip: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """Flat row index of ``frame`` (any shape broadcasting with ``clip``), held at the clip's last frame."""
        clip = np.asarray(clip)
        frame = np.minimum(np.asarray(frame), self.lengths[clip] - 1)
        return self.offsets[clip] + frame

    def frames(self, index: np.ndarray) -> ReferenceFrames:
        return ReferenceFrames.from_rows(self.table[index])


def _clip_rows(clip: MotionClip) -> np.ndarray:
    order = [_body_index(clip, name) for name in TRACKED_BODIES]
    pos, vel, ang = unpack_g_inter(clip.g_inter)
    t = clip.num_frames
    parts = {
        "joint_pos": clip.joint_pos, "joint_vel": clip.joint_vel, "root_pos": clip.root_pos,
        "root_quat": clip.root_quat, "root_lin_vel": clip.root_lin_vel, "root_ang_vel": clip.root_ang_vel,
        "body_pos_w": clip.body_pos_w[:, order], "body_quat_w": clip.body_quat_w[:, order],
        "body_lin_vel_w": clip.body_lin_vel_w[:, order], "body_ang_vel_w": clip.body_ang_vel_w[:, order],
        "inter_pos_w": pos, "inter_vel_w": vel, "inter_root_ang_vel_w": ang,
    }
    return np.concatenate([parts[name].reshape(t, -1) for name, _ in REF_FIELDS], axis=1)


def _body_index(clip: MotionClip, name: str) -> int:
    try:
        return clip.body_names.index(name)
    except ValueError:
        raise MotionFormatError(
            f"clip {clip.name!r} lacks tracked body {name!r} (has {list(clip.body_names)}); "
            f"rebuild its body quantities with zerowbc_envs.motion.kinematics.clip_from_joint_angles"
        ) from None
