"""Checks of a :class:`~locmap.heightmap.HeightMap`'s fields, and the dtypes of its layers.

Shared by the constructor and the file reader (:mod:`locmap.heightmap_io`), so that a map
read from a file is held to the same rules as one built in memory. Each check raises
:class:`~locmap.errors.InputError` naming the field.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from locmap.errors import InputError

__all__ = [
    "LAYER_DTYPES",
    "check_layer",
    "check_origin",
    "check_resolution",
    "check_z",
    "layer_dtype",
]

LAYER_DTYPES: dict[str, np.dtype] = {
    "variance": np.dtype(np.float32),
    "count": np.dtype(np.int32),
    "filled": np.dtype(np.bool_),
    "min_z": np.dtype(np.float32),
    "max_z": np.dtype(np.float32),
}
"""Dtype of each known layer; any other layer name is stored as float32."""


def layer_dtype(name: str) -> np.dtype:
    """The dtype a layer called ``name`` is stored in (:data:`LAYER_DTYPES`, else float32)."""
    return LAYER_DTYPES.get(name, np.dtype(np.float32))


def check_z(z: Any) -> np.ndarray:
    """Return ``z`` as a (rows, cols) float32 array, copying only when the dtype differs."""
    z = np.asarray(z)
    if z.dtype.kind not in "fiu":
        raise InputError(f"z: expected a real numeric array, got dtype {z.dtype}")
    if z.ndim != 2:
        raise InputError(f"z: expected a 2-D (rows, cols) array, got shape {z.shape}")
    if z.size == 0:
        raise InputError(f"z: the grid is empty (shape {z.shape})")
    z = np.asarray(z, dtype=np.float32)
    if np.isinf(z).any():
        raise InputError("z: contains +-inf (use NaN for unknown cells)")
    return z


def check_origin(origin_xy: Any) -> tuple[float, float]:
    """Return ``origin_xy`` as two finite floats (x, y)."""
    try:
        arr = np.asarray(origin_xy, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"origin_xy: expected two numbers (x, y), got {origin_xy!r}") from exc
    if arr.shape != (2,):
        raise InputError(f"origin_xy: expected two numbers (x, y), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"origin_xy: must be finite, got {tuple(arr.tolist())}")
    return (float(arr[0]), float(arr[1]))


def check_resolution(resolution: Any) -> float:
    """Return ``resolution`` as a finite float > 0 (a bool is refused)."""
    if isinstance(resolution, (bool, np.bool_)):
        raise InputError(f"resolution: expected a number of metres, got {resolution!r}")
    try:
        res = float(resolution)
    except (TypeError, ValueError) as exc:
        raise InputError(f"resolution: expected a number of metres, got {resolution!r}") from exc
    if not (np.isfinite(res) and res > 0.0):
        raise InputError(f"resolution: must be finite and > 0, got {res}")
    return res


def check_layer(name: Any, value: Any, shape: tuple[int, int]) -> np.ndarray:
    """Return layer ``name`` as a ``shape`` array of its dtype (:func:`layer_dtype`).

    Bool layers must be bool, integer layers integer and within the dtype's range, others
    real numbers.
    """
    if not isinstance(name, str) or not name:
        raise InputError(f"layers: layer names must be non-empty strings, got {name!r}")
    arr = np.asarray(value)
    where = f"layers[{name!r}]"
    if arr.shape != shape:
        raise InputError(f"{where}: shape {arr.shape} differs from z's shape {shape}")
    dtype = layer_dtype(name)
    if dtype.kind == "b":
        if arr.dtype.kind != "b":
            raise InputError(f"{where}: expected a bool array, got dtype {arr.dtype}")
    elif dtype.kind == "i":
        # Counts stored as floats would hide fractional or NaN values; refuse them.
        if arr.dtype.kind not in "iu":
            raise InputError(f"{where}: expected an integer array, got dtype {arr.dtype}")
        info = np.iinfo(dtype)
        if arr.size and (arr.min() < info.min or arr.max() > info.max):
            raise InputError(f"{where}: values do not fit into {dtype}")
    elif arr.dtype.kind not in "fiub":
        raise InputError(f"{where}: expected a real numeric array, got dtype {arr.dtype}")
    return np.asarray(arr, dtype=dtype)
