"""Cutting strips out of a height map: the 8.5 m x 4.0 m patch of terrain one trial drives across.

Where a strip lies (its frame, edges, cells and the rover's footprint on it) is
:mod:`traversability.data.geometry`.

Interpolation
-------------
Both methods sample the source map's heights, which are taken to sit at its cell centres.

``"clough-tocher"`` (the thesis' method): a :class:`scipy.interpolate.CloughTocher2DInterpolator`
(C1 piecewise cubic) over the source cell centres of the axis-aligned window that covers the
strip, plus a 5-cell margin so that the gradients estimated at the strip's own nodes see
terrain on every side. The window is centred on the strip and its size depends only on the
heading: for the plan's headings (``k * pi / 4``) it is the strip's bounding box plus the
margin (and at most two cells more a side); for any other heading (a settled start, a few degrees
off) it is the box that covers every heading within 12 degrees of the nearest plan heading.
So all windows of a map fall into a handful of shapes, each triangulated once (see
``_template``), and a strip never depends on which other strips are cut with it.
``"bilinear"``: the fast path, vectorised over strips (:func:`scipy.ndimage.map_coordinates`).

Unknown cells
-------------
A strip cell is unknown (NaN) when any of the four source cell centres around it (its
bilinear support) is unknown or lies off the map, whichever the method. For Clough-Tocher the
unknown source cells of the window are first filled with their nearest known neighbour, so
that the gradient estimate, which is global over the window, stays finite; the strip cells
that depend on a filled cell are then set to NaN. Known strip cells next to a hole can thus
differ a little from what a triangulation of the known cells alone would give; in exchange
every window with holes still reuses the shared triangulation (below) instead of needing its
own (about a second each).
"""

from __future__ import annotations

import functools
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from locmap.errors import InputError
from locmap.heightmap import HeightMap
from traversability.data.geometry import (
    BACK_EDGE_M,
    FRONT_EDGE_M,
    STRIP_LENGTH_M,
    STRIP_SHAPE,
    STRIP_WIDTH_M,
    _check_poses,
    _points,
    count_unknown,
    strip_corners,
)

__all__ = ["CT_MARGIN_CELLS", "METHODS", "cut_strip", "cut_strips"]

#: Source cells around the covering window that the Clough-Tocher interpolation also uses.
CT_MARGIN_CELLS = 5
#: Interpolation methods of :func:`cut_strip`.
METHODS = ("clough-tocher", "bilinear")

# Clough-Tocher windows are sized per heading class so that many strips share one
# triangulation: a start exactly on one of the plan's headings (k * pi / 4) gets the tight
# covering window; any other heading (a settled rover is up to 10 degrees off) gets the window
# that covers every heading within _YAW_TOL of the nearest plan heading, or, further off, within
# the next multiple of _YAW_STEP.
_YAW_TOL = math.radians(12.0)
_YAW_STEP = math.radians(2.5)
_YAW_EXACT = 1e-9
# Memory the cached triangulations may hold per process (~220 bytes per node; joblib's loky
# restarts a worker whose memory grows by 300 MB).
_TEMPLATE_BUDGET_BYTES = 160 * 2**20
# Horizontal shear of the Clough-Tocher window per row, in cells (see _template).
_SHEAR = 1e-6
# Most strips per Clough-Tocher task of a parallel run (a crop of the map travels with each).
_CT_TASK_STRIPS = 64
# Strips evaluated together by the bilinear path: bounds the temporaries to ~100 MB.
_BILINEAR_CHUNK = 128


# ----------------------------------------------------------------------------------------
# Source-grid coordinates shared by both methods
# ----------------------------------------------------------------------------------------


def _grid_coords(hm: Any, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points in source cell-centre index units: centre of cell (r, c) at (r, c).

    ``hm`` is a HeightMap or a :class:`_Source` (both have ``origin_xy`` and ``resolution``).
    """
    v = (Y - hm.origin_xy[1]) / hm.resolution - 0.5
    u = (X - hm.origin_xy[0]) / hm.resolution - 0.5
    return v, u


def _support(v: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower neighbour index, weight of the upper one, and whether both exist on the grid.

    The index is clamped to ``n - 2`` so that a point exactly on the last cell centre takes
    it with weight 1 instead of reaching for a cell beyond the grid.
    """
    if n == 1:
        i0 = np.zeros(v.shape, np.intp)
        return i0, np.zeros(v.shape), v == 0.0
    fl = np.floor(v)
    i0 = np.clip(fl, 0, n - 2)
    f = v - i0
    ok = (f >= 0.0) & (f <= 1.0)
    return i0.astype(np.intp), f, ok


def _bilinear_chunk(hm: HeightMap, poses: np.ndarray) -> np.ndarray:
    from scipy.ndimage import map_coordinates

    X, Y = _points(poses)
    v, u = _grid_coords(hm, X, Y)
    # Order 1 without prefilter is bilinear interpolation between cell centres. A NaN
    # neighbour propagates even with weight 0 (NaN * 0 = NaN), and mode "constant" returns
    # cval outside [0, n - 1]: exactly the "unknown support" rule of the module docstring,
    # 2-3x faster than the same arithmetic in numpy.
    out = map_coordinates(
        hm.z, [v.ravel(), u.ravel()], order=1, mode="constant", cval=np.nan, prefilter=False
    )
    return out.reshape(X.shape).astype(np.float32, copy=False)


def _unknown_support(src: _Source, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """True where a point's 2x2 support has an unknown cell or leaves the grid."""
    r0, _, okv = _support(v, src.rows)
    c0, _, oku = _support(u, src.cols)
    r1 = np.minimum(r0 + 1, src.rows - 1)
    c1 = np.minimum(c0 + 1, src.cols - 1)
    bad = src.unknown_at(r0, c0) | src.unknown_at(r0, c1)
    bad |= src.unknown_at(r1, c0) | src.unknown_at(r1, c1)
    return bad | ~(okv & oku)


# ----------------------------------------------------------------------------------------
# Clough-Tocher
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Source:
    """The part of a source map that some strips need, indexed like the whole map.

    ``z`` holds rows ``r_off ..`` and columns ``c_off ..`` of a map of ``rows x cols`` cells.
    Every coordinate is computed in the whole map's frame whatever the crop, so a strip cut
    from a crop in a worker process is bit for bit the strip cut from the whole map here.
    """

    z: np.ndarray
    r_off: int
    c_off: int
    rows: int
    cols: int
    origin_xy: tuple[float, float]
    resolution: float

    @classmethod
    def whole(cls, hm: HeightMap) -> _Source:
        return cls(hm.z, 0, 0, hm.rows, hm.cols, hm.origin_xy, hm.resolution)

    @classmethod
    def around(cls, hm: HeightMap, poses: np.ndarray) -> _Source:
        """The crop holding every Clough-Tocher window of ``poses``."""
        corners = np.concatenate([strip_corners(*p) for p in poses])
        v, u = _grid_coords(hm, corners[:, 0], corners[:, 1])
        pad = CT_MARGIN_CELLS + 3 + math.ceil(_window_slack_m() / hm.resolution)
        r0 = max(math.floor(v.min()) - pad, 0)
        r1 = min(math.floor(v.max()) + pad, hm.rows)
        c0 = max(math.floor(u.min()) - pad, 0)
        c1 = min(math.floor(u.max()) + pad, hm.cols)
        z = hm.z[r0:r1, c0:c1].copy() if r0 < r1 and c0 < c1 else np.zeros((0, 0), np.float32)
        return cls(z, r0, c0, hm.rows, hm.cols, hm.origin_xy, hm.resolution)

    def block(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """Rows ``r0:r1`` and columns ``c0:c1`` of the whole map (inside the crop)."""
        return self.z[r0 - self.r_off : r1 - self.r_off, c0 - self.c_off : c1 - self.c_off]

    def unknown_at(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Whether whole-map cells (r, c) are unknown; cells off the crop count as unknown."""
        if self.z.size == 0:
            return np.ones(np.shape(r), bool)
        rr, cc = r - self.r_off, c - self.c_off
        inside = (rr >= 0) & (rr < self.z.shape[0]) & (cc >= 0) & (cc < self.z.shape[1])
        vals = self.z[np.clip(rr, 0, self.z.shape[0] - 1), np.clip(cc, 0, self.z.shape[1] - 1)]
        return np.isnan(vals) | ~inside


_TEMPLATES: OrderedDict[tuple[int, int, float], Any] = OrderedDict()
_TEMPLATES_LOCK = threading.Lock()


def _template_nbytes(tri) -> int:
    return sum(
        a.nbytes for a in (tri.points, tri.simplices, tri.neighbors, tri.equations, tri.transform)
    )


def _template(h: int, w: int, resolution: float):
    """The cached triangulation of an (h, w) window; least recently used ones are dropped."""
    key = (h, w, resolution)
    with _TEMPLATES_LOCK:
        tri = _TEMPLATES.get(key)
        if tri is not None:
            _TEMPLATES.move_to_end(key)
            return tri
    tri = _build_template(h, w, resolution)  # outside the lock: other threads go on
    with _TEMPLATES_LOCK:
        _TEMPLATES[key] = tri
        total = sum(_template_nbytes(t) for t in _TEMPLATES.values())
        while len(_TEMPLATES) > 1 and total > _TEMPLATE_BUDGET_BYTES:
            _, old = _TEMPLATES.popitem(last=False)
            total -= _template_nbytes(old)
    return tri


def _build_template(h: int, w: int, resolution: float):
    """Delaunay triangulation of an (h, w) window of cell centres, in metres from cell (0, 0).

    Why a template: the source is a regular grid, so every window of the same shape and cell
    size has the same triangulation up to a translation. Triangulating once per shape and
    translating the query points into the window's frame (Clough-Tocher is translation
    invariant) replaces a Qhull run per strip by one per shape.

    Why the shear: the four corners of a grid square lie on one circle, so Delaunay may split
    each square along either diagonal and Qhull's choice depends on rounding; Clough-Tocher
    strips then differ by up to ~1 mm between two valid choices. Shearing the window by
    :data:`_SHEAR` (the same map is applied to the query points, see :func:`_sheared`) makes
    the split unique: every square along the same diagonal. It also makes Qhull 2-3x faster.
    Since the query points are sheared alike, the interpolant is the affine image of the
    unsheared one except through the gradient estimate, which is not affine invariant: an
    effect of relative order ``_SHEAR``, far below float32 resolution.

    The barycentric transforms are built here too, under a one-thread BLAS limit: scipy
    computes them with one small LAPACK call per triangle, which a multi-threaded BLAS slows
    down by 20-50x.
    """
    from scipy.spatial import Delaunay
    from threadpoolctl import threadpool_limits

    r, c = np.mgrid[0:h, 0:w]
    pts = _sheared(c.ravel().astype(np.float64), r.ravel().astype(np.float64), h, resolution)
    with threadpool_limits(limits=1, user_api="blas"):
        tri = Delaunay(pts)
        tri.transform  # noqa: B018 (built lazily by scipy; do it once, here)
    return tri


def _sheared(u: np.ndarray, v: np.ndarray, h: int, resolution: float) -> np.ndarray:
    """(K, 2) window coordinates in metres of points at window cell coordinates (u, v)."""
    return np.column_stack([(u + _SHEAR * (v - h / 2.0)) * resolution, v * resolution])


def _fill_nearest(z: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    from scipy.ndimage import distance_transform_edt

    idx = distance_transform_edt(unknown, return_distances=False, return_indices=True)
    return z[tuple(idx)]


@functools.lru_cache(maxsize=256)
def _half_extents(k: int, tol: float) -> tuple[float, float]:
    """Largest half-extents (x, y) in metres of the strip's bounding box about its centre.

    Over headings within ``tol`` of ``k * pi / 4``.
    """
    theta = k * math.pi / 4 + np.linspace(-tol, tol, 721 if tol > 0 else 1)
    a, b = STRIP_LENGTH_M / 2.0, STRIP_WIDTH_M / 2.0
    ex = np.abs(a * np.cos(theta)) + np.abs(b * np.sin(theta))
    ey = np.abs(a * np.sin(theta)) + np.abs(b * np.cos(theta))
    # The dense sampling can miss a maximum between samples by ~1e-5 m; pad by 1 mm.
    return float(ex.max()) + 1e-3, float(ey.max()) + 1e-3


def _window_slack_m() -> float:
    """How far beyond a strip's own bounding box its window can reach (for crops)."""
    ex, ey = _half_extents(0, math.pi / 8)
    return max(ex, ey) - min(STRIP_WIDTH_M, STRIP_LENGTH_M) / 2.0 + 0.01


def _heading_class(yaw: float) -> tuple[int, float]:
    """Nearest plan heading ``k`` (of 8) and the heading tolerance of the window."""
    k = round(yaw / (math.pi / 4))
    off = abs(yaw - k * math.pi / 4)
    if off <= _YAW_EXACT:
        tol = 0.0
    elif off <= _YAW_TOL:
        tol = _YAW_TOL
    else:
        tol = min(math.ceil(off / _YAW_STEP) * _YAW_STEP, math.pi / 8)
    # Opposite headings have the same bounding box: k and k + 4 share a window shape.
    return k % 4, tol


def _ct_window(src: _Source, pose: np.ndarray):
    """The covering window (plus margin) of one strip: index ranges and filled heights.

    The window's shape depends only on the heading class (:func:`_heading_class`) and the cell
    size; its position on the strip's centre. Returns ``(r_lo, c_lo, z_window float64 (h, w),
    any_known)``; cells off the map count as unknown.
    """
    k, tol = _heading_class(float(pose[2]))
    ex, ey = _half_extents(k, tol)
    res = src.resolution
    mid = (BACK_EDGE_M + FRONT_EDGE_M) / 2.0
    cx = pose[0] + mid * math.cos(pose[2])
    cy = pose[1] + mid * math.sin(pose[2])
    vc, uc = _grid_coords(src, cx, cy)
    m = CT_MARGIN_CELLS
    # Covers [vc - ey / res - m, vc + ey / res + m], and so every strip point plus the margin.
    h = math.ceil(2.0 * ey / res) + 2 + 2 * m
    w = math.ceil(2.0 * ex / res) + 2 + 2 * m
    r_lo = math.floor(vc - ey / res) - m
    c_lo = math.floor(uc - ex / res) - m
    r_hi, c_hi = r_lo + h - 1, c_lo + w - 1
    win = np.full((h, w), np.nan, np.float64)
    rs0, rs1 = max(r_lo, 0), min(r_hi + 1, src.rows)
    cs0, cs1 = max(c_lo, 0), min(c_hi + 1, src.cols)
    if rs0 < rs1 and cs0 < cs1:
        win[rs0 - r_lo : rs1 - r_lo, cs0 - c_lo : cs1 - c_lo] = src.block(rs0, rs1, cs0, cs1)
    unknown = np.isnan(win)
    if unknown.all():
        return r_lo, c_lo, win, False
    if unknown.any():
        win = _fill_nearest(win, unknown)
    return r_lo, c_lo, win, True


def _ct_strip(src: _Source, pose: np.ndarray) -> np.ndarray:
    from scipy.interpolate import CloughTocher2DInterpolator

    X, Y = _points(pose[None, :])
    v, u = _grid_coords(src, X[0], Y[0])
    bad = _unknown_support(src, v, u)
    if bad.all():
        return np.full(STRIP_SHAPE, np.nan, np.float32)
    r_lo, c_lo, win, any_known = _ct_window(src, pose)
    if not any_known:
        return np.full(STRIP_SHAPE, np.nan, np.float32)
    tri = _template(win.shape[0], win.shape[1], src.resolution)
    interp = CloughTocher2DInterpolator(tri, win.ravel())
    q = _sheared((u - c_lo).ravel(), (v - r_lo).ravel(), win.shape[0], src.resolution)
    out = interp(q).reshape(STRIP_SHAPE)
    out[bad] = np.nan
    return out.astype(np.float32)


def _ct_strips(src: _Source, poses: np.ndarray) -> np.ndarray:
    """Clough-Tocher strips of ``poses``, one at a time (also the task of a worker)."""
    from threadpoolctl import threadpool_limits

    out = np.empty((len(poses), *STRIP_SHAPE), np.float32)
    # One thread: the per-triangle LAPACK work inside scipy only slows down with more.
    with threadpool_limits(limits=1, user_api="blas"):
        for k, pose in enumerate(poses):
            out[k] = _ct_strip(src, pose)
    return out


def _ct_task(item: tuple[_Source, np.ndarray]) -> np.ndarray:
    return _ct_strips(*item)


def _ct_parallel(
    hm: HeightMap, poses: np.ndarray, workers: int, scheduler: str | None
) -> np.ndarray:
    """Clough-Tocher strips on worker processes, each task with a crop of the map.

    Poses are grouped by place (10 m bands of y, then x) so that each task's crop is small;
    tasks are submitted in waves so that only a few crops exist at a time.
    """
    from locmap.parallel import map_tasks

    order = np.lexsort((poses[:, 0], np.floor(poses[:, 1] / 10.0)))
    size = max(1, min(_CT_TASK_STRIPS, math.ceil(len(poses) / (4 * max(workers, 1)))))
    groups = [order[k : k + size] for k in range(0, len(order), size)]
    out = np.empty((len(poses), *STRIP_SHAPE), np.float32)
    wave = 4 * max(workers, 1)
    for k in range(0, len(groups), wave):
        batch = groups[k : k + wave]
        items = [(_Source.around(hm, poses[g]), poses[g]) for g in batch]
        results = map_tasks(_ct_task, items, workers=workers, scheduler=scheduler, progress=False)
        for g, res in zip(batch, results):
            out[g] = res
    return out


# ----------------------------------------------------------------------------------------
# Public cutting functions
# ----------------------------------------------------------------------------------------


def _check_inputs(height_map: Any, method: str, workers: Any = 1) -> None:
    if not isinstance(height_map, HeightMap):
        raise InputError(
            f"height_map: expected a locmap.heightmap.HeightMap, got {type(height_map).__name__}"
        )
    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: expected an integer >= 1, got {workers!r}")


def cut_strips(
    height_map: HeightMap,
    poses: Any,
    method: str = "clough-tocher",
    *,
    return_counts: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Cut the strips of many start poses out of a height map.

    Parameters
    ----------
    height_map : HeightMap
        The source: the world's true terrain or a map built by the mapping stack, any cell
        size. Its heights are taken to sit at its cell centres.
    poses : (N, 3) array_like
        Start poses ``x, y, yaw`` (centre of the rover's footprint and heading). A single
        (3,) pose is taken as N = 1.
    method : {"clough-tocher", "bilinear"}
        ``"clough-tocher"`` (thesis): C1 cubic interpolation over the covering window plus
        :data:`CT_MARGIN_CELLS`, one strip at a time (tens of ms each). ``"bilinear"``: the
        fast path, vectorised over strips.
    return_counts : bool
        Also return the number of unknown cells of each strip.
    workers : int
        Processes for the Clough-Tocher path (1 = this process); each task gets a crop of
        the map around its strips, so a large world is not copied to every task. The
        strips are the same, bit for bit, for any number of workers.
    scheduler : str, optional
        A Dask scheduler for the Clough-Tocher path; see :func:`locmap.parallel.map_tasks`.

    Returns
    -------
    strips : (N, 170, 80) float32
        Heights in metres, row 0 at the back edge, column 0 on the rover's left; NaN where
        the source does not know the terrain (see the module docstring).
    n_unknown : (N,) int64
        Only with ``return_counts``: NaN cells per strip.

    Raises
    ------
    InputError
        For a source that is not a HeightMap, a malformed pose array or an unknown method.
    """
    _check_inputs(height_map, method, workers)
    poses = _check_poses(poses)
    out = np.empty((len(poses), *STRIP_SHAPE), np.float32)
    if method == "bilinear":
        for k in range(0, len(poses), _BILINEAR_CHUNK):
            out[k : k + _BILINEAR_CHUNK] = _bilinear_chunk(
                height_map, poses[k : k + _BILINEAR_CHUNK]
            )
    elif (workers == 1 and scheduler is None) or len(poses) < 2:
        out = _ct_strips(_Source.whole(height_map), poses)
    else:
        out = _ct_parallel(height_map, poses, workers, scheduler)
    if return_counts:
        return out, count_unknown(out)
    return out


def cut_strip(
    height_map: HeightMap,
    x: float,
    y: float,
    yaw: float,
    method: str = "clough-tocher",
    *,
    return_count: bool = False,
) -> np.ndarray | tuple[np.ndarray, int]:
    """Cut the strip of one start pose out of a height map.

    Parameters
    ----------
    height_map : HeightMap
    x, y, yaw : float
        Start pose (centre of the rover's footprint, heading in radians).
    method : {"clough-tocher", "bilinear"}
        See :func:`cut_strips`.
    return_count : bool
        Also return the number of unknown cells.

    Returns
    -------
    strip : (170, 80) float32
    n_unknown : int
        Only with ``return_count``.
    """
    strips = cut_strips(height_map, [[x, y, yaw]], method)
    if return_count:
        return strips[0], count_unknown(strips[0])
    return strips[0]
