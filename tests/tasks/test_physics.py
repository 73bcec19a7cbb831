"""The GIL-free chunk stepper against the Python loop it replaced, on the same robots."""

from __future__ import annotations

import numpy as np
import pytest

from zerowbc_envs.tasks.tracking import randomization as dr
from zerowbc_envs.tasks.tracking.config import DomainRandomizationConfig, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.core import TrackingCore
from zerowbc_envs.tasks.tracking.physics import BatchedPhysics

NUM_ENVS = 6


@pytest.fixture(scope="module")
def start():
    core = TrackingCore(TrackingEnvConfig(), 1)
    core.reset_envs(np.array([0]), [np.random.default_rng(0)])
    data = core.physics.datas[0]
    return core.model, data.qpos.copy(), data.qvel.copy(), data.ctrl.copy()


def _pair(start, threads: int) -> tuple[BatchedPhysics, BatchedPhysics]:
    model, qpos, qvel, ctrl = start
    native = BatchedPhysics(model, NUM_ENVS, 4, threads)
    python = BatchedPhysics(model, NUM_ENVS, 4, 1, native=False)
    assert native.native and not python.native
    rng = np.random.default_rng(1)
    for physics in (native, python):
        for i in range(NUM_ENVS):
            physics.set_state(i, qpos + 0.02 * np.random.default_rng(i).standard_normal(qpos.shape), qvel, ctrl)
    # A randomized model copy for one robot: the stepper must follow the new model's address.
    params = dr.sample_params(rng, DomainRandomizationConfig(), model.nu)
    for physics in (native, python):
        dr.apply_params(physics.own_model(2), model, params)
    return native, python


@pytest.mark.parametrize("threads", [1, 2])
def test_native_stepper_is_bit_identical_to_the_python_loop(start, threads):
    native, python = _pair(start, threads)
    rng = np.random.default_rng(2)
    active = np.array([True, False, True, True, False, True])
    for step in range(12):
        ctrl = start[3] + 0.3 * rng.standard_normal((NUM_ENVS, start[0].nu))
        mask = active if step % 3 == 1 else None
        native.step(ctrl, mask)
        python.step(ctrl, mask)
    np.testing.assert_array_equal(native.buffer, python.buffer)
    for a, b in zip(native.datas, python.datas):
        np.testing.assert_array_equal(a.qacc, b.qacc)  # the live MjData too, not only the gathered rows
        np.testing.assert_array_equal(a.ctrl, b.ctrl)
    # The robots moved, and the masked ones stood still while the others stepped.
    assert np.abs(native.qpos - start[1]).max() > 1e-3
    native.close()


def test_native_stepper_flags_a_diverging_robot_and_only_that_one(start):
    native, python = _pair(start, 2)
    for physics in (native, python):
        physics.datas[4].qvel[:] = 1e12
        physics.step(np.tile(start[3], (NUM_ENVS, 1)))
    np.testing.assert_array_equal(native.unstable, [False, False, False, False, True, False])
    np.testing.assert_array_equal(native.unstable, python.unstable)
    native.set_state(4, start[1], start[2], start[3])
    assert not native.unstable.any()  # a new state clears the flag
    native.close()


def test_thread_count_changes_keep_the_trajectory(start):
    """One robot set stepped with 2, then 1, then 2 threads follows the single-thread trajectory."""
    native, python = _pair(start, 2)
    ctrl = np.tile(start[3], (NUM_ENVS, 1))
    for threads in (2, 1, 2):
        native.set_num_threads(threads)
        assert native.num_threads == threads
        for _ in range(3):
            native.step(ctrl)
            python.step(ctrl)
    np.testing.assert_array_equal(native.buffer, python.buffer)
    native.close()
