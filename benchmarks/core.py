"""Core benchmarks: localizer step cost, TUM and SensorLog I/O, metrics. One JSON object a line.

Run: .venv/bin/python benchmarks/core.py
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from locmap.metrics import ate, rpe
from locmap.pipeline import bench_localize
from locmap.sensorlog import read_sensorlog, write_sensorlog
from locmap.testing import make_synthetic_log
from locmap.trajectory import read_tum, write_tum


def _best(fn, repeats=3):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    for row in bench_localize(None, repeats=3):
        print(json.dumps(row))
    log = make_synthetic_log(seed=0, n_steps=20000, n_landmarks=100)
    traj = log.truth_trajectory()
    with tempfile.TemporaryDirectory() as tmp:
        tum = Path(tmp) / "t.tum"
        h5 = Path(tmp) / "log.h5"
        w = _best(lambda: write_tum(tum, traj))
        r = _best(lambda: read_tum(tum))
        print(
            json.dumps(
                {
                    "bench": "tum_io",
                    "poses": len(traj),
                    "write_poses_per_s": len(traj) / w,
                    "read_poses_per_s": len(traj) / r,
                }
            )
        )
        w = _best(lambda: write_sensorlog(h5, log))
        r = _best(lambda: read_sensorlog(h5))
        print(
            json.dumps(
                {
                    "bench": "sensorlog_io",
                    "steps": log.n_steps,
                    "landmark_obs": len(log.landmarks),
                    "write_s": w,
                    "read_s": r,
                    "file_mb": h5.stat().st_size / 1e6,
                }
            )
        )
    a = _best(lambda: ate(traj, traj, align="se3"))
    b = _best(lambda: rpe(traj, traj, delta=5.0, delta_unit="m"))
    print(
        json.dumps(
            {"bench": "metrics", "poses": len(traj), "ate_se3_ms": 1e3 * a, "rpe_5m_ms": 1e3 * b}
        )
    )


if __name__ == "__main__":
    main()
