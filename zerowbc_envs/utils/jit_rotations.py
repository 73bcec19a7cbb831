"""Quaternion helpers for one rotation at a time, compiled with numba for the per-step kernels.

Same conventions as :mod:`zerowbc_envs.utils.rotations` (wxyz, Hamilton product); the
batched numpy versions there serve offline tools, these the environment's hot path.
Outputs are written into caller-provided arrays to avoid allocations.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from zerowbc_envs.utils import numba_cache  # noqa: F401  (before the first cached function: the cache folder)

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@jit
def quat_mul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw


@jit
def quat_conj_mul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """a^-1 * b for unit a: b expressed in a's frame."""
    aw, ax, ay, az = a[0], -a[1], -a[2], -a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw


@jit
def rotate(q: np.ndarray, v: np.ndarray, out: np.ndarray, inverse: bool) -> None:
    """out = R(q) v, or R(q)^T v when ``inverse``."""
    w = q[0]
    s = -1.0 if inverse else 1.0
    x, y, z = s * q[1], s * q[2], s * q[3]
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    out[0] = v[0] + w * tx + (y * tz - z * ty)
    out[1] = v[1] + w * ty + (z * tx - x * tz)
    out[2] = v[2] + w * tz + (x * ty - y * tx)


@jit
def to_6d(q: np.ndarray, out: np.ndarray) -> None:
    """First two columns of R(q), column-major (as rotations.quat_to_6d)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = 1.0 - 2.0 * (y * y + z * z)
    out[1] = 2.0 * (x * y + w * z)
    out[2] = 2.0 * (x * z - w * y)
    out[3] = 2.0 * (x * y - w * z)
    out[4] = 1.0 - 2.0 * (x * x + z * z)
    out[5] = 2.0 * (y * z + w * x)


@jit
def yaw_of(q: np.ndarray) -> float:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@jit
def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle of a^-1 b in [0, pi]."""
    dot = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(dot, 1.0))


@jit
def gravity_z_in_body(q: np.ndarray) -> float:
    """z component of the world's (0, 0, -1) in the body frame of q."""
    return -(1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
