"""The per-step evaluation kernel: observations, reward terms, failures and metrics for a batch.

One compiled call per control step replaces a few hundred small numpy calls, so that a
single environment costs little more than its physics. The kernel only composes the term
functions of :mod:`observations`, :mod:`rewards` and :mod:`terminations`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zerowbc_envs.robots.g1 import G1Indices
from zerowbc_envs.tasks.tracking import observations as obs
from zerowbc_envs.tasks.tracking import rewards as rew
from zerowbc_envs.tasks.tracking import terminations as term
from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.utils import jit_rotations as jr

METRIC_COLUMNS: tuple[str, ...] = ("mpjpe", "mpjae", "mpjve", "mpipe", "mpive")
N_TERMS = len(rew.KERNEL_TERMS)
_R_IP = REF_COLUMNS["inter_pos_w"].start
_R_IV = REF_COLUMNS["inter_vel_w"].start
_R_JP = REF_COLUMNS["joint_pos"].start
_R_JV = REF_COLUMNS["joint_vel"].start
_R_BP = REF_COLUMNS["body_pos_w"].start
REF_COLUMNS_ROOT_QUAT = REF_COLUMNS["root_quat"].start
N_J = obs.N_JOINTS
N_B = obs.N_BODIES


@dataclass(frozen=True)
class StateIndex:
    """Index arrays into one row of the physics state buffer [qpos | qvel | sensordata]."""

    root_qpos: np.ndarray
    root_qvel: np.ndarray
    joint_qpos: np.ndarray
    joint_qvel: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    body_linvel: np.ndarray
    body_angvel: np.ndarray
    contact_force: np.ndarray

    @classmethod
    def from_indices(cls, indices: G1Indices, nq: int, nv: int) -> StateIndex:
        s = nq + nv
        return cls(indices.root_qpos, indices.root_qvel + nq, indices.joint_qpos, indices.joint_qvel + nq,
                   indices.body_pos + s, indices.body_quat + s, indices.body_linvel + s, indices.body_angvel + s,
                   indices.contact_force + s)


@jr.jit
def _gather(row: np.ndarray, index: np.ndarray, out: np.ndarray) -> None:
    flat_index = index.reshape(-1)
    flat_out = out.reshape(-1)
    for i in range(flat_index.shape[0]):
        flat_out[i] = row[flat_index[i]]


@jr.jit
def _metrics(body_pos, joint_pos, joint_vel, body_vel, ref, inter, out) -> None:
    e = 0.0
    for n in range(N_B):
        e += np.sqrt((body_pos[n, 0] - ref[_R_BP + 3 * n]) ** 2 + (body_pos[n, 1] - ref[_R_BP + 3 * n + 1]) ** 2
                     + (body_pos[n, 2] - ref[_R_BP + 3 * n + 2]) ** 2)
    out[0] = e / N_B
    ea = 0.0
    ev = 0.0
    for j in range(N_J):
        ea += abs(joint_pos[j] - ref[_R_JP + j])
        ev += abs(joint_vel[j] - ref[_R_JV + j])
    out[1] = ea / N_J
    out[2] = ev / N_J
    ep = 0.0
    eq = 0.0
    for k in range(inter.shape[0]):
        ep += np.sqrt(rew.sq_dist(body_pos[inter[k]], ref, _R_IP + 3 * k))
        eq += np.sqrt(rew.sq_dist(body_vel[inter[k]], ref, _R_IV + 3 * k))
    out[3] = ep / inter.shape[0]
    out[4] = eq / inter.shape[0]


@jr.jit
def evaluate_batch(
    state, table, row_start, row_last, frame, offsets, action, prev_action, params,
    i_root_qpos, i_root_qvel, i_joint_qpos, i_joint_qvel, i_body_pos, i_body_quat, i_body_linvel, i_body_angvel,
    i_contact, undesired, feet, inter, default_joint_pos, soft_limits, sigmas, contact_threshold, thresholds, flags,
    policy_out, critic_out, terms_out, fail_out, metrics_out,
):
    """Fill the output rows of every environment.

    The reference rows of environment b are ``table[min(row_start[b] + frame[b] + offsets, row_last[b])]``:
    offset 0 first (the current frame, for rewards and failures), then the command frames. ``flags`` = (n_current, n_short, include_current, include_long, include_interaction,
    terminations_enabled); ``thresholds`` = (anchor height, anchor orientation, end-effector height).
    """
    n_env = state.shape[0]
    n_cmd = offsets.shape[0] - 1
    n_current, n_short = flags[0], flags[1]
    include_current, include_long, include_interaction = flags[2] != 0, flags[3] != 0, flags[4] != 0
    policy_dim = policy_out.shape[1]
    command_dim = n_cmd * obs.TARGET_DIM
    root_qpos = np.empty(7)
    root_qvel = np.empty(6)
    joint_pos = np.empty(N_J)
    joint_vel = np.empty(N_J)
    body_pos = np.empty((N_B, 3))
    body_quat = np.empty((N_B, 4))
    body_vel = np.empty((N_B, 3))
    body_ang = np.empty((N_B, 3))
    contact = np.empty(i_contact.shape)
    ang_w = np.empty(3)
    lin_b = np.empty(3)
    for b in range(n_env):
        s = state[b]
        _gather(s, i_root_qpos, root_qpos)
        _gather(s, i_root_qvel, root_qvel)
        _gather(s, i_joint_qpos, joint_pos)
        _gather(s, i_joint_qvel, joint_vel)
        _gather(s, i_body_pos, body_pos)
        _gather(s, i_body_quat, body_quat)
        _gather(s, i_body_linvel, body_vel)
        _gather(s, i_body_angvel, body_ang)
        _gather(s, i_contact, contact)
        root_pos, root_quat = root_qpos[0:3], root_qpos[3:7]
        ref = table[min(row_start[b] + frame[b], row_last[b])]
        yaw = jr.yaw_of(root_quat)
        policy = policy_out[b]
        for k in range(n_cmd):
            target = policy[k * obs.TARGET_DIM:(k + 1) * obs.TARGET_DIM]
            zeroed = (k < n_current and not include_current) or (k >= n_current + n_short and not include_long)
            if zeroed:
                target[:] = 0.0
            else:
                row = table[min(row_start[b] + frame[b] + offsets[1 + k], row_last[b])]
                obs.write_target(row, root_pos, yaw, include_interaction, target)
        obs.write_proprioception(root_quat, ref[REF_COLUMNS_ROOT_QUAT:REF_COLUMNS_ROOT_QUAT + 4], root_qvel[3:6],
                                 joint_pos, default_joint_pos, joint_vel, action[b], policy[command_dim:])
        critic = critic_out[b]
        critic[:policy_dim] = policy
        extra = critic[policy_dim:]
        jr.rotate(root_quat, root_qvel[0:3], lin_b, True)
        extra[0:3] = lin_b
        extra[3] = root_pos[2]
        o = 4
        obs.write_bodies_in_anchor(body_pos, body_quat, rew.ANCHOR, extra[o:o + 3 * N_B],
                                   extra[o + 3 * N_B:o + 9 * N_B])
        o += 9 * N_B
        ref_pos, ref_quat = obs.reference_body_arrays(ref)
        obs.write_bodies_in_anchor(ref_pos, ref_quat, rew.ANCHOR, extra[o:o + 3 * N_B],
                                   extra[o + 3 * N_B:o + 9 * N_B])
        o += 9 * N_B
        for f in range(feet.shape[0]):
            extra[o + 3 * f:o + 3 * f + 3] = contact[feet[f]]
        o += 3 * feet.shape[0]
        extra[o:o + params.shape[1]] = params[b]

        jr.rotate(root_quat, root_qvel[3:6], ang_w, False)
        terms = terms_out[b]
        rew.interaction_terms(body_pos, body_vel, ang_w, joint_pos, joint_vel, ref, sigmas, terms)
        rew.general_terms(body_pos, body_quat, body_vel, body_ang,
                          extra[4:4 + 3 * N_B], extra[4 + 3 * N_B:4 + 9 * N_B],
                          extra[4 + 9 * N_B:4 + 12 * N_B], extra[4 + 12 * N_B:4 + 18 * N_B], ref, sigmas, terms)
        terms[14] = rew.action_rate(action[b], prev_action[b])
        terms[15] = rew.joint_limit(joint_pos, soft_limits)
        terms[16] = rew.undesired_contacts(contact, undesired, contact_threshold)

        enabled = flags[5] != 0
        fail_out[b, 0] = enabled and term.anchor_height_error(body_pos, ref) > thresholds[0]
        fail_out[b, 1] = enabled and term.anchor_orientation_error(body_quat, ref) > thresholds[1]
        fail_out[b, 2] = enabled and term.end_effector_height_error(body_pos, ref) > thresholds[2]
        _metrics(body_pos, joint_pos, joint_vel, body_vel, ref, inter, metrics_out[b])

