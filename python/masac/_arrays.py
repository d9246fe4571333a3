"""Turning user input into the arrays the Rust core reads, with errors that name the argument.

The core takes C-contiguous float64 arrays. Integers and float32 are converted; booleans,
complex numbers, strings and objects are refused with a :class:`~masac.errors.DTypeError`.
Shapes and values (finiteness, rotation-ness) are checked by the core itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from masac.errors import DTypeError, NonFiniteError


def as_f64(name: str, value: Any) -> np.ndarray:
    """``value`` as a C-contiguous float64 array, or a ``DTypeError`` naming ``name``."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise DTypeError(f"{name}: cannot be read as a numeric array ({exc})") from None
    if arr.dtype.kind not in "fiu":
        raise DTypeError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def as_finite_f64(name: str, value: Any) -> np.ndarray:
    """Like :func:`as_f64`, and refuses NaN or infinity with a ``NonFiniteError``."""
    arr = as_f64(name, value)
    if not np.isfinite(arr).all():
        raise NonFiniteError(
            f"{name}: non-finite value (NaN or inf) at index {np.argwhere(~np.isfinite(arr))[0].tolist()}"
        )
    return arr
