"""Reward terms of the tracking task: one small kernel per term, weights only in the config.

Kernel terms are exp(-err^2 / sigma^2) with err^2 the mean over the bodies (or joints)
of the squared error. Interaction terms compare world-frame quantities of the robot
with the human-derived targets g_inter (DESIGN.md); the general (BeyondMimic) terms
compare anchor-relative bodies. Penalties return counts or norms; their (negative)
weights come from the config. Every function handles one environment (numba).
"""

from __future__ import annotations

import math

import numpy as np

from zerowbc_envs.robots.g1 import INTERACTION_BODIES, INTERACTION_KEYS, TRACKED_BODIES
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.utils import jit_rotations as jr

# Where the interaction bodies sit among the tracked bodies, and which g_inter rows are which.
INTER_IN_TRACKED = np.array([TRACKED_BODIES.index(name) for name in INTERACTION_BODIES])
ROOT = INTERACTION_KEYS.index("root")
WRISTS = (INTERACTION_KEYS.index("left_wrist"), INTERACTION_KEYS.index("right_wrist"))
FEET = (INTERACTION_KEYS.index("left_foot"), INTERACTION_KEYS.index("right_foot"))
ANCHOR = TRACKED_BODIES.index("pelvis")
N_BODIES = len(TRACKED_BODIES)

# Order of the term columns the step kernel writes; the config refers to terms by these names.
KERNEL_TERMS: tuple[str, ...] = (
    "wrist_pos", "wrist_vel", "foot_pos", "foot_vel", "root_pos", "root_ang_vel", "joint_pos", "joint_vel",
    "anchor_pos", "anchor_ori", "body_pos", "body_ori", "body_lin_vel", "body_ang_vel",
    "action_rate", "joint_limit", "undesired_contacts",
)
PENALTY_TERMS = frozenset({"action_rate", "joint_limit", "undesired_contacts"})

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
def interaction_terms(body_pos: np.ndarray, body_vel: np.ndarray, root_ang_vel_w: np.ndarray,
                      joint_pos: np.ndarray, joint_vel: np.ndarray, ref: np.ndarray, sigma: np.ndarray,
                      out: np.ndarray) -> None:
    """The paper's task table, written to out[0:8] (KERNEL_TERMS order)."""
    out[0] = exp_kernel(pair_error(body_pos, _I_LW, _I_RW, ref, _R_IP, 1, 2), sigma[0])
    out[1] = exp_kernel(pair_error(body_vel, _I_LW, _I_RW, ref, _R_IV, 1, 2), sigma[1])
    out[2] = exp_kernel(pair_error(body_pos, _I_LF, _I_RF, ref, _R_IP, 3, 4), sigma[2])
    out[3] = exp_kernel(pair_error(body_vel, _I_LF, _I_RF, ref, _R_IV, 3, 4), sigma[3])
    out[4] = exp_kernel(sq_dist(body_pos[_I_ROOT], ref, _R_IP), sigma[4])
    out[5] = exp_kernel(sq_dist(root_ang_vel_w, ref, _R_IW), sigma[5])
    n = joint_pos.shape[0]
    e_pos = 0.0
    e_vel = 0.0
    for j in range(n):
        e_pos += (joint_pos[j] - ref[_R_JP + j]) ** 2
        e_vel += (joint_vel[j] - ref[_R_JV + j]) ** 2
    out[6] = exp_kernel(e_pos / n, sigma[6])
    out[7] = exp_kernel(e_vel / n, sigma[7])


@jr.jit
def general_terms(body_pos: np.ndarray, body_quat: np.ndarray, body_vel: np.ndarray, body_ang_vel: np.ndarray,
                  body_pos_b: np.ndarray, body_ori_b: np.ndarray, ref_pos_b: np.ndarray, ref_ori_b: np.ndarray,
                  ref: np.ndarray, sigma: np.ndarray, out: np.ndarray, scratch: np.ndarray) -> None:
    """The field's standard tracking terms, written to out[8:14]; ``*_b`` are anchor-relative (flattened).

    ``scratch`` is a work array of at least 8 floats.
    """
    out[8] = exp_kernel(sq_dist(body_pos[ANCHOR], ref, _R_BP + 3 * ANCHOR), sigma[8])
    qa_ref = ref[_R_BQ + 4 * ANCHOR:_R_BQ + 4 * ANCHOR + 4]
    out[9] = exp_kernel(jr.angle_between(body_quat[ANCHOR], qa_ref) ** 2, sigma[9])
    e_pos = 0.0
    e_ori = 0.0
    e_vel = 0.0
    e_ang = 0.0
    q, q_ref = scratch[0:4], scratch[4:8]
    for n in range(N_BODIES):
        e_pos += (body_pos_b[3 * n] - ref_pos_b[3 * n]) ** 2 + (body_pos_b[3 * n + 1] - ref_pos_b[3 * n + 1]) ** 2 \
            + (body_pos_b[3 * n + 2] - ref_pos_b[3 * n + 2]) ** 2
        jr.quat_conj_mul(body_quat[ANCHOR], body_quat[n], q)
        jr.quat_conj_mul(qa_ref, ref[_R_BQ + 4 * n:_R_BQ + 4 * n + 4], q_ref)
        e_ori += jr.angle_between(q, q_ref) ** 2
        e_vel += sq_dist(body_vel[n], ref, _R_BV + 3 * n)
        e_ang += sq_dist(body_ang_vel[n], ref, _R_BW + 3 * n)
    out[10] = exp_kernel(e_pos / N_BODIES, sigma[10])
    out[11] = exp_kernel(e_ori / N_BODIES, sigma[11])
    out[12] = exp_kernel(e_vel / N_BODIES, sigma[12])
    out[13] = exp_kernel(e_ang / N_BODIES, sigma[13])


@jr.jit
def action_rate(action: np.ndarray, prev_action: np.ndarray) -> float:
    total = 0.0
    for j in range(action.shape[0]):
        total += (action[j] - prev_action[j]) ** 2
    return total


@jr.jit
def joint_limit(joint_pos: np.ndarray, soft_limits: np.ndarray) -> float:
    """Number of joints outside their soft limits."""
    count = 0.0
    for j in range(joint_pos.shape[0]):
        if joint_pos[j] < soft_limits[j, 0] or joint_pos[j] > soft_limits[j, 1]:
            count += 1.0
    return count


@jr.jit
def undesired_contacts(contact_force: np.ndarray, bodies: np.ndarray, threshold: float) -> float:
    """Number of listed bodies whose net contact force exceeds ``threshold``."""
    count = 0.0
    for i in bodies:
        f = contact_force[i]
        if f[0] * f[0] + f[1] * f[1] + f[2] * f[2] > threshold * threshold:
            count += 1.0
    return count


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


def weight_vector(terms: dict, dt_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(weights * dt_scale, sigmas) over KERNEL_TERMS; inactive terms get weight 0."""
    weights = np.zeros(len(KERNEL_TERMS))
    sigmas = np.ones(len(KERNEL_TERMS))
    for i, name in enumerate(KERNEL_TERMS):
        term = terms.get(name)
        if term is not None:
            weights[i] = term.weight * dt_scale
            if term.sigma is not None:
                sigmas[i] = term.sigma
    return weights, sigmas
