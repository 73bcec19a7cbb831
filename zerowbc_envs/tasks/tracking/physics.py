"""Batched MuJoCo physics for B robots: one (MjModel, MjData) pair per environment.

Stepping splits ``mj_step`` at the control boundary so that no physics work is
repeated: every ``MjData`` is kept *after* ``mj_step1`` (positions, velocities and
their sensors computed for the current state). A control step then runs
``mj_step2`` with the new control (finishing the first substep), ``decimation - 1``
full ``mj_step`` calls, and ``mj_step1`` again, so observations read sensors of the
*final* state at the cost of exactly ``decimation`` physics steps. Contact-force
sensors (acceleration stage) hold the values of the last substep.

A thread pool steps one contiguous chunk of environments per core. Each chunk is one compiled
call that holds no GIL (:mod:`native_step`); where MuJoCo's library cannot be located, a Python
loop over the same calls runs instead (MuJoCo releases the GIL inside them, the glue holds it).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from zerowbc_envs.robots.g1 import G1Indices
from zerowbc_envs.tasks.tracking import native_step


def chunk_pool(num_threads: int | None, num_envs: int) -> tuple[int, ThreadPoolExecutor | None, list[int]]:
    """Threads (None: one per core, at most one per environment), their pool (None for one) and the
    bounds of one contiguous chunk of environments per thread."""
    threads = max(1, min(num_threads or os.cpu_count() or 1, num_envs))
    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    return threads, pool, [int(b) for b in np.linspace(0, num_envs, threads + 1)]


class BatchedPhysics:
    """B environments of one compiled G1 model, optionally with per-environment model copies."""

    def __init__(self, model: mujoco.MjModel, num_envs: int, decimation: int, num_threads: int | None = None,
                 native: bool = True):
        self.base_model = model
        self.num_envs = num_envs
        self.decimation = decimation
        self.models = [model] * num_envs
        self.datas = [mujoco.MjData(model) for _ in range(num_envs)]
        self.indices = G1Indices.from_model(model)
        # Set when a step left an environment's physics unusable; cleared by set_state.
        self.unstable = np.zeros(num_envs, dtype=bool)
        # One row per environment: [qpos | qvel | sensordata]; the named arrays are views of it.
        self.buffer = np.zeros((num_envs, model.nq + model.nv + model.nsensordata))
        self.qpos = self.buffer[:, :model.nq]
        self.qvel = self.buffer[:, model.nq:model.nq + model.nv]
        self.sensordata = self.buffer[:, model.nq + model.nv:]
        self._pool = None
        self.set_num_threads(num_threads)
        self._step_chunk_native = native_step.step_chunk_function() if native else None
        self._addresses = np.stack([native_step.addresses(model, data) for data in self.datas])
        self._all_envs = np.arange(num_envs)

    def set_num_threads(self, num_threads: int | None) -> None:
        """Step on ``num_threads`` threads from now on (None: one per core, at most one per environment)."""
        self.close()
        self.num_threads, self._pool, self._bounds = chunk_pool(num_threads, self.num_envs)

    @property
    def native(self) -> bool:
        """Whether chunks are stepped by the compiled, GIL-free stepper."""
        return self._step_chunk_native is not None

    def const_data(self, env: int) -> mujoco.MjData:
        """Environment ``env``'s MjData, the scratch space of ``mj_setConst`` (its next ``set_state`` follows)."""
        return self.datas[env]

    def own_model(self, env: int) -> mujoco.MjModel:
        """A private copy of the model for environment ``env`` (for domain randomization)."""
        if self.models[env] is self.base_model:
            self.models[env] = copy.copy(self.base_model)  # MjModel's copy is a deep copy
            self._addresses[env] = native_step.addresses(self.models[env], self.datas[env])
        return self.models[env]

    def set_state(self, env: int, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray,
                  mocap: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Place environment ``env`` in a state and complete a forward pass (the post-step1 invariant).

        ``mocap`` = (positions (nmocap, 3), quaternions (nmocap, 4)) of the mocap bodies (static props);
        None keeps the model's defaults.
        """
        model, data = self.models[env], self.datas[env]
        mujoco.mj_resetData(model, data)  # also zeroes the warning counters
        self.unstable[env] = False
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        data.ctrl[:] = ctrl
        if mocap is not None:
            data.mocap_pos[:], data.mocap_quat[:] = mocap
        mujoco.mj_forward(model, data)
        self._gather(env)

    def add_root_velocity(self, env: int, delta: np.ndarray) -> None:
        """Velocity kick on the floating base (a push); recomputes velocity-stage quantities."""
        model, data = self.models[env], self.datas[env]
        data.qvel[self.indices.root_qvel] += delta
        mujoco.mj_step1(model, data)
        self._gather(env)

    def refresh(self, env: int) -> None:
        """Recompute position- and velocity-stage quantities after the caller edited environment ``env``'s
        state in place (e.g. moved a prop's ``mocap_pos`` or free joint mid-episode)."""
        mujoco.mj_step1(self.models[env], self.datas[env])
        self._gather(env)

    def step(self, ctrl: np.ndarray, active: np.ndarray | None = None,
             after_chunk: Callable[[int, int], None] | None = None) -> None:
        """Advance the ``active`` environments (all when None) by one control step with controls ``ctrl`` (B, nu).

        The batch is cut into one contiguous chunk per thread. ``after_chunk(lo, hi)``, when given,
        runs on the same thread right after its chunk ``lo..hi-1`` is stepped, while that chunk's
        data is still in the core's cache (the step kernel, which releases the GIL, runs there).
        """
        ctrl = np.ascontiguousarray(ctrl, dtype=np.float64)
        if self._pool is None:
            self._step_chunk(0, self.num_envs, ctrl, active, after_chunk)
        else:
            bounds = self._bounds
            list(self._pool.map(lambda c: self._step_chunk(bounds[c], bounds[c + 1], ctrl, active, after_chunk),
                                range(len(bounds) - 1)))

    def _step_chunk(self, lo: int, hi: int, ctrl: np.ndarray, active: np.ndarray | None,
                    after_chunk: Callable[[int, int], None] | None) -> None:
        envs = self._all_envs[lo:hi] if active is None else lo + np.flatnonzero(active[lo:hi])
        self._step_envs(envs, ctrl)
        if after_chunk is not None:
            after_chunk(lo, hi)

    def _step_envs(self, envs: np.ndarray, ctrl: np.ndarray) -> None:
        if self._step_chunk_native is not None:
            base = self.base_model
            self._step_chunk_native(envs, self.decimation - 1, self._addresses, ctrl, self.buffer,
                                    base.nq, base.nv, base.nsensordata, self.unstable)
        else:
            self._step_python(envs, ctrl)

    def _step_python(self, envs: np.ndarray, ctrl: np.ndarray) -> None:
        substeps = self.decimation - 1
        for i in envs:
            model, data = self.models[i], self.datas[i]
            data.ctrl[:] = ctrl[i]
            mujoco.mj_step2(model, data)
            if substeps:
                mujoco.mj_step(model, data, substeps)
            mujoco.mj_step1(model, data)
            # mj_step and mj_step1 reset the data of a diverging simulation (NaN or huge qpos, qvel or qacc)
            # and carry on from qpos0: a robot standing there again must not count as tracking.
            if any(data.warning[w].number for w in native_step.BAD_STATE_WARNINGS):
                self.unstable[i] = True
            self._gather(i)

    def _gather(self, i: int) -> None:
        data = self.datas[i]
        row = self.buffer[i]
        nq, nv = self.base_model.nq, self.base_model.nv
        row[:nq] = data.qpos
        row[nq:nq + nv] = data.qvel
        row[nq + nv:] = data.sensordata

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None
