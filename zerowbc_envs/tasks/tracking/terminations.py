"""Termination (failure) and truncation (time-out) conditions.

Failures end the episode without bootstrapping; truncations (clip end, time limit)
are time-outs, and the agent bootstraps from the last observation.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from zerowbc_envs.robots.g1 import TRACKED_BODIES
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.utils import jit_rotations as jr

# The first three are evaluated by the step kernel; physics_unstable by BatchedPhysics (MuJoCo reported
# a bad state and reset its data, or the state is not finite), so it comes last.
FAILURE_NAMES: tuple[str, ...] = ("anchor_height", "anchor_orientation", "end_effector_height", "physics_unstable")
KERNEL_FAILURES = 3
TIME_OUT_NAMES: tuple[str, ...] = ("clip_end", "time_limit")


def episode_end(terminated: bool, flags: Mapping[str, bool]) -> tuple[str, str | None]:
    """How an episode ended, from its last step's ``terminated`` and ``info["termination"]`` flags:
    ``(end_reason, termination_cause)``, the reason ``"terminated"``, ``"clip_end"`` or ``"time_limit"``,
    the cause the failures that fired joined by ``"+"`` (None for a time-out, which is a success)."""
    if terminated:
        return "terminated", "+".join(name for name in FAILURE_NAMES if flags.get(name))
    return ("clip_end" if flags.get("clip_end") else "time_limit"), None


ANCHOR = TRACKED_BODIES.index("pelvis")
END_EFFECTORS = np.array([TRACKED_BODIES.index(name) for name in (
    "left_wrist_yaw_link", "right_wrist_yaw_link", "left_ankle_roll_link", "right_ankle_roll_link")])
_R_BP = REF_COLUMNS["body_pos_w"].start
_R_BQ = REF_COLUMNS["body_quat_w"].start


@jr.jit
def anchor_height_error(body_pos: np.ndarray, ref: np.ndarray) -> float:
    return abs(body_pos[ANCHOR, 2] - ref[_R_BP + 3 * ANCHOR + 2])


@jr.jit
def anchor_orientation_error(body_quat: np.ndarray, ref: np.ndarray) -> float:
    """|z of projected gravity (robot) - z of projected gravity (reference)| at the anchor."""
    return abs(jr.gravity_z_in_body(body_quat[ANCHOR]) - jr.gravity_z_in_body(ref[_R_BQ + 4 * ANCHOR:]))


@jr.jit
def end_effector_height_error(body_pos: np.ndarray, ref: np.ndarray) -> float:
    """Largest |z error| over the wrists and ankles."""
    worst = 0.0
    for n in END_EFFECTORS:
        worst = max(worst, abs(body_pos[n, 2] - ref[_R_BP + 3 * n + 2]))
    return worst

