"""Termination (failure) and truncation (time-out) conditions.

Failures end the episode without bootstrapping; truncations (clip end, time limit)
are time-outs, and the agent bootstraps from the last observation.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from numba import literal_unroll

from zerowbc_envs.robots.g1 import TRACKED_BODIES
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.tasks.tracking.term_inputs import TermInputs
from zerowbc_envs.utils import jit_rotations as jr

TIME_OUT_NAMES: tuple[str, ...] = ("clip_end", "time_limit")
# Set by the physics (MuJoCo reported a bad state and reset its data, or the state is not finite),
# not by the step kernel: it comes after the declared failures.
PHYSICS_FAILURE = "physics_unstable"

_FAILURES: list[tuple[str, Callable[[TermInputs], float]]] = []


def failure_term(function):
    """Declare a failure: the function returns an error, and the episode fails when it exceeds the
    threshold of the same name in ``TerminationConfig``. Its flag follows the declaration order."""
    compiled = jr.jit(function)
    _FAILURES.append((function.__name__, compiled))
    return compiled


def episode_end(terminated: bool, flags: Mapping[str, bool]) -> tuple[str, str | None]:
    """How an episode ended, from its last step's ``terminated`` and ``info["termination"]`` flags:
    ``(end_reason, termination_cause)``, the reason ``"terminated"``, ``"clip_end"`` or ``"time_limit"``,
    the cause the failures that fired joined by ``"+"`` (None for a time-out, which is a success)."""
    if terminated:
        return "terminated", "+".join(name for name in FAILURE_NAMES if flags.get(name))
    return ("clip_end" if flags.get("clip_end") else "time_limit"), None


ANCHOR = TRACKED_BODIES.index("pelvis")
END_EFFECTOR_NAMES = ("left_wrist_yaw_link", "right_wrist_yaw_link", "left_ankle_roll_link", "right_ankle_roll_link")
END_EFFECTORS = np.array([TRACKED_BODIES.index(name) for name in END_EFFECTOR_NAMES])
_R_BP = REF_COLUMNS["body_pos_w"].start
_R_BQ = REF_COLUMNS["body_quat_w"].start


@failure_term
def anchor_height(x: TermInputs) -> float:
    """|z_pelvis - z_ref| [m]."""
    return abs(x.body_pos[ANCHOR, 2] - x.ref[_R_BP + 3 * ANCHOR + 2])


@failure_term
def anchor_orientation(x: TermInputs) -> float:
    """|z of projected gravity (robot) - z of projected gravity (reference)| at the anchor."""
    return abs(jr.gravity_z_in_body(x.body_quat[ANCHOR]) - jr.gravity_z_in_body(x.ref[_R_BQ + 4 * ANCHOR:]))


@jr.jit
def end_effector_error(body_pos, ref, k):
    """|z error| [m] of end effector ``k`` (END_EFFECTOR_NAMES order): tracked bodies' world positions
    ``body_pos`` (14, 3) against the reference row ``ref``."""
    n = END_EFFECTORS[k]
    return abs(body_pos[n, 2] - ref[_R_BP + 3 * n + 2])


@failure_term
def end_effector_height(x: TermInputs) -> float:
    """Largest |z error| over the wrists and ankles [m]."""
    worst = 0.0
    for k in range(END_EFFECTORS.shape[0]):
        worst = max(worst, end_effector_error(x.body_pos, x.ref, k))
    return worst


def worst_end_effector(body_pos: np.ndarray, ref: np.ndarray) -> tuple[str, float]:
    """Which end effector ``end_effector_height`` reads as the worst, and its error [m]: which body ended an
    episode on that failure (an evaluation's diagnosis; the term itself returns only the largest error)."""
    errors = [float(end_effector_error(body_pos, ref, k)) for k in range(len(END_EFFECTOR_NAMES))]
    k = int(np.argmax(errors))
    return END_EFFECTOR_NAMES[k], errors[k]


# Everything below is derived from the declarations above.
KERNEL_FAILURE_NAMES: tuple[str, ...] = tuple(name for name, _ in _FAILURES)
KERNEL_FAILURES = len(KERNEL_FAILURE_NAMES)
FAILURE_NAMES: tuple[str, ...] = (*KERNEL_FAILURE_NAMES, PHYSICS_FAILURE)
_FUNCTIONS = tuple(function for _, function in _FAILURES)


def threshold_vector(config) -> np.ndarray:
    """The thresholds of a ``TerminationConfig``, in the declared order (a field per declared failure)."""
    missing = [name for name in KERNEL_FAILURE_NAMES if not hasattr(config, name)]
    if missing:
        raise ValueError(f"TerminationConfig has no threshold for the declared failures {missing}")
    return np.array([float(getattr(config, name)) for name in KERNEL_FAILURE_NAMES])


@jr.jit
def evaluate_failures(x: TermInputs, thresholds: np.ndarray, out: np.ndarray) -> bool:
    """Each declared failure's flag (error > threshold) into ``out`` as 0/1; whether any fired."""
    failed = False
    i = 0
    for function in literal_unroll(_FUNCTIONS):
        fired = function(x) > thresholds[i]
        out[i] = fired
        failed = failed | fired  # no `or`: the torch path maps this over the batch
        i += 1
    return failed

