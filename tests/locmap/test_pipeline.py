import json

import matplotlib.image as mpimg
import numpy as np
import pytest

from locmap.cli import main
from locmap.pipeline import (
    DEMO_LOCALIZERS,
    DemoConfig,
    bench_localize,
    format_table,
    run_demo,
)
from locmap.trajectory import read_tum


def test_demo_writes_outputs_and_orders_error(tmp_path, capsys):
    assert (
        main(
            [
                "demo",
                "--out",
                str(tmp_path / "demo"),
                "--set",
                "n_steps=300",
                "--set",
                "frame_every=10",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "| localizer |" in out and "trajectories.png" in out
    rows = json.loads((tmp_path / "demo" / "table.json").read_text())
    assert [r["localizer"] for r in rows] == [spec.label for spec in DEMO_LOCALIZERS]
    assert (tmp_path / "demo" / "config.resolved.toml").exists()
    ate = {r["localizer"]: r["ate_rmse_m"] for r in rows}
    assert ate["ground-truth"] == pytest.approx(0.0, abs=1e-12)
    # the dial: more drift, more error
    assert (
        0
        < ate["perturbed-truth(0.01)"]
        < ate["perturbed-truth(0.03)"]
        < ate["perturbed-truth(0.10)"]
    )
    for spec in DEMO_LOCALIZERS:
        assert len(read_tum(tmp_path / "demo" / f"{spec.label}.tum")) == 300
    # the chain: ground truth maps the analytic surface to the depth quantisation, and the
    # map error grows with the localization error
    rmse = {r["localizer"]: r["map_rmse_m"] for r in rows}
    assert rmse["ground-truth"] < 1e-3
    assert rmse["ground-truth"] < rmse["perturbed-truth(0.01)"] < rmse["perturbed-truth(0.10)"]
    assert (tmp_path / "demo" / "maps.png").exists()
    assert (tmp_path / "demo" / "map_error_vs_ate.png").exists()
    img = mpimg.imread(tmp_path / "demo" / "trajectories.png")
    assert img.ndim == 3 and img.shape[0] > 200 and img.std() > 0.01  # a picture, not blank


def test_demo_is_deterministic(tmp_path):
    cfg = DemoConfig(seed=3, n_steps=80, frame_every=20)
    a = run_demo(tmp_path / "a", cfg, progress=False)
    b = run_demo(tmp_path / "b", cfg, progress=False)
    for spec in DEMO_LOCALIZERS:
        assert (tmp_path / "a" / f"{spec.label}.tum").read_bytes() == (
            tmp_path / "b" / f"{spec.label}.tum"
        ).read_bytes()
    assert [r["ate_rmse_m"] for r in a["rows"]] == [r["ate_rmse_m"] for r in b["rows"]]


def test_format_table():
    text = format_table([{"a": "x", "b": 0.123456}, {"a": "y", "b": 2.0}])
    assert text.splitlines() == ["| a | b |", "|---|---|", "| x | 0.1235 |", "| y | 2 |"]
    assert format_table([]) == "(no results)"


def test_bench_localize_on_synthetic_log():
    rows = bench_localize(None, ["ground-truth"], repeats=1)
    assert rows[0]["steps"] == 600 and np.isfinite(rows[0]["ms_per_step"])


def test_demo_config_file_and_overrides(tmp_path, capsys):
    cfg = tmp_path / "demo.toml"
    cfg.write_text(
        'seed = 2\nn_steps = 60\n[[localizers]]\nlabel = "dr"\nname = "dead-reckoning"\n'
        '[[localizers]]\nlabel = "pt"\nname = "perturbed-truth"\n'
        "[localizers.params]\ndrift_xy_per_m = 0.05\n"
    )
    out = tmp_path / "o"
    assert main(["demo", "--config", str(cfg), "--out", str(out), "--set", "n_steps=40"]) == 0
    rows = json.loads((out / "table.json").read_text())
    assert [r["localizer"] for r in rows] == ["dr", "pt"]
    assert "n_steps = 40" in (out / "config.resolved.toml").read_text()
    assert len(read_tum(out / "pt.tum")) == 40
    capsys.readouterr()
    bad = tmp_path / "bad.toml"
    bad.write_text('[[localizers]]\nlabel = "x"\nname = "no-such"\n')
    assert main(["demo", "--config", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "unknown localizer 'no-such'" in capsys.readouterr().err
    assert not (tmp_path / "b" / "table.json").exists()
    bad.write_text("sed = 3\n")
    assert main(["demo", "--config", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "did you mean 'seed'" in capsys.readouterr().err
