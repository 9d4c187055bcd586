"""`locmap bench collect / strips / models`: options and outputs checked before any work.

Every seed and count is refused in one line (argparse types on the command line, a
ConfigError from the functions); ``bench collect --out`` and ``bench models --out`` are
checked first and written all or nothing (the output cases of tests/outputs cover every
bad path kind).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from locmap.errors import ConfigError, LocmapError, OutputPathError

from .._cli import run_cli_full as _run

BAD_OPTIONS = [
    ("collect", "--seed", "-1"),
    ("collect", "--seed", str(2**32)),
    ("collect", "--trials", "0"),
    ("collect", "--trials", "-4"),
    ("collect", "--workers", "0"),
    ("collect", "--workers", "-3"),
    ("collect", "--balance", "-1"),
    ("collect", "--balance", "two"),
    ("collect", "--resolution", "0"),
    ("collect", "--resolution", "-0.05"),
    ("collect", "--resolution", "nan"),
    ("collect", "--resolution", "1e-6"),  # a 12 m world in 1 um cells
    ("strips", "--seed", "-1"),
    ("strips", "--ct-strips", "0"),
    ("strips", "--bilinear-strips", "-5"),
    ("strips", "--workers", "0"),
    ("strips", "--workers", "1.5"),
    ("models", "--seed", "-1"),
    ("models", "--synthetic", "0"),
    ("models", "--epochs", "0"),
    ("models", "--large-train", "0"),
    ("models", "--large-test", "-1"),
    ("models", "--upd-max-iter", "0"),
    ("models", "--threads", "0"),
    ("models", "--threads", "-2"),
    ("models", "--budget-s", "0"),
    ("models", "--budget-s", "-45"),
    ("models", "--budget-s", "nan"),
    ("models", "--budget-s", "inf"),
]


@pytest.mark.parametrize(("what", "option", "value"), BAD_OPTIONS)
def test_a_bad_option_is_one_line_naming_it(what, option, value, capsys):
    rc, out, err = _run(["bench", what, "--quick", option, value], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and option in lines[0], err
    assert out == ""


def test_bench_collect_out_needs_the_full_plan(tmp_path, capsys):
    out = tmp_path / "coll"
    rc, stdout, err = _run(["bench", "collect", "--quick", "--out", str(out)], capsys)
    assert rc == 2 and stdout == ""
    assert len(err.strip().splitlines()) == 1 and "--full-plan" in err
    assert not out.exists()


@pytest.mark.parametrize("what", ["collect", "models"])
def test_an_out_folder_that_holds_files_needs_force(what, tmp_path, capsys):
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "report.json").write_text("{}\n")
    extra = ["--full-plan"] if what == "collect" else []
    rc, stdout, err = _run(["bench", what, "--quick", *extra, "--out", str(out)], capsys)
    assert rc == 2 and stdout == ""
    line = err.strip()
    assert "\n" not in line and str(out) in line and "--force" in line
    assert [p.name for p in out.iterdir()] == ["report.json"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"trials": 0}, "trials"),
        ({"workers": -1}, "workers"),
        ({"workers": True}, "workers"),
        ({"balance": -1}, "balance"),
        ({"out": "somewhere"}, "--full-plan"),
    ],
)
def test_bench_collect_checks_its_arguments_before_any_work(kwargs, match):
    from traversability.bench import bench_collect

    with pytest.raises(ConfigError, match=match):
        bench_collect(quick=True, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": -1}, "seed"),
        ({"ct_strips": 0}, "ct_strips"),
        ({"bilinear_strips": -1}, "bilinear_strips"),
        ({"workers": 0}, "workers"),
        ({"resolutions": (0.05, 0.0)}, "resolutions"),
        ({"resolutions": (math.nan,)}, "resolutions"),
    ],
)
def test_bench_strips_checks_its_arguments_before_any_work(kwargs, match):
    from traversability.bench import bench_strips

    with pytest.raises(ConfigError, match=match):
        bench_strips(quick=True, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": 2**32}, "seed"),
        ({"synthetic": 0}, "synthetic"),
        ({"epochs": -1}, "epochs"),
        ({"threads": 0}, "threads"),
        ({"upd_max_iter": 0}, "upd_max_iter"),
        ({"budget_s": math.nan}, "budget_s"),
        ({"budget_s": -1.0}, "budget_s"),
        ({"models": ["compact", "no-such-net"]}, "no-such-net"),
    ],
)
def test_bench_models_checks_its_arguments_before_any_work(kwargs, match, tmp_path):
    from traversability.bench_models import bench_models

    out = tmp_path / "report"
    with pytest.raises(LocmapError, match=match):
        bench_models(quick=True, out=str(out), **kwargs)
    assert not out.exists()


def test_bench_models_refuses_its_dataset_as_the_output(tmp_path):
    from traversability.bench_models import bench_models

    data = tmp_path / "strips.h5"
    data.write_bytes(b"")
    with pytest.raises(OutputPathError, match="--dataset"):
        bench_models(quick=True, dataset=str(data), out=str(tmp_path), force=True)


def _no_temporaries(folder: Path) -> None:
    assert not [p for p in folder.iterdir() if p.name.startswith(".")], list(folder.iterdir())


@pytest.mark.slow
def test_bench_collect_keeps_the_full_plan_in_out(tmp_path, capsys):
    out = tmp_path / "coll"
    argv = ["bench", "collect", "--quick", "--full-plan", "--rate-only", "--out", str(out)]
    rc, stdout, err = _run(argv, capsys)
    assert rc == 0, err
    rows = [json.loads(line) for line in stdout.splitlines()]
    assert rows[0]["bench"] == "collect_full_plan" and rows[0]["trials"] == 12
    assert (out / "trials.h5").is_file()
    _no_temporaries(tmp_path)
    # --force replaces the earlier collection as a whole
    (out / "stale.txt").write_text("from before\n")
    rc, _, err = _run([*argv, "--force"], capsys)
    assert rc == 0, err
    assert (out / "trials.h5").is_file() and not (out / "stale.txt").exists()
    _no_temporaries(tmp_path)


@pytest.mark.slow
def test_bench_models_writes_its_report_folder_as_a_whole(tmp_path, capsys):
    from traversability.data.dataset_io import write_strip_dataset
    from traversability.data.synthetic import make_synthetic_strips

    data = write_strip_dataset(tmp_path / "strips.h5", make_synthetic_strips(24, seed=0))
    out = tmp_path / "report"
    argv = ["bench", "models", "--quick", "--no-baselines", "--dataset", str(data)]
    rc, stdout, err = _run([*argv, "--out", str(out)], capsys)
    assert rc == 0, err
    rows = [json.loads(line) for line in stdout.splitlines()]
    report = next(r for r in rows if r["bench"] == "models_report")
    assert report["json"] == str(out / "report.json")  # the final place, not the staging
    assert json.loads((out / "report.json").read_text())["rows"]
    _no_temporaries(tmp_path)
    (out / "stale.txt").write_text("from before\n")
    rc, _, err = _run([*argv, "--out", str(out), "--force"], capsys)
    assert rc == 0, err
    assert (out / "report.json").is_file() and not (out / "stale.txt").exists()
    _no_temporaries(tmp_path)
