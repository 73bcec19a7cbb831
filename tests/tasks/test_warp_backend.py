"""The MuJoCo Warp backend (``TrackingEnvConfig(backend="warp")``) against C MuJoCo, on warp's CPU device.

Warp computes in float32 and stops its solver at a tolerance of 1e-6 (C: float64, 1e-8), so the
backends agree within tolerances, not bit for bit. Largest errors measured over these rollouts, and
the tolerances (about 10x or more):

=========================================  ==========  =========
quantity                                   measured    tolerance
=========================================  ==========  =========
qpos                                       1.3e-6      2e-5
qvel, position/velocity-stage sensors      9e-5        1e-3
contact-force sensors (up to 500 N)        5e-3 N      0.5 N
policy observations, critic w/o contacts   4e-5        1e-3
foot contact forces in the critic          6e-3 N      0.5 N
rewards                                    3e-7        1e-5
=========================================  ==========  =========

These hold for the start states used here: a contact that begins one substep earlier on one backend
(a foot within rounding of the floor) opens a gap of ~5e-3 rad, as ``benchmarks/throughput.py
--warp`` shows for one of its 32 robots.

The first warp step compiles MuJoCo Warp's kernels (46 s on 2 cores with an empty warp kernel cache,
the module 60 s in all; 14 s with a warm cache): the physics tests share one module-scoped
``WarpPhysics`` and every env here is built on the same model, so that compile is paid once.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.utils.passive_env_checker import check_obs, env_render_passive_checker

pytest.importorskip("mujoco_warp")

from zerowbc_envs import TRACKING_ENV_ID  # noqa: E402
from zerowbc_envs.motion.library import MotionLibrary  # noqa: E402
from zerowbc_envs.scene.layout import SceneSpec  # noqa: E402
from zerowbc_envs.scene.props import PropSpec  # noqa: E402
from zerowbc_envs.tasks.tracking import randomization as dr  # noqa: E402
from zerowbc_envs.tasks.tracking import warp_physics  # noqa: E402
from zerowbc_envs.tasks.tracking.config import (  # noqa: E402
    DomainRandomizationConfig,
    ObservationNoiseConfig,
    SceneConfig,
    TrackingEnvConfig,
)
from zerowbc_envs.tasks.tracking.core import TrackingCore  # noqa: E402
from zerowbc_envs.tasks.tracking.physics import BatchedPhysics  # noqa: E402
from zerowbc_envs.tasks.tracking.warp_physics import (  # noqa: E402
    PER_WORLD_FIELDS,
    UNUSED_DERIVED_FIELDS,
    WarpPhysics,
)

NUM_ENVS = 4
DECIMATION = TrackingEnvConfig().decimation
WARP = TrackingEnvConfig(backend="warp")
# Absolute tolerances, warp vs C (see the module doc for the measured errors).
QPOS_ATOL = 2e-5
QVEL_ATOL = 1e-3  # m/s, rad/s; also the position- and velocity-stage sensors
CONTACT_ATOL = 0.5  # N
OBS_ATOL = 1e-3
REWARD_ATOL = 1e-5


@pytest.fixture(scope="module")
def starts():
    """The task's model and NUM_ENVS start states reset by the env (different clips, frames and noise)."""
    core = TrackingCore(TrackingEnvConfig(), NUM_ENVS)
    core.reset_envs(np.arange(NUM_ENVS), [np.random.default_rng(i) for i in range(NUM_ENVS)])
    states = [(data.qpos.copy(), data.qvel.copy(), data.ctrl.copy()) for data in core.physics.datas]
    return core.model, states


@pytest.fixture(scope="module")
def warp(starts):
    physics = WarpPhysics(starts[0], NUM_ENVS, DECIMATION)
    yield physics
    physics.close()


def _place(physics, states) -> None:
    for i, state in enumerate(states):
        physics.set_state(i, *state)


def _assert_close(c: BatchedPhysics | np.ndarray, w: WarpPhysics | np.ndarray,
                  model: mujoco.MjModel) -> dict[str, float]:
    """Warp's rows within tolerance of C's (physics objects or their buffer rows); returns the max errors."""
    error = np.abs((c if isinstance(c, np.ndarray) else c.buffer) - (w if isinstance(w, np.ndarray) else w.buffer))
    nq, nv = model.nq, model.nv
    contact = np.zeros(model.nsensordata, dtype=bool)
    for s in np.flatnonzero(model.sensor_type == mujoco.mjtSensor.mjSENS_CONTACT):
        contact[model.sensor_adr[s]:model.sensor_adr[s] + model.sensor_dim[s]] = True
    sensors = error[:, nq + nv:]
    errors = {"qpos": error[:, :nq].max(), "qvel": error[:, nq:nq + nv].max(),
              "sensors": sensors[:, ~contact].max(), "contact": sensors[:, contact].max()}
    for kind, atol in (("qpos", QPOS_ATOL), ("qvel", QVEL_ATOL), ("sensors", QVEL_ATOL), ("contact", CONTACT_ATOL)):
        assert errors[kind] < atol, (kind, errors)
    return errors


def test_warp_steps_like_c_mujoco(starts, warp):
    """25 control steps of PD targets near the start pose, a masked step every third step and a push:
    qpos within 2e-5, qvel and position/velocity sensors within 1e-3, contact forces within 0.5 N."""
    model, states = starts
    c = BatchedPhysics(model, NUM_ENVS, DECIMATION, 1)
    _place(c, states)
    _place(warp, states)
    np.testing.assert_array_equal(warp.buffer, c.buffer)  # set_state's rows are C MuJoCo's
    rng = np.random.default_rng(0)
    targets = np.stack([ctrl for _, _, ctrl in states])
    active = np.array([True, False, True, False])
    for step in range(25):
        ctrl = targets + 0.1 * rng.standard_normal(targets.shape)
        mask = active if step % 3 == 1 else None
        if step == 5:
            push = np.array([0.4, -0.3, 0.0, 0.0, 0.0, 0.5])
            c.add_root_velocity(1, push)
            warp.add_root_velocity(1, push)
            _assert_close(c, warp, model)
        before = warp.buffer.copy()
        c.step(ctrl, mask)
        warp.step(ctrl, mask)
        if mask is not None:
            np.testing.assert_array_equal(warp.buffer[~mask], before[~mask])  # the masked worlds did not move
        _assert_close(c, warp, model)
    assert np.abs(warp.qpos - np.stack([q for q, _, _ in states])).max() > 1e-2  # the robots moved
    assert not warp.unstable.any()
    # The host MjData follows the world: its state and the time of 25 or 17 control steps.
    data = warp.datas[1]
    np.testing.assert_array_equal(data.qpos, warp.qpos[1])
    assert data.time == pytest.approx(c.datas[1].time)
    c.close()


def test_device_views_hold_the_buffer(starts, warp):
    torch = pytest.importorskip("torch")
    _place(warp, starts[1])
    warp.step(np.stack([ctrl for _, _, ctrl in starts[1]]))
    state = warp.device_state()
    assert isinstance(state, torch.Tensor) and state.shape == warp.buffer.shape
    np.testing.assert_array_equal(state.cpu().numpy(), warp.buffer.astype(np.float32))
    data = warp.device_data(2)
    np.testing.assert_array_equal(data.qpos, warp.qpos[2])
    np.testing.assert_array_equal(data.sensordata, warp.sensordata[2])


def test_a_diverging_world_is_reset_and_flagged_as_on_c_mujoco(starts, warp):
    """A world thrown at 1e12 rad/s: reset to qpos0 and flagged, the others untouched, as on the C path."""
    model, states = starts
    c = BatchedPhysics(model, NUM_ENVS, DECIMATION, 1)
    ctrl = np.stack([s[2] for s in states])
    qpos, qvel, _ = states[2]
    for physics in (c, warp):
        _place(physics, states)
        physics.set_state(2, qpos, np.full_like(qvel, 1e12), ctrl[2])
        physics.step(ctrl)
    np.testing.assert_array_equal(warp.unstable, [False, False, True, False])
    np.testing.assert_array_equal(warp.unstable, c.unstable)
    others = [0, 1, 3]
    _assert_close(c.buffer[others], warp.buffer[others], model)  # the shared contact pool did not overflow
    # Both carried on from qpos0 (C resets before the first substep's integration, warp after it).
    assert np.all(np.isfinite(warp.buffer)) and np.abs(warp.qpos[2] - model.qpos0).max() < 0.05
    warp.set_state(2, *states[2])
    assert not warp.unstable.any()  # a new state clears the flag
    warp.step(ctrl)
    assert not warp.unstable.any() and np.all(np.isfinite(warp.buffer))
    c.close()


def test_randomized_worlds_diverge_and_follow_their_own_model(starts, warp):
    """Low floor friction in world 1, a heavier torso with a shifted CoM in world 2, softer gains in world 3:
    each world leaves world 0's trajectory and stays on C MuJoCo's trajectory with the same model copy."""
    model, states = starts
    nominal = dr.nominal_params(model)
    variants = {
        1: dataclasses.replace(nominal, friction=0.1),
        2: dataclasses.replace(nominal, torso_added_mass=2.0, torso_com_offset=np.array([0.025, 0.0, 0.05])),
        3: dataclasses.replace(nominal, kp_scale=np.full(model.nu, 0.9), kd_scale=np.full(model.nu, 0.9)),
    }
    c = BatchedPhysics(model, NUM_ENVS, DECIMATION, 1)
    start = states[0]
    for physics in (c, warp):
        for env, params in variants.items():
            dr.apply_params(physics.own_model(env), model, params)
            mujoco.mj_setConst(physics.models[env], physics.datas[env])
        _place(physics, [start] * NUM_ENVS)
        # A sideways shove, so that the feet slide and friction matters.
        for env in range(NUM_ENVS):
            physics.add_root_velocity(env, np.array([0.0, 1.5, 0.0, 0.0, 0.0, 0.0]))
    for _ in range(20):
        ctrl = np.tile(start[2], (NUM_ENVS, 1))
        c.step(ctrl)
        warp.step(ctrl)
    _assert_close(c, warp, model)
    spread = np.abs(warp.qpos[1:] - warp.qpos[0]).max(axis=1)  # measured: 0.17, 0.07, 0.07
    assert np.all(spread > 0.02), spread  # each randomized world is somewhere else than world 0
    c.close()
    # Back to nominal for the other tests of the shared physics.
    for env in variants:
        dr.apply_params(warp.own_model(env), model, nominal)
        mujoco.mj_setConst(warp.models[env], warp.datas[env])


@pytest.mark.parametrize("share", [0.0, 1.0], ids=["whole_arrays", "changed_rows"])
def test_a_changed_model_reaches_its_world_alone(starts, warp, monkeypatch, share):
    """A world's randomized model rows reach the device, by whole arrays or by its rows alone; the others keep theirs."""
    monkeypatch.setattr(warp_physics, "ROW_UPLOAD_SHARE", share)
    model, ctrl = starts[0], np.tile(starts[1][0][2], (NUM_ENVS, 1))
    nominal = dr.nominal_params(model)
    _place(warp, starts[1])
    warp.step(ctrl)  # uploads what earlier tests left queued
    before = {name: getattr(warp.warp_model, name).numpy().copy() for name in PER_WORLD_FIELDS}
    # A NumPy index, as the core's partial resets give it (warp's row slices once refused those).
    dr.apply_params(warp.own_model(np.int64(2)), model, dataclasses.replace(nominal, friction=0.3, torso_added_mass=1.5))
    mujoco.mj_setConst(warp.models[2], warp.datas[2])
    _place(warp, starts[1])
    warp.step(ctrl)
    after = {name: getattr(warp.warp_model, name).numpy() for name in PER_WORLD_FIELDS}
    changed = {name for name in PER_WORLD_FIELDS if not np.array_equal(after[name][2], before[name][2])}
    assert {"geom_friction", "body_mass"} <= changed
    for name in PER_WORLD_FIELDS:
        np.testing.assert_allclose(after[name][2], getattr(warp.models[2], name), rtol=1e-6, atol=1e-6)
        others = [i for i in range(NUM_ENVS) if i != 2]
        np.testing.assert_array_equal(after[name][others], before[name][others])
    dr.apply_params(warp.own_model(2), model, nominal)
    mujoco.mj_setConst(warp.models[2], warp.datas[2])
    _place(warp, starts[1])


def test_every_field_randomization_changes_reaches_the_worlds(starts):
    """apply_params + mj_setConst change only fields pushed to the worlds, or fields warp's physics never reads."""
    model = starts[0]
    randomized = copy.copy(model)
    params = dr.sample_params(np.random.default_rng(0), DomainRandomizationConfig(), model.nu)
    dr.apply_params(randomized, model, params)
    mujoco.mj_setConst(randomized, mujoco.MjData(randomized))
    changed = {name for name in dir(model) if not name.startswith("_")
               and isinstance(getattr(model, name), np.ndarray)
               and not np.array_equal(getattr(model, name), getattr(randomized, name))}
    assert changed - set(PER_WORLD_FIELDS) - set(UNUSED_DERIVED_FIELDS) == set()


def _infos_keys(info: dict, prefix: str = "") -> set[str]:
    keys = set()
    for key, value in info.items():
        keys.add(prefix + key)
        if isinstance(value, dict):
            keys |= _infos_keys(value, f"{prefix}{key}/")
    return keys


NOISY = dataclasses.replace(
    TrackingEnvConfig(episode_length_s=0.3),
    domain_randomization=DomainRandomizationConfig(enabled=True, push_interval_s=(0.1, 0.2)),
    observation_noise=ObservationNoiseConfig(enabled=True),
)


@pytest.mark.parametrize("config", [TrackingEnvConfig(), NOISY], ids=["default", "randomized_with_resets"])
def test_vector_env_on_warp_matches_c(config):
    """Same spaces and info keys; observations within 1e-3 (foot contact forces in the critic within 0.5 N),
    rewards within 1e-5, the same terminations, over 20 steps (with randomization: autoresets every 15
    steps, randomized models and pushes of both backends drawn from the same seeds)."""
    n = 3
    envs = {backend: gym.make_vec(TRACKING_ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                                  config=dataclasses.replace(config, backend=backend)) for backend in ("mujoco", "warp")}
    c, w = envs["mujoco"], envs["warp"]
    assert isinstance(w.unwrapped.core.physics, WarpPhysics)
    assert w.observation_space == c.observation_space and w.action_space == c.action_space
    contact = w.unwrapped.core.critic_layout["foot_contact_forces"]
    obs_c, info_c = c.reset(seed=3)
    obs_w, info_w = w.reset(seed=3)
    assert _infos_keys(info_w) == _infos_keys(info_c)
    rng = np.random.default_rng(0)
    for _ in range(20):
        for key in ("policy", "critic"):
            np.testing.assert_allclose(obs_w[key][:, :contact.start], obs_c[key][:, :contact.start], atol=OBS_ATOL)
        np.testing.assert_allclose(obs_w["critic"][:, contact], obs_c["critic"][:, contact], atol=CONTACT_ATOL)
        np.testing.assert_allclose(obs_w["critic"][:, contact.stop:], obs_c["critic"][:, contact.stop:], atol=OBS_ATOL)
        action = c.unwrapped.reference_action() + rng.normal(0.0, 0.1, (n, 29)).astype(np.float32)
        obs_c, rew_c, term_c, trunc_c, info_c = c.step(action)
        obs_w, rew_w, term_w, trunc_w, info_w = w.step(action)
        np.testing.assert_allclose(rew_w, rew_c, atol=REWARD_ATOL)
        np.testing.assert_array_equal(term_w, term_c)
        np.testing.assert_array_equal(trunc_w, trunc_c)
        assert _infos_keys(info_w) == _infos_keys(info_c)
    for env in envs.values():
        env.close()


def test_gymnasium_check_env_on_warp():
    env = gym.make(TRACKING_ENV_ID, config=dataclasses.replace(WARP, render_size=(96, 128)), render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    env.step(env.unwrapped.reference_action())
    env_render_passive_checker(env.unwrapped)  # rendered from the host MjData synced from the world
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (96, 128, 3)
    env.close()


def test_gymnasium_checks_of_the_warp_vector_env():
    """Gymnasium has no check_env for vector envs: its passive checks on every reset and step, and its
    seed and step determinism checks, done on the batch."""
    vec = gym.make_vec(TRACKING_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=WARP)
    obs, info = vec.reset(seed=5)
    check_obs(obs, vec.observation_space, "reset")
    again, _ = vec.reset(seed=5)
    assert data_equivalence(obs, again), "reset with the same seed must give the same observation"
    actions = vec.action_space.sample()
    first = [vec.step(actions)[:4] for _ in range(3)]
    vec.reset(seed=5)
    second = [vec.step(actions)[:4] for _ in range(3)]
    for (obs_a, rew_a, term_a, trunc_a), (obs_b, rew_b, term_b, trunc_b) in zip(first, second):
        check_obs(obs_a, vec.observation_space, "step")
        assert data_equivalence(obs_a, obs_b) and data_equivalence(rew_a, rew_b), "steps must be deterministic"
        assert rew_a.dtype == np.float64 and term_a.dtype == trunc_a.dtype == np.bool_
        assert np.array_equal(term_a, term_b) and np.array_equal(trunc_a, trunc_b)
    vec.close()


def test_config_refuses_what_warp_cannot_run(monkeypatch):
    with pytest.raises(ValueError, match="backend must be one of"):
        TrackingEnvConfig(backend="bullet")
    with pytest.raises(ValueError, match="warp_device"):
        TrackingEnvConfig(backend="warp", warp_device="gpu0")
    with pytest.raises(ValueError, match="empty floor"):
        TrackingEnvConfig(backend="warp", scene=SceneConfig(pool=(("box", 1),)))
    with pytest.raises(ValueError, match="empty floor"):  # a pool is compiled in even with scenes off
        TrackingEnvConfig(backend="warp", scene=SceneConfig(enabled=False, pool=(("box", 1),)))
    TrackingEnvConfig(backend="warp", scene=SceneConfig(enabled=False))
    # Clips whose scenes name props: the core refuses them on warp (the config cannot know the clips).
    clip = dataclasses.replace(MotionLibrary.builtin().clips[0],
                               scene=SceneSpec((PropSpec("box", x=0.9, y=0.4, size=(0.35, 0.35, 0.35)),)))
    with pytest.raises(ValueError, match="clips without scenes"):
        TrackingCore(WARP, 1, motions=[clip])
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *args: None)
    with pytest.raises(ImportError, match=r"pip install -e \.\[warp\]"):
        TrackingEnvConfig(backend="warp")
    TrackingEnvConfig()  # the C backend does not need it
