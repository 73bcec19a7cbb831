"""Tracking metrics of the paper (its joint-level motion tracking table), per step and per episode.

All inputs are batch-first: ``(B, ...)`` arrays, one row per environment (or per frame).

- MPJPE (m): mean Euclidean distance between robot and reference positions of the
  tracked bodies, in world coordinates.
- MPJAE (rad): mean absolute joint-angle error.
- MPJVE (rad/s): mean absolute joint-velocity error.
- MPIPE (m): mean Euclidean distance between the robot's interaction bodies (root,
  wrists, feet) and the human-derived targets of g_inter.
- MPIVE (m/s): the same for their linear velocities.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

METRIC_NAMES: tuple[str, ...] = ("mpjpe", "mpjae", "mpjve", "mpipe", "mpive")


def mean_position_error(pos: np.ndarray, pos_ref: np.ndarray) -> np.ndarray:
    """(B, N, 3), (B, N, 3) -> (B,) mean over bodies of the Euclidean distance."""
    return np.linalg.norm(pos - pos_ref, axis=-1).mean(axis=-1)


def mean_absolute_error(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
    """(B, J), (B, J) -> (B,) mean absolute error over the last axis."""
    return np.abs(x - x_ref).mean(axis=-1)


def mpjpe(body_pos_w: np.ndarray, body_pos_ref_w: np.ndarray) -> np.ndarray:
    return mean_position_error(body_pos_w, body_pos_ref_w)


def mpjae(joint_pos: np.ndarray, joint_pos_ref: np.ndarray) -> np.ndarray:
    return mean_absolute_error(joint_pos, joint_pos_ref)


def mpjve(joint_vel: np.ndarray, joint_vel_ref: np.ndarray) -> np.ndarray:
    return mean_absolute_error(joint_vel, joint_vel_ref)


def mpipe(inter_pos_w: np.ndarray, inter_pos_target_w: np.ndarray) -> np.ndarray:
    return mean_position_error(inter_pos_w, inter_pos_target_w)


def mpive(inter_vel_w: np.ndarray, inter_vel_target_w: np.ndarray) -> np.ndarray:
    return mean_position_error(inter_vel_w, inter_vel_target_w)


@dataclass
class EpisodeMetrics:
    """Running per-environment sums of step metrics (columns in METRIC_NAMES order); episode value = mean."""

    num_envs: int
    sums: np.ndarray = field(init=False)
    steps: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.sums = np.zeros((self.num_envs, len(METRIC_NAMES)))
        self.steps = np.zeros(self.num_envs, dtype=np.int64)

    def add(self, values: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Accumulate one step of (B, 5) values; ``mask`` (B,) bool selects the environments that stepped."""
        if mask is None:
            self.sums += values
            self.steps += 1
        else:
            self.sums += values * mask[:, None]
            self.steps += mask

    def means(self) -> dict[str, np.ndarray]:
        per_env = self.sums / np.maximum(self.steps, 1)[:, None]
        return {name: per_env[:, i] for i, name in enumerate(METRIC_NAMES)}

    def reset(self, env_ids: np.ndarray) -> None:
        self.sums[env_ids] = 0.0
        self.steps[env_ids] = 0
