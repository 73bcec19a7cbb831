"""Reference state initialization: a reference frame plus uniform noise, as generalized coordinates."""

from __future__ import annotations

import math

from zerowbc_envs.tasks.tracking.reference import REF_COLUMNS
from zerowbc_envs.utils import jit_rotations as jr

_RP = REF_COLUMNS["root_pos"].start
_RQ = REF_COLUMNS["root_quat"].start
_RV = REF_COLUMNS["root_lin_vel"].start
_RW = REF_COLUMNS["root_ang_vel"].start
_JP = REF_COLUMNS["joint_pos"].start
_JV = REF_COLUMNS["joint_vel"].start
# Layout of the 41 noise draws: root position (3), roll/pitch/yaw (3), root linear velocity (3),
# root angular velocity (3), joints (29).
NOISE_DIM = 41


# Scratch of one reset: the orientation noise (4), the noisy orientation (4), the world and body
# angular velocities (3 + 3); a caller's array, so that the same source runs batched on torch.
WORK_DIM = 14


@jr.jit
def reference_state(row, noise, joint_limits, root_qpos, root_qvel, joint_qpos, joint_qvel, work, qpos, qvel):
    """Write the noisy reference state of one table ``row`` into ``qpos``/``qvel`` (zeroed first).

    The orientation noise is R = R_ref Rz(yaw) Ry(pitch) Rx(roll); the angular velocity noise is in
    the world frame; joints are clipped to ``joint_limits`` (J, 2). ``work``: (WORK_DIM,) scratch.
    """
    qpos[:] = 0.0
    qvel[:] = 0.0
    delta, quat, ang_w, ang_b = work[0:4], work[4:8], work[8:11], work[11:14]
    roll, pitch, yaw = noise[3], noise[4], noise[5]
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    delta[0] = cr * cp * cy + sr * sp * sy
    delta[1] = sr * cp * cy - cr * sp * sy
    delta[2] = cr * sp * cy + sr * cp * sy
    delta[3] = cr * cp * sy - sr * sp * cy
    jr.quat_mul(row[_RQ:_RQ + 4], delta, quat)
    for i in range(3):
        qpos[root_qpos[i]] = row[_RP + i] + noise[i]
        qvel[root_qvel[i]] = row[_RV + i] + noise[6 + i]
    for i in range(4):
        qpos[root_qpos[3 + i]] = quat[i]
    for i in range(3):
        ang_w[i] = row[_RW + i] + noise[9 + i]
    jr.rotate(quat, ang_w, ang_b, True)
    for i in range(3):
        qvel[root_qvel[3 + i]] = ang_b[i]
    for j in range(joint_qpos.shape[0]):
        qpos[joint_qpos[j]] = min(max(row[_JP + j] + noise[12 + j], joint_limits[j, 0]), joint_limits[j, 1])
        qvel[joint_qvel[j]] = row[_JV + j]
