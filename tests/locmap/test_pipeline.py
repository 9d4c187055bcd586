import json

import matplotlib.image as mpimg
import numpy as np
import pytest

from locmap.cli import main
from locmap.pipeline import DEMO_LOCALIZERS, bench_localize, format_table, run_demo
from locmap.trajectory import read_tum


def test_demo_writes_outputs_and_orders_error(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert "| localizer |" in out and "trajectories.png" in out
    rows = json.loads((tmp_path / "demo" / "table.json").read_text())
    assert [r["localizer"] for r in rows] == [label for label, _, _ in DEMO_LOCALIZERS]
    ate = {r["localizer"]: r["ate_rmse_m"] for r in rows}
    assert ate["ground-truth"] == pytest.approx(0.0, abs=1e-12)
    # the dial: more drift, more error
    assert (
        0
        < ate["perturbed-truth(0.01)"]
        < ate["perturbed-truth(0.03)"]
        < ate["perturbed-truth(0.10)"]
    )
    for label, _, _ in DEMO_LOCALIZERS:
        assert len(read_tum(tmp_path / "demo" / f"{label}.tum")) == 600
    img = mpimg.imread(tmp_path / "demo" / "trajectories.png")
    assert img.ndim == 3 and img.shape[0] > 200 and img.std() > 0.01  # a picture, not blank


def test_demo_is_deterministic(tmp_path):
    a = run_demo(tmp_path / "a", seed=3, n_steps=80, progress=False)
    b = run_demo(tmp_path / "b", seed=3, n_steps=80, progress=False)
    for label, _, _ in DEMO_LOCALIZERS:
        assert (tmp_path / "a" / f"{label}.tum").read_bytes() == (
            tmp_path / "b" / f"{label}.tum"
        ).read_bytes()
    assert [r["ate_rmse_m"] for r in a["rows"]] == [r["ate_rmse_m"] for r in b["rows"]]


def test_format_table():
    text = format_table([{"a": "x", "b": 0.123456}, {"a": "y", "b": 2.0}])
    assert text.splitlines() == ["| a | b |", "|---|---|", "| x | 0.1235 |", "| y | 2 |"]
    assert format_table([]) == "(no results)"


def test_bench_localize_on_synthetic_log():
    rows = bench_localize(None, ["ground-truth"], repeats=1)
    assert rows[0]["steps"] == 600 and np.isfinite(rows[0]["ms_per_step"])
