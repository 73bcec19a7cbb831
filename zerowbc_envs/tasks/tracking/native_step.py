"""A chunk of environments stepped in one compiled call that holds no GIL.

The Python loop over environments takes the GIL several times per robot (setting the controls,
three MuJoCo calls, the warning checks, the copies into the state buffer), so two threads
step 64 robots only 1.1-1.6x faster than one. Here numba calls MuJoCo's C functions through
ctypes on raw pointers, and copies with ``memmove``: the whole chunk runs without the GIL, on
the same ``MjData`` objects the rest of the code reads and edits. The result is bit-identical
to the Python loop (tested).

:mod:`mujoco.batch` (MuJoCo >= 4.2) also steps many simulations on threads, but it owns its
``MjData`` and hands out copies, while renderers, scenes and success judges here read and
write each environment's live ``MjData``.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os

import mujoco
import numba
import numpy as np

# Columns of the address table, one row per environment.
ADDRESS_COLUMNS = ("model", "data", "ctrl", "qpos", "qvel", "sensordata", "warning_number")
_MODEL, _DATA, _CTRL, _QPOS, _QVEL, _SENSOR, _WARNING = range(len(ADDRESS_COLUMNS))

# MuJoCo's bad-state warnings: each means it reset the data of a diverging simulation.
BAD_STATE_WARNINGS = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                      int(mujoco.mjtWarning.mjWARN_BADQACC))
_WARNING_STRIDE = mujoco.MjData(mujoco.MjModel.from_xml_string("<mujoco/>")).warning.number.strides[0]


def _library() -> ctypes.CDLL | None:
    """The MuJoCo shared library that the Python bindings loaded (same file, so the same handle)."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return ctypes.CDLL(found[0])
    return None


def _compile():
    lib = _library()
    if lib is None:
        return None
    u64 = ctypes.c_uint64  # pointers as integers: same width and calling convention on 64-bit platforms

    def stepper(name: str):
        function = getattr(lib, name)
        function.argtypes, function.restype = [u64, u64], None
        return function

    step1, step2, step = stepper("mj_step1"), stepper("mj_step2"), stepper("mj_step")
    memmove = ctypes.CFUNCTYPE(u64, u64, u64, u64)(ctypes.cast(ctypes.memmove, ctypes.c_void_p).value)
    bad = np.array(BAD_STATE_WARNINGS, dtype=np.uint64) * np.uint64(_WARNING_STRIDE)

    # Not cached: the function pointers are compiled in as constants of this process. All address
    # arithmetic stays in uint64 (numba turns uint64 + int64 into a float).
    @numba.njit(nogil=True)
    def step_chunk(envs, substeps, table, ctrl, buffer, nq, nv, nsensor, unstable):
        count = np.zeros(1, dtype=np.int32)
        count_address = count.ctypes.data
        eight = np.uint64(8)
        nu_bytes = np.uint64(ctrl.shape[1]) * eight
        row_bytes = np.uint64(buffer.shape[1]) * eight
        nq_bytes, nv_bytes = np.uint64(nq) * eight, np.uint64(nv) * eight
        sensor_bytes = np.uint64(nsensor) * eight
        ctrl_base, buffer_base = np.uint64(ctrl.ctypes.data), np.uint64(buffer.ctypes.data)
        for i in envs:
            m, d = table[i, _MODEL], table[i, _DATA]
            memmove(table[i, _CTRL], ctrl_base + np.uint64(i) * nu_bytes, nu_bytes)
            step2(m, d)
            for _ in range(substeps):
                step(m, d)
            step1(m, d)
            # mj_step and mj_step1 reset a diverging simulation and count a bad-state warning.
            for k in range(bad.shape[0]):
                memmove(count_address, table[i, _WARNING] + bad[k], np.uint64(4))
                if count[0] != 0:
                    unstable[i] = True
            row = buffer_base + np.uint64(i) * row_bytes
            memmove(row, table[i, _QPOS], nq_bytes)
            memmove(row + nq_bytes, table[i, _QVEL], nv_bytes)
            memmove(row + nq_bytes + nv_bytes, table[i, _SENSOR], sensor_bytes)

    return step_chunk


def step_chunk_function():
    """The compiled chunk stepper, or None where MuJoCo's library cannot be found or numba's JIT is off
    (``NUMBA_DISABLE_JIT``); the Python loop runs then."""
    return None if numba.config.DISABLE_JIT else _compiled()


@functools.cache
def _compiled():
    return _compile()


def addresses(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """One row of the address table for one environment."""
    return np.array([model._address, data._address, data.ctrl.ctypes.data, data.qpos.ctypes.data,
                     data.qvel.ctypes.data, data.sensordata.ctypes.data, data.warning.number.ctypes.data],
                    dtype=np.uint64)
