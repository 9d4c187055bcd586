"""Terrain: determinism, exact windows, crater and rock statistics, relief, DEM import."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.errors import ConfigError, DatasetFormatError, UnknownNameError
from locmap.sim.dem import load_dem, read_stl
from locmap.sim.registry import (
    DemSpec,
    WorldSpec,
    available_worlds,
    spec_replace,
    world_spec,
    world_summary,
)
from locmap.sim.relief import crater_profile
from locmap.sim.terrain import Terrain, get_terrain


def test_registered_worlds():
    ids = available_worlds()
    for wid in ("lunar-v0", "mars-v0", "lunar-small-v0", "tiny-v0"):
        assert wid in ids
    assert world_spec("lunar-v0").size_m == (145.5, 126.0)
    assert world_spec("lunar-v0").seed == 1
    assert world_spec("mars-v0").size_m == (208.2, 188.6)
    for wid in ids:
        s = world_spec(wid)
        assert s.gravity_m_s2 == 1.62 and s.friction == 1.0
        assert world_summary(s)["features"]
    with pytest.raises(UnknownNameError, match="tiny-v0"):
        world_spec("tiny-v9")


def test_same_seed_same_terrain_other_seed_other_terrain():
    a = Terrain("tiny-v0")
    b = Terrain("tiny-v0")
    assert a.truth().equals(b.truth())
    assert np.array_equal(a.rocks.x, b.rocks.x) and np.array_equal(a.anchors, b.anchors)
    c = Terrain(spec_replace(world_spec("tiny-v0"), seed=2))
    assert not np.allclose(a.truth().z, c.truth().z)


@pytest.mark.parametrize("res", [0.03, 0.07])
def test_window_equals_crop_bit_for_bit(res):
    t = get_terrain("tiny-v0")
    full = t.grid(res)
    rng = np.random.default_rng(1)
    for _ in range(3):
        x0, y0 = rng.uniform(-6, 3, 2)
        region = (x0, x0 + rng.uniform(0.5, 3), y0, y0 + rng.uniform(0.5, 3))
        assert t.grid(res, region).equals(full.crop(*region))


def test_point_evaluation_matches_the_grid():
    t = get_terrain("tiny-v0")
    g = t.truth()
    X, Y = g.cell_centers()
    idx = np.random.default_rng(0).integers(0, g.z.size, 500)
    z = t.height(X.ravel()[idx], Y.ravel()[idx])
    assert np.allclose(z, g.z.ravel()[idx], atol=1e-5)


def test_crater_depth_ratios_in_the_configured_range():
    spec = spec_replace(
        world_spec("tiny-v0"),
        id="tiny-craters-only",
        **{"fractal.weight": 0.0, "rocks.enabled": False},
    )
    t = Terrain(spec)
    c = t.craters
    cs = spec.craters
    assert len(c) >= 5
    assert np.all((c.depth_ratio >= cs.depth_ratio_min) & (c.depth_ratio <= cs.depth_ratio_max))
    # deeper with size (rank correlation; the jitter is 0.01)
    ranks = np.argsort(np.argsort(c.diameter)), np.argsort(np.argsort(c.depth_ratio))
    assert np.corrcoef(*ranks)[0, 1] > 0.8
    measured = 0
    for k in range(len(c)):
        others = np.hypot(c.x - c.x[k], c.y - c.y[k]) < c.diameter + c.diameter[k]
        others[k] = False
        if others.any() or not t.contains(c.x[k], c.y[k], margin=c.diameter[k]):
            continue
        D = c.diameter[k]
        g = t.grid(0.004, (c.x[k] - 0.6 * D, c.x[k] + 0.6 * D, c.y[k] - 0.6 * D, c.y[k] + 0.6 * D))
        X, Y = g.cell_centers()
        r = np.hypot(X - c.x[k], Y - c.y[k])
        depth = g.z[r <= 0.55 * D].max() - g.z[r <= 0.1 * D].min()
        assert depth / D == pytest.approx(c.depth_ratio[k], abs=0.004)
        # the rim stands above the surroundings
        assert g.z[np.abs(r - 0.5 * D) < 0.01].max() > spec.z_range_m[0] + 0.1 * depth
        measured += 1
    assert measured >= 3


def test_crater_profile_shape():
    D, q = 2.0, 0.15
    r = np.array([0.0, 1.0, 2.0, 3.0])
    z = crater_profile(r, D, q, rim_fraction=0.25)
    assert z[0] == pytest.approx(0.25 * q * D - q * D)  # floor
    assert z[1] == pytest.approx(0.25 * q * D)  # rim crest
    assert z[2] == pytest.approx(0.0) and z[3] == 0.0


def test_crater_and_rock_counts_follow_the_power_laws():
    t = get_terrain("lunar-v0")
    area_km2 = 145.5 * 126.0 / 1e6
    cs = t.spec.craters
    for d in (1.0, 2.0, 4.0):
        expect = area_km2 * cs.density_per_km2 * (d**-cs.exponent - cs.max_diameter_m**-cs.exponent)
        n = int((t.craters.diameter >= d).sum())
        assert abs(n - expect) < 4.0 * math.sqrt(expect) + 1
    rs = t.spec.rocks
    for d in (0.05, 0.1, 0.2, 0.5):
        expect = (
            145.5
            * 126.0
            * rs.density_coefficient
            * (d**-rs.exponent - rs.max_diameter_m**-rs.exponent)
        )
        n = int((t.rocks.diameter >= d).sum())
        assert abs(n - expect) < 4.0 * math.sqrt(expect) + 1
    ratio = np.median(t.rocks.height / t.rocks.diameter)
    assert 0.55 < ratio < 0.65
    # the landmarks are the rocks of the landmark size
    assert t.landmarks.shape[0] == int(
        (t.rocks.diameter >= t.spec.landmarks.min_rock_diameter_m).sum()
    )


def test_landmarks_stand_where_the_sensor_sees_them():
    # rocks: x, y of the centre (bit for bit), z of the top, which the truth surface reaches
    t = get_terrain("tiny-v0")
    assert t.landmark_kind == "rocks" and t.landmarks.shape[1] == 3
    keep = t.rocks.diameter >= t.spec.landmarks.min_rock_diameter_m
    assert np.array_equal(t.landmarks[:, 0], t.rocks.x[keep])
    assert np.array_equal(t.landmarks[:, 1], t.rocks.y[keep])
    top = t.rocks.z_center[keep] + t.rocks.semi_z[keep]
    assert np.array_equal(t.landmarks[:, 2], top)
    ground = t.ground(t.landmarks[:, 0], t.landmarks[:, 1])
    np.testing.assert_allclose(t.landmarks[:, 2] - ground, t.rocks.height[keep], atol=1e-12)
    assert np.all(t.height(t.landmarks[:, 0], t.landmarks[:, 1]) >= t.landmarks[:, 2])
    # beacons: a mast on the ground, x, y those of the beacon grid the world seed fixes
    from locmap.sim.relief import _TAG_BEACONS, _jittered_grid, world_rng
    from locmap.sim.terrain import BEACON_MAST_HEIGHT_M

    for wid, n in (("flat-v0", 12), ("mars-v0", None)):
        b = get_terrain(wid)
        assert b.landmark_kind == "beacons" and b.landmarks.shape[1] == 3
        n = b.landmarks.shape[0] if n is None else n
        xy = _jittered_grid(world_rng(b.spec.seed, _TAG_BEACONS), n, b.origin_xy, b.size_m)
        assert np.array_equal(b.landmarks[:, :2], xy)
        z = b.height(xy[:, 0], xy[:, 1]) + BEACON_MAST_HEIGHT_M
        assert np.array_equal(b.landmarks[:, 2], z)
    assert np.all(get_terrain("flat-v0").landmarks[:, 2] == BEACON_MAST_HEIGHT_M)


def test_relief_of_the_thesis_worlds():
    lo, hi = get_terrain("lunar-v0").z_bounds()
    assert -3.7 < lo < -2.9 and 5.8 < hi < 6.8
    t = get_terrain("mars-v0")
    lo, hi = t.z_bounds()
    assert 5.4 < lo < 5.8 and 25.8 < hi < 26.3
    assert len(t.rocks) == 0 and len(t.craters) == 0
    assert t.landmark_kind == "beacons" and t.landmarks.shape[0] > 20


def test_truth_includes_rocks_ground_does_not():
    t = get_terrain("tiny-v0")
    big = np.argmax(t.rocks.diameter)
    x, y = t.rocks.x[big], t.rocks.y[big]
    assert t.height(x, y) - t.ground(x, y) == pytest.approx(t.rocks.height[big], abs=1e-9)
    g = t.grid(0.03, (x - 0.1, x + 0.1, y - 0.1, y + 0.1), rocks=False)
    assert np.all(g.z < t.height(x, y))


# --------------------------------------------------------------------------------- DEM


def _plane(x, y):
    return 1.0 + 0.1 * x - 0.2 * y


def _grid_mesh(n=21, size=4.0, f=None):
    f = f or (lambda x, y: 0.3 * (x**2 + y**2) / size)
    xs = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(xs, xs)
    V = np.stack([X, Y, f(X, Y)], -1)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = V[i, j], V[i, j + 1], V[i + 1, j], V[i + 1, j + 1]
            tris += [(a, b, d), (a, d, c)]
    return np.array(tris), f


def _write_binary_stl(path, tris):
    rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    a = np.zeros(len(tris), rec)
    a["v"] = tris
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + np.uint32(len(tris)).tobytes() + a.tobytes())


def _write_ascii_stl(path, tris):
    lines = ["solid test"]
    for t in tris:
        lines += ["facet normal 0 0 1", "outer loop"]
        lines += [f"vertex {v[0]!r} {v[1]!r} {v[2]!r}" for v in t.tolist()]
        lines += ["endloop", "endfacet"]
    lines.append("endsolid test")
    path.write_text("\n".join(lines) + "\n")


def test_npy_dem_world(tmp_path):
    res = 0.1
    n_r, n_c = 40, 60
    xc = (np.arange(n_c) + 0.5) * res - n_c * res / 2
    yc = (np.arange(n_r) + 0.5) * res - n_r * res / 2
    X, Y = np.meshgrid(xc, yc)
    np.save(tmp_path / "dem.npy", _plane(X, Y))
    spec = WorldSpec(
        id="dem-npy", kind="dem", dem=DemSpec(path=str(tmp_path / "dem.npy"), resolution_m=res)
    )
    t = Terrain(spec)
    assert t.size_m == pytest.approx((6.0, 4.0))
    g = t.grid(0.03, (-2.0, 2.0, -1.0, 1.0))
    Xg, Yg = g.cell_centers()
    assert np.allclose(g.z, _plane(Xg, Yg), atol=1e-5)  # bilinear is exact on a plane


@pytest.mark.parametrize("bits", [8, 16])
def test_png_dem_with_height_scale(tmp_path, bits):
    from PIL import Image

    img = np.zeros((20, 30), np.uint16 if bits == 16 else np.uint8)
    img[:, :] = np.arange(30)[None, :] * (1000 if bits == 16 else 5)
    img[0, 0] = img.max()  # top-left pixel = north-west corner
    Image.fromarray(img).save(tmp_path / "dem.png")
    scale = 0.001 if bits == 16 else 0.2
    z, res = load_dem(tmp_path / "dem.png", resolution_m=0.5, height_scale_m=scale)
    assert z.shape == (20, 30) and res == 0.5
    assert z[-1, 0] == pytest.approx(img.max() * scale)  # row grows northwards
    assert z[0, 5] == pytest.approx(img[-1, 5] * scale)


@pytest.mark.parametrize("kind", ["binary", "ascii"])
def test_stl_dem_clough_tocher(tmp_path, kind):
    tris, f = _grid_mesh()
    path = tmp_path / f"m-{kind}.stl"
    (_write_binary_stl if kind == "binary" else _write_ascii_stl)(path, tris)
    back = read_stl(path)
    assert back.shape == tris.shape and np.allclose(back, tris, atol=1e-6)
    z, res = load_dem(path, resolution_m=0.05)
    n = z.shape[0]
    c = (np.arange(n) + 0.5) * res - 2.0
    X, Y = np.meshgrid(c, c)
    inner = (np.abs(X) < 1.8) & (np.abs(Y) < 1.8)
    assert np.abs(z - f(X, Y))[inner].max() < 2e-3


def test_bad_dem_files(tmp_path):
    with pytest.raises(DatasetFormatError, match="not found"):
        load_dem(tmp_path / "none.npy")
    np.save(tmp_path / "one.npy", np.zeros(5))
    with pytest.raises(DatasetFormatError, match="one.npy.*2-D"):
        load_dem(tmp_path / "one.npy")
    (tmp_path / "cut.stl").write_bytes(b"\0" * 80 + np.uint32(10).tobytes() + b"\0" * 30)
    with pytest.raises(DatasetFormatError, match="cut.stl"):
        read_stl(tmp_path / "cut.stl")
    (tmp_path / "bad.stl").write_text("solid x\nfacet\nouter loop\nvertex 1 2 x\n")
    with pytest.raises(DatasetFormatError, match=r"bad.stl:4"):
        read_stl(tmp_path / "bad.stl")
    from PIL import Image

    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(DatasetFormatError, match="greyscale"):
        load_dem(tmp_path / "rgb.png")
    (tmp_path / "x.tif").write_bytes(b"")
    with pytest.raises(DatasetFormatError, match="unknown DEM format"):
        load_dem(tmp_path / "x.tif")
    with pytest.raises(ConfigError, match="dem.path"):
        WorldSpec(id="d", kind="dem")


def test_world_toml_with_base(tmp_path):
    from locmap.sim.registry import load_world_spec

    (tmp_path / "w.toml").write_text(
        'base = "tiny-v0"\nid = "tiny-steep"\nz_range_m = [-1.0, 1.0]\n[craters]\nenabled = false\n'
    )
    s = load_world_spec(tmp_path / "w.toml")
    assert s.id == "tiny-steep" and s.size_m == (12.0, 12.0) and not s.craters.enabled
    (tmp_path / "bad.toml").write_text('base = "tiny-v0"\nid = "x"\n[rocks]\nheight_ratio = -1\n')
    with pytest.raises(ConfigError, match="height_ratio"):
        load_world_spec(tmp_path / "bad.toml")
