"""Stepping on the warp device (device_step.py): the same transitions as the host step on the same physics,
the same episode summaries, and host views that follow the device."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode

from zerowbc_envs.tasks.tracking.config import TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import TrackingCore
from zerowbc_envs.tasks.tracking.vector_env import G1InteractiveTrackingVectorEnv

pytest.importorskip("mujoco_warp")


def _config(**changes) -> TrackingEnvConfig:
    config = TrackingEnvConfig(backend="warp", **changes)
    # Noise off: the device draws it from another stream, and the host's draws would move its reset streams.
    return dataclasses.replace(config, observation_noise=dataclasses.replace(config.observation_noise, enabled=False))


PUSHED = {"domain_randomization": dataclasses.replace(TrackingEnvConfig().domain_randomization, enabled=True,
                                                        push_interval_s=(0.04, 0.1))}


@pytest.mark.parametrize("changes", [{}, PUSHED], ids=["nominal", "randomized-and-pushed"])
def test_a_device_step_gives_the_host_steps_transitions(changes):
    from zerowbc_envs.tasks.tracking.device_step import DeviceTracking

    n = 4
    host, device = TrackingCore(_config(**changes), n), TrackingCore(_config(**changes), n)
    host_rngs, device_rngs = ([np.random.default_rng(i) for i in range(n)] for _ in range(2))
    host.reset_envs(np.arange(n), host_rngs)
    device.reset_envs(np.arange(n), device_rngs)
    stepper = DeviceTracking(device, dtype=torch.float64)  # the host kernel's precision, on the same worlds
    stepper.push(np.arange(n))
    ended = 0
    for action in np.random.default_rng(0).uniform(-0.4, 0.4, (8, n, 29)):
        expected = host.step(action, None, host_rngs)
        got = stepper.step(torch.as_tensor(action), device_rngs)
        np.testing.assert_allclose(got.critic.numpy(), expected.observation["critic"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(got.policy.numpy(), expected.observation["policy"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(got.reward.numpy(), expected.reward, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got.terms.numpy(), expected.terms, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(got.terminated.numpy(), expected.terminated)
        np.testing.assert_array_equal(got.flags.numpy(), expected.flags)
        ended += int(expected.terminated.sum())
    assert ended  # the comparison covered failures, not only running episodes
    if changes:  # per-world models and pushes were compared too
        assert len({float(m.body_mass.sum()) for m in device.physics.models}) == n
        assert (device.push_countdown >= 0).all() and host.push_countdown.tolist() == device.push_countdown.tolist()
    stepper.pull()
    np.testing.assert_array_equal(device.cursor, host.cursor)
    np.testing.assert_allclose(device.episode_metrics.sums, host.episode_metrics.sums, rtol=1e-9)
    # The host view of the physics follows the device (sync_host on access).
    np.testing.assert_allclose(device.physics.datas[2].qpos, host.physics.datas[2].qpos, atol=1e-6)


def test_the_vector_env_on_the_device_logs_the_host_steps_episodes():
    n, steps = 3, 30
    host = G1InteractiveTrackingVectorEnv(n, _config(), autoreset_mode=AutoresetMode.DISABLED)
    device = G1InteractiveTrackingVectorEnv(n, _config(), autoreset_mode=AutoresetMode.DISABLED)
    host.reset(seed=3)
    policy, critic = device.reset_device(seed=3, dtype=torch.float64)
    assert policy.shape == (n, host.single_observation_space["policy"].shape[0]) and critic.dtype == torch.float32
    actions = np.random.default_rng(1).uniform(-0.6, 0.6, (steps, n, 29))
    for action in actions:
        _, _, terminated, truncated, _ = host.step(action)
        done = terminated | truncated
        _, _, _, d_terminated, d_truncated = device.step_device(torch.as_tensor(action))
        np.testing.assert_array_equal((d_terminated | d_truncated).numpy(), done)
        if done.any():
            host.reset(options={"reset_mask": done})
            device.reset_device(torch.as_tensor(done))
    expected, got = host.drain_episodes(), device.drain_episodes()
    assert len(expected["clip"]) >= 2 and set(got) == set(expected)
    for key in ("clip", "start_frame", "length", "success", "termination"):
        np.testing.assert_array_equal(got[key], expected[key])
    for key in ("mpjpe", "mpjae", "mpipe"):
        np.testing.assert_allclose(got[key], expected[key], rtol=1e-9)
    host_terms, device_terms = host.drain_reward_terms(), device.drain_reward_terms()
    for name, value in host_terms.items():
        assert device_terms[name] == pytest.approx(value, rel=1e-9)
    np.testing.assert_array_equal(device.episode_steps, host.episode_steps)
    np.testing.assert_allclose(device.reference_action(), host.reference_action(), atol=1e-6)
    host.close()
    device.close()


def test_device_stepping_refuses_what_it_cannot_do():
    env = G1InteractiveTrackingVectorEnv(2, _config())  # next-step autoreset
    with pytest.raises(ValueError, match="autoreset_mode=DISABLED"):
        env.reset_device()
    env.close()
    env = G1InteractiveTrackingVectorEnv(2, _config(), autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="reset_device before"):
        env.step_device(torch.zeros(2, 29))
    env.reset_device()
    with pytest.raises(ValueError, match="steps on the device"):
        env.step(np.zeros((2, 29)))
    with pytest.raises(ValueError, match="dtype"):
        env.reset_device(dtype=torch.float64)
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step_device(torch.full((2, 29), float("nan")))
    with pytest.raises(ValueError, match="shape"):
        env.step_device(torch.zeros(3, 29))
    env.close()
    mujoco_env = G1InteractiveTrackingVectorEnv(1, TrackingEnvConfig(), autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="warp backend"):
        mujoco_env.reset_device()
    mujoco_env.close()


def test_reset_observations_are_the_host_resets_with_contact_forces():
    n = 3
    host = G1InteractiveTrackingVectorEnv(n, _config(), autoreset_mode=AutoresetMode.DISABLED)
    device = G1InteractiveTrackingVectorEnv(n, _config(), autoreset_mode=AutoresetMode.DISABLED)
    expected, _ = host.reset(seed=4)
    _, critic = device.reset_device(seed=4, dtype=torch.float64)
    contact = host.core.critic_layout["foot_contact_forces"]
    assert np.abs(expected["critic"][:, contact]).max() > 1.0  # standing robots press on the floor
    np.testing.assert_allclose(critic.numpy(), expected["critic"], rtol=1e-6, atol=1e-6)
    action = np.zeros((n, 29))
    host.step(action)
    device.step_device(torch.as_tensor(action))
    mask = np.array([False, True, False])
    expected, _ = host.reset(options={"reset_mask": mask})
    _, critic = device.reset_device(torch.as_tensor(mask))
    np.testing.assert_allclose(critic.numpy(), expected["critic"], rtol=1e-6, atol=1e-6)
    host.close()
    device.close()


def test_seeding_repeats_the_device_noise():
    config = dataclasses.replace(_config(), observation_noise=TrackingEnvConfig().observation_noise)
    env = G1InteractiveTrackingVectorEnv(2, config, autoreset_mode=AutoresetMode.DISABLED)
    first, _ = env.reset_device(seed=0)
    step_first = env.step_device(torch.zeros(2, 29))[0]
    again, _ = env.reset_device(seed=0)
    assert torch.equal(first, again) and torch.equal(env.step_device(torch.zeros(2, 29))[0], step_first)
    other, _ = env.reset_device(seed=1)
    assert not torch.equal(other, first)
    env.close()


def test_pushes_and_randomized_resets_stay_on_the_device(monkeypatch):
    from zerowbc_envs.tasks.tracking import warp_physics

    env = G1InteractiveTrackingVectorEnv(6, _config(**PUSHED), autoreset_mode=AutoresetMode.DISABLED)
    env.reset_device(seed=0)
    calls = []
    real = warp_physics.mjw.step1
    monkeypatch.setattr(warp_physics.mjw, "step1", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    physics, pushes = env.core.physics, 0
    for _ in range(12):
        due = int((env.core.push_countdown == 0).sum())
        pushes += due
        before = len(calls)
        env.step_device(torch.zeros(6, 29))
        # One step1 ends the step; the kicks of all due pushes share at most one more.
        assert len(calls) - before == (2 if due else 1)
        assert physics._host_stale  # nothing was copied back to the host
    assert pushes >= 6
    env.reset_device(np.array([True, False, True, False, False, False]))  # randomized models: mj_setConst
    assert physics._host_stale
    env.close()
