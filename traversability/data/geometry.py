"""Strip geometry: where the 8.5 m x 4.0 m patch of terrain one trial drives across lies.

Geometry (thesis section 5.4)
-----------------------------
A strip is a (170, 80) grid of 5 cm cells aligned with the driving direction of a start pose
``(x, y, yaw)``, where ``(x, y)`` is the centre of the rover's footprint at the start and
``yaw`` its heading (REP-103: 0 = east, counter-clockwise). In the strip frame, ``s`` is the
distance ahead of the start centre and ``l`` the distance to its left:

==========================  ===========================  ===============================
edge                        strip frame                  why
==========================  ===========================  ===============================
back edge (row 0 side)      ``s = -2.143`` m             1.0 m behind the back edge
                                                         (half length 1.143 m)
front edge (row 169 side)   ``s = +6.357`` m             0.6 m ahead of the front edge
                                                         after driving 4.614 m
left edge (column 0 side)   ``l = +2.0`` m
right edge (column 79 side) ``l = -2.0`` m
==========================  ===========================  ===============================

so ``1.0 + 2.286 + 4.614 + 0.6 = 8.5`` m. The centre of strip cell ``(i, j)`` lies at
``s = -2.143 + (i + 0.5) * 0.05`` and ``l = 2.0 - (j + 0.5) * 0.05``; in the world it is
``(x, y) + s * (cos yaw, sin yaw) + l * (-sin yaw, cos yaw)``. For a start facing north
(``yaw = pi / 2``) rows therefore grow with +y and columns with +x, exactly like a
:class:`~locmap.heightmap.HeightMap`: such a strip is a plain crop of a 5 cm map whose cell
centres coincide with the strip's.

The rover (2.286 m x 2.2098 m) covers, in fractional strip cell coordinates (cell ``i`` spans
``[i, i + 1)``):

* at the start: rows ``[20.0, 65.72)``, i.e. cells 20-65, with its centre at row 42.86;
* at the destination: rows ``[112.28, 158.0)``, i.e. cells 112-157;
* across, in both: columns ``[17.90, 62.10)``, i.e. cells 17-62, centred on the line between
  columns 39 and 40.

(:data:`START_FOOTPRINT` and :data:`END_FOOTPRINT` hold these numbers.)

Cutting a strip out of a height map is :mod:`traversability.data.strips`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from locmap.errors import InputError

__all__ = [
    "BACK_EDGE_M",
    "BACK_MARGIN_M",
    "DRIVE_DISTANCE_M",
    "END_FOOTPRINT",
    "FRONT_EDGE_M",
    "FRONT_MARGIN_M",
    "ROBOT_LENGTH_M",
    "ROBOT_WIDTH_M",
    "START_FOOTPRINT",
    "STRIP_COLS",
    "STRIP_LENGTH_M",
    "STRIP_RESOLUTION",
    "STRIP_ROWS",
    "STRIP_SHAPE",
    "STRIP_WIDTH_M",
    "count_unknown",
    "strip_cell_centers",
    "strip_cell_of",
    "strip_corners",
]

#: Strip cell size in metres.
STRIP_RESOLUTION = 0.05
#: Strip size in cells: rows along the driving direction, columns across.
STRIP_ROWS = 170
STRIP_COLS = 80
STRIP_SHAPE = (STRIP_ROWS, STRIP_COLS)
#: Rover after the NASA SRC scout: length along its heading and width across it.
ROBOT_LENGTH_M = 2.286
ROBOT_WIDTH_M = 2.2098
#: Straight driving distance of one trial.
DRIVE_DISTANCE_M = 4.614
#: Free terrain behind the rover's back edge at the start and ahead of its front edge at the
#: destination.
BACK_MARGIN_M = 1.0
FRONT_MARGIN_M = 0.6
#: Strip length along the driving direction and width across it.
STRIP_LENGTH_M = BACK_MARGIN_M + ROBOT_LENGTH_M + DRIVE_DISTANCE_M + FRONT_MARGIN_M
STRIP_WIDTH_M = STRIP_COLS * STRIP_RESOLUTION
#: Back and front edges of the strip, in metres ahead of the start centre.
BACK_EDGE_M = -(BACK_MARGIN_M + ROBOT_LENGTH_M / 2.0)
FRONT_EDGE_M = BACK_EDGE_M + STRIP_LENGTH_M

_HALF_WIDTH_M = STRIP_WIDTH_M / 2.0


def strip_cell_of(forward_m: Any, left_m: Any) -> tuple[Any, Any]:
    """Fractional strip cell coordinates of points given in the strip frame.

    Parameters
    ----------
    forward_m, left_m : float or array_like
        Distance ahead of and to the left of the start centre, in metres.

    Returns
    -------
    row, col : float or ndarray
        Cell ``i`` spans ``[i, i + 1)``; ``floor`` gives the index of the cell holding the
        point (outside ``[0, 170) x [0, 80)`` the point is off the strip).
    """
    row = (np.asarray(forward_m, dtype=np.float64) - BACK_EDGE_M) / STRIP_RESOLUTION
    col = (_HALF_WIDTH_M - np.asarray(left_m, dtype=np.float64)) / STRIP_RESOLUTION
    return (row[()] if row.ndim == 0 else row), (col[()] if col.ndim == 0 else col)


def _footprint(forward_back_m: float) -> tuple[float, float, float, float]:
    r0, c0 = strip_cell_of(forward_back_m, ROBOT_WIDTH_M / 2.0)
    r1, c1 = strip_cell_of(forward_back_m + ROBOT_LENGTH_M, -ROBOT_WIDTH_M / 2.0)
    return (float(r0), float(r1), float(c0), float(c1))


#: The rover's footprint at the start as fractional strip cells (row_lo, row_hi, col_lo,
#: col_hi): about (20.0, 65.72, 17.90, 62.10).
START_FOOTPRINT = _footprint(-ROBOT_LENGTH_M / 2.0)
#: The same at the destination, 4.614 m ahead: about (112.28, 158.0, 17.90, 62.10).
END_FOOTPRINT = _footprint(DRIVE_DISTANCE_M - ROBOT_LENGTH_M / 2.0)

# Strip-frame coordinates of the cell centres: forward (rows) and left (columns).
_S = BACK_EDGE_M + (np.arange(STRIP_ROWS) + 0.5) * STRIP_RESOLUTION
_L = _HALF_WIDTH_M - (np.arange(STRIP_COLS) + 0.5) * STRIP_RESOLUTION


def _check_poses(poses: Any) -> np.ndarray:
    try:
        arr = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"poses: expected numbers (x, y, yaw), got {poses!r}") from exc
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"poses: expected shape (N, 3) of x, y, yaw, got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise InputError(f"poses[{bad}]: must be finite, got {arr[bad].tolist()}")
    return arr


def _points(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World x, y of every strip cell centre: two (N, 170, 80) float64 arrays."""
    x, y, yaw = (poses[:, k, None, None] for k in range(3))
    c, s = np.cos(yaw), np.sin(yaw)
    X = x + _S[None, :, None] * c - _L[None, None, :] * s
    Y = y + _S[None, :, None] * s + _L[None, None, :] * c
    return X, Y


def strip_cell_centers(x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """World coordinates of the cell centres of one strip.

    Parameters
    ----------
    x, y, yaw : float
        Start pose: centre of the rover's footprint and heading (radians).

    Returns
    -------
    X, Y : (170, 80) float64
        ``X[i, j], Y[i, j]`` is the centre of strip cell ``(i, j)``; row 0 is the back edge,
        column 0 the rover's left.
    """
    X, Y = _points(_check_poses([x, y, yaw]))
    return X[0], Y[0]


def strip_corners(x: float, y: float, yaw: float) -> np.ndarray:
    """World x, y of the strip's outer corners.

    Parameters
    ----------
    x, y, yaw : float
        Start pose.

    Returns
    -------
    (4, 2) float64
        Back-left, back-right, front-right, front-left.
    """
    pose = _check_poses([x, y, yaw])[0]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty((4, 2))
    for k, (fwd, left) in enumerate(
        (
            (BACK_EDGE_M, _HALF_WIDTH_M),
            (BACK_EDGE_M, -_HALF_WIDTH_M),
            (FRONT_EDGE_M, -_HALF_WIDTH_M),
            (FRONT_EDGE_M, _HALF_WIDTH_M),
        )
    ):
        out[k] = (pose[0] + fwd * c - left * s, pose[1] + fwd * s + left * c)
    return out


def count_unknown(strips: np.ndarray) -> np.ndarray:
    """Number of unknown (NaN) cells of each strip.

    Parameters
    ----------
    strips : (N, 170, 80) or (170, 80) float

    Returns
    -------
    (N,) int64, or an int for a single strip
    """
    strips = np.asarray(strips)
    n = np.isnan(strips).reshape(-1, STRIP_ROWS * STRIP_COLS).sum(axis=1).astype(np.int64)
    return int(n[0]) if strips.ndim == 2 else n
