"""The height map: the grid type shared by the simulator, the mapping stack and traversability.

A :class:`HeightMap` is a regular square grid of terrain heights in the world frame (REP-103:
x east, y north, z up). The simulator stores its true terrain in one, the mapping stack builds
one from depth frames, and traversability cuts strips out of either kind.

Grid convention
---------------
``z[r, c]`` is the height of the cell whose lower-left corner lies at
``(origin_x + c * resolution, origin_y + r * resolution)``; the row index grows northwards
(+y) and the column index eastwards (+x), so the cell centre is at
``(origin_x + (c + 0.5) * resolution, origin_y + (r + 0.5) * resolution)``.
``NaN`` means unknown. Sentinel heights (0 = unknown) exist only in exported images, which are
drawn top-down (row 0 of an image is the north edge).

Layers
------
Optional ``(rows, cols)`` arrays stored beside ``z``. Known names and their dtypes:

========== ======= ==========================================================
name       dtype   meaning
========== ======= ==========================================================
variance   float32 height variance in m^2, NaN where unknown
count      int32   number of points that fell into the cell
filled     bool    the height came from hole filling, not from a measurement
min_z      float32 lowest point in the cell
max_z      float32 highest point in the cell
(other)    float32 anything else
========== ======= ==========================================================

File format
-----------
``.npz`` (written by :meth:`HeightMap.save`) with keys ``z`` (rows, cols) float32,
``origin_xy`` (2,) float64, ``resolution`` () float64, ``format_version`` () int64 = 1 and
``layer__<name>`` for each layer.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from locmap._io import atomic_open
from locmap.errors import DatasetFormatError, InputError

__all__ = [
    "FORMAT_VERSION",
    "LAYER_DTYPES",
    "HeightMap",
    "load_height_map",
    "save_height_map",
]

FORMAT_VERSION = 1
"""Version of the ``.npz`` layout written by :meth:`HeightMap.save`."""

LAYER_DTYPES: dict[str, np.dtype] = {
    "variance": np.dtype(np.float32),
    "count": np.dtype(np.int32),
    "filled": np.dtype(np.bool_),
    "min_z": np.dtype(np.float32),
    "max_z": np.dtype(np.float32),
}
"""Dtype of each known layer; any other layer name is stored as float32."""

_LAYER_PREFIX = "layer__"
_SAMPLE_METHODS = ("nearest", "bilinear")
_AGGREGATE_METHODS = ("mean", "max", "min")
# How each known layer is combined when several old cells make one new cell; others: nearest.
_LAYER_AGGREGATION = {
    "variance": "mean",
    "count": "sum",
    "filled": "any",
    "min_z": "min",
    "max_z": "max",
}
# Layers that are interpolated like z when resampling bilinearly; others keep nearest values
# because their meaning (counts, labels) does not survive blending.
_LAYER_INTERPOLATED = ("variance", "min_z", "max_z")
# Casting a float index beyond this to int would overflow; such points are far outside anyway.
_INDEX_LIMIT = float(2**52)
_NPZ_READ_ERRORS = (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, zlib.error)


def _layer_dtype(name: str) -> np.dtype:
    return LAYER_DTYPES.get(name, np.dtype(np.float32))


def _check_z(z: Any) -> np.ndarray:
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


def _check_origin(origin_xy: Any) -> tuple[float, float]:
    try:
        arr = np.asarray(origin_xy, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"origin_xy: expected two numbers (x, y), got {origin_xy!r}") from exc
    if arr.shape != (2,):
        raise InputError(f"origin_xy: expected two numbers (x, y), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"origin_xy: must be finite, got {tuple(arr.tolist())}")
    return (float(arr[0]), float(arr[1]))


def _check_resolution(resolution: Any) -> float:
    if isinstance(resolution, (bool, np.bool_)):
        raise InputError(f"resolution: expected a number of metres, got {resolution!r}")
    try:
        res = float(resolution)
    except (TypeError, ValueError) as exc:
        raise InputError(f"resolution: expected a number of metres, got {resolution!r}") from exc
    if not (np.isfinite(res) and res > 0.0):
        raise InputError(f"resolution: must be finite and > 0, got {res}")
    return res


def _check_layer(name: Any, value: Any, shape: tuple[int, int]) -> np.ndarray:
    if not isinstance(name, str) or not name:
        raise InputError(f"layers: layer names must be non-empty strings, got {name!r}")
    arr = np.asarray(value)
    where = f"layers[{name!r}]"
    if arr.shape != shape:
        raise InputError(f"{where}: shape {arr.shape} differs from z's shape {shape}")
    dtype = _layer_dtype(name)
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


def _as_float_array(a: Any, what: str) -> np.ndarray:
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what}: expected numbers, got {a!r}") from exc


def _scalar_or_array(a: np.ndarray) -> Any:
    # 0-d results come back as numpy scalars so that scalar in gives scalar out.
    return a[()] if a.ndim == 0 else a


def _axis_bilinear(u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Neighbour indices and weight along one axis.

    Parameters
    ----------
    u : ndarray of float64
        Coordinates in cell units with cell edges at integers (cell ``i`` spans ``[i, i+1)``).
    n : int
        Number of cells along the axis.

    Returns
    -------
    i0, i1 : ndarray of intp
        The two neighbouring cells (equal when ``n == 1``).
    f : ndarray of float64
        Weight of ``i1``; points in the outer half cell are clamped to the edge centre.
    """
    centre = np.clip(np.nan_to_num(u - 0.5, nan=0.0), 0.0, n - 1.0)
    i0 = np.clip(np.floor(centre), 0, max(n - 2, 0)).astype(np.intp)
    i1 = np.minimum(i0 + 1, n - 1)
    f = np.where(n > 1, centre - i0, 0.0)
    return i0, i1, f


def _bilinear(
    a: np.ndarray,
    rows: tuple[np.ndarray, np.ndarray, np.ndarray],
    cols: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Blend the four neighbours of each point (row and column parts broadcast together).

    Returns the float64 values and a mask of points that had an unknown (NaN) neighbour with
    a non-zero weight. A neighbour with zero weight (a point exactly on a row or column of
    cell centres) does not make the result unknown: it does not contribute to it.
    """
    r0, r1, fv = rows
    c0, c1, fu = cols
    out = np.zeros(np.broadcast_shapes(r0.shape, c0.shape), dtype=np.float64)
    unknown = np.zeros(out.shape, dtype=bool)
    for r, c, w in (
        (r0, c0, (1.0 - fv) * (1.0 - fu)),
        (r0, c1, (1.0 - fv) * fu),
        (r1, c0, fv * (1.0 - fu)),
        (r1, c1, fv * fu),
    ):
        v = a[r, c].astype(np.float64)
        used = w > 0.0
        nan = np.isnan(v)
        unknown |= used & nan
        out += np.where(used & ~nan, v, 0.0) * w
    return out, unknown


def _bilinear_any(
    a: np.ndarray,
    rows: tuple[np.ndarray, np.ndarray, np.ndarray],
    cols: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """True where any neighbour with a non-zero bilinear weight is True (for ``filled``)."""
    r0, r1, fv = rows
    c0, c1, fu = cols
    out = np.zeros(np.broadcast_shapes(r0.shape, c0.shape), dtype=bool)
    for r, c, w in (
        (r0, c0, (1.0 - fv) * (1.0 - fu)),
        (r0, c1, (1.0 - fv) * fu),
        (r1, c0, fv * (1.0 - fu)),
        (r1, c1, fv * fu),
    ):
        out |= a[r, c] & (w > 0.0)
    return out


def _aggregate(a: np.ndarray, flat: np.ndarray, valid: np.ndarray, n: int, how: str) -> np.ndarray:
    """Combine the old cells that fall into each of ``n`` new cells.

    ``flat`` is the new cell of every old cell and ``valid`` masks old cells that land inside
    the new grid. Returns a flat (n,) array; the caller reshapes it.
    """
    if how == "any":
        sel = valid & a
        return np.bincount(flat[sel], minlength=n) > 0
    if how == "sum":
        total = np.bincount(flat[valid], weights=a[valid].astype(np.float64), minlength=n)
        return np.rint(total)
    sel = valid & ~np.isnan(a)
    idx = flat[sel]
    vals = a[sel].astype(np.float64)
    if how == "mean":
        total = np.bincount(idx, weights=vals, minlength=n)
        count = np.bincount(idx, minlength=n)
        out = np.full(n, np.nan)
        np.divide(total, count, out=out, where=count > 0)
        return out
    out = np.full(n, np.nan)
    # fmax/fmin ignore the NaN the output starts with, so a new cell stays NaN only when
    # every old cell in it was unknown.
    (np.fmax if how == "max" else np.fmin).at(out, idx, vals)
    return out


def _atomic_write(path: str | os.PathLike, write: Callable[[Any], None]) -> None:
    """Write a file through ``write(fileobj)`` so that ``path`` is either old or complete."""
    with atomic_open(path, "wb") as f:
        write(f)


@dataclass(eq=False)
class HeightMap:
    """A regular grid of terrain heights with optional per-cell layers.

    Parameters
    ----------
    z : (rows, cols) float32
        Heights in metres; NaN marks unknown cells. Other real dtypes are converted (a float32
        array is used as is, without a copy). Must not contain +-inf.
    origin_xy : (float, float)
        World x, y of the lower-left (south-west) corner of cell (0, 0), in metres.
    resolution : float
        Edge length of the square cells in metres, finite and > 0.
    layers : dict of str to (rows, cols) ndarray, optional
        Extra per-cell data; see the module docstring for the known names and dtypes. The dict
        is copied, the arrays are converted to their layer's dtype (copied only if needed).

    Raises
    ------
    InputError
        If any field is malformed; the message names the field.

    Notes
    -----
    Row ``r`` grows northwards and column ``c`` eastwards: the centre of cell (r, c) lies at
    ``x = origin_x + (c + 0.5) * resolution``, ``y = origin_y + (r + 0.5) * resolution``.
    """

    z: np.ndarray
    origin_xy: tuple[float, float]
    resolution: float
    layers: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.z = _check_z(self.z)
        self.origin_xy = _check_origin(self.origin_xy)
        self.resolution = _check_resolution(self.resolution)
        if self.layers is None:
            self.layers = {}
        if not isinstance(self.layers, Mapping):
            raise InputError(f"layers: expected a dict of arrays, got {type(self.layers).__name__}")
        self.layers = {
            name: _check_layer(name, value, self.z.shape) for name, value in self.layers.items()
        }

    def __repr__(self) -> str:
        return (
            f"HeightMap(shape={self.shape}, origin_xy={self.origin_xy}, "
            f"resolution={self.resolution}, layers={sorted(self.layers)}, "
            f"coverage={self.coverage:.3f})"
        )

    # ----------------------------------------------------------------------------- geometry

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the grid."""
        return self.z.shape  # type: ignore[return-value]

    @property
    def rows(self) -> int:
        """Number of rows (south to north)."""
        return int(self.z.shape[0])

    @property
    def cols(self) -> int:
        """Number of columns (west to east)."""
        return int(self.z.shape[1])

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid's outer edges in metres."""
        x0, y0 = self.origin_xy
        return (x0, x0 + self.cols * self.resolution, y0, y0 + self.rows * self.resolution)

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the grid in metres (east-west, north-south)."""
        return (self.cols * self.resolution, self.rows * self.resolution)

    @property
    def known_mask(self) -> np.ndarray:
        """(rows, cols) bool, True where the height is known (not NaN)."""
        return ~np.isnan(self.z)

    @property
    def coverage(self) -> float:
        """Fraction of cells whose height is known, in [0, 1]."""
        return float(np.count_nonzero(self.known_mask)) / self.z.size

    def _cell_coords(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """World points in fractional (row, col) units with cell edges at integers."""
        x = _as_float_array(x, "x")
        y = _as_float_array(y, "y")
        x, y = np.broadcast_arrays(x, y)
        u = (x - self.origin_xy[0]) / self.resolution
        v = (y - self.origin_xy[1]) / self.resolution
        return v, u

    def _inside(self, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        # Comparisons with NaN are False, so non-finite points count as outside.
        return (v >= 0) & (v < self.rows) & (u >= 0) & (u < self.cols)

    def world_to_cell(self, x: Any, y: Any) -> tuple[Any, Any]:
        """Cell indices of world points.

        Parameters
        ----------
        x, y : float or array_like of float
            World coordinates in metres; broadcast against each other.

        Returns
        -------
        row, col : intp or ndarray of intp
            ``floor`` of the fractional cell position, with the broadcast shape of ``x`` and
            ``y``. Points outside the grid give indices outside ``[0, rows)`` / ``[0, cols)``
            (use :meth:`contains`); they are never wrapped.

        Raises
        ------
        InputError
            If a coordinate is NaN or infinite (it has no cell).
        """
        v, u = self._cell_coords(x, y)
        if not (np.isfinite(u).all() and np.isfinite(v).all()):
            raise InputError("x, y: non-finite coordinates have no cell")
        row = np.floor(np.clip(v, -_INDEX_LIMIT, _INDEX_LIMIT)).astype(np.intp)
        col = np.floor(np.clip(u, -_INDEX_LIMIT, _INDEX_LIMIT)).astype(np.intp)
        return _scalar_or_array(row), _scalar_or_array(col)

    def cell_to_world(self, row: Any, col: Any) -> tuple[Any, Any]:
        """World coordinates of cell centres.

        Parameters
        ----------
        row, col : int or array_like of int
            Cell indices; broadcast against each other. Indices outside the grid are allowed
            and give the centres the grid would have there.

        Returns
        -------
        x, y : float64 or ndarray of float64
            Cell centres in metres.
        """
        row = _as_float_array(row, "row")
        col = _as_float_array(col, "col")
        row, col = np.broadcast_arrays(row, col)
        x = self.origin_xy[0] + (col + 0.5) * self.resolution
        y = self.origin_xy[1] + (row + 0.5) * self.resolution
        return _scalar_or_array(x), _scalar_or_array(y)

    def contains(self, x: Any, y: Any) -> Any:
        """True for world points inside the grid (``x_min <= x < x_max``, same for y).

        Parameters
        ----------
        x, y : float or array_like of float
            World coordinates in metres; NaN counts as outside.

        Returns
        -------
        bool or ndarray of bool
            With the broadcast shape of ``x`` and ``y``.
        """
        v, u = self._cell_coords(x, y)
        return _scalar_or_array(self._inside(v, u))

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates of every cell centre.

        Returns
        -------
        X, Y : (rows, cols) float64
            ``X[r, c]``, ``Y[r, c]`` is the centre of cell (r, c).
        """
        xs = self.origin_xy[0] + (np.arange(self.cols) + 0.5) * self.resolution
        ys = self.origin_xy[1] + (np.arange(self.rows) + 0.5) * self.resolution
        return np.meshgrid(xs, ys, indexing="xy")

    # ----------------------------------------------------------------------------- sampling

    def height_at(self, x: Any, y: Any, method: str = "nearest") -> Any:
        """Sample heights at world points.

        Parameters
        ----------
        x, y : float or array_like of float
            World coordinates in metres; broadcast against each other.
        method : {"nearest", "bilinear"}
            ``"nearest"`` returns the height of the cell containing the point. ``"bilinear"``
            blends the four cell centres around the point; in the outer half cell along the
            grid's border the point is clamped to the edge centres (constant, no
            extrapolation).

        Returns
        -------
        float64 or ndarray of float64
            Heights with the broadcast shape; NaN outside the grid, in unknown cells
            (nearest) or where a neighbour with non-zero weight is unknown (bilinear).
        """
        v, u = self._cell_coords(x, y)
        inside = self._inside(v, u)
        if method == "nearest":
            r = np.clip(np.nan_to_num(np.floor(v), nan=0.0), 0, self.rows - 1).astype(np.intp)
            c = np.clip(np.nan_to_num(np.floor(u), nan=0.0), 0, self.cols - 1).astype(np.intp)
            out = self.z[r, c].astype(np.float64)
        elif method == "bilinear":
            out, unknown = _bilinear(
                self.z, _axis_bilinear(v, self.rows), _axis_bilinear(u, self.cols)
            )
            out[unknown] = np.nan
        else:
            raise InputError(f"method: expected one of {_SAMPLE_METHODS}, got {method!r}")
        out = np.where(inside, out, np.nan)
        return _scalar_or_array(out)

    # ------------------------------------------------------------------------ derived maps

    def crop(self, x_min: float, x_max: float, y_min: float, y_max: float) -> HeightMap:
        """The sub-grid of cells whose centres lie inside a box (edges included).

        Parameters
        ----------
        x_min, x_max, y_min, y_max : float
            The box in world metres.

        Returns
        -------
        HeightMap
            A copy (no shared memory) with the same resolution, the layers cropped alike and
            ``origin_xy`` at the lower-left corner of the first kept cell.

        Raises
        ------
        InputError
            If the box is malformed or contains no cell centre.
        """
        box = _as_float_array([x_min, x_max, y_min, y_max], "crop box")
        if not np.isfinite(box).all() or box[0] > box[1] or box[2] > box[3]:
            raise InputError(
                f"crop box: need finite x_min <= x_max and y_min <= y_max, got {tuple(box)}"
            )
        xc, _ = self.cell_to_world(0, np.arange(self.cols))
        _, yc = self.cell_to_world(np.arange(self.rows), 0)
        cols = np.flatnonzero((xc >= box[0]) & (xc <= box[1]))
        rows = np.flatnonzero((yc >= box[2]) & (yc <= box[3]))
        if cols.size == 0 or rows.size == 0:
            raise InputError(
                f"crop box {tuple(box.tolist())} contains no cell centre of the map "
                f"with extent {self.extent}"
            )
        rs = slice(int(rows[0]), int(rows[-1]) + 1)
        cs = slice(int(cols[0]), int(cols[-1]) + 1)
        origin = (
            self.origin_xy[0] + cs.start * self.resolution,
            self.origin_xy[1] + rs.start * self.resolution,
        )
        return HeightMap(
            self.z[rs, cs].copy(),
            origin,
            self.resolution,
            {name: a[rs, cs].copy() for name, a in self.layers.items()},
        )

    def resample(self, resolution: float, method: str = "mean") -> HeightMap:
        """The same area on a grid with another cell size.

        Parameters
        ----------
        resolution : float
            New cell size in metres.
        method : {"mean", "max", "min", "nearest", "bilinear"}
            ``"mean"``, ``"max"`` and ``"min"`` aggregate the old cells whose centres fall into
            each new cell (nan-aware: a new cell is NaN only if all its old cells are unknown).
            For an integer coarsening factor ``k`` these are exactly the ``k x k`` blocks.
            When refining (new cells smaller than old ones) each new cell holds at most one old
            centre, so these methods fall back to ``"nearest"``. ``"nearest"`` and
            ``"bilinear"`` sample the old map (see :meth:`height_at`) at the new cell centres.

        Returns
        -------
        HeightMap
            With the same ``origin_xy``, ``cols' = round(width / resolution)`` and
            ``rows' = round(height / resolution)`` (halves round up). When the old size is not
            a whole number of new cells, the new grid ends up to half a new cell short of or
            beyond the old north and east edges: old cells beyond the new grid are dropped, and
            new cells without data (centre outside the old map, or no old centre inside) are
            NaN.

            Layers: when aggregating, ``variance`` is averaged, ``count`` summed, ``filled``
            any-ed, ``min_z`` / ``max_z`` take the min / max, other layers the nearest value;
            when sampling bilinearly, ``variance``, ``min_z`` and ``max_z`` are interpolated,
            ``filled`` is True if any contributing cell is, others take the nearest value.

        Raises
        ------
        InputError
            For a bad resolution or method, or if the new grid would have no cells.
        """
        new_res = _check_resolution(resolution)
        if method not in _AGGREGATE_METHODS + _SAMPLE_METHODS:
            raise InputError(
                f"method: expected one of {_AGGREGATE_METHODS + _SAMPLE_METHODS}, got {method!r}"
            )
        ratio = new_res / self.resolution
        # Snap near-integer ratios so that e.g. 0.1 -> 0.3 m is treated as exactly 3x.
        for exact in (round(ratio), 1.0 / max(round(1.0 / ratio), 1)):
            if exact > 0 and abs(ratio - exact) <= 1e-9 * ratio:
                ratio = float(exact)
                break
        new_rows = int(np.floor(self.rows / ratio + 0.5))
        new_cols = int(np.floor(self.cols / ratio + 0.5))
        if new_rows < 1 or new_cols < 1:
            raise InputError(
                f"resolution: {new_res} m leaves no cell on a map of {self.size_m} m "
                f"({self.rows} x {self.cols} cells of {self.resolution} m)"
            )
        if ratio == 1.0:
            out = self.copy()
            out.resolution = new_res
            return out
        if method in _AGGREGATE_METHODS and ratio > 1.0:
            return self._resample_aggregate(new_res, ratio, new_rows, new_cols, method)
        if method in _AGGREGATE_METHODS:
            method = "nearest"
        return self._resample_sample(new_res, ratio, new_rows, new_cols, method)

    def _resample_aggregate(
        self, new_res: float, ratio: float, new_rows: int, new_cols: int, method: str
    ) -> HeightMap:
        # Old cell centres in new-cell units; for integer ratios these are never on a boundary.
        rb = np.floor((np.arange(self.rows) + 0.5) / ratio).astype(np.intp)
        cb = np.floor((np.arange(self.cols) + 0.5) / ratio).astype(np.intp)
        valid = (rb < new_rows)[:, None] & (cb < new_cols)[None, :]
        flat = rb[:, None] * new_cols + cb[None, :]
        n = new_rows * new_cols
        shape = (new_rows, new_cols)
        z = _aggregate(self.z, flat, valid, n, method).reshape(shape)
        sample = self._sample_grid_indices(ratio, new_rows, new_cols)
        # A new cell along the north/east edge may have its centre off the old grid yet hold
        # old cells; it takes the nearest of them rather than nothing.
        inside = (np.bincount(flat[valid], minlength=n) > 0).reshape(shape)
        layers = {}
        for name, a in self.layers.items():
            how = _LAYER_AGGREGATION.get(name, "nearest")
            if how == "nearest":
                layers[name] = self._nearest_layer(a, sample, inside)
            else:
                layers[name] = _aggregate(a, flat, valid, n, how).reshape(shape)
                if how == "sum":
                    info = np.iinfo(_layer_dtype(name))
                    layers[name] = np.clip(layers[name], info.min, info.max)
                layers[name] = layers[name].astype(_layer_dtype(name))
        return HeightMap(z.astype(np.float32), self.origin_xy, new_res, layers)

    def _new_centres(self, ratio: float, new_rows: int, new_cols: int):
        """New cell centres in old cell units (edges at integers), per row and per column."""
        v = (np.arange(new_rows) + 0.5) * ratio
        u = (np.arange(new_cols) + 0.5) * ratio
        return v, u

    def _sample_grid_indices(self, ratio: float, new_rows: int, new_cols: int):
        """Index (for ``a[idx]``) of the old cell holding each new centre, clamped to the grid."""
        v, u = self._new_centres(ratio, new_rows, new_cols)
        r = np.clip(np.floor(v), 0, self.rows - 1).astype(np.intp)
        c = np.clip(np.floor(u), 0, self.cols - 1).astype(np.intp)
        return np.ix_(r, c)

    def _centres_inside(self, ratio: float, new_rows: int, new_cols: int) -> np.ndarray:
        """(new_rows, new_cols) bool: the new cell centre lies on the old grid."""
        v, u = self._new_centres(ratio, new_rows, new_cols)
        return (v < self.rows)[:, None] & (u < self.cols)[None, :]

    @staticmethod
    def _nearest_layer(a: np.ndarray, index: Any, inside: np.ndarray) -> np.ndarray:
        # Beyond the old map there is nothing to count or label: NaN for floats, else zero.
        fill = np.nan if a.dtype.kind == "f" else 0
        return np.where(inside, a[index], fill).astype(a.dtype)

    def _resample_sample(
        self, new_res: float, ratio: float, new_rows: int, new_cols: int, method: str
    ) -> HeightMap:
        v, u = self._new_centres(ratio, new_rows, new_cols)
        inside = self._centres_inside(ratio, new_rows, new_cols)
        nearest = self._sample_grid_indices(ratio, new_rows, new_cols)
        axes = (_axis_bilinear(v[:, None], self.rows), _axis_bilinear(u[None, :], self.cols))

        def sample(a: np.ndarray) -> np.ndarray:
            if method == "nearest":
                out = a[nearest].astype(np.float64)
            else:
                out, unknown = _bilinear(a, *axes)
                out[unknown] = np.nan
            return np.where(inside, out, np.nan).astype(np.float32)

        layers = {}
        for name, a in self.layers.items():
            if method == "bilinear" and name in _LAYER_INTERPOLATED:
                layers[name] = sample(a)
            elif method == "bilinear" and name == "filled":
                layers[name] = _bilinear_any(a, *axes) & inside
            else:
                layers[name] = self._nearest_layer(a, nearest, inside)
        return HeightMap(sample(self.z), self.origin_xy, new_res, layers)

    def copy(self) -> HeightMap:
        """A deep copy (z and every layer copied)."""
        return HeightMap(
            self.z.copy(),
            self.origin_xy,
            self.resolution,
            {name: a.copy() for name, a in self.layers.items()},
        )

    # ---------------------------------------------------------------------------- compare

    def _same_frame(self, other: Any) -> bool:
        return (
            isinstance(other, HeightMap)
            and self.shape == other.shape
            and set(self.layers) == set(other.layers)
        )

    def equals(self, other: Any) -> bool:
        """True if ``other`` is the same map exactly.

        Same shape, origin, resolution and layer names; NaN in the same places, every other
        value equal, layer dtypes equal.
        """
        if not self._same_frame(other):
            return False
        if self.origin_xy != other.origin_xy or self.resolution != other.resolution:
            return False
        if not np.array_equal(self.z, other.z, equal_nan=True):
            return False
        for name, a in self.layers.items():
            b = other.layers[name]
            if a.dtype != b.dtype:
                return False
            if not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
                return False
        return True

    def allclose(self, other: Any, *, rtol: float = 0.0, atol: float = 1e-6) -> bool:
        """True if ``other`` matches within tolerances (``numpy.allclose`` semantics).

        Heights, float layers, origin and resolution are compared with ``rtol`` / ``atol``;
        NaN must sit in the same places; integer and bool layers must be equal.
        """
        if not self._same_frame(other):
            return False
        frame_a = np.array([*self.origin_xy, self.resolution])
        frame_b = np.array([*other.origin_xy, other.resolution])
        if not np.allclose(frame_a, frame_b, rtol=rtol, atol=atol):
            return False
        if not np.allclose(self.z, other.z, rtol=rtol, atol=atol, equal_nan=True):
            return False
        for name, a in self.layers.items():
            b = other.layers[name]
            if a.dtype.kind == "f" and b.dtype.kind == "f":
                if not np.allclose(a, b, rtol=rtol, atol=atol, equal_nan=True):
                    return False
            elif not np.array_equal(a, b):
                return False
        return True

    def stats(self) -> dict[str, float]:
        """Summary of the known heights.

        Returns
        -------
        dict
            ``min``, ``max``, ``mean``, ``std`` of the known heights in metres (NaN when no
            cell is known) and ``coverage`` (fraction of known cells).
        """
        known = self.z[self.known_mask].astype(np.float64)
        if known.size == 0:
            return {
                "min": float("nan"),
                "max": float("nan"),
                "mean": float("nan"),
                "std": float("nan"),
                "coverage": 0.0,
            }
        return {
            "min": float(known.min()),
            "max": float(known.max()),
            "mean": float(known.mean()),
            "std": float(known.std()),
            "coverage": self.coverage,
        }

    # ---------------------------------------------------------------------------- builders

    @classmethod
    def from_function(
        cls,
        fn: Callable[[np.ndarray, np.ndarray], Any],
        origin_xy: tuple[float, float],
        shape: tuple[int, int],
        resolution: float,
        layers: dict[str, np.ndarray] | None = None,
    ) -> HeightMap:
        """Build a map by evaluating ``fn(X, Y)`` at the cell centres.

        Parameters
        ----------
        fn : callable
            ``fn(X, Y) -> Z`` with ``X``, ``Y`` (rows, cols) float64 world coordinates; ``Z``
            must broadcast to (rows, cols) (a scalar gives a flat map).
        origin_xy : (float, float)
            Lower-left corner of cell (0, 0).
        shape : (int, int)
            (rows, cols), both >= 1.
        resolution : float
            Cell size in metres.
        layers : dict, optional
            Passed on to :class:`HeightMap`.

        Returns
        -------
        HeightMap
        """
        try:
            rows, cols = (int(s) for s in shape)
        except (TypeError, ValueError) as exc:
            raise InputError(f"shape: expected (rows, cols), got {shape!r}") from exc
        if rows < 1 or cols < 1:
            raise InputError(f"shape: rows and cols must be >= 1, got {(rows, cols)}")
        frame = cls(np.zeros((rows, cols), np.float32), origin_xy, resolution)
        X, Y = frame.cell_centers()
        z = np.asarray(fn(X, Y))
        try:
            z = np.broadcast_to(z, (rows, cols))
        except ValueError as exc:
            raise InputError(
                f"fn: returned shape {z.shape}, which does not broadcast to {(rows, cols)}"
            ) from exc
        return cls(np.array(z, dtype=np.float32), frame.origin_xy, frame.resolution, layers or {})

    # -------------------------------------------------------------------------------- I/O

    def save(self, path: str | os.PathLike) -> None:
        """Write the map to ``path`` as ``.npz`` (see the module docstring), atomically.

        The file is written exactly at ``path`` (no ``.npz`` suffix is added). If anything
        fails, a file that was already at ``path`` is left as it was.
        """
        arrays = {
            "z": self.z,
            "origin_xy": np.asarray(self.origin_xy, dtype=np.float64),
            "resolution": np.asarray(self.resolution, dtype=np.float64),
            "format_version": np.asarray(FORMAT_VERSION, dtype=np.int64),
        }
        for name, a in self.layers.items():
            arrays[_LAYER_PREFIX + name] = a
        _atomic_write(path, lambda f: np.savez(f, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike) -> HeightMap:
        """Read a map written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike

        Returns
        -------
        HeightMap

        Raises
        ------
        DatasetFormatError
            If the file is not a readable ``.npz`` archive (truncated, garbage, a bare
            ``.npy``), a key is missing, the format version is not supported, or an array has
            the wrong shape, dtype or content. The error names the file and the field.
        """
        path = os.fspath(path)
        try:
            archive = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise DatasetFormatError("no such file", path=path) from None
        except (IsADirectoryError, PermissionError) as exc:
            raise DatasetFormatError(f"cannot open ({exc.strerror})", path=path) from None
        except _NPZ_READ_ERRORS as exc:
            raise DatasetFormatError(
                f"not a readable .npz archive ({type(exc).__name__}: {exc})", path=path
            ) from exc
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise DatasetFormatError("not an .npz archive (a single .npy array?)", path=path)
        with archive:
            keys = set(archive.files)

            def read(key: str) -> np.ndarray:
                if key not in keys:
                    raise DatasetFormatError("missing", path=path, field=key)
                try:
                    return archive[key]
                except _NPZ_READ_ERRORS as exc:
                    raise DatasetFormatError(
                        f"cannot read array ({type(exc).__name__}: {exc})", path=path, field=key
                    ) from exc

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
                raise DatasetFormatError(
                    f"wrong dtype {z.dtype}, expected float32", path=path, field="z"
                )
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
                if a.dtype != _layer_dtype(name):
                    raise DatasetFormatError(
                        f"wrong dtype {a.dtype}, expected {_layer_dtype(name)}",
                        path=path,
                        field=key,
                    )
                layers[name] = a

        checked: dict[str, Any] = {}
        for key, check, value in (
            ("z", _check_z, z),
            ("origin_xy", _check_origin, origin),
            ("resolution", _check_resolution, resolution),
        ):
            try:
                checked[key] = check(value)
            except InputError as exc:
                raise DatasetFormatError(str(exc), path=path, field=key) from exc
        for name, a in layers.items():
            try:
                _check_layer(name, a, checked["z"].shape)
            except InputError as exc:
                raise DatasetFormatError(str(exc), path=path, field=_LAYER_PREFIX + name) from exc
        return cls(checked["z"], checked["origin_xy"], checked["resolution"], layers)

    # ------------------------------------------------------------------------------ images

    def _value_range(self, vmin: float | None, vmax: float | None) -> tuple[float, float]:
        known = self.z[self.known_mask]
        lo = float(known.min()) if vmin is None and known.size else vmin
        hi = float(known.max()) if vmax is None and known.size else vmax
        lo = 0.0 if lo is None else float(lo)
        hi = lo if hi is None else float(hi)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
            raise InputError(f"vmin, vmax: need finite vmin <= vmax, got {lo}, {hi}")
        return lo, hi

    def to_image(
        self,
        mode: str = "gray",
        vmin: float | None = None,
        vmax: float | None = None,
        cmap: str = "terrain",
    ) -> np.ndarray:
        """Render the map as an image array, drawn top-down (image row 0 is the north edge).

        Parameters
        ----------
        mode : {"gray", "color"}
            ``"gray"``: heights scaled linearly from ``vmin..vmax`` to 1..255 (clipped), unknown
            cells 0. ``"color"``: heights through the matplotlib colormap ``cmap``, unknown
            cells black.
        vmin, vmax : float, optional
            Height range of the scale; default the smallest / largest known height. When
            ``vmin == vmax`` every known cell gets the bottom of the scale.
        cmap : str
            Colormap name for ``"color"`` (e.g. ``"terrain"``, ``"viridis"``).

        Returns
        -------
        (rows, cols) uint8 for ``"gray"``, (rows, cols, 3) uint8 for ``"color"``
        """
        if mode not in ("gray", "color"):
            raise InputError(f"mode: expected 'gray' or 'color', got {mode!r}")
        lo, hi = self._value_range(vmin, vmax)
        known = self.known_mask[::-1]
        z = self.z[::-1].astype(np.float64)
        span = hi - lo
        with np.errstate(invalid="ignore"):
            t = np.clip((z - lo) / span, 0.0, 1.0) if span > 0 else np.zeros_like(z)
        t = np.where(known, t, 0.0)
        if mode == "gray":
            # Half-up rounding (not numpy's half-to-even) so that values can be checked by hand.
            return np.where(known, 1 + np.floor(t * 254.0 + 0.5), 0).astype(np.uint8)
        import matplotlib

        rgba = matplotlib.colormaps[cmap](t, bytes=True)
        rgb = np.ascontiguousarray(rgba[..., :3])
        rgb[~known] = 0
        return rgb

    def save_png(
        self,
        path: str | os.PathLike,
        mode: str = "gray",
        vmin: float | None = None,
        vmax: float | None = None,
        title: str | None = None,
        cmap: str = "terrain",
    ) -> None:
        """Write the map as a PNG, atomically.

        Parameters
        ----------
        path : str or os.PathLike
            Output file (PNG whatever the extension).
        mode : {"gray", "color"}
            ``"gray"``: exactly the pixels of :meth:`to_image` as an 8-bit greyscale PNG, one
            pixel per cell, north up, unknown = 0. ``"color"``: a figure with the map in world
            coordinates (axes "x [m]", "y [m]"), a colour bar "height [m]" and unknown cells
            in black.
        vmin, vmax : float, optional
            Height range of the scale; default the known heights' range.
        title : str, optional
            Figure title (``"color"`` only).
        cmap : str
            Colormap for ``"color"``.
        """
        if mode == "gray":
            img = self.to_image("gray", vmin, vmax)
            # Pillow is a hard dependency of matplotlib; it writes true 8-bit greyscale, which
            # the colormap path of matplotlib.image.imsave would turn into RGBA.
            from PIL import Image

            _atomic_write(path, lambda f: Image.fromarray(img).save(f, format="PNG"))
            return
        if mode != "color":
            raise InputError(f"mode: expected 'gray' or 'color', got {mode!r}")
        lo, hi = self._value_range(vmin, vmax)
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        colormap = matplotlib.colormaps[cmap].with_extremes(bad="black")
        width, height = self.size_m
        aspect = height / width
        fig = Figure(figsize=(7.0, max(2.5, min(12.0, 6.0 * aspect + 1.0))))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        image = ax.imshow(
            np.ma.masked_invalid(self.z),
            origin="lower",
            extent=self.extent,
            cmap=colormap,
            vmin=lo,
            vmax=hi if hi > lo else lo + 1e-6,
            interpolation="nearest",
        )
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        if title is not None:
            ax.set_title(title)
        fig.colorbar(image, ax=ax, label="height [m]")
        _atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=100, bbox_inches="tight"))


def save_height_map(hm: HeightMap, path: str | os.PathLike) -> None:
    """Write ``hm`` to ``path``; same as :meth:`HeightMap.save`."""
    hm.save(path)


def load_height_map(path: str | os.PathLike) -> HeightMap:
    """Read a map from ``path``; same as :meth:`HeightMap.load`."""
    return HeightMap.load(path)
