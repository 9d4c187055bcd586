"""Map error against the truth: closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.errors import InputError
from locmap.heightmap import HeightMap
from mapping.metrics import map_error


def _plane(x, y):
    return 0.2 * x - 0.1 * y + 1.0


def test_a_constant_offset_gives_rmse_bias_and_p95_equal_to_it():
    truth = HeightMap.from_function(_plane, (0.0, 0.0), (20, 30), 0.1)
    est = HeightMap(truth.z + np.float32(0.05), truth.origin_xy, truth.resolution)
    e = map_error(est, truth)
    assert e.rmse == pytest.approx(0.05, abs=1e-6)
    assert e.bias == pytest.approx(0.05, abs=1e-6)
    assert e.p95_abs == pytest.approx(0.05, abs=1e-6)
    assert e.n_cells == 600 and e.coverage == 1.0


def test_unknown_filled_and_masked_cells():
    truth = HeightMap.from_function(_plane, (0.0, 0.0), (10, 10), 0.1)
    z = truth.z.copy()
    z[:5] += 0.1  # the south half is off by 0.1
    z[9, :] = np.nan  # the north row is unknown
    filled = np.zeros((10, 10), bool)
    filled[8, :] = True
    est = HeightMap(z, truth.origin_xy, 0.1, {"filled": filled})
    e = map_error(est, truth)
    assert e.n_region == 100 and e.n_cells == 90
    assert e.coverage == pytest.approx(0.8) and e.coverage_filled == pytest.approx(0.9)
    assert e.rmse == pytest.approx(np.sqrt(50 * 0.01 / 90), rel=1e-4)
    measured = map_error(est, truth, include_filled=False)
    assert measured.n_cells == 80
    north = np.zeros((10, 10), bool)
    north[5:] = True
    m = map_error(est, truth, north)
    assert m.rmse == pytest.approx(0.0, abs=1e-6) and m.n_cells == 40 and m.n_region == 50
    with pytest.raises(InputError, match="mask"):
        map_error(est, truth, np.ones((3, 3), bool))


def test_a_finer_truth_grid_is_sampled_at_the_estimate_cell_centres():
    truth = HeightMap.from_function(_plane, (0.0, 0.0), (100, 100), 0.03)
    est = HeightMap.from_function(_plane, (0.3, 0.3), (20, 20), 0.1)
    e = map_error(est, truth)
    assert e.n_cells == 400 and e.rmse < 1e-6  # bilinear is exact on a plane
    nothing = map_error(HeightMap(np.full((2, 2), np.nan), (50.0, 50.0), 1.0), truth)
    assert np.isnan(nothing.rmse) and nothing.n_region == 0
