"""User terrain models: ``.npy`` grids, ``.png`` images and ``.stl`` meshes.

An ``.stl`` mesh is interpolated onto a grid with scipy's Clough-Tocher interpolator, as the
thesis did for its Mars model.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from locmap.errors import DatasetFormatError

__all__ = ["load_dem", "read_stl"]


def load_dem(
    path: str | os.PathLike,
    *,
    resolution_m: float = 0.1,
    height_scale_m: float = 1.0,
    height_offset_m: float = 0.0,
    xy_scale: float = 1.0,
) -> tuple[np.ndarray, float]:
    """Read a user DEM into a grid of heights in metres.

    Parameters
    ----------
    path : str or os.PathLike
        ``.npy`` (2-D float array, row 0 = south), ``.png`` (8/16-bit greyscale, row 0 =
        north) or ``.stl`` (triangle mesh, binary or ASCII).
    resolution_m : float
        Cell size of the ``.npy`` / ``.png`` grid, or of the grid an ``.stl`` is
        interpolated onto (Clough-Tocher).
    height_scale_m, height_offset_m : float
        Height = value * scale + offset (``.npy``, ``.png``); ``.stl`` z values are multiplied
        by the scale and shifted by the offset.
    xy_scale : float
        Horizontal scale of an ``.stl`` mesh (a rescaled model).

    Returns
    -------
    z : (rows, cols) float64
        Row index grows northwards.
    resolution : float

    Raises
    ------
    DatasetFormatError
        Missing, unreadable or malformed file (the message names it).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.exists():
        raise DatasetFormatError("DEM file not found", path=p)
    if suffix == ".npy":
        try:
            z = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise DatasetFormatError(f"not a readable .npy array ({exc})", path=p) from None
        if z.ndim != 2 or z.dtype.kind not in "fiu" or min(z.shape) < 2:
            raise DatasetFormatError(
                f"expected a 2-D numeric array of at least 2 x 2, got {z.dtype} {z.shape}", path=p
            )
        z = z.astype(np.float64)
        if not np.all(np.isfinite(z)):
            raise DatasetFormatError("contains NaN or infinite heights", path=p)
        return z * height_scale_m + height_offset_m, float(resolution_m)
    if suffix == ".png":
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(p) as img:
                mode = img.mode
                if mode not in ("L", "I;16", "I;16B", "I;16L", "I"):
                    raise DatasetFormatError(
                        f"expected an 8- or 16-bit greyscale PNG, got mode {mode!r}", path=p
                    )
                a = np.asarray(img)
        except (UnidentifiedImageError, OSError) as exc:
            raise DatasetFormatError(f"not a readable PNG ({exc})", path=p) from None
        if a.ndim != 2 or min(a.shape) < 2:
            raise DatasetFormatError(f"expected a 2-D image, got shape {a.shape}", path=p)
        z = a[::-1].astype(np.float64)  # image row 0 is the north edge
        return z * height_scale_m + height_offset_m, float(resolution_m)
    if suffix == ".stl":
        tri = read_stl(p)
        v = tri.reshape(-1, 3) * np.array([xy_scale, xy_scale, height_scale_m])
        v[:, 2] += height_offset_m
        return _stl_to_grid(v, float(resolution_m), p), float(resolution_m)
    raise DatasetFormatError(f"unknown DEM format {suffix!r} (expected .npy, .png or .stl)", path=p)


_STL_VERTEX = re.compile(rb"^\s*vertex\s+(\S+)\s+(\S+)\s+(\S+)\s*$")


def read_stl(path: str | os.PathLike) -> np.ndarray:
    """Triangles of an STL file (binary or ASCII), shape (T, 3, 3) float64.

    Hand-written: the format is 50 bytes a triangle (binary) or ``vertex x y z`` lines
    (ASCII); the one library here that reads it (Open3D) belongs to the mapping package.

    Raises
    ------
    DatasetFormatError
        A truncated binary file, a malformed ASCII line (with its line number), or no
        triangles.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise DatasetFormatError(f"cannot read ({exc.strerror or exc})", path=p) from None
    if len(data) >= 84:
        n = int(np.frombuffer(data[80:84], dtype="<u4")[0])
        if len(data) == 84 + 50 * n and n > 0:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            tris = np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].astype(np.float64)
            if not np.all(np.isfinite(tris)):
                raise DatasetFormatError("non-finite vertex coordinates", path=p)
            return tris
    if not data.lstrip().lower().startswith(b"solid"):
        raise DatasetFormatError("neither a binary STL (size mismatch) nor an ASCII STL", path=p)
    verts = []
    for lineno, line in enumerate(data.splitlines(), start=1):
        s = line.strip().lower()
        if not s.startswith(b"vertex"):
            continue
        mt = _STL_VERTEX.match(line.strip())
        try:
            if mt is None:
                raise ValueError
            verts.append([float(mt.group(i)) for i in (1, 2, 3)])
        except ValueError:
            raise DatasetFormatError(
                f"malformed vertex line {line.strip()[:60]!r}", path=p, line=lineno
            ) from None
    if not verts or len(verts) % 3:
        raise DatasetFormatError(
            f"expected triangles (3 vertices each), got {len(verts)} vertices", path=p
        )
    tris = np.asarray(verts, dtype=np.float64).reshape(-1, 3, 3)
    if not np.all(np.isfinite(tris)):
        raise DatasetFormatError("non-finite vertex coordinates", path=p)
    return tris


def _stl_to_grid(vertices: np.ndarray, res: float, path: Path) -> np.ndarray:
    """Clough-Tocher interpolation of mesh vertices onto cell centres over the mesh's extent."""
    from scipy.interpolate import CloughTocher2DInterpolator, NearestNDInterpolator

    v = np.unique(vertices, axis=0)
    xy, z = v[:, :2], v[:, 2]
    # a vertical wall gives one xy with two heights: keep the highest surface
    order = np.lexsort((-z, xy[:, 1], xy[:, 0]))
    xy, z = xy[order], z[order]
    first = np.ones(len(xy), bool)
    first[1:] = np.any(np.diff(xy, axis=0) != 0, axis=1)
    xy, z = xy[first], z[first]
    if len(xy) < 3:
        raise DatasetFormatError("fewer than 3 distinct vertices", path=path)
    lo = xy.min(axis=0)
    hi = xy.max(axis=0)
    cols = max(2, math.floor((hi[0] - lo[0]) / res))
    rows = max(2, math.floor((hi[1] - lo[1]) / res))
    gx = lo[0] + (np.arange(cols) + 0.5) * res
    gy = lo[1] + (np.arange(rows) + 0.5) * res
    X, Y = np.meshgrid(gx, gy)
    try:
        ct = CloughTocher2DInterpolator(xy, z)
    except Exception as exc:  # qhull errors for degenerate (collinear) meshes
        raise DatasetFormatError(
            f"cannot triangulate the mesh's vertices ({exc})", path=path
        ) from None
    out = ct(X, Y)
    holes = ~np.isfinite(out)
    if holes.any():  # outside the convex hull: nearest vertex height
        out[holes] = NearestNDInterpolator(xy, z)(X[holes], Y[holes])
    return out
