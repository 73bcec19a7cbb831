"""Per-frame tokenizer features of an SMPLMotion, and their normalizer.

A frame is the 69-vector ``[pose 66, trans 3]`` (the paper's m = m_smpl + m_trans): axis-angle of
the root orientation (channels 0:3) and joints 1-21 (3:66), then the root translation (66:69).
The network sees them normalized per channel, (x - mean) / std, with statistics from the
training split only (DESIGN.md section 3) and the std floored so that near-constant channels do not blow up.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from generation.smpl.motion import SMPLMotion
from generation.tokenizer.config import FEATURE_DIM

POSE = slice(0, 66)
ROOT_ROT = slice(0, 3)
TRANS = slice(66, 69)


def motion_to_features(motion: SMPLMotion) -> np.ndarray:
    """(T, 69) float32 ``[pose, trans]``."""
    return np.concatenate([motion.pose, motion.trans], axis=1).astype(np.float32)


def features_to_motion(features: np.ndarray, fps: float = 30.0, name: str = "") -> SMPLMotion:
    """The SMPLMotion (Z-up) of (T, 69) features."""
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[1] != FEATURE_DIM:
        raise ValueError(f"features have shape {features.shape}, expected (T, {FEATURE_DIM})")
    return SMPLMotion(fps=fps, pose=features[:, POSE], trans=features[:, TRANS], name=name)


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
