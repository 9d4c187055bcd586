"""The ``.npz`` file of a :class:`~locmap.heightmap.HeightMap`: writing and checked reading.

Layout (version :data:`~locmap.heightmap.FORMAT_VERSION` = 1): keys ``z`` (rows, cols)
float32, ``origin_xy`` (2,) float64, ``resolution`` () float64, ``format_version`` () int64
and ``layer__<name>`` for each layer, in the layer's dtype. Files are written atomically and
read with ``allow_pickle=False``; :meth:`HeightMap.save <locmap.heightmap.HeightMap.save>`
and :meth:`HeightMap.load <locmap.heightmap.HeightMap.load>` call the two functions here.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np

from locmap._io import NpzArrays, atomic_open, load_numpy
from locmap.errors import DatasetFormatError, InputError
from locmap.heightmap import FORMAT_VERSION
from locmap.heightmap_checks import (
    check_layer,
    check_origin,
    check_resolution,
    check_z,
    layer_dtype,
)

if TYPE_CHECKING:
    from locmap.heightmap import HeightMap

__all__ = ["read_npz", "write_npz"]

_LAYER_PREFIX = "layer__"


def _layer_values_problem(name: str, a: np.ndarray) -> str | None:
    """What is wrong with the values of a known layer read from a file (None: nothing)."""
    if name == "variance":
        if np.isinf(a).any():
            return "contains +-inf (use NaN for unknown cells)"
        if (a < 0).any():  # NaN compares False: unknown cells stay allowed
            return f"negative variance {float(np.nanmin(a))!r}"
    elif name in ("min_z", "max_z") and np.isinf(a).any():
        return "contains +-inf (use NaN for unknown cells)"
    elif name == "count" and a.size and a.min() < 0:
        return f"negative count {int(a.min())}"
    return None


def write_npz(hm: HeightMap, path: str | os.PathLike) -> None:
    """Write ``hm`` to ``path`` as ``.npz``, atomically.

    Parameters
    ----------
    hm : HeightMap
        The map.
    path : str or os.PathLike
        Written exactly there (no ``.npz`` suffix is added). If anything fails, a file that
        was already at ``path`` is left as it was.
    """
    arrays = {
        "z": hm.z,
        "origin_xy": np.asarray(hm.origin_xy, dtype=np.float64),
        "resolution": np.asarray(hm.resolution, dtype=np.float64),
        "format_version": np.asarray(FORMAT_VERSION, dtype=np.int64),
    }
    for name, a in hm.layers.items():
        arrays[_LAYER_PREFIX + name] = a
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)


def read_npz(path: str | os.PathLike, cls: type[HeightMap]) -> HeightMap:
    """Read a map written by :func:`write_npz`.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    cls : type
        :class:`~locmap.heightmap.HeightMap` or a subclass, which is built.

    Returns
    -------
    HeightMap

    Raises
    ------
    DatasetFormatError
        If the file is not a readable ``.npz`` archive (truncated, garbage, a bare
        ``.npy``, a member that is not an ``.npy`` or holds pickled objects), a key is
        missing, the format version is not supported, or an array has the wrong shape,
        dtype or content (+-inf heights, negative or infinite variances, negative counts).
        The error names the file and the field, on one line.
    """
    path = os.fspath(path)
    archive = load_numpy(path, what=".npz archive")
    if not isinstance(archive, NpzArrays):
        raise DatasetFormatError("not an .npz archive (a single .npy array?)", path=path)
    keys = set(archive.files)

    def read(key: str) -> np.ndarray:
        if key not in keys:
            raise DatasetFormatError("missing", path=path, field=key)
        return archive[key]

    def expect(key: str, a: np.ndarray, shape: tuple | None, kinds: str) -> None:
        if a.dtype.kind not in kinds:
            raise DatasetFormatError(f"wrong dtype {a.dtype}", path=path, field=key)
        if shape is not None and a.shape != shape:
            raise DatasetFormatError(
                f"wrong shape {a.shape}, expected {shape}", path=path, field=key
            )

    version = read("format_version")
    expect("format_version", version, (), "iu")
    if int(version) != FORMAT_VERSION:
        raise DatasetFormatError(
            f"unsupported version {int(version)} (this reader knows {FORMAT_VERSION})",
            path=path,
            field="format_version",
        )
    z = read("z")
    if z.dtype != np.float32:
        raise DatasetFormatError(f"wrong dtype {z.dtype}, expected float32", path=path, field="z")
    origin = read("origin_xy")
    expect("origin_xy", origin, (2,), "f")
    resolution = read("resolution")
    expect("resolution", resolution, (), "f")
    layers = {}
    for key in sorted(keys):
        if not key.startswith(_LAYER_PREFIX):
            continue
        name = key[len(_LAYER_PREFIX) :]
        a = read(key)
        if a.dtype != layer_dtype(name):
            raise DatasetFormatError(
                f"wrong dtype {a.dtype}, expected {layer_dtype(name)}",
                path=path,
                field=key,
            )
        layers[name] = a

    checked: dict[str, Any] = {}
    for key, check, value in (
        ("z", check_z, z),
        ("origin_xy", check_origin, origin),
        ("resolution", check_resolution, resolution),
    ):
        try:
            checked[key] = check(value)
        except InputError as exc:
            raise DatasetFormatError(str(exc), path=path, field=key) from exc
    for name, a in layers.items():
        try:
            check_layer(name, a, checked["z"].shape)
        except InputError as exc:
            raise DatasetFormatError(str(exc), path=path, field=_LAYER_PREFIX + name) from exc
        problem = _layer_values_problem(name, a)
        if problem:
            raise DatasetFormatError(problem, path=path, field=_LAYER_PREFIX + name)
    return cls(checked["z"], checked["origin_xy"], checked["resolution"], layers)
