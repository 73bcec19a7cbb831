"""The environment's per-environment numba functions, run batched on torch: the same source, not a copy.

A function written for one environment (scalars, small arrays, loops over bodies, outputs written
into caller-provided slices) is re-bound to a torch namespace and mapped over the batch with
``torch.vmap``, so that a term declared once for the C path's numba kernel also runs on a torch
device (the warp backend's GPU). :func:`torch_version` makes the new function from the old one's
code object with its module globals translated:

* a numba-compiled function, or a plain one of this package (numba's functions under
  ``NUMBA_DISABLE_JIT``), becomes its own ``torch_version`` (recursively, so helpers follow);
* ``math`` becomes :data:`TORCH_MATH` (``exp``, ``acos``, ... as torch ops), ``np`` :data:`TORCH_NUMPY`
  (its elementwise functions take tensors, the rest is numpy);
* a tuple of compiled functions (a registry that numba unrolls) becomes a tuple of their versions;
* a module of this package (``jit_rotations as jr``) becomes a namespace of its members' versions;
* the builtins ``min`` and ``max`` take tensors (``abs``, ``range``, arithmetic already do).

What the source may not do under ``vmap``: branch on a value (``if x < y:``; write ``1.0 * (x < y)``
or ``min``/``max``), call numpy functions on per-environment values, or use ``and``/``or``/``not``
on them. Such a function raises at its first call, it does not return a wrong value.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable

import numpy as np
import torch
from numba.core.registry import CPUDispatcher


def _as_like(value, like: torch.Tensor) -> torch.Tensor:
    """A number as a tensor on ``like``'s device, in its dtype when of the same kind (a float beside an
    integer tensor stays a float, so that the result promotes instead of truncating)."""
    same_kind = isinstance(value, float) == like.dtype.is_floating_point
    return torch.as_tensor(value, dtype=like.dtype if same_kind else None, device=like.device)


def _pair(a, b) -> tuple[torch.Tensor, torch.Tensor]:
    like = a if isinstance(a, torch.Tensor) else b
    return tuple(v if isinstance(v, torch.Tensor) else _as_like(v, like) for v in (a, b))


def _min(a, b):
    if not isinstance(a, torch.Tensor) and not isinstance(b, torch.Tensor):
        return min(a, b)
    return torch.minimum(*_pair(a, b))


def _max(a, b):
    if not isinstance(a, torch.Tensor) and not isinstance(b, torch.Tensor):
        return max(a, b)
    return torch.maximum(*_pair(a, b))


def _atan2(y, x):
    if not isinstance(y, torch.Tensor) and not isinstance(x, torch.Tensor):
        return math.atan2(y, x)
    return torch.atan2(*_pair(y, x))


def _unary(op: Callable, scalar: Callable) -> Callable:
    return lambda v: op(v) if isinstance(v, torch.Tensor) else scalar(v)


TORCH_MATH = types.SimpleNamespace(
    exp=_unary(torch.exp, math.exp), log=_unary(torch.log, math.log), sqrt=_unary(torch.sqrt, math.sqrt),
    sin=_unary(torch.sin, math.sin), cos=_unary(torch.cos, math.cos), acos=_unary(torch.acos, math.acos),
    asin=_unary(torch.asin, math.asin), tanh=_unary(torch.tanh, math.tanh), fabs=_unary(torch.abs, math.fabs),
    atan2=_atan2, pi=math.pi, inf=math.inf,
)


class _TorchNumpy:
    """``np`` for the translated functions: the elementwise functions they call on values take tensors;
    every other name (dtypes, constants, functions of host arrays) is numpy's own."""

    sqrt = staticmethod(_unary(torch.sqrt, np.sqrt))
    exp = staticmethod(_unary(torch.exp, np.exp))
    abs = staticmethod(_unary(torch.abs, np.abs))
    isfinite = staticmethod(_unary(torch.isfinite, np.isfinite))
    ascontiguousarray = staticmethod(_unary(torch.Tensor.contiguous, np.ascontiguousarray))

    def __getattr__(self, name: str):
        return getattr(np, name)


TORCH_NUMPY = _TorchNumpy()
_BUILTINS = {"min": _min, "max": _max}
_VERSIONS: dict[types.FunctionType, types.FunctionType] = {}
_MODULES: dict[str, types.SimpleNamespace] = {}


_PACKAGE = __name__.split(".")[0]  # with NUMBA_DISABLE_JIT the kernel's functions are plain: this package's


def _ours(value) -> bool:
    return isinstance(value, CPUDispatcher) or (
        isinstance(value, types.FunctionType) and (value.__module__ or "").split(".")[0] == _PACKAGE)


def _translated(value):
    if _ours(value):
        return torch_version(value)
    if value is math:
        return TORCH_MATH
    if value is np:
        return TORCH_NUMPY
    if isinstance(value, tuple) and value and all(_ours(v) for v in value):
        return tuple(torch_version(v) for v in value)  # a registry's functions (unrolled by numba)
    if isinstance(value, types.ModuleType) and value.__name__.split(".")[0] == _PACKAGE:
        if value.__name__ not in _MODULES:
            _MODULES[value.__name__] = types.SimpleNamespace()  # before its members: they may name it
            vars(_MODULES[value.__name__]).update({k: _translated(v) for k, v in vars(value).items()
                                                   if not k.startswith("__")})
        return _MODULES[value.__name__]
    return value


def torch_version(function: Callable) -> types.FunctionType:
    """``function`` (a numba-compiled function or its Python source) with its globals in torch's namespace."""
    source = getattr(function, "py_func", function)
    if source not in _VERSIONS:
        namespace: dict = {}
        version = types.FunctionType(source.__code__, namespace, source.__name__, source.__defaults__,
                                     source.__closure__)
        version.__doc__, version.__wrapped__ = source.__doc__, source
        _VERSIONS[source] = version  # before its globals are filled: a function may call itself
        namespace.update({name: _translated(value) for name, value in source.__globals__.items()})
        namespace.update(_BUILTINS)
    return _VERSIONS[source]
