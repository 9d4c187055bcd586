"""Map error against a truth height map: RMSE, bias, 95th percentile, coverage.

The estimate's cells are compared with the truth sampled at their centres (bilinearly when
the two grids differ, directly when they are the same grid), over the cells both know.
Coverage is the fraction of cells (of the region compared: the truth's known cells, inside
the mask) that were *measured*, i.e. known before hole filling.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from locmap.errors import InputError
from locmap.heightmap import HeightMap

__all__ = ["MapError", "map_error", "truth_on_grid"]


@dataclass(frozen=True)
class MapError:
    """Height error of a map against the truth (metres).

    Attributes
    ----------
    rmse, bias, p95_abs, max_abs : float
        Over the compared cells; ``bias`` is the mean of estimate - truth. NaN when no cell
        is compared.
    n_cells : int
        Cells compared (known in both, inside the mask).
    coverage : float
        Measured (known and not filled) cells / cells of the region, in [0, 1].
    coverage_filled : float
        The same, counting filled cells as known.
    n_region : int
        Cells in the region (inside the mask, truth known).
    """

    rmse: float
    bias: float
    p95_abs: float
    max_abs: float
    n_cells: int
    coverage: float
    coverage_filled: float
    n_region: int

    def as_dict(self) -> dict:
        """The fields as a plain dict (for tables and JSON)."""
        return asdict(self)


def truth_on_grid(estimate: HeightMap, truth: HeightMap) -> np.ndarray:
    """The truth's heights at the estimate's cell centres, (rows, cols) float64."""
    same = (
        truth.shape == estimate.shape
        and np.allclose(truth.origin_xy, estimate.origin_xy, rtol=0, atol=1e-9)
        and abs(truth.resolution - estimate.resolution) <= 1e-12
    )
    if same:
        return truth.z.astype(np.float64)
    X, Y = estimate.cell_centers()
    return np.asarray(truth.height_at(X, Y, method="bilinear"), dtype=np.float64)


def map_error(
    estimate: HeightMap,
    truth: HeightMap,
    mask=None,
    *,
    include_filled: bool = True,
) -> MapError:
    """Height error of ``estimate`` against ``truth``.

    Parameters
    ----------
    estimate, truth : HeightMap
        Any grids; the truth is sampled at the estimate's cell centres.
    mask : (rows, cols) bool, optional
        On the estimate's grid: only these cells count (e.g. a strip, or the cells the
        rover's camera could see). Default: every cell.
    include_filled : bool
        Compare filled cells too (they are part of the map a consumer gets); False scores
        measured cells only.

    Returns
    -------
    MapError
    """
    if not isinstance(estimate, HeightMap) or not isinstance(truth, HeightMap):
        raise InputError("map_error: estimate and truth must be HeightMaps")
    if mask is None:
        mask = np.ones(estimate.shape, bool)
    else:
        mask = np.asarray(mask)
        if mask.shape != estimate.shape or mask.dtype != bool:
            raise InputError(
                f"mask: expected a bool array of the estimate's shape {estimate.shape}, "
                f"got {mask.dtype} {mask.shape}"
            )
    t = truth_on_grid(estimate, truth)
    e = estimate.z.astype(np.float64)
    filled = estimate.layers.get("filled", np.zeros(estimate.shape, bool))
    region = mask & ~np.isnan(t)
    known = ~np.isnan(e)
    measured = known & ~filled
    n_region = int(np.count_nonzero(region))
    coverage = float(np.count_nonzero(measured & region)) / n_region if n_region else 0.0
    coverage_filled = float(np.count_nonzero(known & region)) / n_region if n_region else 0.0
    use = region & (known if include_filled else measured)
    d = e[use] - t[use]
    if d.size == 0:
        nan = float("nan")
        return MapError(nan, nan, nan, nan, 0, coverage, coverage_filled, n_region)
    a = np.abs(d)
    return MapError(
        rmse=float(np.sqrt(np.mean(d * d))),
        bias=float(d.mean()),
        p95_abs=float(np.percentile(a, 95)),
        max_abs=float(a.max()),
        n_cells=int(d.size),
        coverage=coverage,
        coverage_filled=coverage_filled,
        n_region=n_region,
    )
