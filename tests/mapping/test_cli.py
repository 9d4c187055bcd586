"""``locmap map`` and ``locmap bench mapping`` through locmap.cli.main."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from locmap.cli import main
from locmap.heightmap import HeightMap
from locmap.sensorlog import write_sensorlog
from locmap.trajectory import write_tum


@pytest.fixture(scope="module")
def files(tmp_path_factory, framed_log, terrain):
    d = tmp_path_factory.mktemp("map_cli")
    log_path = write_sensorlog(d / "run.h5", framed_log)
    bare = write_sensorlog(d / "bare.h5", dataclasses.replace(framed_log, frames=None))
    truth = terrain.height_map((-6.0, 8.0, -12.0, 2.0), 0.05)
    truth.save(d / "truth.npz")
    tum = write_tum(d / "truth.tum", framed_log.truth_trajectory())
    return {"dir": d, "log": log_path, "bare": bare, "truth": d / "truth.npz", "tum": tum}


def test_map_from_a_localizer_writes_the_map_and_prints_its_error(files, capsys):
    out = files["dir"] / "gt.npz"
    png = files["dir"] / "gt.png"
    rc = main(
        [
            "map",
            "--log", str(files["log"]),
            "--localizer", "ground-truth",
            "--resolution", "0.05",
            "--backend", "grid",
            "--out", str(out),
            "--png", str(png),
            "--truth", str(files["truth"]),
            "--no-fill",
        ]
    )  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "coverage" in text and "out of bounds" in text and "RMSE" in text
    hm = HeightMap.load(out)
    assert hm.resolution == 0.05 and hm.origin_xy == (-6.0, -12.0)  # the truth's frame
    assert {"variance", "count", "filled", "min_z", "max_z"} <= set(hm.layers)
    assert png.stat().st_size > 1000


def test_map_from_a_tum_file_as_json_and_with_config_overrides(files, capsys):
    out = files["dir"] / "tum.npz"
    rc = main(
        [
            "map",
            "--log", str(files["log"]),
            "--traj", str(files["tum"]),
            "--backend", "octree",
            "--set", "voxel_size=0.05",
            "--set", "engine='numpy'",
            "--out", str(out),
            "--truth", str(files["truth"]),
            "--json",
        ]
    )  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert summary["backend"] == "octree" and summary["points_in"] > 0
    assert summary["error_measured"]["rmse"] < 0.05  # 5 cm voxels: their top faces
    assert summary["cells_filled"] > 0  # filling is on by default


def test_map_errors_are_one_line_and_leave_an_existing_map_alone(files, capsys):
    out = files["dir"] / "keep.npz"
    HeightMap(np.zeros((2, 2), np.float32), (0.0, 0.0), 1.0).save(out)
    before = out.read_bytes()
    nan_tum = files["dir"] / "nan.tum"
    nan_tum.write_text(files["tum"].read_text().replace("\n0.4 ", "\nnan ", 1))
    for args in (
        ["--log", str(files["bare"]), "--localizer", "ground-truth"],
        ["--log", str(files["log"]), "--traj", str(nan_tum)],
        ["--log", str(files["log"]), "--localizer", "no-such-localizer"],
        ["--log", str(files["log"]), "--traj", str(files["dir"] / "missing.tum")],
        ["--log", str(files["log"]), "--localizer", "ground-truth", "--set", "backend='x'"],
        ["--log", str(files["log"]), "--traj", str(files["tum"]), "--cov", str(out)],
    ):
        rc = main(["map", *args, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2, args
        assert err.startswith("locmap map: error:") and err.count("\n") == 1, err
    assert out.read_bytes() == before


def test_bench_mapping_prints_json_lines(capsys):
    rc = main(["bench", "mapping", "--quick", "--only", "fill"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert rc == 0
    rows = [json.loads(line) for line in lines]
    assert rows[0]["bench"] == "mapping_fill" and rows[0]["fast_equals_reference_on_crop"]
