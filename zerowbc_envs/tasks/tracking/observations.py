"""Observation terms of the tracking task: layouts and per-environment kernels (numba).

Actor (``policy``, 880): command 784 = current target (98) + short-horizon targets
(2 x 98) + long-horizon targets (5 x 98), then proprioception 96 =
motion_anchor_ori_b (6) + base_ang_vel (3) + joint_pos (29, relative to default) +
joint_vel (29) + prev_actions (29).

Per-frame target (98): q_ref (29), qdot_ref (29), g_inter (33) in the robot's
current heading frame (positions relative to the robot's root), reference root
height (1), reference root orientation in the heading frame as a 6-D rotation (6).

Critic (``critic``): the actor terms without noise, then base linear velocity (body
frame), root height, tracked-body positions and 6-D orientations in the anchor (pelvis)
frame, the same for the reference in its anchor frame, foot contact forces and the
randomized physical parameters.

Each ``write_*`` kernel fills one slice of an output row in place; the step kernel in
:mod:`zerowbc_envs.tasks.tracking.kernel` calls them for every environment.
"""

from __future__ import annotations

import math

import numpy as np

from zerowbc_envs.motion.clip import G_INTER_DIM
from zerowbc_envs.robots.g1 import JOINT_NAMES, TRACKED_BODIES
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.utils import jit_rotations as jr

N_JOINTS = len(JOINT_NAMES)
N_BODIES = len(TRACKED_BODIES)
N_INTER = 5


def _layout(parts: list[tuple[str, int]]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in parts:
        out[name] = slice(start, start + size)
        start += size
    return out


TARGET_LAYOUT = _layout([
    ("joint_pos_ref", N_JOINTS), ("joint_vel_ref", N_JOINTS), ("g_inter", G_INTER_DIM),
    ("root_height_ref", 1), ("root_ori_ref_6d", 6),
])
TARGET_DIM = TARGET_LAYOUT["root_ori_ref_6d"].stop  # 98

PROPRIO_LAYOUT = _layout([
    ("motion_anchor_ori_b", 6), ("base_ang_vel", 3), ("joint_pos", N_JOINTS), ("joint_vel", N_JOINTS),
    ("prev_actions", N_JOINTS),
])
PROPRIO_DIM = PROPRIO_LAYOUT["prev_actions"].stop  # 96

N_PHYSICS_PARAMS = 7  # friction, torso added mass, torso CoM offset (3), mean kp scale, mean kd scale
CRITIC_EXTRA_LAYOUT = _layout([
    ("base_lin_vel", 3), ("root_height", 1),
    ("body_pos_b", 3 * N_BODIES), ("body_ori_b", 6 * N_BODIES),
    ("body_pos_ref_b", 3 * N_BODIES), ("body_ori_ref_b", 6 * N_BODIES),
    ("foot_contact_forces", 6), ("physics_params", N_PHYSICS_PARAMS),
])
CRITIC_EXTRA_DIM = CRITIC_EXTRA_LAYOUT["physics_params"].stop


def policy_layout(n_current: int, n_short: int, n_long: int) -> dict[str, slice]:
    """Slices of the actor vector: the three command groups, then the proprioceptive terms."""
    command = _layout([
        ("current_target", n_current * TARGET_DIM),
        ("short_future_targets", n_short * TARGET_DIM),
        ("long_future_targets", n_long * TARGET_DIM),
    ])
    start = command["long_future_targets"].stop
    proprio = {name: slice(s.start + start, s.stop + start) for name, s in PROPRIO_LAYOUT.items()}
    return {**command, "command": slice(0, start), **proprio}


def critic_layout(policy_dim: int) -> dict[str, slice]:
    extras = {name: slice(s.start + policy_dim, s.stop + policy_dim) for name, s in CRITIC_EXTRA_LAYOUT.items()}
    return {"policy_terms": slice(0, policy_dim), **extras}


# Reference-row column starts used by the kernels (ints, so numba sees constants).
_R_JP = REF_COLUMNS["joint_pos"].start
_R_JV = REF_COLUMNS["joint_vel"].start
_R_RP = REF_COLUMNS["root_pos"].start
_R_RQ = REF_COLUMNS["root_quat"].start
_R_BP = REF_COLUMNS["body_pos_w"].start
_R_BQ = REF_COLUMNS["body_quat_w"].start
_R_IP = REF_COLUMNS["inter_pos_w"].start
_R_IV = REF_COLUMNS["inter_vel_w"].start
_R_IW = REF_COLUMNS["inter_root_ang_vel_w"].start
_T_GI = TARGET_LAYOUT["g_inter"].start
_T_RH = TARGET_LAYOUT["root_height_ref"].start
_T_RO = TARGET_LAYOUT["root_ori_ref_6d"].start
_P_AO = PROPRIO_LAYOUT["motion_anchor_ori_b"].start
_P_AV = PROPRIO_LAYOUT["base_ang_vel"].start
_P_JP = PROPRIO_LAYOUT["joint_pos"].start
_P_JV = PROPRIO_LAYOUT["joint_vel"].start
_P_PA = PROPRIO_LAYOUT["prev_actions"].start


@jr.jit
def write_target(ref: np.ndarray, root_pos: np.ndarray, yaw: float, include_interaction: bool,
                 out: np.ndarray, scratch: np.ndarray) -> None:
    """One 98-d target from a reference row, in the heading frame (yaw) of a robot at root_pos.

    ``scratch`` is a work array of at least 8 floats (avoids allocations in the step kernel).
    """
    for j in range(N_JOINTS):
        out[j] = ref[_R_JP + j]
        out[N_JOINTS + j] = ref[_R_JV + j]
    c, s = math.cos(-yaw), math.sin(-yaw)
    if include_interaction:
        for k in range(N_INTER):
            dx = ref[_R_IP + 3 * k] - root_pos[0]
            dy = ref[_R_IP + 3 * k + 1] - root_pos[1]
            out[_T_GI + 3 * k] = c * dx - s * dy
            out[_T_GI + 3 * k + 1] = s * dx + c * dy
            out[_T_GI + 3 * k + 2] = ref[_R_IP + 3 * k + 2] - root_pos[2]
            vx, vy = ref[_R_IV + 3 * k], ref[_R_IV + 3 * k + 1]
            out[_T_GI + 3 * N_INTER + 3 * k] = c * vx - s * vy
            out[_T_GI + 3 * N_INTER + 3 * k + 1] = s * vx + c * vy
            out[_T_GI + 3 * N_INTER + 3 * k + 2] = ref[_R_IV + 3 * k + 2]
        wx, wy = ref[_R_IW], ref[_R_IW + 1]
        out[_T_GI + 6 * N_INTER] = c * wx - s * wy
        out[_T_GI + 6 * N_INTER + 1] = s * wx + c * wy
        out[_T_GI + 6 * N_INTER + 2] = ref[_R_IW + 2]
    else:
        for i in range(G_INTER_DIM):
            out[_T_GI + i] = 0.0
    out[_T_RH] = ref[_R_RP + 2]
    heading, q = scratch[0:4], scratch[4:8]
    heading[0], heading[1], heading[2], heading[3] = math.cos(-0.5 * yaw), 0.0, 0.0, math.sin(-0.5 * yaw)
    jr.quat_mul(heading, ref[_R_RQ:_R_RQ + 4], q)
    jr.to_6d(q, out[_T_RO:_T_RO + 6])


@jr.jit
def write_proprioception(root_quat: np.ndarray, root_quat_ref: np.ndarray, ang_vel_b: np.ndarray,
                         joint_pos: np.ndarray, default_joint_pos: np.ndarray, joint_vel: np.ndarray,
                         last_action: np.ndarray, out: np.ndarray, scratch: np.ndarray) -> None:
    """The 96 proprioceptive values in PROPRIO_LAYOUT order."""
    q = scratch[0:4]
    jr.quat_conj_mul(root_quat, root_quat_ref, q)
    jr.to_6d(q, out[_P_AO:_P_AO + 6])
    for i in range(3):
        out[_P_AV + i] = ang_vel_b[i]
    for j in range(N_JOINTS):
        out[_P_JP + j] = joint_pos[j] - default_joint_pos[j]
        out[_P_JV + j] = joint_vel[j]
        out[_P_PA + j] = last_action[j]


@jr.jit
def write_bodies_in_anchor(body_pos: np.ndarray, body_quat: np.ndarray, anchor: int,
                           pos_out: np.ndarray, ori_out: np.ndarray, scratch: np.ndarray) -> None:
    """Body positions (N, 3) and orientations (6-D) relative to body ``anchor``, flattened."""
    qa = body_quat[anchor]
    d, p, q = scratch[0:3], scratch[3:6], scratch[6:10]
    for n in range(body_pos.shape[0]):
        for i in range(3):
            d[i] = body_pos[n, i] - body_pos[anchor, i]
        jr.rotate(qa, d, p, True)
        for i in range(3):
            pos_out[3 * n + i] = p[i]
        jr.quat_conj_mul(qa, body_quat[n], q)
        jr.to_6d(q, ori_out[6 * n:6 * n + 6])


@jr.jit
def reference_body_arrays(ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) positions and (N, 4) orientations of the tracked bodies in one reference row (views)."""
    return (np.ascontiguousarray(ref[_R_BP:_R_BP + 3 * N_BODIES]).reshape(N_BODIES, 3),
            np.ascontiguousarray(ref[_R_BQ:_R_BQ + 4 * N_BODIES]).reshape(N_BODIES, 4))
