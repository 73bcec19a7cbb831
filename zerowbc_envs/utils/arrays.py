"""Checked conversion of file fields into arrays, with errors that name the file, field and shape."""

from __future__ import annotations

from typing import Any

import numpy as np


def shape_text(spec: tuple[int | str, ...]) -> str:
    """``("T", 3)`` -> ``"(T, 3)"``; named dimensions stay names."""
    return "(" + ", ".join(str(d) for d in spec) + ("," if len(spec) == 1 else "") + ")"


def checked_array(value: Any, spec: tuple[int | str, ...], where: str, key: str, dims: dict[str, int],
                  error: type[Exception]) -> np.ndarray:
    """``value`` as a finite float array of shape ``spec``.

    Named dimensions ("T") must agree across the fields checked with the same ``dims`` dict, which
    records them. Failures raise ``error`` with a message that starts with ``where``.
    """
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{where}: field {key!r} is not numeric ({exc}); expected shape {shape_text(spec)}") from None
    bound = tuple(dims.get(d, d) if isinstance(d, str) else d for d in spec)
    if array.ndim != len(spec) or any(isinstance(d, int) and d != n for d, n in zip(bound, array.shape, strict=True)):
        raise error(f"{where}: field {key!r} has shape {array.shape}, expected {shape_text(spec)}"
                    + (f" = {shape_text(bound)}" if bound != spec else ""))
    for d, n in zip(spec, array.shape, strict=True):
        if isinstance(d, str):
            dims.setdefault(d, n)
    if not np.all(np.isfinite(array)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise error(f"{where}: field {key!r} has a non-finite value (NaN or inf) at index {bad}")
    return array
