"""Resets and pushes on the warp device (device_reset.py): the host reset's states, the curriculum's
distribution of starts, randomized physics with MuJoCo's derived constants, pushes, episode summaries."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import TrackingCore
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

pytest.importorskip("mujoco_warp")


def _config(noise_scale: float | None = None, **randomization) -> TrackingEnvConfig:
    config = TrackingEnvConfig(backend="warp")
    config = dataclasses.replace(config, observation_noise=dataclasses.replace(config.observation_noise, enabled=False))
    if noise_scale is not None:
        config = dataclasses.replace(config, reset_noise=dataclasses.replace(config.reset_noise, scale=noise_scale))
    if randomization:
        config = dataclasses.replace(config, domain_randomization=dataclasses.replace(
            config.domain_randomization, enabled=True, **randomization))
    return config


def _acc_columns(core) -> np.ndarray:
    """State-row columns of the acceleration-stage sensors (contact forces)."""
    model, columns = core.model, np.zeros(core.physics.buffer.shape[1], dtype=bool)
    start = model.nq + model.nv
    for s in np.flatnonzero(model.sensor_needstage == mujoco.mjtStage.mjSTAGE_ACC):
        columns[start + model.sensor_adr[s]:start + model.sensor_adr[s] + model.sensor_dim[s]] = True
    return columns


def test_a_device_reset_places_the_host_resets_state_and_steps_as_it():
    from zerowbc_envs.tasks.tracking.device_step import DeviceTracking

    n, start = 3, (1, 30)
    host, device = TrackingCore(_config(noise_scale=0.0), n), TrackingCore(_config(noise_scale=0.0), n)
    host.reset_envs(np.arange(n), [np.random.default_rng(i) for i in range(n)], start=start)
    stepper = DeviceTracking(device, dtype=torch.float64, resets="device")
    stepper.reset(np.arange(n), start=start)
    state = device.physics.device_state().double().numpy()
    # Positions, velocities and the position/velocity-stage sensors: the host's, rounded to float32.
    # (Contact forces are warp's forward here, the C forward's on the host path: the reference's feet rest
    # at the floor's height to 1e-8 m, where float32 and float64 disagree on touching.)
    still = ~_acc_columns(host)
    np.testing.assert_allclose(state[:, still], host.physics.buffer[:, still], rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(device.physics.unstable, False)
    for action in np.random.default_rng(0).uniform(-0.3, 0.3, (6, n, 29)):
        expected, got = host.step(action, None, None), stepper.step(torch.as_tensor(action))
        np.testing.assert_allclose(got.critic.numpy(), expected.observation["critic"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(got.reward.numpy(), expected.reward, rtol=1e-9, atol=1e-12)
    stepper.pull()
    np.testing.assert_array_equal(device.cursor, host.cursor)
    assert device.clip.tolist() == [1] * n and device.start_frame.tolist() == [30] * n


def test_resetting_some_worlds_leaves_the_others_exactly():
    env = G1InteractiveTrackingVectorEnv(4, _config(), autoreset_mode=AutoresetMode.DISABLED)
    env.reset_device(seed=0, resets="device")
    for _ in range(3):
        env.step_device(torch.zeros(4, 29))
    physics = env.core.physics
    before = physics.device_state().clone()
    policy_before, critic_before = env._last_device_obs
    mask = np.array([False, True, False, True])
    policy, critic = env.reset_device(torch.as_tensor(mask))
    after = physics.device_state()
    assert torch.equal(after[~torch.as_tensor(mask)], before[~torch.as_tensor(mask)])  # sensors included
    assert not torch.equal(after[1], before[1])
    assert torch.equal(critic[[0, 2]], critic_before[[0, 2]]) and torch.equal(policy[[0, 2]], policy_before[[0, 2]])
    cursor = env.device_tracking.cursor
    assert cursor[[1, 3], 3].tolist() == [0, 0] and cursor[[0, 2], 3].tolist() == [3, 3]  # episode steps
    env.close()


def test_device_starts_follow_the_curriculums_weights():
    env = G1InteractiveTrackingVectorEnv(2, _config(), autoreset_mode=AutoresetMode.DISABLED)
    env.reset_device(seed=1, resets="device")
    core, draws = env.core, env.device_tracking.resets
    n_bins = 6  # i / 6 is inexact in float32: the bin edges must be computed in float64, as on the host
    weights = np.zeros((core.bank.num_clips, n_bins))
    weights[0, 1], weights[1, 0], weights[1, 5], weights[2, 5] = 1.0, 2.0, 1.0, 1.0
    core.set_sampling_weights(weights)
    count = 5000
    clip, start_bin, frame = (t.numpy() for t in draws.sample_starts(count))
    assert set(zip(clip.tolist(), start_bin.tolist())) == {(0, 1), (1, 0), (1, 5), (2, 5)}
    for (c, b), share in (((0, 1), 0.2), ((1, 0), 0.4), ((1, 5), 0.2), ((2, 5), 0.2)):
        drawn = np.mean((clip == c) & (start_bin == b))
        assert abs(drawn - share) < 5 * np.sqrt(share * (1 - share) / count)
    # Frames within their bin, as the host's sample_start bounds them, and every frame of a bin drawn.
    last = np.maximum(core.bank.lengths[clip] - 1 - core.config.min_remaining_frames, 0)
    lo = np.floor(start_bin / n_bins * (last + 1))
    hi = np.maximum(np.floor((start_bin + 1) / n_bins * (last + 1)), lo + 1)
    assert ((frame >= lo) & (frame < hi)).all()
    first = (clip == 1) & (start_bin == 0)
    assert set(frame[first].tolist()) == set(range(int(lo[first][0]), int(hi[first][0])))
    # Resets read the new weights.
    env.reset_device(seed=2)
    env.device_tracking.pull()
    assert set(core.clip.tolist()) <= {0, 1}
    env.close()


def test_randomized_device_resets_carry_the_derived_constants():
    from zerowbc_envs.tasks.tracking import randomization as dr

    n = 6
    env = G1InteractiveTrackingVectorEnv(n, _config(device_draws=8), autoreset_mode=AutoresetMode.DISABLED)
    _, critic = env.reset_device(seed=3, resets="device")
    core, draws, model = env.core, env.device_tracking.resets, env.core.model
    warp_model = core.physics.warp_model
    import warp as wp

    mass = wp.to_torch(warp_model.body_mass).double().numpy()
    subtree = wp.to_torch(warp_model.body_subtreemass).double().numpy()
    friction = wp.to_torch(warp_model.geom_friction).double().numpy()[:, :, 0]
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, dr.TORSO_BODY)
    vectors = env.device_tracking.params.double().numpy()
    assert len({round(float(v), 6) for v in vectors[:, 0]}) > 1  # worlds drew different sets
    for world in range(n):
        friction_value, added = vectors[world, 0], vectors[world, 1]
        assert friction[world] == pytest.approx(np.full(model.ngeom, friction_value), abs=1e-6)
        assert mass[world, torso] == pytest.approx(model.body_mass[torso] + added, abs=1e-5)
        # mj_setConst's subtree masses: the world body's is the whole robot's.
        assert subtree[world, 0] == pytest.approx(model.body_mass.sum() + added, abs=1e-4)
        assert any(np.allclose(vectors[world], v, atol=1e-6) for v in draws.set_vectors.numpy())
    layout = core.critic_layout
    np.testing.assert_allclose(critic[:, layout["physics_params"]].numpy(), vectors, atol=1e-6)
    env.close()


def test_device_pushes_kick_the_due_worlds_and_count_down():
    n = 4
    env = G1InteractiveTrackingVectorEnv(n, _config(push_interval_s=(0.04, 0.1)), autoreset_mode=AutoresetMode.DISABLED)
    env.reset_device(seed=4, resets="device")
    draws, physics = env.device_tracking.resets, env.core.physics
    cfg, dt = env.core.config.domain_randomization, env.core.config.control_dt
    countdown = draws.push_countdown.clone()
    assert ((countdown >= round(0.04 / dt)) & (countdown <= round(0.1 / dt))).all()
    import warp as wp

    kicked = 0
    columns = list(physics.indices.root_qvel)
    bound = torch.as_tensor(np.concatenate((cfg.push_lin_vel, cfg.push_ang_vel)), dtype=torch.float32)
    for _ in range(12):
        due = draws.push_countdown == 0
        qvel = wp.to_torch(physics.warp_data.qvel)[:, columns].clone()
        draws.apply_pushes()
        delta = wp.to_torch(physics.warp_data.qvel)[:, columns] - qvel
        assert torch.equal(delta[~due], torch.zeros_like(delta[~due]))
        assert (delta[due].abs() <= bound + 1e-5).all() and (delta[due].abs().sum(1) > 0).all()
        kicked += int(due.sum())
    assert kicked >= n
    env.close()


def test_device_reset_episodes_and_seeding():
    n = 3
    env = G1InteractiveTrackingVectorEnv(n, _config(), autoreset_mode=AutoresetMode.DISABLED)
    first, _ = env.reset_device(seed=5, resets="device")
    again, _ = env.reset_device(seed=5)
    assert torch.equal(first, again)
    other, _ = env.reset_device(seed=6)
    assert not torch.equal(other, first)
    env.reset_device(seed=5)
    actions = torch.as_tensor(np.random.default_rng(1).uniform(-0.8, 0.8, (40, n, 29)), dtype=torch.float32)
    ended = 0
    for action in actions:
        _, _, _, terminated, truncated = env.step_device(action)
        done = terminated | truncated
        if done.any():
            ended += int(done.sum())
            env.reset_device(done)
    episodes = env.drain_episodes()
    assert ended >= 2 and len(episodes["clip"]) == ended
    assert (episodes["length"] > 0).all() and np.isfinite(episodes["mpjpe"]).all()
    lengths = env.core.bank.lengths[episodes["clip"]]
    assert (episodes["start_frame"] < lengths).all()
    with pytest.raises(ValueError, match="resets on the device"):
        env.reset_device(resets="host")
    with pytest.raises(ValueError, match="use reset"):
        env.device_tracking.push(np.arange(n))
    env.close()


def test_device_resets_keep_the_host_views_and_host_state_they_replace():
    import warp as wp

    from zerowbc_envs.tasks.tracking.device_step import DeviceTracking

    n = 2
    core = TrackingCore(_config(device_draws=4), n)
    core.reset_envs(np.arange(n), [np.random.default_rng(i) for i in range(n)])  # randomized on the host
    host_countdown = core.push_countdown.copy()
    assert (host_countdown > 0).all()
    stepper = DeviceTracking(core, resets="device")
    assert stepper.resets.push_countdown.tolist() == host_countdown.tolist()  # mirrored, not reset to -1
    stepper.reset(np.array([0]))
    physics = core.physics
    physics.sync_host()
    # The host view is the reset world right away, not the world before it.
    np.testing.assert_allclose(physics.buffer, physics.device_state().double().numpy(), atol=1e-6)
    friction = float(wp.to_torch(physics.warp_model.geom_friction)[0, 0, 0])
    assert friction == pytest.approx(float(stepper.params[0, 0]), abs=1e-6)
    # A host edit of that world afterwards does not bring back its old host-randomized model.
    physics.refresh(0)
    physics.device_state()
    assert float(wp.to_torch(physics.warp_model.geom_friction)[0, 0, 0]) == pytest.approx(friction, abs=1e-6)
    stepper.pull()
    assert core.push_countdown[1] == host_countdown[1]


def test_device_reset_noise_spans_the_configured_ranges():
    from zerowbc_envs.tasks.tracking.device_step import DeviceTracking

    n, start = 256, (1, 30)
    config = _config()
    core = TrackingCore(config, n)
    stepper = DeviceTracking(core, dtype=torch.float64, resets="device")
    qpos, qvel = stepper.resets._reference_states(torch.full((n,), start[0]), torch.full((n,), start[1]))
    exact = TrackingCore(_config(noise_scale=0.0), 1)
    exact.reset_envs(np.arange(1), [np.random.default_rng(0)], start=start)
    ref_qpos, ref_qvel = exact.physics.datas[0].qpos, exact.physics.datas[0].qvel
    idx, noise = core.indices, config.reset_noise
    # Root position and linear velocity: uniform within their own half-ranges, per axis.
    for got, ref, columns, half in ((qpos.numpy(), ref_qpos, idx.root_qpos[:3], noise.root_pos),
                                    (qvel.numpy(), ref_qvel, idx.root_qvel[:3], noise.root_lin_vel)):
        offset = np.abs(got[:, columns] - ref[columns])
        assert (offset <= np.asarray(half) + 1e-9).all() and (offset.max(0) > 0.9 * np.asarray(half)).all()
    # Joints: within the joint range's half-width (clipped at the soft limits, never beyond it).
    offset = np.abs(qpos.numpy()[:, idx.joint_qpos] - ref_qpos[idx.joint_qpos])
    assert (offset <= noise.joint_pos + 1e-9).all() and offset.max() > 0.9 * noise.joint_pos
    # The orientation stays a unit quaternion within the roll/pitch/yaw noise of the reference's.
    quat = qpos.numpy()[:, idx.root_qpos[3:]]
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-9)
    angle = 2 * np.arccos(np.clip(np.abs(quat @ ref_qpos[idx.root_qpos[3:]]), 0, 1))
    assert angle.max() <= np.linalg.norm(noise.root_rpy) + 1e-6 and angle.max() > 0.1
