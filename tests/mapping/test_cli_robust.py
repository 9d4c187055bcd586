"""``locmap map`` and :class:`MapConfig` on hostile input (issue 20).

Every MapConfig field is checked where the config is made; seeds, resolutions that would
need too many cells, garbage covariances and truth maps without a known cell are one line
before (or instead of) a library traceback or a printed "nan"; a failing run leaves the
old map byte-identical; ``--truth`` takes a truth file or a world.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from locmap.cli import main
from locmap.errors import ConfigError, InputError
from locmap.heightmap import HeightMap
from locmap.sensorlog import write_sensorlog
from locmap.trajectory import write_tum
from mapping.build import MAX_MAP_CELLS, MapConfig, check_map_size

from .._cli import no_temporaries, one_line, run_cli

GOOD = b"an earlier, good output\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory, framed_log, terrain):
    d = tmp_path_factory.mktemp("map_robust")
    log_path = write_sensorlog(d / "run.h5", framed_log)
    truth = terrain.height_map((-6.0, 8.0, -12.0, 2.0), 0.05)
    truth.save(d / "truth.npz")
    nan_truth = dataclasses.replace(truth, z=np.full_like(truth.z, np.nan))
    nan_truth.save(d / "nan-truth.npz")
    far = terrain.height_map((500.0, 510.0, 500.0, 510.0), 0.05)
    far.save(d / "far-truth.npz")
    traj = framed_log.truth_trajectory()
    tum = write_tum(d / "truth.tum", traj)
    return {
        "dir": d,
        "log": log_path,
        "truth": d / "truth.npz",
        "nan_truth": d / "nan-truth.npz",
        "far_truth": d / "far-truth.npz",
        "tum": tum,
        "n": len(traj),
    }


def _good(path: Path) -> Path:
    path.write_bytes(GOOD)
    return path


# ---------------------------------------------------------------------------- MapConfig

# (field, a bad value): every field of MapConfig appears at least once
BAD_FIELDS = [
    ("resolution", 0.0),
    ("resolution", -0.05),
    ("resolution", math.nan),
    ("resolution", math.inf),
    ("resolution", 1e-6),
    ("resolution", True),
    ("backend", "nope"),
    ("bounds", (0.0, -1.0, 0.0, 1.0)),
    ("bounds", (0.0, math.nan, 0.0, 1.0)),
    ("margin", math.nan),
    ("margin", -1.0),
    ("z_range", (1.0, -1.0)),
    ("z_range", (math.nan, 1.0)),
    ("min_depth", -0.5),
    ("min_depth", math.nan),
    ("max_depth", math.inf),
    ("pixel_stride", 0),
    ("pixel_stride", 1.5),
    ("frame_stride", -1),
    ("voxel_down", 0.0),
    ("voxel_down", math.nan),
    ("outlier_neighbors", -3),
    ("outlier_neighbors", 0),
    ("outlier_neighbors", 2.5),
    ("outlier_std", 0.0),
    ("outlier_std", math.nan),
    ("height", "mean"),
    ("depth_sigma", (-0.1, 0.0, 0.0)),
    ("depth_sigma", (math.nan, 0.0, 0.0)),
    ("depth_sigma", (0.1, 0.2)),
    ("min_variance", 0.0),
    ("min_variance", math.inf),
    ("max_slope", -1.0),
    ("max_slope", math.nan),
    ("voxel_size", 0.0),
    ("voxel_size", math.nan),
    ("free_band", -0.3),
    ("free_band", math.nan),
    ("free_ray_step", 0),
    ("memory_budget_mb", 0.0),
    ("memory_budget_mb", math.nan),
    ("surface", "bottom"),
    ("engine", "torch"),
    ("prune_levels", -1),
    ("fill", "yes"),
    ("fill_max_iterations", -2),
    ("lift", "sometimes"),
    ("max_dt", math.nan),
    ("max_dt", -0.01),
    ("terrain_height", "maybe"),
    ("terrain_radius_m", 0.0),
    ("terrain_radius_m", math.nan),
    ("terrain_min_points", 0),
    ("terrain_pixel_stride", 0),
    ("terrain_fit", "spline"),
    ("terrain_z_std_per_m", -0.1),
    ("terrain_z_std_per_m", math.nan),
    ("terrain_anchor_m", 0.0),
    ("terrain_anchor_m", math.nan),
]


def test_every_map_config_field_has_a_bad_value_case():
    assert {f.name for f in dataclasses.fields(MapConfig)} == {name for name, _ in BAD_FIELDS}


@pytest.mark.parametrize(("name", "value"), BAD_FIELDS, ids=[f"{n}={v!r}" for n, v in BAD_FIELDS])
def test_map_config_refuses_a_bad_field_naming_it(name, value):
    with pytest.raises(ConfigError, match=name):
        MapConfig(**{name: value})


def test_map_config_still_takes_every_default_and_sane_values():
    MapConfig()
    MapConfig(
        resolution=0.01,
        bounds=(0.0, 10.0, 0.0, 10.0),
        voxel_down=0.02,
        outlier_neighbors=8,
        depth_sigma=None,
        free_band=None,
        fill_max_iterations=0,
        prune_levels=0,
        max_dt=0.0,
    )


def test_check_map_size_names_the_cell_count():
    assert check_map_size((0.0, 10.0, 0.0, 5.0), 0.05) == (100, 200)
    with pytest.raises(ConfigError, match=r"4000000000000 cells"):
        check_map_size((0.0, 1000.0, 0.0, 1000.0), 5e-4)
    side = math.isqrt(MAX_MAP_CELLS) + 1
    with pytest.raises(ConfigError, match="cells"):
        MapConfig(resolution=1.0, bounds=(0.0, float(side), 0.0, float(side)))


# ---------------------------------------------------------------------------- the CLI


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--seed", "-1"], ["--seed"]),
        (["--resolution", "1e-6"], ["resolution"]),
        (["--resolution", "nan"], ["--resolution"]),
        (["--resolution", "-0.05"], ["--resolution"]),
        (["--resolution", "0.002", "--bounds", "0", "1000", "0", "1000"], ["250000000000 cells"]),
        (["--bounds", "0", "nan", "0", "1"], ["--bounds"]),
        (["--set", "outlier_neighbors=-3"], ["outlier_neighbors"]),
        (["--set", "margin=nan"], ["margin"]),
        (["--set", "outlier_std=0"], ["outlier_std"]),
        (["--set", "voxel_down=-1.0"], ["voxel_down"]),
    ],
)
def test_map_bad_numbers_are_one_line_and_keep_the_old_map(files, capsys, args, words):
    out = _good(files["dir"] / "keep.npz")
    rc, err = run_cli(
        ["map", "--log", files["log"], "--localizer", "ground-truth", "--out", out, *args], capsys
    )
    assert rc == 2
    one_line(err, *words)
    assert out.read_bytes() == GOOD


def _covs(files, edit) -> Path:
    covs = np.tile(np.diag([0.01, 0.01, 0.001]), (files["n"], 1, 1))
    edit(covs)
    path = files["dir"] / "covs.npy"
    np.save(path, covs)
    return path


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda c: c.__setitem__((4, 1, 1), -0.01), ["pose 4", "negative"]),
        (lambda c: c.__setitem__((2, 0, 0), np.nan), ["pose 2", "finite"]),
        (lambda c: c.__setitem__((3, 0, 1), 0.005), ["pose 3", "symmetric"]),
        (  # a valid diagonal, but not positive semi-definite
            lambda c: c.__setitem__((5, slice(0, 2), slice(0, 2)), [[0.01, 0.02], [0.02, 0.01]]),
            ["pose 5", "semi-definite"],
        ),
    ],
    ids=["negative-variance", "nan", "asymmetric", "not-psd"],
)
def test_map_refuses_garbage_covariances(files, capsys, edit, words):
    cov = _covs(files, edit)
    out = _good(files["dir"] / "keep.npz")
    rc, err = run_cli(
        ["map", "--log", files["log"], "--traj", files["tum"], "--cov", cov, "--out", out], capsys
    )
    assert rc == 2
    one_line(err, "covs.npy", *words)
    assert out.read_bytes() == GOOD


def test_map_takes_good_covariances(files, capsys):
    cov = _covs(files, lambda c: None)
    out = files["dir"] / "cov.npz"
    rc, err = run_cli(
        ["map", "--log", files["log"], "--traj", files["tum"], "--cov", cov, "--out", out], capsys
    )
    assert rc == 0, err


@pytest.mark.parametrize(
    ("truth", "words"),
    [
        ("nan_truth", ["nan-truth.npz"]),
        ("far_truth", ["far-truth.npz", "no cell"]),
    ],
)
def test_map_refuses_a_truth_it_cannot_score_against(files, capsys, truth, words):
    out = _good(files["dir"] / "keep.npz")
    argv = ["map", "--log", files["log"], "--localizer", "ground-truth", "--out", out]
    argv += ["--truth", files[truth]]
    if truth == "far_truth":  # bounds where the frames are: the map is built, then scored
        argv += ["--bounds", "-6", "8", "-12", "2"]
    rc, err = run_cli(argv, capsys)
    assert rc == 2
    line = one_line(err, *words)
    assert "rmse nan" not in line.lower()
    assert out.read_bytes() == GOOD
    no_temporaries(files["dir"])


def test_map_unwritable_png_leaves_the_old_map(files, tmp_path, capsys):
    out = _good(tmp_path / "good.npz")
    blocker = _good(tmp_path / "blocker")
    argv = ["map", "--log", files["log"], "--localizer", "ground-truth", "--out", out]
    for png in (blocker / "m.png", Path("/proc/locmap-test/m.png"), tmp_path, out):
        rc, err = run_cli([*argv, "--png", png], capsys)
        assert rc == 2
        one_line(err, "--png")
        assert out.read_bytes() == GOOD and blocker.read_bytes() == GOOD
    no_temporaries(tmp_path)


def test_map_failing_png_after_the_build_leaves_the_old_map(files, tmp_path, capsys, monkeypatch):
    def broken(self, *args, **kwargs):
        raise InputError("the png could not be drawn")

    monkeypatch.setattr(HeightMap, "save_png", broken)
    out = _good(tmp_path / "good.npz")
    argv = ["map", "--log", files["log"], "--localizer", "ground-truth", "--out", out]
    rc, err = run_cli([*argv, "--png", tmp_path / "m.png"], capsys)
    assert rc == 2
    one_line(err, "png")
    assert out.read_bytes() == GOOD and not (tmp_path / "m.png").exists()
    no_temporaries(tmp_path)


def test_map_truth_that_is_neither_a_file_nor_a_world(files, capsys):
    out = _good(files["dir"] / "keep.npz")
    argv = ["map", "--log", files["log"], "--localizer", "ground-truth", "--out", out]
    rc, err = run_cli([*argv, "--truth", files["dir"] / "missing.npz"], capsys)
    assert rc == 2
    one_line(err, "missing.npz")
    rc, err = run_cli([*argv, "--truth", "no-such-world-v0"], capsys)
    assert rc == 2
    one_line(err, "no-such-world-v0")
    assert out.read_bytes() == GOOD


def test_map_truth_may_be_a_world_or_the_file_locmap_truth_wrote(tmp_path, capsys):
    route = Path(__file__).resolve().parents[2] / "data" / "worlds" / "tiny-route.csv"
    log = tmp_path / "run.h5"
    sim = [
        "simulate", "--world", "tiny-v0", "--seed", "1", "--route", route, "--max-time", "3",
        "--param", "sensors.camera.width=40", "--param", "sensors.camera.height=30",
        "--out", log,
    ]  # fmt: skip
    assert run_cli(sim, capsys)[0] == 0
    truth = tmp_path / "truth.npz"
    assert run_cli(["truth", "--world", "tiny-v0", "--out", truth], capsys)[0] == 0
    world = tmp_path / "tiny.toml"
    world.write_text('base = "tiny-v0"\n')
    outputs = []
    for given in (truth, "tiny-v0", world):
        capsys.readouterr()
        out = tmp_path / f"map-{len(outputs)}.npz"
        rc = main(
            ["map", "--log", str(log), "--localizer", "ground-truth", "--resolution", "0.1",
             "--out", str(out), "--truth", str(given)]
        )  # fmt: skip
        text = capsys.readouterr().out
        assert rc == 0, text
        line = next(x for x in text.splitlines() if "error vs" in x)
        outputs.append((line.split(":", 1)[1], out.read_bytes()))
    assert outputs[0] == outputs[1] == outputs[2]
