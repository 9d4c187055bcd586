"""Hole filling: the thesis's Algorithm 4 and a fast equivalent.

Algorithm 4 repeatedly gives each hole the mean of its valid 8-neighbours. Each pass reads
the heights of the previous pass (a Jacobi sweep), so the result does not depend on the
order in which the cells are visited; cells filled in one pass are valid neighbours in the
next. It stops when a pass fills nothing (or after ``max_iterations`` passes).

:func:`fill_holes_reference` is that loop, cell by cell, as written. :func:`fill_holes` gives
the same result, bit for bit: a hole is filled in pass ``k`` exactly when its (chessboard,
through fillable cells) distance to the known cells is ``k``, and its value depends only on
neighbours filled in earlier passes, so the passes can be run as a breadth-first sweep over
frontiers, each touching only its own cells (work proportional to the number of holes, not
to holes x passes). Both sum the neighbours in the same order in float64.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import InputError
from locmap.heightmap import HeightMap

__all__ = ["NEIGHBOURS", "fill_height_map", "fill_holes", "fill_holes_reference"]

#: The 8-neighbourhood, in the order both implementations add the neighbours up.
NEIGHBOURS: tuple[tuple[int, int], ...] = (
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, -1),
    (0, 1),
    (1, -1),
    (1, 0),
    (1, 1),
)


def _check(z, mask, max_iterations) -> tuple[np.ndarray, np.ndarray, int | None]:
    z = np.asarray(z)
    if z.ndim != 2 or z.size == 0 or z.dtype.kind != "f":
        raise InputError(f"z: expected a non-empty (rows, cols) float array, got {z.shape}")
    if mask is None:
        mask = np.ones(z.shape, bool)
    else:
        mask = np.asarray(mask)
        if mask.shape != z.shape or mask.dtype != bool:
            raise InputError(f"mask: expected a bool array of shape {z.shape}, got {mask.shape}")
    if max_iterations is not None:
        max_iterations = int(max_iterations)
        if max_iterations < 0:
            raise InputError(f"max_iterations: must be >= 0, got {max_iterations}")
    return z, mask, max_iterations


def fill_holes_reference(
    z, *, max_iterations: int | None = None, mask=None
) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 4, literally (a Python loop over cells: for tests and small maps).

    Parameters
    ----------
    z : (rows, cols) float array
        Heights, NaN = hole.
    max_iterations : int, optional
        Most passes (how far, in cells, filling reaches); None = until nothing changes.
    mask : (rows, cols) bool, optional
        Holes that may be filled (others stay NaN and never become valid); default all.

    Returns
    -------
    z_filled : (rows, cols) float64
    filled : (rows, cols) bool
        Cells that got their height from filling.
    """
    z, mask, max_iterations = _check(z, mask, max_iterations)
    rows, cols = z.shape
    cur = z.astype(np.float64)
    filled = np.zeros(z.shape, bool)
    passes = 0
    while max_iterations is None or passes < max_iterations:
        nxt = cur.copy()
        changed = False
        for r in range(rows):
            for c in range(cols):
                if not (np.isnan(cur[r, c]) and mask[r, c]):
                    continue
                total = 0.0
                n = 0
                for dr, dc in NEIGHBOURS:
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < rows and 0 <= cc < cols and not np.isnan(cur[rr, cc]):
                        total += cur[rr, cc]
                        n += 1
                if n:
                    nxt[r, c] = total / n
                    filled[r, c] = True
                    changed = True
        cur = nxt
        passes += 1
        if not changed:
            break
    return cur, filled


def fill_holes(z, *, max_iterations: int | None = None, mask=None) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 4, fast: the same result as :func:`fill_holes_reference`, bit for bit.

    Parameters and returns as :func:`fill_holes_reference`.
    """
    z, mask, max_iterations = _check(z, mask, max_iterations)
    rows, cols = z.shape
    # a one-cell NaN border: neighbours beyond the edge read as invalid without bounds checks
    pc = cols + 2
    work = np.full((rows + 2) * pc, np.nan)
    inner = work.reshape(rows + 2, pc)[1:-1, 1:-1]
    inner[...] = z
    fillable = np.zeros((rows + 2) * pc, bool)
    fillable.reshape(rows + 2, pc)[1:-1, 1:-1] = mask & np.isnan(z)
    offsets = np.array([dr * pc + dc for dr, dc in NEIGHBOURS], dtype=np.intp)
    filled = np.zeros((rows + 2) * pc, bool)

    # first frontier: fillable holes with a known neighbour
    known = ~np.isnan(work)
    touch = np.zeros_like(known)
    for off in offsets:
        touch |= np.roll(known, -off)  # border cells never wrap into the inside: they are NaN
    frontier = np.flatnonzero(fillable & touch)
    passes = 0
    while len(frontier) and (max_iterations is None or passes < max_iterations):
        total = np.zeros(len(frontier))
        count = np.zeros(len(frontier), np.int64)
        for off in offsets:
            v = work[frontier + off]
            ok = ~np.isnan(v)
            total += np.where(ok, v, 0.0)
            count += ok
        work[frontier] = total / count
        filled[frontier] = True
        fillable[frontier] = False
        passes += 1
        nbrs = (frontier[:, None] + offsets[None, :]).ravel()
        nbrs = np.unique(nbrs[fillable[nbrs]])
        frontier = nbrs
    out = inner.copy()
    return out, filled.reshape(rows + 2, pc)[1:-1, 1:-1].copy()


def fill_height_map(
    hm: HeightMap,
    *,
    max_iterations: int | None = None,
    mask=None,
    method: str = "fast",
) -> HeightMap:
    """A copy of ``hm`` with its holes filled and the ``filled`` layer set.

    The ``variance`` layer (if any) is filled the same way as the heights, so a filled cell
    carries its neighbours' uncertainty; ``count`` stays 0 there and ``min_z`` / ``max_z``
    stay NaN (nothing was measured). A ``filled`` layer already present is kept (OR-ed).

    Parameters
    ----------
    hm : HeightMap
    max_iterations : int, optional
    mask : (rows, cols) bool, optional
        See :func:`fill_holes`.
    method : {"fast", "reference"}
    """
    if method not in ("fast", "reference"):
        raise InputError(f"method: expected 'fast' or 'reference', got {method!r}")
    fill = fill_holes if method == "fast" else fill_holes_reference
    z, filled = fill(hm.z, max_iterations=max_iterations, mask=mask)
    layers = {name: a.copy() for name, a in hm.layers.items()}
    if "variance" in layers:
        var = layers["variance"].astype(np.float64)
        # fill only where z was filled: the variance follows its own cells' heights
        var_mask = filled | ~np.isnan(var)
        v, _ = fill(var, max_iterations=max_iterations, mask=var_mask)
        layers["variance"] = np.where(filled | ~np.isnan(var), v, np.nan).astype(np.float32)
    layers["filled"] = filled | layers.get("filled", np.zeros(hm.shape, bool))
    return HeightMap(z.astype(np.float32), hm.origin_xy, hm.resolution, layers)
