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

**Values, not views.** In numba an element read from an array is a number; on torch it is a 0-d view
of the array. The source is therefore re-compiled with two rewrites (:class:`_ValueSemantics`): a
name bound to an indexed element holds a copy (``t = a[0]`` is ``t = _value(a[0])``, which clones
0-d tensors and leaves slices the views they are in numba), and ``x += y`` on a name is in place only
for arrays, as in numba (``x = _augmented("+", x, y)``).

**Precision.** Numbers beside tensors take the tensors' float dtype, and integer tensors become floats
as numba's float64 arithmetic would; :func:`default_dtype` makes Python floats times booleans
(``1.0 * (x < y)``) the batch's dtype as well.

What the source may not do under ``vmap``: branch on a value (``if x < y:``; write ``1.0 * (x < y)``
or ``min``/``max``), call numpy functions on per-environment values, or use ``and``/``or``/``not``
on them. Such a function raises at its first call (``vmap`` refuses them), it does not return a
wrong value. Globals are read once, at the first translation of a function.
"""

from __future__ import annotations

import ast
import contextlib
import inspect
import math
import operator
import textwrap
import threading
import types
from collections.abc import Callable, Iterator

import numpy as np
import torch
from numba.core.registry import CPUDispatcher


def as_like(value, like: torch.Tensor) -> torch.Tensor:
    """A number as a tensor on ``like``'s device (a tensor as it is): in ``like``'s dtype when both are floats
    or both integers; a float beside an integer tensor becomes the default float dtype (it promotes, never
    truncates)."""
    if isinstance(value, torch.Tensor):
        return value
    if isinstance(value, float) and not like.dtype.is_floating_point:
        return torch.as_tensor(value, dtype=torch.get_default_dtype(), device=like.device)
    return torch.as_tensor(value, dtype=like.dtype, device=like.device)


def _pair(a, b) -> tuple[torch.Tensor, torch.Tensor]:
    like = a if isinstance(a, torch.Tensor) else b
    return tuple(as_like(v, like) for v in (a, b))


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


def _float(v: torch.Tensor) -> torch.Tensor:
    return v if v.dtype.is_floating_point else v.to(torch.get_default_dtype())


def _unary(op: Callable, scalar: Callable, keeps_type: bool = False) -> Callable:
    """``op`` on tensors (integer ones as floats, as numba's math functions return floats), ``scalar`` else."""
    if keeps_type:
        return lambda v: op(v) if isinstance(v, torch.Tensor) else scalar(v)
    return lambda v: op(_float(v)) if isinstance(v, torch.Tensor) else scalar(v)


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
    abs = staticmethod(_unary(torch.abs, np.abs, keeps_type=True))
    isfinite = staticmethod(_unary(torch.isfinite, np.isfinite, keeps_type=True))
    ascontiguousarray = staticmethod(_unary(torch.Tensor.contiguous, np.ascontiguousarray, keeps_type=True))

    def __getattr__(self, name: str):
        return getattr(np, name)


TORCH_NUMPY = _TorchNumpy()


def _value(v):
    """An element read from an array as a value: a 0-d tensor is copied (numba reads a number); a slice
    stays the view it is in numba too."""
    return v.clone() if isinstance(v, torch.Tensor) and v.dim() == 0 else v


_OPERATORS = {"+": (operator.add, operator.iadd), "-": (operator.sub, operator.isub),
              "*": (operator.mul, operator.imul), "/": (operator.truediv, operator.itruediv),
              "//": (operator.floordiv, operator.ifloordiv), "%": (operator.mod, operator.imod),
              "**": (operator.pow, operator.ipow), "|": (operator.or_, operator.ior),
              "&": (operator.and_, operator.iand), "^": (operator.xor, operator.ixor)}
_AST_OPERATORS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//", ast.Mod: "%",
                  ast.Pow: "**", ast.BitOr: "|", ast.BitAnd: "&", ast.BitXor: "^"}


def _augmented(symbol: str, x, y):
    """``x op= y`` as numba means it: in place for an array (a view writes through), a new value for a number."""
    plain, in_place = _OPERATORS[symbol]
    if isinstance(x, torch.Tensor) and x.dim() > 0:
        return in_place(x, y)
    return plain(x, y)


class _ValueSemantics(ast.NodeTransformer):
    """The two rewrites of the module doc: copies for names bound to elements, numba's ``op=`` on names."""

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.FunctionDef:
        node.decorator_list = []  # the source's @jit: the translated function is plain Python
        self.generic_visit(node)
        return node

    def visit_Assign(self, node: ast.Assign) -> ast.Assign:
        self.generic_visit(node)
        if all(isinstance(t, (ast.Name, ast.Tuple)) for t in node.targets):
            node.value = self._copied(node.value)
        return node

    def visit_AugAssign(self, node: ast.AugAssign):
        self.generic_visit(node)
        symbol = _AST_OPERATORS.get(type(node.op))
        if not isinstance(node.target, ast.Name) or symbol is None:
            return node  # an element (out[i] += v) is written in place on both paths
        call = ast.Call(ast.Name("_augmented", ast.Load()),
                        [ast.Constant(symbol), ast.Name(node.target.id, ast.Load()), node.value], [])
        return ast.copy_location(ast.Assign([ast.Name(node.target.id, ast.Store())], call), node)

    def _copied(self, value: ast.expr) -> ast.expr:
        if isinstance(value, ast.Subscript):
            return ast.copy_location(ast.Call(ast.Name("_value", ast.Load()), [value], []), value)
        if isinstance(value, ast.Tuple):
            value.elts = [self._copied(e) for e in value.elts]
        return value


_HELPERS = {"min": _min, "max": _max, "_value": _value, "_augmented": _augmented}
_VERSIONS: dict[types.FunctionType, types.FunctionType] = {}
_MODULES: dict[str, _TranslatedModule] = {}
_LOCK = threading.RLock()  # one translation at a time: entries are published before their globals are filled


@contextlib.contextmanager
def default_dtype(dtype: torch.dtype) -> Iterator[None]:
    """Torch's default float dtype set to ``dtype`` for a block (Python floats times tensors of booleans or
    integers take it); process-wide, so the block should not race other threads' tensor creation."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        yield
    finally:
        torch.set_default_dtype(previous)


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
        return _MODULES.setdefault(value.__name__, _TranslatedModule(value))
    return value


class _TranslatedModule:
    """A module of this package as the translated functions see it: each member translated when first read."""

    def __init__(self, module: types.ModuleType) -> None:
        self._module = module

    def __getattr__(self, name: str):
        with _LOCK:
            value = _translated(getattr(self._module, name))
            setattr(self, name, value)
            return value


def _rewritten(source: types.FunctionType, namespace: dict) -> types.FunctionType:
    """``source`` compiled again from its text with :class:`_ValueSemantics`, its globals ``namespace``."""
    if source.__closure__:
        raise ValueError(f"{source.__qualname__}: a closure cannot be translated (its cells stay numba's)")
    tree = ast.parse(textwrap.dedent(inspect.getsource(source)))
    if len(tree.body) != 1 or not isinstance(tree.body[0], ast.FunctionDef) or tree.body[0].name != source.__name__:
        raise ValueError(f"{source.__qualname__}: only functions defined by a def statement can be translated")
    tree = ast.fix_missing_locations(_ValueSemantics().visit(tree))
    ast.increment_lineno(tree, source.__code__.co_firstlineno - 1)  # tracebacks point at the real lines
    namespace.update(source.__globals__)  # the def's defaults and annotations see the module's own names
    exec(compile(tree, source.__code__.co_filename, "exec"), namespace)  # noqa: S102 (the package's own source)
    version = namespace[source.__name__]
    version.__defaults__, version.__kwdefaults__ = source.__defaults__, source.__kwdefaults__
    return version


def _global_names(code: types.CodeType) -> set[str]:
    """The names ``code`` (and the code nested in it) may read as globals; attribute names come along, harmlessly."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _global_names(const)
    return names


def torch_version(function: Callable) -> types.FunctionType:
    """``function`` (a numba-compiled function or its Python source) with its globals in torch's namespace."""
    source = getattr(function, "py_func", function)
    with _LOCK:
        if source not in _VERSIONS:
            namespace: dict = {}
            version = _rewritten(source, namespace)
            version.__wrapped__ = source
            _VERSIONS[source] = version  # before its globals are filled: a function may call itself
            name = source.__name__
            used = _global_names(source.__code__) & source.__globals__.keys()
            namespace.update({k: _translated(source.__globals__[k]) for k in used if k != name})
            namespace.update(_HELPERS)
            namespace[name] = version
        return _VERSIONS[source]
