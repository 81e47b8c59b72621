"""Small helpers to validate and freeze numpy arrays held by the data types."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ScanError


def frozen_array(
    values: ArrayLike, *, name: str, dtype=np.float64, shape: tuple[int | None, ...] | None = None
) -> NDArray:
    """Copy ``values`` to a C-contiguous, read-only array of ``dtype`` and check its shape.

    ``shape`` entries that are ``None`` accept any length. Raises :class:`ScanError` with the
    array's name on a mismatch.
    """
    try:
        arr = np.array(values, dtype=dtype, copy=True)
    except (TypeError, ValueError) as exc:
        raise ScanError(f"{name}: cannot convert to {np.dtype(dtype).name} array ({exc})") from exc
    if shape is not None:
        if arr.size == 0 and len(shape) > 1 and arr.ndim == 1:
            arr = arr.reshape((0,) + tuple(s or 0 for s in shape[1:]))
        mismatch = any(s is not None and s != a for s, a in zip(shape, arr.shape))
        if arr.ndim != len(shape) or mismatch:
            want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            raise ScanError(f"{name}: expected shape {want}, got {arr.shape}")
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr
