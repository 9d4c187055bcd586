"""``locmap train`` and ``locmap baselines`` through locmap.cli.main."""

from __future__ import annotations

import json

import numpy as np
import pytest

from locmap.cli import main
from traversability.data.dataset_io import write_strip_dataset

from .._data import small_strips


def _dataset(tmp_path):
    return write_strip_dataset(tmp_path / "strips.h5", small_strips().subset(np.arange(120)))


def test_train_and_resume(tmp_path, capsys):
    data = _dataset(tmp_path)
    out = tmp_path / "run"
    args = [
        "train",
        "--dataset",
        str(data),
        "--model",
        "compact",
        "--task",
        "classification",
        "--out",
        str(out),
        "--epochs",
        "1",
        "--batch-size",
        "32",
        "--json",
    ]
    assert main(args) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["model"] == "compact" and 0 <= row["accuracy"] <= 1 and row["strips_per_s"] > 0
    assert row["training"]["epochs_run"] == 1
    for name in ("best.pt", "last.pt", "report.json", "report.md", "accuracy.png", "time_hist.png"):
        assert (out / name).is_file(), name
    args[args.index("--epochs") + 1] = "2"
    assert main([*args, "--resume"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["training"]["epochs_run"] == 2


def test_baselines_command(tmp_path, capsys):
    data = _dataset(tmp_path)
    out = tmp_path / "b"
    assert (
        main(
            [
                "baselines",
                "--dataset",
                str(data),
                "--out",
                str(out),
                "--method",
                "roughness",
                "--method",
                "max-height",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "| roughness | ordinary |" in text and "| max-height | optimal |" in text
    rows = json.loads((out / "report.json").read_text())["rows"]
    assert len(rows) == 2 * 2 * 2


def test_user_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"nope")
    assert main(["baselines", "--dataset", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "bad.h5" in capsys.readouterr().err
    assert (
        main(
            ["train", "--dataset", "synthetic:40", "--model", "nope", "--out", str(tmp_path / "y")]
        )
        == 2
    )
    assert "unknown model" in capsys.readouterr().err


def test_default_model_constant_matches_registry_and_parser_does_not_import_torch():
    import subprocess
    import sys

    from traversability.learn import cli as trav_cli
    from traversability.learn.models import DEFAULT_MODEL

    assert trav_cli._DEFAULT_MODEL == DEFAULT_MODEL
    code = "import sys, locmap.cli as c; c.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_train_model_kwargs_reach_the_checkpoint(tmp_path, capsys):
    from traversability.learn.checkpoints import load_trained_model

    data = _dataset(tmp_path)
    out = tmp_path / "wide"
    kw = '{"widths": [8, 16, 24], "depths": [1, 1, 2]}'
    args = ["train", "--dataset", str(data), "--out", str(out), "--epochs", "1"]
    assert main([*args, "--model-kwargs", kw]) == 0
    capsys.readouterr()
    net = load_trained_model(out / "best.pt")
    assert list(net.config()["build_kwargs"]["widths"]) == [8, 16, 24]
    assert net.backbone.num_features == 2 * 24 * 5 * 3  # max and mean, 5 columns, 3 bands
    # a JSON value that is not an object, or not JSON at all, is refused by the parser
    for bad in ("[1, 2]", "{widths"):
        with pytest.raises(SystemExit) as exc:
            main([*args, "--model-kwargs", bad])
        assert exc.value.code == 2
        assert "--model-kwargs" in capsys.readouterr().err


def test_checkpoints_record_the_resolved_architecture():
    from traversability.learn.models import create_model, model_build_kwargs

    net = create_model("compact", "classification")
    assert net.config()["build_kwargs"] == model_build_kwargs("compact")
    assert model_build_kwargs("compact")["widths"] == (24, 48, 64)
    assert model_build_kwargs("compact", widths=(8, 8, 8))["widths"] == (8, 8, 8)
    assert model_build_kwargs("resnet50") == {"drop_path_rate": 0.0}
