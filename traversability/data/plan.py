"""The trial plan: where and in which direction each physics trial starts (thesis section 5.4).

The world is divided into square sample cells (4 m x 4 m) aligned to the world origin: cell
edges lie at ``origin + k * cell_size`` on both axes, and only cells that lie wholly inside
the world's bounds take part. Each cell yields one start per heading at its centre, with
heading ``k * 2 pi / n_headings`` (8 headings, ``k * pi / 4``, in general; 4 on mars-v0). A
start whose strip (:mod:`traversability.data.geometry`) would leave the world is skipped, as the
thesis skips the last row or column of cells in the driving direction.

Trial ids
---------
A start's id depends only on its place in the full grid of the world, never on which starts
were skipped::

    trial_id = (cell_row * n_cell_cols + cell_col) * n_headings + heading_index

with ``cell_row`` / ``cell_col`` counted from the south-west cell inside the bounds. The
world's bounds are fixed per world, so ``(world seed, trial id)`` names one trial for good;
:func:`trial_seed` turns that pair into the trial's random seed.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from locmap.errors import InputError
from locmap.geometry import wrap_angle
from locmap.heightmap import HeightMap
from traversability.data.geometry import strip_corners

__all__ = [
    "CELL_SIZE_M",
    "MAX_JITTER_XY_M",
    "MAX_JITTER_YAW_DEG",
    "N_HEADINGS",
    "TrialSpec",
    "headings_for_world",
    "jitter_specs",
    "plan_grid",
    "plan_trials",
    "specs_to_arrays",
    "trial_seed",
]

#: Edge of a sample cell in metres.
CELL_SIZE_M = 4.0
#: Largest start offset of :func:`jitter_specs` per axis: half a sample cell, so that a
#: jittered start stays in its cell.
MAX_JITTER_XY_M = CELL_SIZE_M / 2.0
#: Largest heading offset of :func:`jitter_specs` in degrees (any heading).
MAX_JITTER_YAW_DEG = 180.0
#: Headings per start in general (k * pi / 4); see :func:`headings_for_world`.
N_HEADINGS = 8
# Bounds are compared with this slack (metres) so that a strip edge lying exactly on the
# world's edge, up to rounding, is inside.
_EPS_M = 1e-9


@dataclass(frozen=True)
class TrialSpec:
    """One planned trial.

    Parameters
    ----------
    trial_id : int
        Stable id (see the module docstring).
    cell : (int, int)
        Sample cell ``(row, col)``, counted from the south-west cell inside the bounds; rows
        grow northwards, columns eastwards.
    heading_index : int
        ``k`` of the heading ``k * 2 pi / n_headings``.
    x, y : float
        Start position: the cell centre, in world metres.
    yaw : float
        Start heading in radians, wrapped to [-pi, pi).
    """

    trial_id: int
    cell: tuple[int, int]
    heading_index: int
    x: float
    y: float
    yaw: float

    @property
    def pose(self) -> np.ndarray:
        """(3,) float64: ``x, y, yaw``."""
        return np.array([self.x, self.y, self.yaw])


def headings_for_world(world_id: str) -> int:
    """Headings per start the thesis used in a world: 4 on mars worlds, 8 elsewhere.

    Parameters
    ----------
    world_id : str
        E.g. ``"lunar-v0"``, ``"mars-v0"``.

    Returns
    -------
    int
    """
    return 4 if str(world_id).startswith("mars") else N_HEADINGS


def trial_seed(world_seed: int, trial_id: int) -> int:
    """The random seed of one trial, derived from the world seed and the trial id.

    Uses :class:`numpy.random.SeedSequence` with the trial id as spawn key, so the result
    equals ``locmap.parallel.spawn_seeds(world_seed, n)[trial_id]`` for any ``n > trial_id``:
    a trial's seed does not depend on the plan's size or on which trials run.

    Parameters
    ----------
    world_seed : int
        >= 0.
    trial_id : int
        >= 0.

    Returns
    -------
    int
        In ``[0, 2**32)``; pass it to ``numpy.random.default_rng``.
    """
    for name, value in (("world_seed", world_seed), ("trial_id", trial_id)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
            raise InputError(f"{name}: expected an integer >= 0, got {value!r}")
    seq = np.random.SeedSequence(int(world_seed), spawn_key=(int(trial_id),))
    return int(seq.generate_state(1)[0])


def _bounds(bounds: Any) -> tuple[float, float, float, float]:
    if isinstance(bounds, HeightMap):
        return bounds.extent
    try:
        b = np.asarray(bounds, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"bounds: expected a HeightMap or (x_min, x_max, y_min, y_max), got {bounds!r}"
        ) from exc
    if b.shape != (4,) or not np.isfinite(b).all() or b[0] >= b[1] or b[2] >= b[3]:
        raise InputError(
            "bounds: expected a HeightMap or finite (x_min, x_max, y_min, y_max) with "
            f"x_min < x_max and y_min < y_max, got {bounds!r}"
        )
    return (float(b[0]), float(b[1]), float(b[2]), float(b[3]))


def _positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a number, got {value!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name}: must be finite and > 0, got {value!r}")
    return v


def plan_grid(
    bounds: Any, *, cell_size: float = CELL_SIZE_M, origin: Sequence[float] = (0.0, 0.0)
) -> tuple[float, float, int, int]:
    """The sample-cell grid inside a world's bounds.

    Parameters
    ----------
    bounds : HeightMap or (x_min, x_max, y_min, y_max)
        The world (a map's :attr:`~locmap.heightmap.HeightMap.extent`) in metres.
    cell_size : float
        Cell edge in metres.
    origin : (float, float)
        A point on the cell edges (the world origin).

    Returns
    -------
    x0, y0 : float
        World coordinates of the south-west corner of cell (0, 0).
    n_rows, n_cols : int
        Cells wholly inside the bounds (0 when the world is smaller than a cell).
    """
    x_min, x_max, y_min, y_max = _bounds(bounds)
    size = _positive(cell_size, "cell_size")
    ox, oy = (float(v) for v in origin)
    k0x = math.ceil((x_min - ox) / size - _EPS_M)
    k1x = math.floor((x_max - ox) / size + _EPS_M)
    k0y = math.ceil((y_min - oy) / size - _EPS_M)
    k1y = math.floor((y_max - oy) / size + _EPS_M)
    return ox + k0x * size, oy + k0y * size, max(k1y - k0y, 0), max(k1x - k0x, 0)


def plan_trials(
    bounds: Any,
    *,
    n_headings: int = N_HEADINGS,
    cell_size: float = CELL_SIZE_M,
    origin: Sequence[float] = (0.0, 0.0),
    skip_outside: bool = True,
) -> list[TrialSpec]:
    """The trials of one world, in trial-id order.

    Parameters
    ----------
    bounds : HeightMap or (x_min, x_max, y_min, y_max)
        The world's extent in metres (usually its true terrain map).
    n_headings : int
        Headings per start (8; 4 for mars-v0, see :func:`headings_for_world`).
    cell_size : float
        Sample cell edge in metres (4.0).
    origin : (float, float)
        The point the cell grid is aligned to (the world origin).
    skip_outside : bool
        Skip starts whose strip would leave the bounds (the thesis does).

    Returns
    -------
    list of TrialSpec
        Sorted by trial id; ids of skipped starts are simply absent.

    Raises
    ------
    InputError
        For malformed bounds, a cell size <= 0 or ``n_headings < 1``.
    """
    if isinstance(n_headings, bool) or not isinstance(n_headings, numbers.Integral):
        raise InputError(f"n_headings: expected an integer >= 1, got {n_headings!r}")
    if n_headings < 1:
        raise InputError(f"n_headings: expected an integer >= 1, got {n_headings!r}")
    x_min, x_max, y_min, y_max = _bounds(bounds)
    size = _positive(cell_size, "cell_size")
    x0, y0, n_rows, n_cols = plan_grid(bounds, cell_size=size, origin=origin)
    specs = []
    for row in range(n_rows):
        cy = y0 + (row + 0.5) * size
        for col in range(n_cols):
            cx = x0 + (col + 0.5) * size
            for k in range(int(n_headings)):
                yaw = wrap_angle(2.0 * math.pi * k / n_headings)
                if skip_outside:
                    corners = strip_corners(cx, cy, yaw)
                    if (
                        corners[:, 0].min() < x_min - _EPS_M
                        or corners[:, 0].max() > x_max + _EPS_M
                        or corners[:, 1].min() < y_min - _EPS_M
                        or corners[:, 1].max() > y_max + _EPS_M
                    ):
                        continue
                specs.append(
                    TrialSpec(
                        trial_id=(row * n_cols + col) * int(n_headings) + k,
                        cell=(row, col),
                        heading_index=k,
                        x=cx,
                        y=cy,
                        yaw=float(yaw),
                    )
                )
    return specs


def specs_to_arrays(specs: Sequence[TrialSpec]) -> dict[str, np.ndarray]:
    """Column view of a plan.

    Parameters
    ----------
    specs : sequence of TrialSpec

    Returns
    -------
    dict
        ``trial_id`` (N,) int64, ``cell`` (N, 2) int64, ``heading_index`` (N,) int64 and
        ``pose`` (N, 3) float64 (x, y, yaw).
    """
    n = len(specs)
    return {
        "trial_id": np.fromiter((s.trial_id for s in specs), np.int64, n),
        "cell": np.array([s.cell for s in specs], np.int64).reshape(n, 2),
        "heading_index": np.fromiter((s.heading_index for s in specs), np.int64, n),
        "pose": np.array([(s.x, s.y, s.yaw) for s in specs], np.float64).reshape(n, 3),
    }


def jitter_specs(
    specs: Sequence[TrialSpec],
    *,
    xy_m: float,
    yaw_deg: float,
    seed: int,
) -> list[TrialSpec]:
    """The same trials from starts moved by less than a map can tell apart.

    Each start moves by independent uniform offsets in ``[-xy_m, xy_m]`` along x and y and
    ``[-yaw_deg, yaw_deg]`` in heading; ids, cells and heading indices are kept. The
    offsets of a trial are drawn from ``trial_seed(seed, trial_id)``, so they depend only on
    the seed and the trial, not on which other trials are jittered. Re-running a plan
    jittered with a few seeds measures how repeatable each trial's outcome is: the label
    noise that no strip-based model can predict (``locmap repeat``,
    :mod:`traversability.data.repeat`).

    Parameters
    ----------
    specs : sequence of TrialSpec
    xy_m : float
        Largest position offset per axis, metres, in [0, :data:`MAX_JITTER_XY_M`] (half a
        5 cm map cell: 0.025).
    yaw_deg : float
        Largest heading offset, degrees, in [0, :data:`MAX_JITTER_YAW_DEG`].
    seed : int
        >= 0; one seed per repeat.

    Returns
    -------
    list of TrialSpec
        In the order of ``specs``.

    Raises
    ------
    InputError
        For an offset outside its range, a bad seed or an item that is not a TrialSpec.
    """
    limits = {}
    for name, value, top in (
        ("xy_m", xy_m, MAX_JITTER_XY_M),
        ("yaw_deg", yaw_deg, MAX_JITTER_YAW_DEG),
    ):
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not ok or not math.isfinite(value) or not 0 <= value <= top:
            raise InputError(f"{name}: expected a number in [0, {top:g}], got {value!r}")
        limits[name] = float(value)
    yaw_rad = math.radians(limits["yaw_deg"])
    out = []
    for i, spec in enumerate(specs):
        if not isinstance(spec, TrialSpec):
            raise InputError(f"specs[{i}]: expected a TrialSpec, got {type(spec).__name__}")
        dx, dy, dyaw = np.random.default_rng(trial_seed(seed, spec.trial_id)).uniform(-1, 1, 3)
        out.append(
            TrialSpec(
                trial_id=spec.trial_id,
                cell=spec.cell,
                heading_index=spec.heading_index,
                x=spec.x + limits["xy_m"] * float(dx),
                y=spec.y + limits["xy_m"] * float(dy),
                yaw=float(wrap_angle(spec.yaw + yaw_rad * float(dyaw))),
            )
        )
    return out
