"""Reward terms of the tracking task: one small kernel per term, weights only in the config.

Kernel terms are exp(-err^2 / sigma^2) with err^2 the mean over the bodies (or joints)
of the squared error. Interaction terms compare world-frame quantities of the robot
with the human-derived targets g_inter (DESIGN.md); the general (BeyondMimic) terms
compare anchor-relative bodies. Penalties return counts or norms; their (negative)
weights come from the config. Every function handles one environment (numba); the same source
runs batched on torch (:mod:`torch_terms`), so a term does not branch on a value.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import literal_unroll

from zerowbc_envs.robots.g1 import INTERACTION_BODIES, INTERACTION_KEYS, TRACKED_BODIES
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.tasks.tracking.term_inputs import TermInputs
from zerowbc_envs.utils import jit_rotations as jr

# Where the interaction bodies sit among the tracked bodies, and which g_inter rows are which.
INTER_IN_TRACKED = np.array([TRACKED_BODIES.index(name) for name in INTERACTION_BODIES])
ROOT = INTERACTION_KEYS.index("root")
WRISTS = (INTERACTION_KEYS.index("left_wrist"), INTERACTION_KEYS.index("right_wrist"))
FEET = (INTERACTION_KEYS.index("left_foot"), INTERACTION_KEYS.index("right_foot"))
ANCHOR = TRACKED_BODIES.index("pelvis")
N_BODIES = len(TRACKED_BODIES)

_R_JP = REF_COLUMNS["joint_pos"].start
_R_JV = REF_COLUMNS["joint_vel"].start
_R_BP = REF_COLUMNS["body_pos_w"].start
_R_BQ = REF_COLUMNS["body_quat_w"].start
_R_BV = REF_COLUMNS["body_lin_vel_w"].start
_R_BW = REF_COLUMNS["body_ang_vel_w"].start
_R_IP = REF_COLUMNS["inter_pos_w"].start
_R_IV = REF_COLUMNS["inter_vel_w"].start
_R_IW = REF_COLUMNS["inter_root_ang_vel_w"].start
_I_ROOT, _I_LW, _I_RW, _I_LF, _I_RF = (int(i) for i in INTER_IN_TRACKED)

@dataclass(frozen=True)
class RewardTermSpec:
    """A reward term: its name (the config's key and the info's), its compiled function and its kind.

    ``kernel`` terms return a squared error ``e`` and contribute exp(-e / sigma^2); the others are
    penalties and contribute their value (a count or a norm). The weight (and sigma) come from the config.
    """

    name: str
    function: Callable[[TermInputs], float]
    kernel: bool
    family: str  # "interaction" (the paper's), "general" (BeyondMimic's) or "penalty"


_SPECS: list[RewardTermSpec] = []


def reward_term(family: str, kernel: bool = True):
    """Declare a reward term: the function's name is the term's name; its column follows the declaration order."""

    def declare(function):
        compiled = jr.jit(function)
        _SPECS.append(RewardTermSpec(function.__name__, compiled, kernel, family))
        return compiled

    return declare


@jr.jit
def exp_kernel(err_sq: float, sigma: float) -> float:
    return math.exp(-err_sq / (sigma * sigma))


@jr.jit
def sq_dist(a: np.ndarray, ref: np.ndarray, start: int) -> float:
    """|a - ref[start:start+3]|^2."""
    return (a[0] - ref[start]) ** 2 + (a[1] - ref[start + 1]) ** 2 + (a[2] - ref[start + 2]) ** 2


@jr.jit
def pair_error(values: np.ndarray, i: int, j: int, ref: np.ndarray, start: int, k_i: int, k_j: int) -> float:
    """Mean squared distance of bodies i, j of (N, 3) ``values`` to interaction targets k_i, k_j of a ref row."""
    return 0.5 * (sq_dist(values[i], ref, start + 3 * k_i) + sq_dist(values[j], ref, start + 3 * k_j))


@jr.jit
def mean_sq_error(values: np.ndarray, ref: np.ndarray, start: int) -> float:
    """Mean over entries of (values - ref[start:start + n])^2."""
    n = values.shape[0]
    total = 0.0
    for j in range(n):
        total += (values[j] - ref[start + j]) ** 2
    return total / n


# ---------------------------------------------------------------- the paper's task terms (g_inter)
@reward_term("interaction")
def wrist_pos(x: TermInputs) -> float:
    return pair_error(x.body_pos, _I_LW, _I_RW, x.ref, _R_IP, 1, 2)


@reward_term("interaction")
def wrist_vel(x: TermInputs) -> float:
    return pair_error(x.body_vel, _I_LW, _I_RW, x.ref, _R_IV, 1, 2)


@reward_term("interaction")
def foot_pos(x: TermInputs) -> float:
    return pair_error(x.body_pos, _I_LF, _I_RF, x.ref, _R_IP, 3, 4)


@reward_term("interaction")
def foot_vel(x: TermInputs) -> float:
    return pair_error(x.body_vel, _I_LF, _I_RF, x.ref, _R_IV, 3, 4)


@reward_term("interaction")
def root_pos(x: TermInputs) -> float:
    return sq_dist(x.body_pos[_I_ROOT], x.ref, _R_IP)


@reward_term("interaction")
def root_ang_vel(x: TermInputs) -> float:
    return sq_dist(x.root_ang_vel_w, x.ref, _R_IW)


@reward_term("interaction")
def joint_pos(x: TermInputs) -> float:
    return mean_sq_error(x.joint_pos, x.ref, _R_JP)


@reward_term("interaction")
def joint_vel(x: TermInputs) -> float:
    return mean_sq_error(x.joint_vel, x.ref, _R_JV)


# ---------------------------------------------------------------- the field's standard tracking terms
@reward_term("general")
def anchor_pos(x: TermInputs) -> float:
    return sq_dist(x.body_pos[ANCHOR], x.ref, _R_BP + 3 * ANCHOR)


@reward_term("general")
def anchor_ori(x: TermInputs) -> float:
    return jr.angle_between(x.body_quat[ANCHOR], x.ref[_R_BQ + 4 * ANCHOR:_R_BQ + 4 * ANCHOR + 4]) ** 2


@reward_term("general")
def body_pos(x: TermInputs) -> float:
    return mean_sq_error(x.body_pos_b, x.ref_pos_b, 0) * 3.0  # mean over bodies of |dp|^2


@reward_term("general")
def body_ori(x: TermInputs) -> float:
    """Mean over bodies of the squared angle between the anchor-relative orientations."""
    q, q_ref = x.scratch[0:4], x.scratch[4:8]
    anchor_ref = x.ref[_R_BQ + 4 * ANCHOR:_R_BQ + 4 * ANCHOR + 4]
    total = 0.0
    for n in range(N_BODIES):
        jr.quat_conj_mul(x.body_quat[ANCHOR], x.body_quat[n], q)
        jr.quat_conj_mul(anchor_ref, x.ref[_R_BQ + 4 * n:_R_BQ + 4 * n + 4], q_ref)
        total += jr.angle_between(q, q_ref) ** 2
    return total / N_BODIES


@reward_term("general")
def body_lin_vel(x: TermInputs) -> float:
    total = 0.0
    for n in range(N_BODIES):
        total += sq_dist(x.body_vel[n], x.ref, _R_BV + 3 * n)
    return total / N_BODIES


@reward_term("general")
def body_ang_vel(x: TermInputs) -> float:
    total = 0.0
    for n in range(N_BODIES):
        total += sq_dist(x.body_ang_vel[n], x.ref, _R_BW + 3 * n)
    return total / N_BODIES


# ---------------------------------------------------------------- penalties
@reward_term("penalty", kernel=False)
def action_rate(x: TermInputs) -> float:
    total = 0.0
    for j in range(x.action.shape[0]):
        total += (x.action[j] - x.prev_action[j]) ** 2
    return total


@reward_term("penalty", kernel=False)
def joint_limit(x: TermInputs) -> float:
    """Number of joints outside their soft limits."""
    count = 0.0
    for j in range(x.joint_pos.shape[0]):  # no branch on a value: the torch path maps this over the batch
        count += 1.0 * ((x.joint_pos[j] < x.soft_limits[j, 0]) | (x.joint_pos[j] > x.soft_limits[j, 1]))
    return count


@reward_term("penalty", kernel=False)
def undesired_contacts(x: TermInputs) -> float:
    """Number of listed bodies whose contact force (less the task's prop contacts) exceeds the threshold."""
    count = 0.0
    threshold_sq = x.contact_threshold * x.contact_threshold
    for i in x.undesired:
        f = x.contact_force[i]
        count += 1.0 * (f[0] * f[0] + f[1] * f[1] + f[2] * f[2] > threshold_sq)
    return count


# Everything below is derived from the declarations above.
REWARD_TERMS: tuple[RewardTermSpec, ...] = tuple(_SPECS)
KERNEL_TERMS: tuple[str, ...] = tuple(spec.name for spec in REWARD_TERMS)  # the term columns, in order
PENALTY_TERMS = frozenset(spec.name for spec in REWARD_TERMS if not spec.kernel)
_FUNCTIONS = tuple(spec.function for spec in REWARD_TERMS)
_IS_KERNEL = np.array([spec.kernel for spec in REWARD_TERMS])


@jr.jit
def evaluate_terms(x: TermInputs, enabled: np.ndarray, sigmas: np.ndarray, out: np.ndarray) -> None:
    """Every enabled term's value into ``out`` (KERNEL_TERMS order); disabled terms are 0 and not computed."""
    i = 0
    for function in literal_unroll(_FUNCTIONS):
        if enabled[i] != 0.0:
            value = function(x)
            out[i] = exp_kernel(value, sigmas[i]) if _IS_KERNEL[i] else value
        else:
            out[i] = 0.0
        i += 1


@jr.jit
def remove_prop_contacts(contact_force: np.ndarray, state: np.ndarray, pairs: np.ndarray, out: np.ndarray) -> None:
    """``out`` = net contact forces (N, 3) less the task's robot-prop forces, read from ``state`` at
    ``pairs[k] = (body row, column)``. Both are world-frame forces on the robot body, so the
    difference is the force from everything else (the floor, other props, the robot itself)."""
    out[:] = contact_force
    for k in range(pairs.shape[0]):
        row, col = pairs[k, 0], pairs[k, 1]
        for i in range(3):
            out[row, i] -= state[col + i]


def soft_limits(limits: np.ndarray, factor: float) -> np.ndarray:
    """Shrink (J, 2) ranges about their centres by ``factor``."""
    centre = limits.mean(axis=1, keepdims=True)
    half = 0.5 * (limits[:, 1:] - limits[:, :1]) * factor
    return np.concatenate((centre - half, centre + half), axis=1)


def weight_vector(terms: dict, dt_scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(weights * dt_scale, sigmas, enabled as 0/1) over KERNEL_TERMS; terms not in ``terms`` are disabled."""
    weights = np.zeros(len(KERNEL_TERMS))
    sigmas = np.ones(len(KERNEL_TERMS))
    enabled = np.zeros(len(KERNEL_TERMS))
    for i, name in enumerate(KERNEL_TERMS):
        term = terms.get(name)
        if term is not None:
            weights[i] = term.weight * dt_scale
            enabled[i] = 1.0
            if term.sigma is not None:
                sigmas[i] = term.sigma
    return weights, sigmas, enabled
