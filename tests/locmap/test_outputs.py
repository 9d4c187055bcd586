"""locmap.outputs and locmap.arguments: output checks, all-or-nothing staging, checked types."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys

import pytest

from locmap.arguments import (
    OneLineArgumentParser,
    bounded_float,
    finite_float,
    fraction,
    nonnegative_int,
    positive_float,
    positive_int,
    seed,
)
from locmap.errors import ConfigError, OutputPathError
from locmap.outputs import StagedOutputs, check_output_dir, check_output_file, check_seed


def test_check_output_file_accepts_new_and_existing_regular_files(tmp_path):
    (tmp_path / "old.tum").write_text("x")
    assert check_output_file(tmp_path / "new.tum") == tmp_path / "new.tum"
    assert check_output_file(tmp_path / "old.tum") == tmp_path / "old.tum"
    assert check_output_file(tmp_path / "a" / "b" / "deep.tum").name == "deep.tum"
    assert not (tmp_path / "a").exists(), "a check must not create folders"


@pytest.mark.parametrize("kind", ["folder", "under-file", "fifo", "input", "symlink-input", "proc"])
def test_check_output_file_refuses(tmp_path, kind):
    log = tmp_path / "run.h5"
    log.write_bytes(b"log")
    path = {
        "folder": tmp_path,
        "under-file": log / "x.tum",
        "fifo": tmp_path / "pipe",
        "input": log,
        "symlink-input": tmp_path / "link.h5",
        "proc": "/proc/locmap/x.tum",
    }[kind]
    if kind == "fifo":
        os.mkfifo(path)
    if kind == "symlink-input":
        os.symlink(log, path)
    with pytest.raises(OutputPathError) as info:
        check_output_file(path, option="--out", inputs={"--log": log})
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"--out {path}:")
    assert log.read_bytes() == b"log"


def test_check_output_file_refuses_a_path_inside_an_input_folder(tmp_path):
    (tmp_path / "trials").mkdir()
    with pytest.raises(OutputPathError, match="input --trials"):
        check_output_file(tmp_path / "trials" / "x.h5", inputs={"--trials": tmp_path / "trials"})


def test_check_output_dir(tmp_path):
    assert check_output_dir(tmp_path / "new") == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    assert check_output_dir(tmp_path / "empty") == tmp_path / "empty"
    run = tmp_path / "run"
    run.mkdir()
    (run / "report.json").write_text("{}")
    with pytest.raises(OutputPathError, match="--resume to continue it or --force"):
        check_output_dir(run)
    with pytest.raises(OutputPathError, match="pass --force"):
        check_output_dir(run, resume_flag=None)
    assert check_output_dir(run, resume=True) == run
    assert check_output_dir(run, force=True) == run
    with pytest.raises(OutputPathError, match="is a file"):
        check_output_dir(run / "report.json")
    with pytest.raises(OutputPathError, match="input --dataset"):
        check_output_dir(tmp_path / "new2", inputs={"--dataset": tmp_path / "new2" / "d.h5"})


def test_staged_outputs_replace_all_targets_only_on_success(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "sub" / "b.txt"
    a.write_text("old a")
    os.chmod(a, 0o640)
    with StagedOutputs() as outputs:
        ta, tb = outputs.file(a), outputs.file(b)
        assert ta.parent == a.parent and ta.suffix == ".txt"
        ta.write_text("new a")
        tb.write_text("new b")
        assert a.read_text() == "old a" and not b.exists()
    assert a.read_text() == "new a" and b.read_text() == "new b"
    assert oct(os.stat(a).st_mode & 0o777) == oct(0o640)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "b.txt", "sub"]


def test_staged_outputs_leave_everything_on_failure(tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("old a")
    with pytest.raises(RuntimeError), StagedOutputs() as outputs:
        outputs.file(a).write_text("new a")
        outputs.file(tmp_path / "new" / "deeper" / "b.txt").write_text("b")
        outputs.dir(tmp_path / "run").joinpath("x").write_text("x")
        raise RuntimeError("scoring failed")
    assert a.read_text() == "old a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"], "temporaries or folders left"


def test_staged_dir_replaces_an_existing_folder(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "old.pt").write_bytes(b"old")
    with StagedOutputs() as outputs:
        staged = outputs.dir(run)
        (staged / "new.pt").write_bytes(b"new")
        assert (run / "old.pt").exists()
    assert sorted(p.name for p in run.iterdir()) == ["new.pt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_staged_file_never_written_is_skipped(tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("old")
    with StagedOutputs() as outputs:
        outputs.file(a)
    assert a.read_text() == "old"


def test_sigterm_removes_staged_temporaries(tmp_path):
    code = (
        "import os, signal, sys, time\n"
        "from locmap.arguments import install_sigterm_handler\n"
        "from locmap.outputs import StagedOutputs\n"
        "install_sigterm_handler()\n"
        f"with StagedOutputs() as o:\n"
        f"    o.file({str(tmp_path / 'out.txt')!r}).write_text('half')\n"
        "    print('ready', flush=True)\n"
        "    time.sleep(30)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    assert len(list(tmp_path.iterdir())) == 1  # the temporary
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 143
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", [0, 1, 2**32 - 1])
def test_check_seed_accepts(value):
    assert check_seed(value) == value


@pytest.mark.parametrize("value", [-1, 2**32, 1.5, True, "3", None])
def test_check_seed_refuses(value):
    with pytest.raises(ConfigError, match="seeds?"):
        check_seed(value, name="seeds[0]")


@pytest.mark.parametrize(
    ("parse", "good", "bad"),
    [
        (seed, {"0": 0, "4294967295": 2**32 - 1}, ["-1", "4294967296", "1.5", "x"]),
        (positive_int, {"1": 1, "7": 7}, ["0", "-3", "2.0", ""]),
        (nonnegative_int, {"0": 0}, ["-1"]),
        (finite_float, {"-2.5": -2.5}, ["nan", "inf", "-inf", "abc"]),
        (positive_float, {"1e-3": 1e-3}, ["0", "-1", "nan"]),
        (fraction, {"0": 0.0, "1": 1.0, "0.2": 0.2}, ["1.01", "-0.1", "nan"]),
        (bounded_float(-180, 180), {"-180": -180.0, "90": 90.0}, ["180.5", "1e9", "nan"]),
    ],
)
def test_argument_types(parse, good, bad):
    for text, value in good.items():
        assert parse(text) == value
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)


def test_one_line_parser_errors(capsys):
    parser = OneLineArgumentParser(prog="locmap x")
    parser.add_argument("--seed", type=seed, required=True)
    with pytest.raises(SystemExit) as info:
        parser.parse_args(["--seed", "-4"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("locmap x: error: argument --seed:")


def test_a_staged_folder_gets_a_usual_mode(tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    os.chmod(old, 0o750)
    with StagedOutputs() as outputs:
        outputs.dir(old)
        outputs.dir(tmp_path / "new")
    new = tmp_path / "new"
    assert oct(os.stat(old).st_mode & 0o777) == oct(0o750)
    umask = os.umask(0)
    os.umask(umask)
    assert oct(os.stat(new).st_mode & 0o777) == oct(0o777 & ~umask)


def test_a_path_with_a_newline_is_one_line(tmp_path):
    from locmap.errors import DatasetFormatError

    bad = tmp_path / "a\nb"
    bad.mkdir()
    with pytest.raises(OutputPathError) as info:
        check_output_file(bad)
    assert "\n" not in str(info.value) and "a\\nb" in str(info.value)
    assert "\n" not in str(DatasetFormatError("bad", path="x\ny.h5"))
