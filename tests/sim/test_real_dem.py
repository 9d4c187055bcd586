"""A real DEM through the importer: the shipped SRTM crop in ``data/dem/`` (see its README).

The truth every test checks against is read here, independently of the importer, from the
ESRI ASCII text the shipped PNG was made from (``srtm_front_range.asc``: first data line =
north edge), with the scale the world file states: one SRTM cell -> 0.5 m, height
``(h - 2400 m) / 160``. A few cells are also written out as literals from the source text.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from locmap.cli import main
from locmap.heightmap import HeightMap
from locmap.sim.cli import world_truth_map
from locmap.sim.dem import load_dem
from locmap.sim.registry import load_world_spec, world_spec
from locmap.sim.terrain import get_terrain
from traversability.data.geometry import DRIVE_DISTANCE_M
from traversability.data.plan import TrialSpec
from traversability.data.trials import DROP_HEIGHTS_M, TrialParams, run_trial

DEM_DIR = Path(__file__).resolve().parents[2] / "data" / "dem"
WORLD = DEM_DIR / "srtm_front_range.toml"
SOURCE = DEM_DIR / "srtm_front_range.asc"
RES = 0.5  # m per SRTM cell in the world
N = 64  # cells per side


def _metres(h):
    """World height of an SRTM elevation (metres above the geoid), as the world file scales it."""
    return (np.asarray(h, dtype=float) - 2400.0) / 160.0


@pytest.fixture(scope="module")
def source() -> np.ndarray:
    """The source grid as written in the text: row 0 = the north edge, SRTM metres."""
    lines = SOURCE.read_text(encoding="ascii").splitlines()
    header = {k.lower(): float(v) for k, v in (ln.split() for ln in lines[:6])}
    assert (header["ncols"], header["nrows"]) == (N, N)
    grid = np.array([[int(v) for v in ln.split()] for ln in lines[6:] if ln.strip()])
    assert grid.shape == (N, N)
    assert not np.any(grid == header["nodata_value"])
    return grid


@pytest.fixture(scope="module")
def spec():
    return load_world_spec(WORLD)


def test_world_file_names_the_shipped_png(spec):
    assert spec.id == "srtm-front-range-v0" and spec.kind == "dem"
    # the relative dem.path is resolved against the TOML's folder, not the working directory
    assert Path(spec.dem.path) == DEM_DIR / "srtm_front_range.png"
    assert Path(spec.dem.path).is_file()
    assert (spec.dem.resolution_m, spec.dem.height_scale_m, spec.dem.height_offset_m) == (
        0.5,
        0.00625,
        -15.0,
    )
    # the physics comes from base = "mars-v2"
    mars = world_spec("mars-v2")
    assert (spec.gravity_m_s2, spec.physics_hz, spec.settle_wait_s, spec.rover) == (
        mars.gravity_m_s2,
        mars.physics_hz,
        mars.settle_wait_s,
        mars.rover,
    )
    assert world_spec(str(WORLD)) == spec  # the CLI's way in
    for name in ("srtm_front_range.png", "srtm_front_range.asc", "srtm_front_range.toml"):
        assert (DEM_DIR / name).stat().st_size < 200_000, name


def test_imported_grid_is_the_source_text(spec, source):
    z, res = load_dem(
        spec.dem.path,
        resolution_m=spec.dem.resolution_m,
        height_scale_m=spec.dem.height_scale_m,
        height_offset_m=spec.dem.height_offset_m,
    )
    assert res == RES and z.shape == (N, N)
    # every cell, with row 0 = south: the text's last line
    np.testing.assert_allclose(z, _metres(source[::-1]), rtol=0, atol=1e-9)
    # corners and the summit, as literals from the text (line, value) -> grid row = 63 - line
    assert z[0, 0] == pytest.approx(_metres(3024))  # SW: last line, first value
    assert z[0, N - 1] == pytest.approx(_metres(2707))  # SE
    assert z[N - 1, 0] == pytest.approx(_metres(2569))  # NW: first line, first value
    assert z[N - 1, N - 1] == pytest.approx(_metres(2577))  # NE
    assert z.max() == pytest.approx(_metres(3210)) == pytest.approx(5.0625)
    assert np.argwhere(z == z.max()).tolist() == [[1, 35]]  # line 63 of 64, value 36
    assert z.min() == pytest.approx(_metres(2426))


def test_terrain_extent_and_heights_at_cell_centres(spec, source):
    terrain = get_terrain(spec)
    assert terrain.size_m == (N * RES, N * RES) == tuple(spec.size_m)
    assert terrain.origin_xy == (-16.0, -16.0)
    assert terrain.extent == (-16.0, 16.0, -16.0, 16.0)
    # the height function passes through the DEM's cell centres (bilinear): the summit at
    # grid (1, 35) is x = -16 + 35.5 * 0.5, y = -16 + 1.5 * 0.5
    cells = [(1, 35), (0, 0), (N - 1, 0), (N - 1, N - 1), (40, 17)]
    x = np.array([-16.0 + (c + 0.5) * RES for _, c in cells])
    y = np.array([-16.0 + (r + 0.5) * RES for r, _ in cells])
    want = [_metres(source[N - 1 - r, c]) for r, c in cells]
    np.testing.assert_allclose(terrain.height(x, y), want, rtol=0, atol=1e-9)
    assert terrain.height(1.75, -15.25) == pytest.approx(5.0625)
    # halfway between two cells east-west: their mean (no overshoot, no smoothing)
    r, c = 20, 10
    mid = terrain.height(-16.0 + (c + 1.0) * RES, -16.0 + (r + 0.5) * RES)
    assert mid == pytest.approx(_metres(source[N - 1 - r, c : c + 2]).mean())
    # the truth map: the whole world at 3 cm, everything known, within the DEM's range
    hm = terrain.truth()
    assert hm.resolution == spec.truth_resolution_m == 0.03
    assert hm.origin_xy == (-16.0, -16.0)
    assert hm.shape == (round(32 / 0.03), round(32 / 0.03))
    assert np.isfinite(hm.z).all()
    lo, hi = _metres(source.min()), _metres(source.max())
    assert lo - 1e-6 <= hm.z.min() and hm.z.max() <= hi + 1e-6
    assert hm.z.max() > hi - 0.05  # the summit shows (a 0.03 m cell lies near its centre)
    # north is up: the truth's top rows are the text's first line (the north edge is the low side)
    assert hm.z[-1, :5].mean() == pytest.approx(_metres(source[0, 0]), abs=0.05)
    assert hm.z[0, :5].mean() == pytest.approx(_metres(source[-1, 0]), abs=0.05)


def test_cli_truth_writes_the_map(tmp_path, spec, capsys):
    out = tmp_path / "truth.npz"
    assert main(["truth", "--world", str(WORLD), "--out", str(out)]) == 0
    assert out.is_file()
    assert "srtm-front-range-v0: truth 1067 x 1067 cells of 0.03 m" in capsys.readouterr().out
    back = HeightMap.load(out)
    want = world_truth_map(spec)
    assert back.origin_xy == want.origin_xy and back.resolution == want.resolution
    np.testing.assert_array_equal(back.z, want.z)


def test_a_physics_trial_on_the_gentlest_start(spec, source):
    # Trial 351 of the world's plan (cell (5, 3), heading 7 of 8: south-east): the strip with
    # the gentlest ground of the plan. From the source text, the slope of the DEM surface
    # along the drive (the start to 5 m ahead) stays under 12 degrees.
    start = TrialSpec(trial_id=351, cell=(5, 3), heading_index=7, x=-2.0, y=6.0, yaw=-math.pi / 4)
    z = _metres(source[::-1])
    gy, gx = np.gradient(z, RES)
    for d in np.linspace(0.0, 5.0, 11):
        px, py = start.x + d * math.cos(start.yaw), start.y + d * math.sin(start.yaw)
        r, c = int((py + 16.0) / RES), int((px + 16.0) / RES)
        assert math.degrees(math.atan(math.hypot(gx[r, c], gy[r, c]))) < 12.0, (d, r, c)

    params = TrialParams()
    result = run_trial(spec, start, params)
    # it settled where planned (procedure: within 1 m and 10 degrees; here much closer) ...
    assert result.drop_height_m in DROP_HEIGHTS_M
    assert math.hypot(result.start_pose[0] - start.x, result.start_pose[1] - start.y) < 0.3
    assert abs(result.start_pose[2] - start.yaw) < math.radians(params.max_start_yaw_deg)
    # ... and drove its 4.614 m down the gentle slope
    assert result.success and result.fail_type == "none"
    heading = np.array([math.cos(result.start_pose[2]), math.sin(result.start_pose[2])])
    assert (result.end_pose[:2] - result.start_pose[:2]) @ heading >= DRIVE_DISTANCE_M - 1e-6
    assert DRIVE_DISTANCE_M / params.speed_m_s < result.time_s < params.time_limit_s
    assert np.allclose(result.odometry[0, 1:], result.start_pose)
