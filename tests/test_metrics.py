"""Metric functions against hand-computed values, and the environment's per-step metrics against them."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from support.tracking import turning_clip

from zerowbc_envs import metrics
from zerowbc_envs.motion.clip import unpack_g_inter
from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv


def test_position_and_angle_errors_by_hand():
    robot = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]])
    ref = np.array([[[3.0, 4.0, 0.0], [1.0, 1.0, 2.0]]])
    assert metrics.mpjpe(robot, ref)[0] == pytest.approx((5.0 + 1.0) / 2)
    assert metrics.mpipe(robot, ref)[0] == pytest.approx(3.0)
    assert metrics.mpive(robot, ref)[0] == pytest.approx(3.0)
    q = np.array([[0.1, -0.2, 0.3]])
    q_ref = np.array([[0.0, 0.0, 0.0]])
    assert metrics.mpjae(q, q_ref)[0] == pytest.approx(0.2)
    assert metrics.mpjve(q, q_ref)[0] == pytest.approx(0.2)


def test_episode_accumulator_means_and_masks():
    acc = metrics.EpisodeMetrics(2)
    acc.add(np.array([[1.0, 2, 3, 4, 5], [10, 10, 10, 10, 10]]))
    acc.add(np.array([[3.0, 2, 1, 0, 5], [0, 0, 0, 0, 0]]), mask=np.array([True, False]))
    means = acc.means()
    assert means["mpjpe"].tolist() == [2.0, 10.0]
    assert means["mpipe"].tolist() == [2.0, 10.0]
    acc.reset(np.array([0]))
    assert acc.steps.tolist() == [0, 1]


def test_environment_metrics_match_the_definitions():
    clip = turning_clip(inter_offset=0.04)
    env = G1InteractiveTrackingEnv(dataclasses.replace(TrackingEnvConfig(), motions="builtin"), motions=[clip])
    env.reset(seed=2)
    sums = np.zeros(5)
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(env.reference_action())
        data, model = env.core.physics.datas[0], env.core.model
        frame = info["frame"]
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in g1.TRACKED_BODIES]
        inter = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in g1.INTERACTION_BODIES]
        order = [clip.body_index(n) for n in g1.TRACKED_BODIES]
        pos, vel, _ = unpack_g_inter(clip.g_inter[frame])
        joint_pos = data.qpos[env.core.indices.joint_qpos]
        joint_vel = data.qvel[env.core.indices.joint_qvel]
        lin_vel = np.empty((len(inter), 3))
        for k, body in enumerate(inter):
            v = np.zeros(6)
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, body, v, 0)
            lin_vel[k] = v[3:]
        expected = {
            "mpjpe": metrics.mpjpe(data.xpos[ids][None], clip.body_pos_w[frame, order][None])[0],
            "mpjae": metrics.mpjae(joint_pos[None], clip.joint_pos[frame][None])[0],
            "mpjve": metrics.mpjve(joint_vel[None], clip.joint_vel[frame][None])[0],
            "mpipe": metrics.mpipe(data.xpos[inter][None], pos[None])[0],
            "mpive": metrics.mpive(lin_vel[None], vel[None])[0],
        }
        for name, value in expected.items():
            assert info["metrics"][name] == pytest.approx(value, rel=1e-6, abs=1e-9), name
        sums += [info["metrics"][n] for n in metrics.METRIC_NAMES]
        assert not (terminated or truncated)
    np.testing.assert_allclose([env.core.episode_metrics.means()[n][0] for n in metrics.METRIC_NAMES], sums / 5)
