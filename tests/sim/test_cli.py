"""`locmap worlds`, `locmap simulate`: output, files, one-line errors before any simulation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from locmap.cli import main
from locmap.sensorlog import read_sensorlog
from locmap.sim.explore_config import explore_preset_path

ROUTE = Path(__file__).resolve().parents[2] / "data" / "worlds" / "tiny-route.csv"
STEEP = Path(__file__).resolve().parents[2] / "data" / "worlds" / "lunar-small-steep.toml"
QUICK = explore_preset_path("quick")


def test_worlds_lists_the_registered_ids(capsys):
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    for wid in ("lunar-v0", "mars-v0", "lunar-small-v0", "tiny-v0", "synthetic-loop"):
        assert wid in out
    assert "145.5 x 126 m" in out and "craters" in out
    assert main(["worlds", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    tiny = next(r for r in rows if r["id"] == "tiny-v0")
    assert tiny["size_m"] == [12.0, 12.0] and tiny["truth_resolution_m"] == 0.03


def test_simulate_synthetic_loop_still_works(tmp_path, capsys):
    out = tmp_path / "s.h5"
    assert main(["simulate", "--world", "synthetic-loop", "--steps", "50", "--out", str(out)]) == 0
    assert read_sensorlog(out).n_steps == 50
    assert "synthetic-loop" in capsys.readouterr().out


def test_simulate_tiny_with_route_and_preview(tmp_path, capsys):
    out = tmp_path / "run.h5"
    png = tmp_path / "run.png"
    argv = [
        "simulate", "--world", "tiny-v0", "--seed", "1", "--mode", "kinematic",
        "--route", str(ROUTE), "--max-time", "8", "--out", str(out), "--preview", str(png),
        "--param", "sensors.camera.width=80", "--param", "sensors.camera.height=60", "--survey",
    ]  # fmt: skip
    assert main(argv) == 0
    log = read_sensorlog(out)
    assert log.world_id == "tiny-v0" and log.seed == 1
    assert log.frames.depth_mm.shape[1:] == (60, 80) and log.survey_xy is not None
    assert log.t[-1] == pytest.approx(8.0)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    text = capsys.readouterr().out
    assert "tiny-v0 (kinematic, seed 1)" in text and "ended: max_time_s" in text


def test_simulate_world_file_dry_run(tmp_path, capsys):
    png = tmp_path / "plan.png"
    argv = [
        "simulate",
        "--world",
        str(STEEP),
        "--out",
        str(tmp_path / "x.h5"),
        "--dry-run",
        "--preview",
        str(png),
    ]
    assert main(argv) == 0
    assert "lunar-small-steep-v0: inputs fine" in capsys.readouterr().out
    assert png.exists() and not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--world", "lunar-v9"], "unknown world 'lunar-v9'"),
        (["--world", "tiny-v0", "--param", "speed_m_s=0"], "speed_m_s"),
        (["--world", "tiny-v0", "--param", "nonsense=1"], "unknown key 'nonsense'"),
        (["--world", "tiny-v0", "--route", "missing.csv"], "missing.csv: route file not found"),
        (["--world", "tiny-v0", "--config", "missing.toml"], "missing.toml"),
        (["--world", "WORLDFILE"], "dem.npy: DEM file not found"),
        (["--world", "tiny-v0", "--route", "BADROUTE"], "bad.csv:3"),
        (["--world", "tiny-v0", "--param", "max_frame_memory_gb=0.005"], "depth frames"),
    ],
)
def test_simulate_errors_are_one_line_and_write_nothing(tmp_path, capsys, args, message):
    (tmp_path / "w.toml").write_text('id = "d"\nkind = "dem"\n[dem]\npath = "dem.npy"\n')
    (tmp_path / "bad.csv").write_text("x,y\n0,0\n1,y\n")
    args = [
        a.replace("WORLDFILE", str(tmp_path / "w.toml")).replace(
            "BADROUTE", str(tmp_path / "bad.csv")
        )
        for a in args
    ]
    args = [str(tmp_path / a) if a.startswith("missing") else a for a in args]
    out = tmp_path / "never.h5"
    assert main(["simulate", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err and err.startswith("locmap simulate: error:")
    assert not out.exists()


def test_lazy_package_import():
    import subprocess
    import sys

    code = "import sys, locmap.sim, locmap.sim.cli; print('pybullet' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "False"
    import locmap.sim as sim

    assert sim.World.__name__ == "World" and np.isclose(sim.RoverParams().wheel_radius_m, 0.275)


def test_bench_sim_quick_depth(capsys):
    assert main(["bench", "sim", "--quick", "--only", "depth"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert rows and rows[0]["bench"] == "sim_depth" and rows[0]["frames_per_s"] > 0
    assert rows[0]["valid_fraction"] > 0.5
