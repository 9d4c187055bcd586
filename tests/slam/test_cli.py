"""`locmap bench slam`: JSON lines and a table; user errors exit 2."""

from __future__ import annotations

import json

from locmap.cli import main


def test_bench_slam_quick_prints_json_lines_and_tables(capsys):
    assert main(["bench", "slam", "--quick", "--what", "ekf", "--what", "isam2"]) == 0
    out = capsys.readouterr().out
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    kinds = {r["bench"] for r in rows}
    assert kinds == {"ekf_scaling", "ekf3d_step", "isam2_steps", "isam2_growth"}
    ekf = [r for r in rows if r["bench"] == "ekf_scaling"]
    assert [r["landmarks"] for r in ekf] == [10, 50]
    assert all(r["update_ms"] > 0 and r["filterpy_update_ms"] > 0 for r in ekf)
    # the 3-D row at the size of issue 19's target (2 ms per update at K = 500)
    (e3,) = [r for r in rows if r["bench"] == "ekf3d_step"]
    assert e3["landmarks"] == 500 and e3["three_d"] and e3["state_dim"] == 4 + 3 * 500
    assert e3["update_ms"] > 0 and e3["planar_update_ms"] > 0
    assert "| landmarks | state_dim |" in out
    isam = {(r["mode"], r["association"]): r for r in rows if r["bench"] == "isam2_steps"}
    assert set(isam) == {(m, a) for m in ("planar", "3d") for a in ("known", "nn")}
    assert all(r["steps"] == 60 and r["median_cpu_ms"] > 0 for r in isam.values())
    for a in ("known", "nn"):
        r3, r2 = isam[("3d", a)], isam[("planar", a)]
        assert r3["ratio_to_planar"] == r3["median_cpu_ms"] / r2["median_cpu_ms"]
    # batched updates: the same graph, so the same smoothed path to a few mm
    one, ten = (r for r in rows if r["bench"] == "isam2_growth")
    assert (one["update_every"], ten["update_every"]) == (1, 10)
    assert one["ratio_to_first"] == 1.0 and ten["ratio_to_first"] > 0
    assert ten["growth"] == ten["last_tenth_ms"] / ten["first_tenth_ms"]
    assert abs(ten["ate_m"] - one["ate_m"]) < 5e-3


def test_bench_slam_on_a_log_file(tmp_path, capsys):
    from locmap.sensorlog import write_sensorlog
    from slam.scenarios import pythonrobotics_log

    path = write_sensorlog(tmp_path / "pr.h5", pythonrobotics_log(0, duration_s=10.0))
    assert (
        main(["bench", "slam", "--log", str(path), "--what", "isam2", "--quick", "--no-table"]) == 0
    )
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    on_log = [r for r in rows if r["bench"] == "slam_log"]
    assert {r["localizer"] for r in on_log} == {
        "dead-reckoning",
        "ekf-slam",
        "fastslam1",
        "fastslam2",
        "isam2",
    }
    dr = next(r for r in on_log if r["localizer"] == "dead-reckoning")
    assert dr["lm_rmse_m"] is None  # NaN is printed as null: strict JSON
    assert all(r["ate_m"] < dr["ate_m"] for r in on_log if r["localizer"] != "dead-reckoning")


def test_bench_slam_missing_log_exits_2(tmp_path, capsys):
    assert main(["bench", "slam", "--log", str(tmp_path / "nope.h5")]) == 2
    err = capsys.readouterr().err
    assert "nope.h5" in err and len(err.strip().splitlines()) == 1


def test_bench_slam_bad_runs_exits_2(capsys):
    try:
        rc = main(["bench", "slam", "--runs", "0", "--what", "accuracy"])
    except SystemExit as exc:  # argparse refuses the value (locmap.arguments.positive_int)
        rc = exc.code
    assert rc == 2
    assert "--runs" in capsys.readouterr().err
