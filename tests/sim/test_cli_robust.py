"""``locmap simulate`` and ``locmap truth`` on hostile input (issue 20).

Bad seeds and counts are one line before any work; a failing run leaves an existing
output byte-identical; the SensorLog's bytes do not depend on ``--workers``; ``locmap
truth`` writes a world's true height map (a registered id or a world file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locmap.errors import ConfigError, InputError
from locmap.heightmap import HeightMap

from .._cli import no_temporaries, one_line, run_cli

ROUTE = Path(__file__).resolve().parents[2] / "data" / "worlds" / "tiny-route.csv"
GOOD = b"an earlier, good output\n"
# the smallest run that renders depth frames on tiny-v0 (about 0.3 s of simulation)
TINY = [
    "simulate", "--world", "tiny-v0", "--seed", "1", "--mode", "kinematic",
    "--route", str(ROUTE), "--max-time", "3",
    "--param", "sensors.camera.width=40", "--param", "sensors.camera.height=30",
]  # fmt: skip


# ---------------------------------------------------------------------------- simulate


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--seed", "-1"], ["--seed", "2**32"]),
        (["--seed", "4294967296"], ["--seed"]),
        (["--workers", "-3"], ["--workers", ">= 1"]),
        (["--workers", "0"], ["--workers", ">= 1"]),
        (["--max-time", "-1"], ["--max-time"]),
        (["--max-time", "nan"], ["--max-time"]),
        (["--max-lanes", "0"], ["--max-lanes"]),
        (["--steps", "-5"], ["--steps"]),
        (["--param", "workers=0"], ["workers"]),
    ],
)
def test_simulate_bad_numbers_are_one_line_before_any_work(tmp_path, capsys, args, words):
    out = tmp_path / "run.h5"
    rc, err = run_cli(["simulate", "--world", "tiny-v0", "--out", out, *args], capsys)
    assert rc == 2
    one_line(err, *words)
    assert not out.exists()


def test_synthetic_simulate_refuses_a_negative_seed(tmp_path, capsys):
    out = tmp_path / "s.h5"
    rc, err = run_cli(
        ["simulate", "--world", "synthetic-loop", "--seed", "-7", "--out", out], capsys
    )
    assert rc == 2 and not out.exists()
    one_line(err, "--seed")


def test_explore_config_checks_workers():
    from locmap.sim.explore_config import ExploreConfig

    for bad in (0, -3, 1.5, True):
        with pytest.raises(ConfigError, match="workers"):
            ExploreConfig(workers=bad)


def test_simulate_bytes_do_not_depend_on_workers(tmp_path, capsys):
    from locmap.sensorlog import read_sensorlog

    one, two = tmp_path / "w1.h5", tmp_path / "w2.h5"
    assert run_cli([*TINY, "--workers", "1", "--out", one], capsys)[0] == 0
    assert run_cli([*TINY, "--workers", "2", "--out", two], capsys)[0] == 0
    assert one.read_bytes() == two.read_bytes()
    log = read_sensorlog(one)
    assert log.frames is not None and len(log.frames) >= 2
    assert "workers" not in log.config["explore"]


def test_simulate_unwritable_preview_leaves_the_old_log(tmp_path, capsys):
    out = tmp_path / "run.h5"
    out.write_bytes(GOOD)
    blocker = tmp_path / "blocker"
    blocker.write_bytes(GOOD)
    rc, err = run_cli([*TINY, "--out", out, "--preview", blocker / "p.png"], capsys)
    assert rc == 2
    one_line(err, "--preview", "blocker")
    assert out.read_bytes() == GOOD
    no_temporaries(tmp_path)


def test_simulate_failing_preview_after_the_run_leaves_the_old_log(tmp_path, capsys, monkeypatch):
    import locmap.sim.preview

    def broken(*args, **kwargs):
        raise InputError("the preview could not be drawn")

    monkeypatch.setattr(locmap.sim.preview, "plot_preview", broken)
    out = tmp_path / "run.h5"
    out.write_bytes(GOOD)
    rc, err = run_cli([*TINY, "--out", out, "--preview", tmp_path / "p.png"], capsys)
    assert rc == 2
    one_line(err, "preview")
    assert out.read_bytes() == GOOD and not (tmp_path / "p.png").exists()
    no_temporaries(tmp_path)


def test_simulate_preview_may_not_be_the_log(tmp_path, capsys):
    out = tmp_path / "run.h5"
    out.write_bytes(GOOD)
    rc, err = run_cli([*TINY, "--out", out, "--preview", out], capsys)
    assert rc == 2
    one_line(err, "--preview")
    assert out.read_bytes() == GOOD


def test_simulate_refuses_its_route_as_output(tmp_path, capsys):
    route = tmp_path / "route.csv"
    route.write_bytes(ROUTE.read_bytes())
    rc, err = run_cli(["simulate", "--world", "tiny-v0", "--route", route, "--out", route], capsys)
    assert rc == 2
    one_line(err, "--route")
    assert route.read_bytes() == ROUTE.read_bytes()


# ---------------------------------------------------------------------------- truth


def _world_file(tmp_path: Path) -> Path:
    path = tmp_path / "my-world.toml"
    path.write_text('base = "tiny-v0"\nid = "my-world-v0"\nseed = 7\n')
    return path


def test_truth_writes_the_world_truth_map(tmp_path, capsys):
    from locmap.sim.terrain import get_terrain

    out = tmp_path / "truth.npz"
    rc, err = run_cli(["truth", "--world", "tiny-v0", "--out", out], capsys)
    assert rc == 0, err
    hm = HeightMap.load(out)
    ref = get_terrain("tiny-v0").truth()
    assert hm.resolution == ref.resolution and hm.origin_xy == ref.origin_xy
    np.testing.assert_array_equal(hm.z, ref.z)


def test_truth_of_a_world_file_at_a_resolution_with_png(tmp_path, capsys):
    world = _world_file(tmp_path)
    out, png = tmp_path / "t.npz", tmp_path / "t.png"
    rc, err = run_cli(
        ["truth", "--world", world, "--resolution", "0.1", "--out", out, "--png", png], capsys
    )
    assert rc == 0, err
    hm = HeightMap.load(out)
    assert hm.resolution == 0.1 and hm.shape == (120, 120)
    assert np.isfinite(hm.z).all()
    assert png.read_bytes()[:4] == b"\x89PNG"
    # another seed than tiny-v0: another terrain
    from locmap.sim.terrain import get_terrain

    assert not np.array_equal(hm.z, get_terrain("tiny-v0").grid(0.1).z)


def test_truth_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert (
        run_cli(["truth", "--world", "tiny-v0", "--resolution", "0.2", "--out", a], capsys)[0] == 0
    )
    assert (
        run_cli(["truth", "--world", "tiny-v0", "--resolution", "0.2", "--out", b], capsys)[0] == 0
    )
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--world", "tiny-v9"], ["unknown world 'tiny-v9'"]),
        (["--world", "tiny-v0", "--resolution", "1e-6"], ["cells", "--resolution"]),
        (["--world", "tiny-v0", "--resolution", "0"], ["--resolution"]),
        (["--world", "tiny-v0", "--resolution", "-0.1"], ["--resolution"]),
        (["--world", "tiny-v0", "--resolution", "inf"], ["--resolution"]),
    ],
)
def test_truth_errors_are_one_line_and_keep_the_old_file(tmp_path, capsys, args, words):
    out = tmp_path / "truth.npz"
    out.write_bytes(GOOD)
    rc, err = run_cli(["truth", *args, "--out", out], capsys)
    assert rc == 2
    one_line(err, *words)
    assert out.read_bytes() == GOOD
    no_temporaries(tmp_path)


def test_truth_refuses_its_world_file_as_output(tmp_path, capsys):
    world = _world_file(tmp_path)
    before = world.read_bytes()
    rc, err = run_cli(["truth", "--world", world, "--out", world], capsys)
    assert rc == 2
    one_line(err, "--world")
    assert world.read_bytes() == before


def test_world_truth_map_takes_an_id_a_file_and_a_seed(tmp_path):
    from locmap.sim.cli import world_truth_map

    world = _world_file(tmp_path)
    from_file = world_truth_map(world, resolution=0.2)
    reseeded = world_truth_map("tiny-v0", seed=7, resolution=0.2)
    np.testing.assert_array_equal(from_file.z, reseeded.z)
    assert not np.array_equal(from_file.z, world_truth_map("tiny-v0", resolution=0.2).z)
    with pytest.raises(ConfigError, match="cells"):
        world_truth_map("tiny-v0", resolution=1e-5)


@pytest.mark.parametrize("kind", ["folder", "under-file", "proc"])
def test_synthetic_simulate_checks_its_output_first(tmp_path, capsys, kind):
    blocker = _good(tmp_path / "blocker") if kind == "under-file" else None
    out = {
        "folder": tmp_path,
        "under-file": blocker / "s.h5" if blocker else None,
        "proc": Path("/proc/locmap-test/s.h5"),
    }[kind]
    rc, err = run_cli(
        ["simulate", "--world", "synthetic-loop", "--steps", "20", "--out", out], capsys
    )
    assert rc == 2
    one_line(err, "--out")
    no_temporaries(tmp_path)


def _good(path: Path) -> Path:
    path.write_bytes(GOOD)
    return path


def test_truth_takes_the_world_seed_of_a_collection(tmp_path, capsys):
    from locmap.sim.cli import world_truth_map

    out = tmp_path / "t.npz"
    argv = ["truth", "--world", "tiny-v0", "--seed", "7", "--resolution", "0.2", "--out", out]
    assert run_cli(argv, capsys)[0] == 0
    expected = world_truth_map("tiny-v0", seed=7, resolution=0.2)
    np.testing.assert_array_equal(HeightMap.load(out).z, expected.z)
    rc, err = run_cli([*argv[:-1], tmp_path / "u.npz", "--seed", "-1"], capsys)
    assert rc == 2
    one_line(err, "--seed")
