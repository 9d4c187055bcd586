"""Numeric kernels of :class:`~locmap.heightmap.HeightMap`: bilinear sampling and resampling.

Plain numpy on ``(rows, cols)`` arrays, so that the grid type in :mod:`locmap.heightmap`
keeps only its bookkeeping. Coordinates here are in *cell units* with cell edges at
integers: cell ``i`` spans ``[i, i + 1)`` and its centre is ``i + 0.5``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = [
    "aggregate",
    "axis_bilinear",
    "bilinear",
    "bilinear_any",
    "resample_aggregate",
    "resample_sample",
]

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

_Axis = tuple[np.ndarray, np.ndarray, np.ndarray]


def axis_bilinear(u: np.ndarray, n: int) -> _Axis:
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


def bilinear(a: np.ndarray, rows: _Axis, cols: _Axis) -> tuple[np.ndarray, np.ndarray]:
    """Blend the four neighbours of each point (row and column parts broadcast together).

    Parameters
    ----------
    a : (rows, cols) ndarray
        The grid.
    rows, cols : tuple
        :func:`axis_bilinear` of the points' row and column coordinates.

    Returns
    -------
    values : ndarray of float64
        The blend, with the broadcast shape of the row and column parts.
    unknown : ndarray of bool
        Points that had an unknown (NaN) neighbour with a non-zero weight. A neighbour with
        zero weight (a point exactly on a row or column of cell centres) does not make the
        result unknown: it does not contribute to it.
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


def bilinear_any(a: np.ndarray, rows: _Axis, cols: _Axis) -> np.ndarray:
    """True where any neighbour with a non-zero bilinear weight is True (for ``filled``).

    Parameters
    ----------
    a : (rows, cols) bool
        The grid.
    rows, cols : tuple
        :func:`axis_bilinear` of the points' row and column coordinates.

    Returns
    -------
    ndarray of bool
    """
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


def aggregate(a: np.ndarray, flat: np.ndarray, valid: np.ndarray, n: int, how: str) -> np.ndarray:
    """Combine the old cells that fall into each of ``n`` new cells.

    Parameters
    ----------
    a : (rows, cols) ndarray
        The old grid.
    flat : (rows, cols) intp
        The new (flat) cell of every old cell.
    valid : (rows, cols) bool
        Old cells that land inside the new grid.
    n : int
        Number of new cells.
    how : {"mean", "max", "min", "sum", "any"}
        ``"mean"``, ``"max"`` and ``"min"`` ignore NaN (a new cell is NaN only when every
        old cell in it is).

    Returns
    -------
    (n,) ndarray
        Float64 (bool for ``"any"``); the caller reshapes it.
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


def _new_centres(ratio: float, new_rows: int, new_cols: int) -> tuple[np.ndarray, np.ndarray]:
    """New cell centres in old cell units (edges at integers), per row and per column."""
    v = (np.arange(new_rows) + 0.5) * ratio
    u = (np.arange(new_cols) + 0.5) * ratio
    return v, u


def _sample_grid_indices(shape: tuple[int, int], ratio: float, new_rows: int, new_cols: int):
    """Index (for ``a[idx]``) of the old cell holding each new centre, clamped to the grid."""
    v, u = _new_centres(ratio, new_rows, new_cols)
    r = np.clip(np.floor(v), 0, shape[0] - 1).astype(np.intp)
    c = np.clip(np.floor(u), 0, shape[1] - 1).astype(np.intp)
    return np.ix_(r, c)


def _centres_inside(
    shape: tuple[int, int], ratio: float, new_rows: int, new_cols: int
) -> np.ndarray:
    """(new_rows, new_cols) bool: the new cell centre lies on the old grid."""
    v, u = _new_centres(ratio, new_rows, new_cols)
    return (v < shape[0])[:, None] & (u < shape[1])[None, :]


def _nearest_layer(a: np.ndarray, index: Any, inside: np.ndarray) -> np.ndarray:
    # Beyond the old map there is nothing to count or label: NaN for floats, else zero.
    fill = np.nan if a.dtype.kind == "f" else 0
    return np.where(inside, a[index], fill).astype(a.dtype)


def resample_aggregate(
    z: np.ndarray,
    layers: Mapping[str, np.ndarray],
    ratio: float,
    new_rows: int,
    new_cols: int,
    method: str,
    layer_dtype: Callable[[str], np.dtype],
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Coarsen a grid by aggregating the old cells whose centres fall into each new cell.

    Parameters
    ----------
    z : (rows, cols) float32
        Heights; NaN = unknown.
    layers : mapping of str to (rows, cols) ndarray
        Per-cell layers, combined as :data:`_LAYER_AGGREGATION` says (others: nearest).
    ratio : float
        New cell size over old cell size, > 1.
    new_rows, new_cols : int
        Shape of the new grid.
    method : {"mean", "max", "min"}
        How the heights are combined.
    layer_dtype : callable
        The dtype of a layer by name.

    Returns
    -------
    z : (new_rows, new_cols) float32
    layers : dict of str to (new_rows, new_cols) ndarray
    """
    rows, cols = z.shape
    # Old cell centres in new-cell units; for integer ratios these are never on a boundary.
    rb = np.floor((np.arange(rows) + 0.5) / ratio).astype(np.intp)
    cb = np.floor((np.arange(cols) + 0.5) / ratio).astype(np.intp)
    valid = (rb < new_rows)[:, None] & (cb < new_cols)[None, :]
    flat = rb[:, None] * new_cols + cb[None, :]
    n = new_rows * new_cols
    shape = (new_rows, new_cols)
    new_z = aggregate(z, flat, valid, n, method).reshape(shape)
    sample = _sample_grid_indices(z.shape, ratio, new_rows, new_cols)
    # A new cell along the north/east edge may have its centre off the old grid yet hold
    # old cells; it takes the nearest of them rather than nothing.
    inside = (np.bincount(flat[valid], minlength=n) > 0).reshape(shape)
    new_layers = {}
    for name, a in layers.items():
        how = _LAYER_AGGREGATION.get(name, "nearest")
        if how == "nearest":
            new_layers[name] = _nearest_layer(a, sample, inside)
        else:
            new_layers[name] = aggregate(a, flat, valid, n, how).reshape(shape)
            if how == "sum":
                info = np.iinfo(layer_dtype(name))
                new_layers[name] = np.clip(new_layers[name], info.min, info.max)
            new_layers[name] = new_layers[name].astype(layer_dtype(name))
    return new_z.astype(np.float32), new_layers


def resample_sample(
    z: np.ndarray,
    layers: Mapping[str, np.ndarray],
    ratio: float,
    new_rows: int,
    new_cols: int,
    method: str,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Resample a grid by sampling it at the new cell centres.

    Parameters
    ----------
    z : (rows, cols) float32
        Heights; NaN = unknown.
    layers : mapping of str to (rows, cols) ndarray
        Per-cell layers: with ``"bilinear"``, ``variance``, ``min_z`` and ``max_z`` are
        interpolated and ``filled`` is any-ed; other layers take the nearest value.
    ratio : float
        New cell size over old cell size.
    new_rows, new_cols : int
        Shape of the new grid.
    method : {"nearest", "bilinear"}
        How the heights are sampled.

    Returns
    -------
    z : (new_rows, new_cols) float32
        NaN where the new centre lies off the old grid.
    layers : dict of str to (new_rows, new_cols) ndarray
    """
    v, u = _new_centres(ratio, new_rows, new_cols)
    inside = _centres_inside(z.shape, ratio, new_rows, new_cols)
    nearest = _sample_grid_indices(z.shape, ratio, new_rows, new_cols)
    axes = (axis_bilinear(v[:, None], z.shape[0]), axis_bilinear(u[None, :], z.shape[1]))

    def sample(a: np.ndarray) -> np.ndarray:
        if method == "nearest":
            out = a[nearest].astype(np.float64)
        else:
            out, unknown = bilinear(a, *axes)
            out[unknown] = np.nan
        return np.where(inside, out, np.nan).astype(np.float32)

    new_layers = {}
    for name, a in layers.items():
        if method == "bilinear" and name in _LAYER_INTERPOLATED:
            new_layers[name] = sample(a)
        elif method == "bilinear" and name == "filled":
            new_layers[name] = bilinear_any(a, *axes) & inside
        else:
            new_layers[name] = _nearest_layer(a, nearest, inside)
    return sample(z), new_layers
