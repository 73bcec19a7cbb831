"""zerowbc_envs.utils.torch_translate: numba per-environment functions run batched on torch from their own source."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
import torch

from zerowbc_envs.utils import jit_rotations as jr
from zerowbc_envs.utils.torch_translate import default_dtype, torch_version


@numba.njit
def _clipped_norm(v, cap):
    return min(math.sqrt(v[0] * v[0] + v[1] * v[1]), cap)


@numba.njit
def _scaled(v, out):
    """A helper that calls another compiled helper and writes into a caller's slice."""
    out[0] = 2.0 * _clipped_norm(v, 1.5)
    out[1] = np.sqrt(abs(v[0]))


@numba.njit
def _floor_at(v, low):
    return max(v[0], low)


@numba.njit
def _swap_and_count(a, out):
    """Element reads are numbers in numba: the swap works and ``t += 10`` leaves ``a`` alone."""
    t = a[0]
    a[0] = a[1]
    a[1] = t
    t += 10.0
    total = a[0]
    for i in range(a.shape[0]):
        total += a[i]
    view = out[0:2]
    view += 1.0  # a slice is a view in numba too: this writes out
    return t + total


@numba.njit
def _branchy(v):
    if v[0] > 0.0:
        return 1.0
    return 0.0


def test_a_function_and_its_helpers_run_batched_with_the_compiled_values():
    rng = np.random.default_rng(0)
    values = rng.standard_normal((32, 2))
    expected = np.zeros((32, 2))
    for b in range(32):
        _scaled(values[b], expected[b])
    out = torch.zeros(32, 2, dtype=torch.float64)
    torch.vmap(torch_version(_scaled), out_dims=None)(torch.from_numpy(values), out)  # writes into out
    np.testing.assert_allclose(out.numpy(), expected, rtol=0, atol=1e-15)
    assert (expected[:, 0] == 3.0).any() and (expected[:, 0] < 3.0).any()  # the cap was reached and not


def test_quaternion_helpers_match_on_torch():
    rng = np.random.default_rng(1)
    q = rng.standard_normal((16, 2, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    expected = np.array([jr.angle_between(a, b) for a, b in q])
    angle = torch.vmap(lambda pair: torch_version(jr.angle_between)(pair[0], pair[1]))(torch.from_numpy(q))
    np.testing.assert_allclose(angle.numpy(), expected, rtol=0, atol=1e-12)


def test_min_and_max_of_integer_tensors_and_floats_promote_instead_of_truncating():
    version = torch_version(_floor_at)
    assert version.__wrapped__ is _floor_at.py_func
    with default_dtype(torch.float64):  # numba's float arithmetic
        result = torch.vmap(lambda v: version(v, 1.5))(torch.tensor([[3, 4], [1, 0]]))
        roots = torch.vmap(lambda v: torch_version(_clipped_norm)(v, 9.0))(torch.tensor([[1, 1]]))
    assert result.tolist() == [3.0, 1.5] and result.dtype == torch.float64
    assert roots.dtype == torch.float64 and roots.item() == _clipped_norm(np.array([1, 1]), 9.0)
    with default_dtype(torch.float32):  # a float32 batch keeps float32
        assert torch.vmap(lambda v: version(v, 1.5))(torch.tensor([[3, 4]])).dtype == torch.float32


def test_element_reads_are_values_and_slices_views_as_in_numba():
    a = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    out = np.zeros((2, 3))
    expected = [_swap_and_count(a[b], out[b]) for b in range(2)]
    ta = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], dtype=torch.float64)
    t_out = torch.zeros(2, 3, dtype=torch.float64)
    result = torch.vmap(torch_version(_swap_and_count))(ta, t_out)
    np.testing.assert_array_equal(result.numpy(), expected)
    np.testing.assert_array_equal(ta.numpy(), a)  # swapped in both, and t += 10 wrote into neither
    np.testing.assert_array_equal(t_out.numpy(), out)
    assert a[0].tolist() == [2.0, 1.0, 3.0] and out[:, :2].tolist() == [[1.0, 1.0], [1.0, 1.0]]


def test_a_branch_on_a_value_raises_instead_of_returning_a_wrong_value():
    with pytest.raises(RuntimeError):
        torch.vmap(torch_version(_branchy))(torch.tensor([[1.0], [-1.0]]))
