"""Reference state initialization against scipy rotations."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from support.tracking import scipy_rot, turning_clip

from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.tracking.reference import ReferenceBank
from zerowbc_envs.tasks.tracking.reset import NOISE_DIM, WORK_DIM, reference_state


def test_noisy_reference_state_by_hand():
    clip = turning_clip()
    bank = ReferenceBank([clip], 0.02)
    model = g1.build_g1_model()
    idx = g1.G1Indices.from_model(model)
    rng = np.random.default_rng(0)
    noise = rng.uniform(-0.2, 0.2, NOISE_DIM)
    limits = np.tile([-0.5, 0.5], (29, 1))
    qpos, qvel = np.empty(model.nq), np.empty(model.nv)
    frame = 33
    reference_state(bank.table[frame], noise, limits, idx.root_qpos, idx.root_qvel, idx.joint_qpos, idx.joint_qvel,
                    np.empty(WORK_DIM), qpos, qvel)
    np.testing.assert_allclose(qpos[idx.root_qpos[:3]], clip.root_pos[frame] + noise[:3])
    roll, pitch, yaw = noise[3:6]
    expected = scipy_rot(clip.root_quat[frame]) * Rotation.from_euler("ZYX", [yaw, pitch, roll])
    got = scipy_rot(qpos[idx.root_qpos[3:]])
    assert (expected.inv() * got).magnitude() < 1e-9
    np.testing.assert_allclose(qvel[idx.root_qvel[:3]], clip.root_lin_vel[frame] + noise[6:9])
    np.testing.assert_allclose(got.apply(qvel[idx.root_qvel[3:]]), clip.root_ang_vel[frame] + noise[9:12], atol=1e-12)
    np.testing.assert_allclose(qpos[idx.joint_qpos], np.clip(clip.joint_pos[frame] + noise[12:], -0.5, 0.5))
    np.testing.assert_allclose(qvel[idx.joint_qvel], clip.joint_vel[frame])
