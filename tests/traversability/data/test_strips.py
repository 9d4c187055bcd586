"""Tests of traversability.data.geometry and .strips: geometry, interpolation, unknown cells.

Expected strip coordinates are written out here from the documented geometry (row 0 at
2.143 m behind the start centre, column 0 at 2.0 m to its left, 5 cm cells), not taken from
the module, so that a wrong rotation, mirror or offset in the code fails the tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.errors import InputError
from locmap.heightmap import HeightMap
from traversability.data import geometry as G
from traversability.data import strips as S

HEADINGS = [k * math.pi / 4 for k in range(8)]
RES = 0.05


def _expected_centres(x, y, yaw):
    """World x, y of strip cell centres from the documented geometry, (170, 80) each."""
    i = np.arange(170)[:, None]
    j = np.arange(80)[None, :]
    fwd = -(1.0 + 2.286 / 2) + (i + 0.5) * RES
    left = 2.0 - (j + 0.5) * RES
    X = x + fwd * math.cos(yaw) - left * math.sin(yaw)
    Y = y + fwd * math.sin(yaw) + left * math.cos(yaw)
    return X, Y


def _surface(X, Y):
    # Asymmetric in x and y, so a mirrored or transposed strip is far off.
    return (
        0.25 * np.sin(2 * np.pi * X / 3.1) * np.cos(2 * np.pi * Y / 4.3)
        + 0.04 * X
        - 0.03 * Y
        + 0.1 * np.sin(2 * np.pi * (X + 2 * Y) / 5.0)
    )


@pytest.fixture(scope="module")
def analytic_map():
    # 10 cm source cells: twice as coarse as the strip, so interpolation really works.
    return HeightMap.from_function(_surface, (-12.0, -11.0), (230, 240), 0.1)


def _rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - b) ** 2)))


# ----------------------------------------------------------------------------------------
# Geometry
# ----------------------------------------------------------------------------------------


def test_geometry_constants_match_the_thesis():
    assert G.STRIP_SHAPE == (170, 80)
    assert G.STRIP_LENGTH_M == pytest.approx(8.5)
    assert G.STRIP_ROWS * G.STRIP_RESOLUTION == pytest.approx(G.STRIP_LENGTH_M)
    assert G.BACK_EDGE_M == pytest.approx(-2.143)
    assert G.FRONT_EDGE_M == pytest.approx(6.357)
    # Footprints in fractional strip cells (documented in the module docstring).
    np.testing.assert_allclose(G.START_FOOTPRINT, (20.0, 65.72, 17.902, 62.098), atol=1e-9)
    np.testing.assert_allclose(G.END_FOOTPRINT, (112.28, 158.0, 17.902, 62.098), atol=1e-9)
    row, col = G.strip_cell_of(0.0, 0.0)
    assert row == pytest.approx(42.86) and col == pytest.approx(40.0)


def test_constants_agree_with_the_strip_dataset():
    dataset = pytest.importorskip("traversability.data.dataset")
    normalize = pytest.importorskip("traversability.data.normalize")
    assert dataset.STRIP_SHAPE == G.STRIP_SHAPE
    assert dataset.RESOLUTION == G.STRIP_RESOLUTION
    assert dataset.ROVER_LENGTH_M == G.ROBOT_LENGTH_M
    assert dataset.ROVER_WIDTH_M == G.ROBOT_WIDTH_M
    assert dataset.DRIVE_DISTANCE_M == G.DRIVE_DISTANCE_M
    assert dataset.BACK_MARGIN_M == G.BACK_MARGIN_M
    assert dataset.FRONT_MARGIN_M == G.FRONT_MARGIN_M
    # Its start-height window is centred on the rover's centre at the start.
    rows, cols = normalize.START_WINDOW
    row, col = G.strip_cell_of(0.0, 0.0)
    assert rows.start <= row < rows.stop and cols.start <= col <= cols.stop
    assert abs((rows.start + rows.stop) / 2 - row) <= 0.5
    assert abs((cols.start + cols.stop) / 2 - col) <= 0.5


@pytest.mark.parametrize("yaw", [*HEADINGS, 0.3, -2.0])
def test_cell_centres_and_corners_follow_the_documented_geometry(yaw):
    X, Y = G.strip_cell_centers(1.5, -2.5, yaw)
    eX, eY = _expected_centres(1.5, -2.5, yaw)
    np.testing.assert_allclose(X, eX, atol=1e-12)
    np.testing.assert_allclose(Y, eY, atol=1e-12)
    corners = G.strip_corners(1.5, -2.5, yaw)
    # Corners are half a cell diagonally beyond the extreme cell centres.
    c, s = math.cos(yaw), math.sin(yaw)
    for k, (i, j, di, dj) in enumerate(((0, 0, -1, -1), (0, 79, -1, 1), (169, 79, 1, 1))):
        fwd, left = di * RES / 2, -dj * RES / 2
        expect = (eX[i, j] + fwd * c - left * s, eY[i, j] + fwd * s + left * c)
        np.testing.assert_allclose(corners[k], expect, atol=1e-12)
    # The strip is 8.5 m long and 4.0 m wide whatever the heading.
    assert np.linalg.norm(corners[3] - corners[0]) == pytest.approx(8.5)
    assert np.linalg.norm(corners[1] - corners[0]) == pytest.approx(4.0)


def test_north_strip_is_a_plain_crop():
    rng = np.random.default_rng(3)
    z = rng.normal(size=(400, 300)).astype(np.float32)  # rough: nothing smooth to hide behind
    hm = HeightMap(z, (0.0, 0.0), RES)
    # x - 2.0 + 0.025 = 8.025 is the centre of column 160; y - 2.143 + 0.025 = 5.025 that of
    # row 100: the strip's cell centres coincide with the map's.
    x, y = 10.0, 2.143 + 5.0
    crop = z[100:270, 160:240]
    for method in S.METHODS:
        strip = S.cut_strip(hm, x, y, math.pi / 2, method=method)
        assert strip.dtype == np.float32 and strip.shape == (170, 80)
        np.testing.assert_allclose(strip, crop, atol=2e-6, err_msg=method)


# ----------------------------------------------------------------------------------------
# Accuracy
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("k", range(8))
def test_clough_tocher_matches_an_analytic_surface(analytic_map, k):
    yaw = HEADINGS[k]
    x, y = 0.37, -0.81
    truth = _surface(*_expected_centres(x, y, yaw))
    ct = S.cut_strip(analytic_map, x, y, yaw)
    bl = S.cut_strip(analytic_map, x, y, yaw, method="bilinear")
    assert not np.isnan(ct).any()
    err_ct = _rmse(ct, truth)
    assert err_ct < 0.005
    # A cubic beats a bilinear interpolation on a curved surface; both are far better
    # than the same strip mirrored left-right (what a wrong column order would give).
    assert err_ct < 0.5 * _rmse(bl, truth)
    assert _rmse(ct, truth[:, ::-1]) > 0.05


def test_bilinear_and_clough_tocher_agree_on_smooth_terrain():
    def smooth(X, Y):
        return 0.2 * np.sin(2 * np.pi * X / 6.0) + 0.15 * np.cos(2 * np.pi * Y / 7.0) + 0.02 * X

    hm = HeightMap.from_function(smooth, (-10.0, -10.0), (200, 200), 0.1)
    poses = np.array([[0.2, 0.3, yaw] for yaw in (0.0, math.pi / 4, 2.0)])
    ct = S.cut_strips(hm, poses)
    bl = S.cut_strips(hm, poses, method="bilinear")
    diff = ct.astype(np.float64) - bl
    assert float(np.sqrt(np.mean(diff**2))) < 0.002
    assert float(np.abs(diff).max()) < 0.01


def test_template_reuse_equals_a_fresh_interpolator(analytic_map):
    # The shared triangulation must give what scipy gives on the window's world points.
    from scipy.interpolate import CloughTocher2DInterpolator
    from threadpoolctl import threadpool_limits

    hm = analytic_map
    x, y, yaw = 0.37, -0.81, 0.3
    strip = S.cut_strip(hm, x, y, yaw)
    X, Y = _expected_centres(x, y, yaw)
    v = (Y - hm.origin_xy[1]) / hm.resolution - 0.5
    u = (X - hm.origin_xy[0]) / hm.resolution - 0.5
    r_lo, c_lo, win, _ = S._ct_window(S._Source.whole(hm), np.array([x, y, yaw]))
    # The window covers the strip's cells plus the 5-cell margin on every side.
    assert v.min() - r_lo >= 5 and r_lo + win.shape[0] - 1 - v.max() >= 5
    assert u.min() - c_lo >= 5 and c_lo + win.shape[1] - 1 - u.max() >= 5
    rows = r_lo + np.arange(win.shape[0])
    cols = c_lo + np.arange(win.shape[1])
    wx, wy = hm.cell_to_world(rows[:, None], cols[None, :])
    # The same tie-break as the module: a tiny horizontal shear, applied to nodes and queries,
    # so that every grid square is split along the same diagonal.
    shear = S._SHEAR

    def sheared(px, py):
        return np.column_stack([(px + shear * (py - 3.0)).ravel(), np.ravel(py)])

    with threadpool_limits(limits=1, user_api="blas"):  # scipy's per-triangle LAPACK calls
        fresh = CloughTocher2DInterpolator(sheared(wx, wy), win.ravel())
        np.testing.assert_allclose(strip, fresh(sheared(X, Y)).reshape(X.shape), atol=1e-6)
        # Without the tie-break, Qhull's arbitrary diagonals give another valid interpolant.
        nodes = np.column_stack([wx.ravel(), wy.ravel()])
        other = CloughTocher2DInterpolator(nodes, win.ravel())(X, Y)
    assert np.abs(other - strip).max() < 0.005


def test_windows_cover_the_strip_with_the_margin_and_share_shapes():
    hm = HeightMap(np.zeros((400, 400), np.float32), (-10.0, -10.0), 0.05)
    src = S._Source.whole(hm)
    rng = np.random.default_rng(2)
    shapes = {}
    for k in range(8):
        for dyaw in (0.0, 0.05, -0.17, 0.35):  # on the plan, settled, far off
            for _ in range(3):
                x, y = rng.uniform(-1, 1, 2)
                yaw = k * math.pi / 4 + dyaw
                r_lo, c_lo, win, _ = S._ct_window(src, np.array([x, y, yaw]))
                X, Y = _expected_centres(x, y, yaw)
                v = (Y + 10.0) / 0.05 - 0.5
                u = (X + 10.0) / 0.05 - 0.5
                h, w = win.shape
                assert v.min() - r_lo >= 5 and r_lo + h - 1 - v.max() >= 5
                assert u.min() - c_lo >= 5 and c_lo + w - 1 - u.max() >= 5
                if dyaw == 0.0:  # the tight box: at most two cells of slack per side
                    assert h - np.ptp(v) - 10 <= 4 + 1e-9 and w - np.ptp(u) - 10 <= 4 + 1e-9
                shapes.setdefault((k % 4, dyaw), set()).add(win.shape)
    # One shape per heading class, whatever the position; settled starts share theirs.
    assert all(len(v) == 1 for v in shapes.values())
    assert shapes[(0, 0.05)] == shapes[(0, -0.17)]


@pytest.mark.parametrize("yaw", [*HEADINGS, 0.3])
def test_a_feature_lands_in_the_predicted_cell(yaw):
    # A bump at P; the start is placed so that P is the centre of strip cell (100, 20):
    # 100.5 cells ahead of the back edge and 20.5 cells right of the left edge.
    P = np.array([1.234, -0.567])
    fwd = -2.143 + 100.5 * RES
    left = 2.0 - 20.5 * RES
    x = P[0] - fwd * math.cos(yaw) + left * math.sin(yaw)
    y = P[1] - fwd * math.sin(yaw) - left * math.cos(yaw)

    def bump(X, Y):
        return np.exp(-((X - P[0]) ** 2 + (Y - P[1]) ** 2) / (2 * 0.3**2))

    hm = HeightMap.from_function(bump, (-12.0, -12.0), (240, 240), 0.1)
    ct = S.cut_strip(hm, x, y, yaw)
    assert np.unravel_index(np.argmax(ct), ct.shape) == (100, 20)
    assert float(ct.max()) == pytest.approx(1.0, abs=0.01)
    bl = S.cut_strip(hm, x, y, yaw, method="bilinear").astype(np.float64)
    w = np.where(bl > 0.5, bl, 0.0)
    i, j = np.mgrid[0:170, 0:80]
    assert abs((w * i).sum() / w.sum() - 100) < 0.2
    assert abs((w * j).sum() / w.sum() - 20) < 0.2


# ----------------------------------------------------------------------------------------
# Unknown cells
# ----------------------------------------------------------------------------------------


def _expected_unknown(hm, X, Y, unknown):
    """True where a point's four surrounding cell centres include an unknown or missing one."""
    v = (Y - hm.origin_xy[1]) / hm.resolution - 0.5
    u = (X - hm.origin_xy[0]) / hm.resolution - 0.5
    r, c = np.floor(v).astype(int), np.floor(u).astype(int)
    out = np.zeros(X.shape, bool)
    for dr in (0, 1):
        for dc in (0, 1):
            rr, cc = r + dr, c + dc
            off = (rr < 0) | (rr >= hm.rows) | (cc < 0) | (cc >= hm.cols)
            out |= off
            out[~off] |= unknown[rr[~off], cc[~off]]
    return out


def test_unknown_source_cells_make_dependent_strip_cells_nan(analytic_map):
    z = analytic_map.z.copy()
    unknown = np.zeros(z.shape, bool)
    unknown[115:122, 118:127] = True  # a 0.7 m x 0.9 m hole near the start
    unknown[140, 100] = True  # and a single cell ahead
    z[unknown] = np.nan
    hm = HeightMap(z, analytic_map.origin_xy, analytic_map.resolution)
    poses = np.array([[0.37, -0.81, 1.1], [0.37, -0.81, math.pi / 2]])
    for method in S.METHODS:
        strips, counts = S.cut_strips(hm, poses, method=method, return_counts=True)
        for k, pose in enumerate(poses):
            X, Y = _expected_centres(*pose)
            expect = _expected_unknown(hm, X, Y, unknown)
            assert expect.sum() > 100  # the holes do fall under the strips
            np.testing.assert_array_equal(np.isnan(strips[k]), expect, err_msg=method)
            assert counts[k] == expect.sum()
            # Known cells keep their accuracy, even right next to the hole.
            truth = _surface(X, Y)
            assert _rmse(strips[k][~expect], truth[~expect]) < 0.005
    strip, n = S.cut_strip(hm, *poses[0], return_count=True)
    assert n == G.count_unknown(strip) == np.isnan(strip).sum()


def test_strip_leaving_the_map_is_unknown_outside():
    hm = HeightMap.from_function(_surface, (0.0, 0.0), (100, 120), 0.1)  # 12 m x 10 m
    pose = (10.5, 5.0, 0.2)  # front half beyond the east edge
    X, Y = _expected_centres(*pose)
    expect = _expected_unknown(hm, X, Y, np.zeros(hm.shape, bool))
    assert 0 < expect.sum() < expect.size
    for method in S.METHODS:
        strip, n = S.cut_strip(hm, *pose, method=method, return_count=True)
        np.testing.assert_array_equal(np.isnan(strip), expect, err_msg=method)
        assert n == expect.sum()
    far = S.cut_strip(hm, 100.0, 100.0, 0.0)
    assert np.isnan(far).all()


def test_all_unknown_window_gives_an_all_nan_strip():
    hm = HeightMap(np.full((200, 200), np.nan, np.float32), (-10.0, -10.0), 0.1)
    for method in S.METHODS:
        strip, n = S.cut_strip(hm, 0.0, 0.0, 0.0, method=method, return_count=True)
        assert n == 170 * 80 and np.isnan(strip).all()


# ----------------------------------------------------------------------------------------
# Batches and input checks
# ----------------------------------------------------------------------------------------


def test_batch_equals_single_strips(analytic_map):
    rng = np.random.default_rng(0)
    poses = np.column_stack(
        [rng.uniform(-2, 2, 5), rng.uniform(-2, 2, 5), rng.uniform(-np.pi, np.pi, 5)]
    )
    for method in S.METHODS:
        batch = S.cut_strips(analytic_map, poses, method=method)
        assert batch.shape == (5, 170, 80) and batch.dtype == np.float32
        for k, p in enumerate(poses):
            np.testing.assert_array_equal(batch[k], S.cut_strip(analytic_map, *p, method=method))
    # More strips than one bilinear chunk.
    many = np.repeat(poses, 30, axis=0)
    out = S.cut_strips(analytic_map, many, method="bilinear")
    np.testing.assert_array_equal(out[-1], S.cut_strip(analytic_map, *poses[-1], "bilinear"))
    assert S.cut_strips(analytic_map, np.zeros((0, 3))).shape == (0, 170, 80)


@pytest.mark.slow
def test_worker_processes_give_the_same_strips(analytic_map):
    z = analytic_map.z.copy()
    z[100:110, 50:200] = np.nan
    hm = HeightMap(z, analytic_map.origin_xy, analytic_map.resolution)
    rng = np.random.default_rng(5)
    poses = np.column_stack(
        [rng.uniform(-12, 12, 12), rng.uniform(-11, 12, 12), rng.integers(0, 8, 12) * np.pi / 4]
    )
    poses[0] = (11.0, 11.5, 0.0)  # mostly off the map
    poses[1] = (-30.0, 0.0, 0.0)  # entirely off the map
    poses[2, 2] += 0.1  # a settled heading: a larger window
    poses[3, 2] += 0.38  # far off the plan's headings
    serial = S.cut_strips(hm, poses)
    parallel = S.cut_strips(hm, poses, workers=2)
    np.testing.assert_array_equal(parallel, serial)  # bit for bit, NaN in the same places
    assert np.isnan(serial[1]).all() and 0 < np.isnan(serial[0]).sum() < serial[0].size


def test_template_cache_stays_within_its_budget(analytic_map, monkeypatch):
    poses = np.array([[0.0, 0.0, k * math.pi / 4 + d] for k in range(4) for d in (0.0, 0.1)])
    before = S.cut_strips(analytic_map, poses)
    monkeypatch.setattr(S, "_TEMPLATE_BUDGET_BYTES", 1)
    monkeypatch.setattr(S, "_TEMPLATES", type(S._TEMPLATES)())
    after = S.cut_strips(analytic_map, poses)
    assert len(S._TEMPLATES) == 1  # only the last one is kept
    np.testing.assert_array_equal(after, before)  # a rebuilt template gives the same strips


def test_bad_inputs_are_refused(analytic_map):
    with pytest.raises(InputError, match="method"):
        S.cut_strip(analytic_map, 0, 0, 0, method="cubic")
    with pytest.raises(InputError, match="poses"):
        S.cut_strips(analytic_map, np.zeros((4, 2)))
    with pytest.raises(InputError, match=r"poses\[1\]"):
        S.cut_strips(analytic_map, [[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(InputError, match="HeightMap"):
        S.cut_strip(np.zeros((10, 10)), 0, 0, 0)
    with pytest.raises(InputError, match="workers"):
        S.cut_strips(analytic_map, np.zeros((2, 3)), workers=0)
