"""Per-frame tokenizer features of an SMPLMotion, and their normalizer.

A frame is the 69-vector ``[pose 66, trans 3]`` (the paper's m = m_smpl + m_trans): axis-angle of
the root orientation (channels 0:3) and joints 1-21 (3:66), then the root translation (66:69) as
its horizontal change since the previous frame (dx, dy, metres per frame) and its height z.

Why the horizontal change and not the position: with absolute positions, a clip that walks 4 m
makes the decoder reproduce metres from a window that cannot see where it started; after 2 epochs
of the ``cpu`` preset the held-out root error was 308 mm of a 322 mm MPJPE on the interaction
clips. Velocities are translation invariant, as in HumanML3D's root representation, and the
paper's root-position loss is kept on the integrated positions (losses.py), so drift is what it
penalises. :func:`features_to_motion` integrates them from a start position: by default the
dataset's convention, the pelvis at the origin at frame 0.
The network sees them normalized per channel, (x - mean) / std, with statistics from the
training split only (DESIGN.md section 3) and the std floored so that near-constant channels do not blow up.

Axis-angle is continuous in time here: a rotation of angle a about n is also one of angle a - 2 pi
about n, and a motion that turns through 180 degrees would otherwise jump from +pi n to -pi n in
one frame. :func:`continuous_axis_angle` picks, per frame and joint, the equivalent vector nearer the
previous frame's, so the network never has to reproduce a jump that is not motion.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numba
import numpy as np

from generation.smpl import skeleton
from generation.smpl.motion import SMPLMotion
from generation.tokenizer.config import FEATURE_DIM

POSE = slice(0, 66)
ROOT_ROT = slice(0, 3)
TRANS = slice(66, 69)  # (dx, dy, z)
VEL_XY = slice(66, 68)
HEIGHT = slice(68, 69)
# trans (x, y) that puts the pelvis at the horizontal origin: SMPL's pelvis is trans + J0, unrotated.
PELVIS_AT_ORIGIN = -skeleton.REST_OFFSETS[0][:2]


def continuous_axis_angle(aa: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (T, J, 3), each replaced by its equivalent nearest the previous frame's."""
    aa = np.ascontiguousarray(aa, dtype=np.float64)
    return _continuous(aa.reshape(len(aa), -1, 3)).reshape(aa.shape)


@numba.njit(cache=True)
def _continuous(aa: np.ndarray) -> np.ndarray:
    # Sequential in time (each frame follows the previous choice), so compiled: millions of frames per dataset.
    out = aa.copy()
    for t in range(1, out.shape[0]):
        for j in range(out.shape[1]):
            angle = np.sqrt(out[t, j, 0] ** 2 + out[t, j, 1] ** 2 + out[t, j, 2] ** 2)
            if angle < 1e-6:
                # (Near) identity: its axis is noise, so continue along the previous vector's axis.
                prev = np.sqrt(out[t - 1, j, 0] ** 2 + out[t - 1, j, 1] ** 2 + out[t - 1, j, 2] ** 2)
                if prev > 1e-6:
                    turns = np.round(prev / (2.0 * np.pi))
                    for c in range(3):
                        out[t, j, c] += 2.0 * np.pi * turns * out[t - 1, j, c] / prev
                continue
            # Equivalents of the same rotation: (angle + 2 pi k) about the same axis u; the k nearest the
            # previous vector p minimises |(angle + 2 pi k) u - p|, i.e. k = round((u . p - angle) / 2 pi).
            along = 0.0
            for c in range(3):
                along += out[t, j, c] / angle * out[t - 1, j, c]
            best_k = np.round((along - angle) / (2.0 * np.pi))
            scale = 1.0 + 2.0 * np.pi * best_k / angle
            for c in range(3):
                out[t, j, c] *= scale
    return out


def motion_to_features(motion: SMPLMotion) -> np.ndarray:
    """(T, 69) float32 ``[pose, dx, dy, z]`` with time-continuous axis-angle (frame 0's step repeats frame 1's)."""
    t = len(motion.pose)
    pose = continuous_axis_angle(motion.pose.reshape(t, -1, 3)).reshape(t, -1)
    step = np.zeros((t, 2))
    if t > 1:
        step[1:] = np.diff(motion.trans[:, :2], axis=0)
        step[0] = step[1]
    return np.concatenate([pose, step, motion.trans[:, 2:3]], axis=1).astype(np.float32)


def features_to_motion(features: np.ndarray, fps: float = 30.0, name: str = "",
                       start_xy: np.ndarray | None = None) -> SMPLMotion:
    """The SMPLMotion (Z-up) of (T, 69) features, its horizontal path integrated from ``start_xy``.

    ``start_xy`` is frame 0's trans (x, y); the default puts the pelvis at the origin.
    """
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[1] != FEATURE_DIM:
        raise ValueError(f"features have shape {features.shape}, expected (T, {FEATURE_DIM})")
    start = PELVIS_AT_ORIGIN if start_xy is None else np.asarray(start_xy, dtype=np.float64).reshape(2)
    xy = start + np.concatenate([np.zeros((min(len(features), 1), 2)), np.cumsum(features[1:, VEL_XY], axis=0)])
    trans = np.concatenate([xy, features[:, HEIGHT]], axis=1)
    return SMPLMotion(fps=fps, pose=features[:, POSE], trans=trans, name=name)


@dataclass(frozen=True)
class Normalizer:
    """Per-channel mean and std (both (69,) float32); std is already floored."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def identity(cls) -> Normalizer:
        return cls(np.zeros(FEATURE_DIM, np.float32), np.ones(FEATURE_DIM, np.float32))


def fit_normalizer(motions: Iterable[SMPLMotion], std_floor: float = 1e-2) -> Normalizer:
    """Mean and std over every frame of ``motions`` (the training split), std floored at ``std_floor``.

    Accumulated in float64 sums, so the motions need not fit in memory at once.
    """
    count, total, total_sq = 0, np.zeros(FEATURE_DIM), np.zeros(FEATURE_DIM)
    for motion in motions:
        x = motion_to_features(motion).astype(np.float64)
        count += len(x)
        total += x.sum(axis=0)
        total_sq += (x * x).sum(axis=0)
    if count == 0:
        raise ValueError("fit_normalizer needs at least one frame")
    mean = total / count
    var = np.maximum(total_sq / count - mean * mean, 0.0)
    std = np.maximum(np.sqrt(var), std_floor)
    return Normalizer(mean.astype(np.float32), std.astype(np.float32))
