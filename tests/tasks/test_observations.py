"""The 880-d actor layout and the critic, each slice checked against values built by hand (scipy rotations)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support.tracking import scipy_rot, six_d, turning_clip, yaw_quat_wxyz

from zerowbc_envs.motion.clip import unpack_g_inter
from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TrackingEnvConfig, ablation
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv
from zerowbc_envs.tasks.tracking.observations import TARGET_LAYOUT

QUIET = dataclasses.replace(TrackingEnvConfig(), reset_noise=ResetNoiseConfig(scale=0.0))


@pytest.fixture(scope="module")
def clip():
    return turning_clip(inter_offset=0.05)


def _place_robot(env, root_pos, root_quat, joint_pos, joint_vel, root_lin_vel, root_ang_vel_b):
    core = env.core
    qpos = np.zeros(core.model.nq)
    qvel = np.zeros(core.model.nv)
    qpos[core.indices.root_qpos] = np.concatenate((root_pos, root_quat))
    qpos[core.indices.joint_qpos] = joint_pos
    qvel[core.indices.root_qvel] = np.concatenate((root_lin_vel, root_ang_vel_b))
    qvel[core.indices.joint_qvel] = joint_vel
    core.physics.set_state(0, qpos, qvel, core.ctrl[0])


def _known_state(env, clip, frame, rng):
    env.reset(seed=0, options={"clip": 0, "start_frame": frame})
    env.core.action[0] = rng.normal(size=29)  # the previous action the observation reports
    state = {
        "root_pos": np.array([0.3, -0.2, 0.74]),
        "root_quat": (scipy_rot(yaw_quat_wxyz(1.1)) * scipy_rot(np.array([0.99, 0.05, -0.08, 0.0]))).as_quat(),
        "joint_pos": clip.joint_pos[frame] + rng.normal(scale=0.05, size=29),
        "joint_vel": rng.normal(size=29),
        "root_lin_vel": np.array([0.4, -0.1, 0.05]),
        "root_ang_vel_b": np.array([0.1, -0.3, 0.6]),
    }
    q = state["root_quat"]
    state["root_quat"] = np.concatenate((q[3:], q[:3]))  # scipy xyzw -> wxyz
    _place_robot(env, **state)
    return state


def _expected_target(clip, frame, root_pos, robot_yaw):
    """The 98-d target of reference frame ``frame`` for a robot at root_pos heading robot_yaw."""
    frame = min(frame, clip.num_frames - 1)
    heading = scipy_rot(yaw_quat_wxyz(robot_yaw))
    pos, vel, ang = unpack_g_inter(clip.g_inter[frame])
    g_inter = np.concatenate((
        heading.inv().apply(pos - root_pos).reshape(-1),
        heading.inv().apply(vel).reshape(-1),
        heading.inv().apply(ang),
    ))
    ori = six_d(heading.inv() * scipy_rot(clip.root_quat[frame]))
    return np.concatenate((clip.joint_pos[frame], clip.joint_vel[frame], g_inter, [clip.root_pos[frame, 2]], ori))


def test_policy_slices_hold_the_right_quantities(clip):
    env = G1InteractiveTrackingEnv(QUIET, motions=[clip])
    rng = np.random.default_rng(3)
    frame = 40
    state = _known_state(env, clip, frame, rng)
    obs = env.core.observe()["policy"][0].astype(np.float64)
    layout = env.observation_structure["policy"]
    assert obs.shape == (880,)
    assert layout["command"] == slice(0, 784) and layout["prev_actions"].stop == 880

    robot = scipy_rot(state["root_quat"])
    robot_yaw = robot.as_euler("ZYX")[0]
    expected_targets = [_expected_target(clip, frame + k, state["root_pos"], robot_yaw)
                        for k in (0, 1, 2, 5, 10, 15, 20, 25)]
    np.testing.assert_allclose(obs[layout["current_target"]], expected_targets[0], atol=2e-5)
    np.testing.assert_allclose(obs[layout["short_future_targets"]], np.concatenate(expected_targets[1:3]), atol=2e-5)
    np.testing.assert_allclose(obs[layout["long_future_targets"]], np.concatenate(expected_targets[3:]), atol=2e-5)

    anchor = six_d(robot.inv() * scipy_rot(clip.root_quat[frame]))
    np.testing.assert_allclose(obs[layout["motion_anchor_ori_b"]], anchor, atol=1e-6)
    np.testing.assert_allclose(obs[layout["base_ang_vel"]], state["root_ang_vel_b"], atol=1e-6)
    np.testing.assert_allclose(obs[layout["joint_pos"]], state["joint_pos"] - env.core.default_joint_pos, atol=1e-6)
    np.testing.assert_allclose(obs[layout["joint_vel"]], state["joint_vel"], atol=1e-5)
    np.testing.assert_allclose(obs[layout["prev_actions"]], env.core.action[0], atol=1e-6)


def test_g_inter_comes_from_the_human_targets_not_the_robot_reference(clip):
    env = G1InteractiveTrackingEnv(QUIET, motions=[clip])
    env.reset(seed=0, options={"clip": 0, "start_frame": 10})
    obs = env.core.observe()["policy"][0]
    g = obs[TARGET_LAYOUT["g_inter"]]
    # The robot stands exactly on the reference: its own wrist would be at the robot reference, the
    # target is shifted by the synthetic human offset (2 x 0.05 m along (1, -0.5, 0.25) for the left wrist).
    heading = scipy_rot(yaw_quat_wxyz(scipy_rot(clip.root_quat[10]).as_euler("ZYX")[0]))
    robot_wrist = clip.body_pos_w[10, clip.body_index("left_wrist_yaw_link")] - clip.root_pos[10]
    offset = heading.inv().apply(0.1 * np.array([1.0, -0.5, 0.25]))
    np.testing.assert_allclose(g[3:6], heading.inv().apply(robot_wrist) + offset, atol=1e-5)


def test_critic_holds_clean_privileged_terms(clip):
    config = dataclasses.replace(QUIET, observation_noise=dataclasses.replace(
        QUIET.observation_noise, enabled=True))
    env = G1InteractiveTrackingEnv(config, motions=[clip])
    rng = np.random.default_rng(5)
    state = _known_state(env, clip, 30, rng)
    obs = env.core.observe(rngs=[np.random.default_rng(0)])
    policy, critic = obs["policy"][0], obs["critic"][0].astype(np.float64)
    layout = env.observation_structure["critic"]
    assert critic.shape == (1149,)
    clean = env.core.observe()["policy"][0]
    # The actor's proprioception is noisy, the critic's copy is not; the command is never noised.
    assert not np.allclose(policy, clean)
    np.testing.assert_array_equal(policy[:784], clean[:784])
    np.testing.assert_array_equal(critic[layout["policy_terms"]], clean)
    robot = scipy_rot(state["root_quat"])
    np.testing.assert_allclose(critic[layout["base_lin_vel"]], robot.inv().apply(state["root_lin_vel"]), atol=1e-6)
    assert critic[layout["root_height"]][0] == pytest.approx(state["root_pos"][2], abs=1e-6)
    data = env.core.physics.datas[0]
    import mujoco

    ids = [mujoco.mj_name2id(env.core.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in g1.TRACKED_BODIES]
    expected = robot.inv().apply(data.xpos[ids] - data.xpos[ids[0]]).reshape(-1)
    np.testing.assert_allclose(critic[layout["body_pos_b"]], expected, atol=1e-6)
    ref_pos = clip.body_pos_w[30]
    expected_ref = scipy_rot(clip.root_quat[30]).inv().apply(ref_pos - ref_pos[0]).reshape(-1)
    np.testing.assert_allclose(critic[layout["body_pos_ref_b"]], expected_ref, atol=1e-6)
    np.testing.assert_allclose(critic[layout["physics_params"]], env.core.nominal_params.vector(), atol=1e-6)


@pytest.mark.parametrize("variant, zeroed", [
    ("wo_curr", "current_target"), ("wo_fc", "long_future_targets"),
])
def test_ablations_zero_their_slices_and_keep_the_layout(clip, variant, zeroed):
    env = G1InteractiveTrackingEnv(ablation(variant, QUIET), motions=[clip])
    obs, _ = env.reset(seed=0)
    layout = env.observation_structure["policy"]
    assert obs["policy"].shape == (880,)
    assert np.all(obs["policy"][layout[zeroed]] == 0)
    other = "short_future_targets"
    assert np.any(obs["policy"][layout[other]] != 0)


def test_wo_interact_zeroes_g_inter_everywhere(clip):
    env = G1InteractiveTrackingEnv(ablation("wo_interact", QUIET), motions=[clip])
    obs, _ = env.reset(seed=0)
    targets = obs["policy"][:784].reshape(8, 98)
    assert np.all(targets[:, TARGET_LAYOUT["g_inter"]] == 0)
    assert np.any(targets[:, TARGET_LAYOUT["joint_pos_ref"]] != 0)
    assert set(env.core.active_term_columns) >= {"body_pos", "anchor_pos"}
    assert "wrist_pos" not in env.core.active_term_columns
