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

This module is the type's home. Its field checks live in :mod:`locmap.heightmap_checks`, its
numeric kernels in :mod:`locmap.heightmap_kernels`, the file in :mod:`locmap.heightmap_io` and
its images in :mod:`locmap.plots`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from locmap.errors import InputError
from locmap.heightmap_checks import (
    LAYER_DTYPES,
    check_layer,
    check_origin,
    check_resolution,
    check_z,
    layer_dtype,
)
from locmap.heightmap_kernels import axis_bilinear, bilinear, resample_aggregate, resample_sample

__all__ = [
    "FORMAT_VERSION",
    "LAYER_DTYPES",
    "HeightMap",
    "load_height_map",
    "save_height_map",
]

FORMAT_VERSION = 1
"""Version of the ``.npz`` layout written by :meth:`HeightMap.save`."""

_SAMPLE_METHODS = ("nearest", "bilinear")
_AGGREGATE_METHODS = ("mean", "max", "min")
# Casting a float index beyond this to int would overflow; such points are far outside anyway.
_INDEX_LIMIT = float(2**52)


def _as_float_array(a: Any, what: str) -> np.ndarray:
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what}: expected numbers, got {a!r}") from exc


def _scalar_or_array(a: np.ndarray) -> Any:
    # 0-d results come back as numpy scalars so that scalar in gives scalar out.
    return a[()] if a.ndim == 0 else a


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
        self.z = check_z(self.z)
        self.origin_xy = check_origin(self.origin_xy)
        self.resolution = check_resolution(self.resolution)
        if self.layers is None:
            self.layers = {}
        if not isinstance(self.layers, Mapping):
            raise InputError(f"layers: expected a dict of arrays, got {type(self.layers).__name__}")
        self.layers = {
            name: check_layer(name, value, self.z.shape) for name, value in self.layers.items()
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
            out, unknown = bilinear(
                self.z, axis_bilinear(v, self.rows), axis_bilinear(u, self.cols)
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
        new_res = check_resolution(resolution)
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
            z, layers = resample_aggregate(
                self.z, self.layers, ratio, new_rows, new_cols, method, layer_dtype
            )
            return HeightMap(z, self.origin_xy, new_res, layers)
        if method in _AGGREGATE_METHODS:
            method = "nearest"
        z, layers = resample_sample(self.z, self.layers, ratio, new_rows, new_cols, method)
        return HeightMap(z, self.origin_xy, new_res, layers)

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
        from locmap.heightmap_io import write_npz

        write_npz(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> HeightMap:
        """Read a map written by :meth:`save` (see :func:`locmap.heightmap_io.read_npz`).

        Raises
        ------
        DatasetFormatError
            The file is not a readable ``.npz`` map or holds a wrong field; the message
            names the file and the field.
        """
        from locmap.heightmap_io import read_npz

        return read_npz(path, cls)

    # ------------------------------------------------------------------------------ images

    def to_image(
        self,
        mode: str = "gray",
        vmin: float | None = None,
        vmax: float | None = None,
        cmap: str = "terrain",
    ) -> np.ndarray:
        """The map as a (rows, cols) or (rows, cols, 3) uint8 image, north up.

        ``"gray"`` scales ``vmin..vmax`` to 1..255 (unknown = 0), ``"color"`` goes through the
        colormap ``cmap`` (unknown = black); see :func:`locmap.plots.height_map_image`.
        """
        from locmap.plots import height_map_image

        return height_map_image(self, mode, vmin, vmax, cmap)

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

        ``"gray"`` writes exactly the pixels of :meth:`to_image`, one per cell; ``"color"`` a
        figure in world coordinates with a colour bar. See
        :func:`locmap.plots.save_height_map_png` for the parameters.
        """
        from locmap.plots import save_height_map_png

        save_height_map_png(self, path, mode, vmin, vmax, title, cmap)


def save_height_map(hm: HeightMap, path: str | os.PathLike) -> None:
    """Write ``hm`` to ``path``; same as :meth:`HeightMap.save`."""
    hm.save(path)


def load_height_map(path: str | os.PathLike) -> HeightMap:
    """Read a map from ``path``; same as :meth:`HeightMap.load`."""
    return HeightMap.load(path)
