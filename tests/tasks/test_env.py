"""The single environment: rewards, terminations, truncations, determinism, resets and bad input."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from support.tracking import scipy_rot, standing_clip, turning_clip

import zerowbc_envs
from zerowbc_envs.motion.clip import unpack_g_inter
from zerowbc_envs.robots import g1
from zerowbc_envs.tasks.tracking.config import (
    GENERAL_TERMS,
    DomainRandomizationConfig,
    ObservationNoiseConfig,
    ResetNoiseConfig,
    RewardConfig,
    RewardTerm,
    TrackingEnvConfig,
)
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv

QUIET = dataclasses.replace(TrackingEnvConfig(), reset_noise=ResetNoiseConfig(scale=0.0))
NOISY = dataclasses.replace(
    TrackingEnvConfig(),
    domain_randomization=DomainRandomizationConfig(enabled=True, push_interval_s=(0.1, 0.3)),
    observation_noise=ObservationNoiseConfig(enabled=True),
)


@pytest.fixture(scope="module")
def clips():
    return [turning_clip(inter_offset=0.03), standing_clip()]


def test_registered_with_gymnasium():
    env = gym.make(zerowbc_envs.TRACKING_ENV_ID)
    assert env.spec.max_episode_steps is None  # the env truncates itself at episode_length_s
    assert env.unwrapped.core.max_episode_steps == 500
    assert isinstance(env.unwrapped, G1InteractiveTrackingEnv)
    obs, info = env.reset(seed=1)
    assert obs["policy"].shape == (880,) and obs["policy"].dtype == np.float32
    assert info["clip_name"] in env.unwrapped.clip_names
    env.close()


def test_reward_is_the_weighted_sum_of_its_logged_terms(clips):
    env = G1InteractiveTrackingEnv(TrackingEnvConfig(), motions=clips)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    weights = {name: term.weight for name, term in env.config.rewards.active().items()}
    assert set(weights) == {"wrist_pos", "wrist_vel", "foot_pos", "foot_vel", "root_pos", "root_ang_vel",
                            "joint_pos", "joint_vel", "action_rate", "joint_limit", "undesired_contacts"}
    for _ in range(40):
        _, reward, terminated, truncated, info = env.step(env.reference_action() + rng.normal(0, 0.3, 29))
        expected = sum(weights[n] * v for n, v in info["reward_terms"].items()) * env.config.control_dt
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12)
        if terminated or truncated:
            env.reset()


def test_interaction_terms_match_hand_computed_world_errors(clips):
    env = G1InteractiveTrackingEnv(QUIET, motions=clips)
    env.reset(seed=0, options={"clip": 0, "start_frame": 20})
    _, _, _, _, info = env.step(env.reference_action())
    data, model = env.core.physics.datas[0], env.core.model
    frame = info["frame"]
    pos, vel, ang = unpack_g_inter(clips[0].g_inter[frame])

    def body(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    wrists = data.xpos[[body("left_wrist_yaw_link"), body("right_wrist_yaw_link")]]
    err = np.mean(np.sum((wrists - pos[1:3]) ** 2, axis=-1))
    assert info["reward_terms"]["wrist_pos"] == pytest.approx(np.exp(-err / 0.3**2), rel=1e-9)
    root_err = np.sum((data.xpos[body("pelvis")] - pos[0]) ** 2)
    assert info["reward_terms"]["root_pos"] == pytest.approx(np.exp(-root_err / 0.2**2), rel=1e-9)
    indices = env.core.indices
    q_err = np.mean((data.qpos[indices.joint_qpos] - clips[0].joint_pos[frame]) ** 2)
    assert info["reward_terms"]["joint_pos"] == pytest.approx(np.exp(-q_err / 0.3**2), rel=1e-9)
    w_robot = scipy_rot(data.qpos[3:7]).apply(data.qvel[3:6])
    w_err = np.sum((w_robot - ang) ** 2)
    assert info["reward_terms"]["root_ang_vel"] == pytest.approx(np.exp(-w_err / 0.4**2), rel=1e-6)
    action = env.core.action[0]
    assert info["reward_terms"]["action_rate"] == pytest.approx(np.sum(action**2), rel=1e-9)


def test_general_reward_set_and_disabled_terms(clips):
    terms = dict(GENERAL_TERMS)
    terms["undesired_contacts"] = None
    env = G1InteractiveTrackingEnv(dataclasses.replace(QUIET, rewards=RewardConfig(terms=terms)), motions=clips)
    env.reset(seed=0, options={"clip": 1, "start_frame": 0})
    _, reward, _, _, info = env.step(env.reference_action())
    assert "undesired_contacts" not in info["reward_terms"] and "wrist_pos" not in info["reward_terms"]
    # Standing exactly on a still reference: every tracking kernel is close to 1.
    for name in ("anchor_pos", "anchor_ori", "body_pos", "body_ori"):
        assert info["reward_terms"][name] > 0.95
    with pytest.raises(ValueError, match="unknown reward terms"):
        RewardConfig(terms={"no_such_term": RewardTerm(1.0, 0.1)})
    with pytest.raises(ValueError, match="needs a sigma"):
        RewardConfig(terms={"wrist_pos": RewardTerm(1.0)})


def test_identical_seeds_give_identical_trajectories(clips):
    def rollout(seed):
        env = G1InteractiveTrackingEnv(NOISY, motions=clips)
        obs, _ = env.reset(seed=seed)
        out = [obs["policy"]]
        rng = np.random.default_rng(42)
        for _ in range(80):
            obs, reward, terminated, truncated, _ = env.step(env.reference_action() + rng.normal(0, 0.5, 29))
            out.append(np.concatenate((obs["policy"], obs["critic"], [reward, terminated, truncated])))
            if terminated or truncated:
                obs, _ = env.reset()
                out.append(obs["policy"])
        return out

    a, b, c = rollout(7), rollout(7), rollout(8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, c))


def test_reset_state_initialization_with_noise(clips):
    env = G1InteractiveTrackingEnv(TrackingEnvConfig(), motions=clips)
    starts = set()
    for seed in range(6):
        _, info = env.reset(seed=seed)
        starts.add((info["clip"], info["frame"]))
        qpos = env.core.physics.qpos[0]
        ref_root = clips[info["clip"]].root_pos[info["frame"]]
        assert np.all(np.abs(qpos[:3] - ref_root) <= np.array([0.05, 0.05, 0.01]) + 1e-9)
    assert len(starts) > 3  # reference state initialization at sampled clips and frames
    env.reset(seed=0, options={"clip": "still", "start_frame": 5})
    assert env.core.clip[0] == 1 and env.core.frame[0] == 5
    with pytest.raises(ValueError, match="unknown clip 'nope'"):
        env.reset(options={"clip": "nope"})


def test_terminated_when_pushed_far_from_the_reference(clips):
    env = G1InteractiveTrackingEnv(QUIET, motions=clips)
    env.reset(seed=0, options={"clip": 1, "start_frame": 0})
    env.core.physics.add_root_velocity(0, np.array([0.0, 0.0, 6.0, 0.0, 0.0, 0.0]))  # a hard upward kick
    for step in range(25):  # noqa: B007 - read after the loop
        _, _, terminated, truncated, info = env.step(env.reference_action())
        if terminated:
            break
    assert terminated and not truncated and step < 20
    assert info["termination"]["anchor_height"]
    assert info["motion_episode"]["success"] is False
    assert info["motion_episode"]["length"] == step + 1


def test_not_terminated_when_tracking_a_still_reference(clips):
    env = G1InteractiveTrackingEnv(QUIET, motions=clips)
    env.reset(seed=0, options={"clip": 1, "start_frame": 0})
    for _ in range(10):
        _, _, terminated, _, info = env.step(env.reference_action())
        assert not terminated
    assert info["metrics"]["mpjpe"] < 0.05


def test_truncated_at_clip_end(clips):
    env = G1InteractiveTrackingEnv(QUIET, motions=clips)
    last = clips[1].num_frames - 1
    env.reset(seed=0, options={"clip": 1, "start_frame": last - 3})
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(env.reference_action())
    assert truncated and not terminated and info["termination"]["clip_end"]
    episode = info["motion_episode"]
    assert episode["success"] is True and episode["length"] == 3 and episode["clip"] == 1
    assert 0 <= episode["mpjpe"] < 0.05 and np.isfinite(episode["mpive"])


def test_time_limit_truncation(clips):
    config = dataclasses.replace(QUIET, episode_length_s=0.1)
    env = G1InteractiveTrackingEnv(config, motions=clips)
    env.reset(seed=0, options={"clip": 1, "start_frame": 0})
    flags = [env.step(env.reference_action())[3] for _ in range(5)]
    assert flags == [False, False, False, False, True]


def test_bad_actions_raise_clear_errors(clips):
    env = G1InteractiveTrackingEnv(QUIET, motions=clips)
    env.reset(seed=0)
    action = np.zeros(29)
    action[[3, 17]] = [np.nan, np.inf]
    before = env.core.physics.qpos.copy()
    with pytest.raises(ValueError, match=r"NaN or infinite.*\(0, 3\), \(0, 17\)"):
        env.step(action)
    np.testing.assert_array_equal(env.core.physics.qpos, before)  # nothing was stepped
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(28))
    env.step(np.full(29, 1e6))
    np.testing.assert_allclose(env.core.action[0], env.core.action_bound)  # clipped to the action space
    np.testing.assert_allclose(env.action_space.high, env.core.action_bound.astype(np.float32))


def test_sampling_weights_choose_clips_and_start_bins(clips):
    env = G1InteractiveTrackingEnv(TrackingEnvConfig(), motions=clips)
    env.set_sampling_weights(np.array([0.0, 1.0]))
    assert {env.reset(seed=s)[1]["clip"] for s in range(5)} == {1}
    weights = np.zeros((2, 4))
    weights[0, 3] = 1.0  # last quarter of clip 0's start frames
    env.set_sampling_weights(weights)
    last_start = clips[0].num_frames - 1 - env.config.min_remaining_frames
    for s in range(5):
        _, info = env.reset(seed=s)
        assert info["clip"] == 0 and info["frame"] >= 0.75 * (last_start + 1) - 1
    with pytest.raises(ValueError, match="shape"):
        env.set_sampling_weights(np.ones(3))
    with pytest.raises(ValueError, match="non-negative"):
        env.set_sampling_weights(np.array([-1.0, 1.0]))


def test_domain_randomization_changes_the_physics(clips):
    env = G1InteractiveTrackingEnv(NOISY, motions=clips)
    env.reset(seed=0)
    model = env.core.physics.models[0]
    assert model is not env.core.model
    params = env.core.params_vector[0]
    assert 0.3 <= params[0] <= 1.6 and model.geom_friction[0, 0] == pytest.approx(params[0])
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
    assert model.body_mass[torso] == pytest.approx(env.core.model.body_mass[torso] + params[1])
    critic = env.core.observe()["critic"][0]
    np.testing.assert_allclose(critic[env.observation_structure["critic"]["physics_params"]], params, rtol=1e-6)


def test_rgb_and_chest_camera_rendering(clips):
    config = dataclasses.replace(QUIET, render_size=(64, 80))
    env = G1InteractiveTrackingEnv(config, motions=clips, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 80, 3) and frame.dtype == np.uint8 and frame.std() > 5
    ego = env.render_camera(g1.CHEST_CAMERA)
    assert ego.shape == (64, 80, 3) and not np.array_equal(ego, frame)
    # Segmentation: the chest camera, pitched 20 deg down, sees the floor in its lower half.
    seg = env.render_camera(g1.CHEST_CAMERA, segmentation=True)
    assert seg.shape == (64, 80, 2)
    floor = mujoco.mj_name2id(env.core.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    bottom = seg[48:, :, :]
    assert np.mean((bottom[..., 0] == floor) & (bottom[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)) > 0.9
    # RGB again afterwards (MuJoCo's infinite floor shifts its texture with the previous camera, so not bitwise).
    again = env.render_camera(g1.CHEST_CAMERA)
    assert again.shape == (64, 80, 3) and np.abs(again.astype(int) - ego).mean() < 3
    env.close()


def test_human_render_without_display_warns_once_and_shows_nothing(clips, monkeypatch):
    # Without a display, 'human' falls back to showing nothing (GLFW would abort the process); one warning
    # says so, however many steps render.
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = G1InteractiveTrackingEnv(QUIET, motions=clips, render_mode="human")
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert env.render() is None
        for _ in range(3):
            env.step(env.reference_action())  # human mode renders each step
    assert len([w for w in caught if "needs a display" in str(w.message)]) == 1
    assert env._viewer is None
    env.close()


def test_clip_negative_rewards_floors_the_step_reward_at_zero(clips):
    rewards = dataclasses.replace(TrackingEnvConfig().rewards, clip_negative=True)
    env = G1InteractiveTrackingEnv(dataclasses.replace(QUIET, rewards=rewards), motions=clips)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    weights = {name: term.weight for name, term in env.config.rewards.active().items()}
    saw_negative_sum = False
    for _ in range(20):
        _, reward, terminated, truncated, info = env.step(rng.normal(0.0, 3.0, 29))  # penalties dominate
        total = sum(weights[n] * v for n, v in info["reward_terms"].items()) * env.config.control_dt
        saw_negative_sum |= total < 0
        assert reward == pytest.approx(max(total, 0.0), abs=1e-12)
        if terminated or truncated:
            env.reset()
    assert saw_negative_sum
