"""Tests of locmap.heightmap against hand-computed or analytic truth."""

from __future__ import annotations

import os
import warnings
import zipfile

import matplotlib.image as mpimg
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locmap.errors import DatasetFormatError, InputError
from locmap.heightmap import HeightMap, load_height_map, save_height_map


def plane(a=0.3, b=-0.7, c=2.0):
    return lambda X, Y: a * X + b * Y + c


@pytest.fixture
def layered():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(5, 7)).astype(np.float32)
    z[1, 2] = np.nan
    z[4, 6] = np.nan
    layers = {
        "variance": rng.uniform(0, 0.1, size=(5, 7)).astype(np.float32),
        "count": rng.integers(0, 50, size=(5, 7)).astype(np.int32),
        "filled": rng.random((5, 7)) < 0.3,
        "roughness": rng.normal(size=(5, 7)).astype(np.float32),
    }
    layers["variance"][1, 2] = np.nan
    return HeightMap(z, (-3.25, 10.5), 0.2, layers)


# ------------------------------------------------------------------------------ validation


def test_construction_converts_and_keeps_float32_without_copy():
    z = np.zeros((2, 3), np.float32)
    hm = HeightMap(z, (1, 2), 1)
    assert hm.z is z
    assert hm.origin_xy == (1.0, 2.0) and isinstance(hm.origin_xy[0], float)
    hm64 = HeightMap(np.ones((2, 3)), (0, 0), 0.5, {"count": np.ones((2, 3), np.int64)})
    assert hm64.z.dtype == np.float32
    assert hm64.layers["count"].dtype == np.int32


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"z": np.zeros((2, 2, 2))}, "z"),
        ({"z": np.zeros((0, 3))}, "z"),
        ({"z": np.array([[0.0, np.inf]])}, "z"),
        ({"z": np.array([[0.0, -np.inf]])}, "z"),
        ({"resolution": -0.1}, "resolution"),
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": np.nan}, "resolution"),
        ({"origin_xy": (0.0, np.nan)}, "origin_xy"),
        ({"origin_xy": (0.0, 1.0, 2.0)}, "origin_xy"),
        ({"layers": {"variance": np.zeros((3, 2), np.float32)}}, "variance"),
        ({"layers": {"filled": np.zeros((2, 3))}}, "filled"),
        ({"layers": {"count": np.full((2, 3), 0.5)}}, "count"),
    ],
)
def test_validation_errors_name_the_field(kwargs, field):
    args = {"z": np.zeros((2, 3)), "origin_xy": (0.0, 0.0), "resolution": 0.5} | kwargs
    with pytest.raises(InputError, match=field):
        HeightMap(**args)


def test_nan_in_z_is_allowed():
    hm = HeightMap(np.array([[np.nan, 1.0]]), (0, 0), 1.0)
    assert hm.coverage == 0.5
    np.testing.assert_array_equal(hm.known_mask, [[False, True]])


# ------------------------------------------------------------------------------- geometry


def test_properties_by_hand():
    hm = HeightMap(np.zeros((3, 4)), (10.0, -2.0), 0.5)
    assert hm.shape == (3, 4) and hm.rows == 3 and hm.cols == 4
    assert hm.extent == (10.0, 12.0, -2.0, -0.5)
    assert hm.size_m == (2.0, 1.5)
    X, Y = hm.cell_centers()
    assert X.shape == Y.shape == (3, 4)
    assert X[0, 0] == 10.25 and Y[0, 0] == -1.75
    # Row index grows north, column east.
    assert X[0, 3] == 11.75 and Y[2, 0] == -0.75
    assert hm.cell_to_world(2, 3) == (11.75, -0.75)
    assert hm.world_to_cell(11.9, -0.6) == (2, 3)
    assert hm.world_to_cell(10.0, -2.0) == (0, 0)
    np.testing.assert_array_equal(
        hm.contains([10.0, 12.0, 11.99, 9.99, np.nan], [-2.0, -1.0, -0.51, -1.0, -1.0]),
        [True, False, True, False, False],
    )


def test_world_to_cell_is_vectorised_and_rejects_nan():
    hm = HeightMap(np.zeros((3, 4)), (0.0, 0.0), 1.0)
    r, c = hm.world_to_cell(np.array([[0.5, 3.5]]), np.array([[2.5], [-0.5]]))
    np.testing.assert_array_equal(r, [[2, 2], [-1, -1]])
    np.testing.assert_array_equal(c, [[0, 3], [0, 3]])
    with pytest.raises(InputError):
        hm.world_to_cell(np.nan, 0.0)


@settings(max_examples=60, deadline=None)
@given(
    ox=st.floats(-1e4, 1e4),
    oy=st.floats(-1e4, 1e4),
    res=st.floats(1e-3, 10.0),
    rows=st.integers(1, 300),
    cols=st.integers(1, 300),
    seed=st.integers(0, 2**32 - 1),
)
def test_cell_world_round_trip(ox, oy, res, rows, cols, seed):
    hm = HeightMap(np.zeros((1, 1), np.float32), (ox, oy), res)
    rng = np.random.default_rng(seed)
    r = rng.integers(-rows, 2 * rows, size=50)
    c = rng.integers(-cols, 2 * cols, size=50)
    x, y = hm.cell_to_world(r, c)
    r2, c2 = hm.world_to_cell(x, y)
    np.testing.assert_array_equal(r2, r)
    np.testing.assert_array_equal(c2, c)
    # Any point within a cell (away from its edges by rounding noise) maps to that cell.
    fx, fy = rng.uniform(-0.49, 0.49, size=(2, 50))
    r3, c3 = hm.world_to_cell(x + fx * res, y + fy * res)
    np.testing.assert_array_equal(r3, r)
    np.testing.assert_array_equal(c3, c)


# ------------------------------------------------------------------------------- sampling


def test_bilinear_reproduces_a_plane_at_interior_points():
    a, b, c = 0.3, -0.7, 2.0
    hm = HeightMap.from_function(plane(a, b, c), (-4.0, 7.0), (20, 30), 0.25)
    rng = np.random.default_rng(1)
    x0, x1, y0, y1 = hm.extent
    half = hm.resolution / 2
    x = rng.uniform(x0 + half, x1 - half, 500)
    y = rng.uniform(y0 + half, y1 - half, 500)
    np.testing.assert_allclose(hm.height_at(x, y, "bilinear"), a * x + b * y + c, rtol=1e-5)


def test_height_at_by_hand():
    z = np.array([[0.0, 1.0], [2.0, np.nan]], np.float32)
    hm = HeightMap(z, (0.0, 0.0), 1.0)
    # nearest: the containing cell; NaN outside and where unknown.
    np.testing.assert_array_equal(
        hm.height_at([0.2, 1.7, 0.9, 1.5, 2.0, -0.1], [0.2, 0.3, 1.9, 1.5, 0.5, 0.5]),
        [0.0, 1.0, 2.0, np.nan, np.nan, np.nan],
    )
    # bilinear between the lower two centres; clamped in the outer half cell.
    assert hm.height_at(0.75, 0.5, "bilinear") == pytest.approx(0.25)
    assert hm.height_at(0.1, 0.1, "bilinear") == 0.0
    assert hm.height_at(1.9, 0.2, "bilinear") == 1.0
    assert hm.height_at(0.2, 1.8, "bilinear") == 2.0
    # A point that uses the unknown cell is unknown; one on the row of centres is not.
    assert np.isnan(hm.height_at(1.0, 1.0, "bilinear"))
    assert hm.height_at(0.5, 1.0, "bilinear") == pytest.approx(1.0)
    assert np.isnan(hm.height_at(2.5, 0.5, "bilinear"))
    with pytest.raises(InputError):
        hm.height_at(0.5, 0.5, "cubic")


def test_height_at_single_cell_map():
    hm = HeightMap(np.array([[3.0]]), (0.0, 0.0), 1.0)
    assert hm.height_at(0.9, 0.1, "bilinear") == 3.0
    assert np.isnan(hm.height_at(1.1, 0.1, "bilinear"))


# ------------------------------------------------------------------------------ crop


def test_crop_by_hand(layered):
    # Centres of columns are at -3.25 + (c + 0.5) * 0.2 = -3.15, -2.95, ..., -1.95.
    # Box x in [-3.0, -2.5] holds the centres -2.95, -2.75, -2.55 -> columns 1..3.
    # Centres of rows: 10.6, 10.8, 11.0, 11.2, 11.4; y in [10.8, 11.2] (edges included) -> 1..3.
    out = layered.crop(-3.0, -2.5, 10.8 - 1e-9, 11.2 + 1e-9)
    assert out.shape == (3, 3)
    assert out.origin_xy == pytest.approx((-3.25 + 1 * 0.2, 10.5 + 1 * 0.2), abs=1e-12)
    assert out.resolution == layered.resolution
    np.testing.assert_array_equal(out.z, layered.z[1:4, 1:4])
    for name, a in layered.layers.items():
        np.testing.assert_array_equal(out.layers[name], a[1:4, 1:4])
        assert out.layers[name].dtype == a.dtype
    # The cropped cells sit at the same world places.
    X, Y = out.cell_centers()
    np.testing.assert_array_equal(out.z, layered.height_at(X, Y))
    # Independent of the source.
    out.z[0, 0] = 99
    assert layered.z[1, 1] != 99


def test_crop_errors():
    hm = HeightMap(np.zeros((4, 4)), (0.0, 0.0), 1.0)
    with pytest.raises(InputError):
        hm.crop(0.6, 1.4, 0.0, 4.0)  # no column centre inside
    with pytest.raises(InputError):
        hm.crop(10.0, 12.0, 0.0, 4.0)
    with pytest.raises(InputError):
        hm.crop(3.0, 1.0, 0.0, 4.0)


# ---------------------------------------------------------------------------- resample


def test_resample_mean_coarsening_by_two_by_hand():
    z = np.array(
        [
            [1.0, 2.0, 3.0, np.nan, 5.0],
            [3.0, 4.0, np.nan, np.nan, 7.0],
            [np.nan, np.nan, 0.5, 1.5, np.nan],
            [np.nan, np.nan, 2.5, 3.5, 9.0],
        ],
        np.float32,
    )
    count = np.arange(20, dtype=np.int32).reshape(4, 5)
    filled = np.zeros((4, 5), bool)
    filled[3, 3] = True
    var = np.full((4, 5), 0.5, np.float32)
    var[0, 0] = 1.5
    hm = HeightMap(z, (2.0, -1.0), 0.5, {"count": count, "filled": filled, "variance": var})
    out = hm.resample(1.0, "mean")
    # 5 columns / 2 = 2.5 -> 3 new columns; the last one holds old column 4 only.
    assert out.shape == (2, 3)
    assert out.origin_xy == (2.0, -1.0) and out.resolution == 1.0
    expected = np.array([[2.5, 3.0, 6.0], [np.nan, 2.0, 9.0]], np.float32)
    np.testing.assert_allclose(out.z, expected, equal_nan=True)
    np.testing.assert_array_equal(
        out.layers["count"],
        [[0 + 1 + 5 + 6, 2 + 3 + 7 + 8, 4 + 9], [10 + 11 + 15 + 16, 12 + 13 + 17 + 18, 14 + 19]],
    )
    np.testing.assert_array_equal(
        out.layers["filled"], [[False, False, False], [False, True, False]]
    )
    np.testing.assert_allclose(out.layers["variance"][0, 0], 0.75)
    np.testing.assert_allclose(
        hm.resample(1.0, "max").z, [[4.0, 3.0, 7.0], [np.nan, 3.5, 9.0]], equal_nan=True
    )
    np.testing.assert_allclose(
        hm.resample(1.0, "min").z, [[1.0, 3.0, 5.0], [np.nan, 0.5, 9.0]], equal_nan=True
    )


def test_resample_mean_matches_block_mean_on_random_map():
    rng = np.random.default_rng(3)
    z = rng.normal(size=(12, 9)).astype(np.float32)
    z[rng.random(z.shape) < 0.3] = np.nan
    out = HeightMap(z, (0.0, 0.0), 0.1).resample(0.3, "mean")
    assert out.shape == (4, 3)
    blocks = z.astype(np.float64).reshape(4, 3, 3, 3).swapaxes(1, 2).reshape(4, 3, 9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN blocks: NaN is the truth
        expected = np.nanmean(blocks, axis=2)
    np.testing.assert_allclose(out.z, expected, rtol=1e-6, equal_nan=True)


def test_resample_bilinear_refine_keeps_a_plane():
    a, b, c = 0.3, -0.7, 2.0
    hm = HeightMap.from_function(plane(a, b, c), (1.0, -2.0), (10, 16), 0.4)
    fine = hm.resample(0.1, "bilinear")
    assert fine.shape == (40, 64) and fine.origin_xy == hm.origin_xy
    X, Y = fine.cell_centers()
    x0, x1, y0, y1 = hm.extent
    half = hm.resolution / 2
    interior = (X >= x0 + half) & (X <= x1 - half) & (Y >= y0 + half) & (Y <= y1 - half)
    assert interior.sum() > 0.8 * interior.size
    np.testing.assert_allclose(fine.z[interior], (a * X + b * Y + c)[interior], rtol=1e-5)
    # The outer half cell is clamped, not extrapolated: equal to the edge centres' values.
    np.testing.assert_allclose(fine.z[0, 10:20], fine.z[1, 10:20])


def test_resample_nearest_refine_by_integer_factor_repeats_cells():
    z = np.array([[1.0, np.nan], [3.0, 4.0]], np.float32)
    hm = HeightMap(z, (0.0, 0.0), 1.0, {"count": np.array([[1, 2], [3, 4]], np.int32)})
    for method in ("nearest", "mean"):
        out = hm.resample(0.5, method)
        np.testing.assert_array_equal(out.z, np.kron(z, np.ones((2, 2), np.float32)))
        np.testing.assert_array_equal(
            out.layers["count"], np.kron(hm.layers["count"], np.ones((2, 2), np.int32))
        )


def test_resample_non_integer_ratio_and_errors():
    hm = HeightMap.from_function(plane(), (0.0, 0.0), (10, 10), 0.1)
    out = hm.resample(0.3, "nearest")
    # 1.0 m / 0.3 m = 3.33 -> 3 cells, origin kept; centres sample the old map.
    assert out.shape == (3, 3) and out.origin_xy == (0.0, 0.0)
    X, Y = out.cell_centers()
    np.testing.assert_array_equal(out.z, hm.height_at(X, Y).astype(np.float32))
    coarse = hm.resample(0.45, "mean")
    assert coarse.shape == (2, 2)
    assert np.isfinite(coarse.z).all()
    with pytest.raises(InputError):
        hm.resample(5.0)
    with pytest.raises(InputError):
        hm.resample(0.2, "median")
    with pytest.raises(InputError):
        hm.resample(-1.0)
    same = hm.resample(0.1, "max")
    assert same.equals(hm) and same.z is not hm.z


# ------------------------------------------------------------------------------ misc


def test_copy_equals_allclose_stats(layered):
    dup = layered.copy()
    assert dup.equals(layered) and dup.allclose(layered)
    assert dup.z is not layered.z and dup.layers["count"] is not layered.layers["count"]
    dup.z[0, 0] += 1e-7
    assert not dup.equals(layered) and dup.allclose(layered, atol=1e-5)
    dup.z[0, 0] = np.nan
    assert not dup.allclose(layered, atol=10)
    other = layered.copy()
    other.layers.pop("roughness")
    assert not other.equals(layered)
    s = HeightMap(np.array([[1.0, np.nan], [2.0, 6.0]]), (0, 0), 1).stats()
    assert s["min"] == 1.0 and s["max"] == 6.0 and s["mean"] == 3.0 and s["coverage"] == 0.75
    empty = HeightMap(np.full((2, 2), np.nan), (0, 0), 1).stats()
    assert np.isnan(empty["mean"]) and empty["coverage"] == 0.0


def test_from_function_broadcasts_scalars_and_checks_shape():
    hm = HeightMap.from_function(lambda X, Y: 2.5, (0, 0), (2, 3), 1.0)
    np.testing.assert_array_equal(hm.z, np.full((2, 3), 2.5, np.float32))
    with pytest.raises(InputError):
        HeightMap.from_function(lambda X, Y: np.zeros(5), (0, 0), (2, 3), 1.0)
    with pytest.raises(InputError):
        HeightMap.from_function(lambda X, Y: X, (0, 0), (0, 3), 1.0)


# ------------------------------------------------------------------------------- files


def test_save_load_round_trip_bitwise(tmp_path, layered):
    path = tmp_path / "map.npz"
    layered.save(path)
    back = HeightMap.load(path)
    assert back.equals(layered)
    assert back.z.tobytes() == layered.z.tobytes()
    for name, a in layered.layers.items():
        assert back.layers[name].tobytes() == a.tobytes()
    with np.load(path, allow_pickle=False) as f:
        assert f["origin_xy"].dtype == np.float64 and f["origin_xy"].shape == (2,)
        assert f["resolution"].shape == () and f["format_version"] == 1
        assert f["format_version"].dtype == np.int64
        assert sorted(k for k in f.files if k.startswith("layer__")) == [
            "layer__count",
            "layer__filled",
            "layer__roughness",
            "layer__variance",
        ]
    # Module-level aliases; the path is used exactly as given.
    save_height_map(layered, tmp_path / "plain")
    assert load_height_map(tmp_path / "plain").equals(layered)
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def _write_npz(path, **arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _good_arrays():
    return {
        "z": np.zeros((2, 3), np.float32),
        "origin_xy": np.zeros(2),
        "resolution": np.float64(0.5),
        "format_version": np.int64(1),
    }


def test_load_truncated_file(tmp_path, layered):
    path = tmp_path / "truncated_map.npz"
    layered.save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetFormatError, match="truncated_map.npz") as info:
        HeightMap.load(path)
    assert info.value.path == str(path)


def test_load_garbage_and_empty_file(tmp_path):
    for name, data in (("garbage.npz", b"this is not a zip file at all" * 10), ("empty.npz", b"")):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(DatasetFormatError, match=name):
            HeightMap.load(path)


def test_load_bare_npy_and_missing_file(tmp_path):
    path = tmp_path / "bare.npy"
    np.save(path, np.zeros((2, 2)))
    with pytest.raises(DatasetFormatError, match="bare.npy"):
        HeightMap.load(path)
    with pytest.raises(DatasetFormatError, match="no such file"):
        HeightMap.load(tmp_path / "nope.npz")


@pytest.mark.parametrize(
    "change, field",
    [
        ({"z": None}, "z"),
        ({"format_version": None}, "format_version"),
        ({"origin_xy": None}, "origin_xy"),
        ({"format_version": np.int64(2)}, "format_version"),
        ({"z": np.zeros((2, 3), np.float64)}, "z"),
        ({"z": np.zeros((2, 3, 1), np.float32)}, "z"),
        ({"z": np.full((2, 3), np.inf, np.float32)}, "z"),
        ({"origin_xy": np.zeros(3)}, "origin_xy"),
        ({"resolution": np.float64(-1.0)}, "resolution"),
        ({"layer__count": np.zeros((2, 3), np.float32)}, "layer__count"),
        ({"layer__variance": np.zeros((3, 3), np.float32)}, "layer__variance"),
    ],
)
def test_load_bad_fields(tmp_path, change, field):
    arrays = _good_arrays() | change
    arrays = {k: v for k, v in arrays.items() if v is not None}
    path = tmp_path / "bad_field.npz"
    _write_npz(path, **arrays)
    with pytest.raises(DatasetFormatError, match="bad_field.npz") as info:
        HeightMap.load(path)
    assert info.value.field == field
    assert field in str(info.value)


def test_load_corrupt_member(tmp_path, layered):
    path = tmp_path / "corrupt.npz"
    layered.save(path)
    # Flip bytes inside the stored z array so that the CRC check fails on reading it.
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("z.npy")
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200
    data[start : start + 8] = b"\xff" * 8
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetFormatError, match="corrupt.npz") as err:
        HeightMap.load(path)
    assert err.value.field == "z"


def test_failed_save_keeps_the_old_file(tmp_path, layered, monkeypatch):
    path = tmp_path / "keep.npz"
    layered.save(path)
    before = path.read_bytes()

    def broken_savez(f, **arrays):
        f.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(RuntimeError, match="disk full"):
        HeightMap(np.ones((3, 3)), (0, 0), 1.0).save(path)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["keep.npz"]
    monkeypatch.undo()
    assert HeightMap.load(path).equals(layered)


# ------------------------------------------------------------------------------ images


def test_to_image_gray_by_hand():
    z = np.array([[0.0, 1.0, np.nan], [2.0, 4.0, 3.0]], np.float32)
    img = HeightMap(z, (0, 0), 1.0).to_image()
    assert img.dtype == np.uint8 and img.shape == (2, 3)
    # Image row 0 is the north edge (map row 1); 0..4 m -> 1..255; unknown -> 0.
    np.testing.assert_array_equal(img, [[128, 255, 192], [1, 65, 0]])
    clipped = HeightMap(z, (0, 0), 1.0).to_image(vmin=1.0, vmax=3.0)
    np.testing.assert_array_equal(clipped, [[128, 255, 255], [1, 1, 0]])
    flat = HeightMap(np.ones((2, 2)), (0, 0), 1.0).to_image()
    np.testing.assert_array_equal(flat, np.ones((2, 2)))
    with pytest.raises(InputError):
        HeightMap(z, (0, 0), 1.0).to_image(vmin=3.0, vmax=1.0)


def test_to_image_color():
    z = np.array([[0.0, np.nan], [1.0, 2.0]], np.float32)
    img = HeightMap(z, (0, 0), 1.0).to_image("color", cmap="viridis")
    assert img.dtype == np.uint8 and img.shape == (2, 2, 3)
    np.testing.assert_array_equal(img[1, 1], [0, 0, 0])  # unknown cell (map row 0, col 1)
    assert img[1, 0].tolist() != img[0, 1].tolist()  # 0 m and 2 m differ


def test_save_png_gray_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    z = rng.uniform(-2.0, 3.0, size=(7, 11)).astype(np.float32)
    z[0, :4] = np.nan  # southern edge, left part unknown
    z[6, 10] = 10.0  # north-east corner is the highest point
    hm = HeightMap(z, (0, 0), 0.1)
    path = tmp_path / "map.png"
    hm.save_png(path)
    back = mpimg.imread(path)
    assert back.shape == (7, 11)
    values = np.rint(back * 255).astype(np.uint8)
    np.testing.assert_array_equal(values, hm.to_image())
    assert values[0, 10] == 255  # north-most row is the first image row
    np.testing.assert_array_equal(values[6, :4], 0)
    assert (values[values != 0] >= 1).all()


def test_save_png_color_is_a_png(tmp_path):
    hm = HeightMap.from_function(lambda X, Y: np.sin(X) + Y, (0, 0), (20, 40), 0.1)
    hm.z[3:6, 3:6] = np.nan
    path = tmp_path / "map_color.png"
    hm.save_png(path, mode="color", title="test map")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4) and min(img.shape[:2]) > 50
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    with pytest.raises(InputError):
        hm.save_png(tmp_path / "x.png", mode="sepia")


def test_images_are_drawn_by_locmap_plots(tmp_path):
    from locmap.plots import height_map_image, save_height_map_png

    hm = HeightMap.from_function(lambda X, Y: X - Y, (0, 0), (6, 9), 0.5)
    hm.z[1, 2] = np.nan
    for mode in ("gray", "color"):
        np.testing.assert_array_equal(height_map_image(hm, mode), hm.to_image(mode))
        save_height_map_png(hm, tmp_path / f"plots-{mode}.png", mode, title="t")
        hm.save_png(tmp_path / f"method-{mode}.png", mode, title="t")
        a = (tmp_path / f"plots-{mode}.png").read_bytes()
        assert a == (tmp_path / f"method-{mode}.png").read_bytes()
