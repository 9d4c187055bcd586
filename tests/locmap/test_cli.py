import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from locmap.cli import _PENDING, build_parser, main
from locmap.sensorlog import write_sensorlog
from locmap.testing import make_synthetic_log
from locmap.trajectory import read_tum


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    return write_sensorlog(
        tmp_path_factory.mktemp("cli") / "run.h5", make_synthetic_log(seed=0, n_steps=150)
    )


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    names = set(parser._subparsers._group_actions[0].choices)
    expected = {
        "demo",
        "worlds",
        "localizers",
        "simulate",
        "localize",
        "map",
        "collect",
        "strips",
        "train",
        "baselines",
        "study",
        "bench",
    }
    assert expected <= names
    for name in sorted(names):
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        assert "usage: locmap" in capsys.readouterr().out


def test_a_command_whose_provider_is_missing_exits_2_with_one_line(monkeypatch, capsys):
    import locmap.cli as cli

    # every provider exists today; a command whose package is absent must still fail cleanly
    monkeypatch.setitem(cli._PROVIDED, "study", ("locmap_no_such_pkg.cli", "a missing package"))
    assert main(["study", "--config", "x.toml"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not built yet" in err[0] and "a missing package" in err[0]
    assert "study" in _PENDING
    monkeypatch.undo()
    build_parser()
    assert "study" not in _PENDING


def test_localizers_lists_registry(capsys):
    assert main(["localizers", "-v"]) == 0
    out = capsys.readouterr().out
    for name in ("ground-truth", "dead-reckoning", "perturbed-truth", "drift_xy_per_m"):
        assert name in out
    assert main(["localizers", "--json"]) == 0
    assert {d["name"] for d in json.loads(capsys.readouterr().out)} >= {"ground-truth"}


@pytest.mark.parametrize("name", ["ground-truth", "dead-reckoning", "perturbed-truth"])
def test_localize_writes_tum_and_prints_ate(name, log_path, tmp_path, capsys):
    out = tmp_path / f"{name}.tum"
    assert (
        main(
            [
                "localize",
                "--log",
                str(log_path),
                "--localizer",
                name,
                "--out",
                str(out),
                "--json",
                "--cov-out",
                str(tmp_path / "cov.npy"),
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    traj = read_tum(out)
    assert len(traj) == 150 and summary["steps"] == 150
    covs = np.load(tmp_path / "cov.npy", allow_pickle=False)
    assert covs.shape == (150, 3, 3)
    if name == "ground-truth":
        assert summary["ate_rmse_m"] == pytest.approx(0.0, abs=1e-12)
    else:
        assert summary["ate_rmse_m"] > 0


def test_localize_params_and_text_output(log_path, tmp_path, capsys):
    out = tmp_path / "p.tum"
    args = ["localize", "--log", str(log_path), "--localizer", "perturbed-truth", "--out", str(out)]
    assert main([*args, "--param", "drift_xy_per_m=0.2"]) == 0
    text = capsys.readouterr().out
    assert "ATE RMSE" in text and str(out) in text
    assert main([*args, "--param", "nope=1"]) == 2
    assert "nope" in capsys.readouterr().err
    assert main([*args, "--param", "a.b=1"]) == 2


def test_localize_malformed_inputs_one_line_exit_2(tmp_path, capsys):
    bad_h5 = tmp_path / "bad.h5"
    bad_h5.write_bytes(b"\x89HDF\r\n\x1a\n garbage")
    rc = main(
        [
            "localize",
            "--log",
            str(bad_h5),
            "--localizer",
            "ground-truth",
            "--out",
            str(tmp_path / "o.tum"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "bad.h5" in err[0]
    assert not (tmp_path / "o.tum").exists()
    rc = main(
        [
            "localize",
            "--log",
            str(tmp_path / "missing.h5"),
            "--localizer",
            "ground-truth",
            "--out",
            str(tmp_path / "o.tum"),
        ]
    )
    assert rc == 2 and "missing.h5" in capsys.readouterr().err


def test_localize_unknown_localizer(log_path, tmp_path, capsys):
    rc = main(
        [
            "localize",
            "--log",
            str(log_path),
            "--localizer",
            "ekf-slm",
            "--out",
            str(tmp_path / "o.tum"),
        ]
    )
    assert rc == 2 and "unknown localizer 'ekf-slm'" in capsys.readouterr().err


def test_simulate_synthetic_and_unknown_world(tmp_path, capsys):
    out = tmp_path / "s.h5"
    assert main(["simulate", "--world", "synthetic-loop", "--out", str(out), "--steps", "50"]) == 0
    assert out.exists()
    capsys.readouterr()
    assert main(["simulate", "--world", "lunar-v9", "--out", str(tmp_path / "l.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown world 'lunar-v9'" in err[0]
    assert not (tmp_path / "l.h5").exists()


def test_bench_localize_prints_json(log_path, capsys):
    assert (
        main(
            [
                "bench",
                "localize",
                "--log",
                str(log_path),
                "--localizer",
                "dead-reckoning",
                "--repeats",
                "1",
            ]
        )
        == 0
    )
    row = json.loads(capsys.readouterr().out.strip().splitlines()[0])
    assert row["localizer"] == "dead-reckoning" and row["ms_per_step"] > 0


def test_bench_localize_passes_params_to_its_one_localizer(log_path, capsys):
    args = ["bench", "localize", "--log", str(log_path), "--repeats", "1"]
    perturbed = [*args, "--localizer", "perturbed-truth"]
    ates = []
    for drift in (0.0, 0.5):
        assert main([*perturbed, "--param", f"drift_xy_per_m={drift}"]) == 0
        row = json.loads(capsys.readouterr().out.strip().splitlines()[0])
        assert row["params"] == {"drift_xy_per_m": drift}
        ates.append(row["ate_rmse_m"])
    assert ates[1] > ates[0]
    # checked before the log is read: a bad value, or parameters without one localizer
    missing = ["bench", "localize", "--log", "no-such.h5", "--repeats", "1"]
    for bad in (
        [*missing, "--localizer", "perturbed-truth", "--param", "drift_xy_per_m=-1"],
        [*missing, "--param", "drift_xy_per_m=0.1"],
    ):
        assert main(bad) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no-such.h5" not in err[0]


def test_localize_against_reference_tum(log_path, tmp_path, capsys):
    from locmap.trajectory import write_tum

    ref = write_tum(
        tmp_path / "ref.tum", make_synthetic_log(seed=0, n_steps=150).truth_trajectory()
    )
    out = tmp_path / "gt.tum"
    assert (
        main(
            [
                "localize",
                "--log",
                str(log_path),
                "--localizer",
                "ground-truth",
                "--out",
                str(out),
                "--reference",
                str(ref),
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["ate_rmse_m"] == pytest.approx(0.0, abs=1e-12)


def test_console_script_and_malformed_tum_through_subprocess(log_path, tmp_path):
    """The installed entry point: user errors are one line on stderr and exit code 2."""
    bad = tmp_path / "bad.tum"
    bad.write_text("0 0 0 0 0 0 0 1\n1 2 3\n")
    out = tmp_path / "out.tum"
    script = Path(sys.executable).with_name("locmap")  # the console script of this venv
    proc = subprocess.run([str(script), "localizers"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "dead-reckoning" in proc.stdout
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "locmap",
            "localize",
            "--log",
            str(log_path),
            "--localizer",
            "ground-truth",
            "--out",
            str(out),
            "--reference",
            str(bad),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert "bad.tum:2:" in err[0] and "expected 8 columns" in err[0]
    assert not out.exists()
