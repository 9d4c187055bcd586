"""Output cases of the mapping commands (see cases.py): ``map`` (its --out and its --png).

The inputs are a 40-step synthetic loop with five 40 x 30 depth frames. The late failures
include a map that is built and then cannot be scored (its truth lies elsewhere).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .cases import Case, Setup


def _inputs(tmp: Path) -> dict[str, Path]:
    from locmap.sensorlog import write_sensorlog
    from locmap.testing import make_synthetic_log
    from locmap.trajectory import write_tum
    from mapping.synthetic import AnalyticTerrain, attach_frames, default_camera

    terrain = AnalyticTerrain()
    K, T = default_camera(40, 30)
    log = make_synthetic_log(seed=3, n_steps=40, noiseless=True, n_anchors=0, n_landmarks=0)
    log = attach_frames(log, terrain, every=8, K=K, T_base_cam=T, shape=(30, 40))
    traj = log.truth_trajectory()
    truth = terrain.height_map((-2.0, 8.0, -12.0, -3.0), 0.1)
    covs = np.tile(np.diag([0.01, 0.01, 0.001]), (len(traj), 1, 1))
    covs[3, 1, 1] = -0.01  # a negative variance
    paths = {
        "log": write_sensorlog(tmp / "run.h5", log),
        "tum": write_tum(tmp / "truth.tum", traj),
        "truth": tmp / "truth.npz",
        "nan_truth": tmp / "nan-truth.npz",
        "far_truth": tmp / "far-truth.npz",
        "cov": tmp / "bad-cov.npy",
    }
    truth.save(paths["truth"])
    dataclasses.replace(truth, z=np.full_like(truth.z, np.nan)).save(paths["nan_truth"])
    terrain.height_map((500.0, 505.0, 500.0, 505.0), 0.1).save(paths["far_truth"])
    np.save(paths["cov"], covs)
    return paths


def _late(p: dict[str, Path], base: list[str], outputs) -> dict:
    """The late failures of a map command line; ``outputs(out)`` names the outputs."""
    return {
        "all-nan-truth": lambda out: [*base, *outputs(out), "--truth", str(p["nan_truth"])],
        # built over the frames, then scored against a truth that shares no cell with it
        "truth-elsewhere": lambda out: [
            *base,
            *outputs(out),
            "--truth",
            str(p["far_truth"]),
            "--bounds",
            "-2",
            "8",
            "-12",
            "-3",
        ],
        "negative-cov": lambda out: [
            "map",
            "--log",
            str(p["log"]),
            "--traj",
            str(p["tum"]),
            "--cov",
            str(p["cov"]),
            *outputs(out),
        ],
        "png-is-the-log": lambda out: [*base, *outputs(out), "--png", str(p["log"])],
    }


LATE = ("all-nan-truth", "truth-elsewhere", "negative-cov", "png-is-the-log")


def _map(tmp: Path) -> Setup:
    p = _inputs(tmp)
    base = ["map", "--log", str(p["log"]), "--localizer", "ground-truth", "--resolution", "0.1"]

    def outputs(out):
        return ["--out", out]

    return Setup(
        argv=lambda out: [*base, *outputs(out), "--truth", str(p["truth"])],
        inputs=[p["log"], p["truth"]],
        late=_late(p, base, outputs),
    )


def _map_png(tmp: Path) -> Setup:
    p = _inputs(tmp)
    base = ["map", "--log", str(p["log"]), "--localizer", "ground-truth", "--resolution", "0.1"]
    npz = str(tmp / "map.npz")

    def outputs(out):
        return ["--out", npz, "--png", out]

    late = _late(p, base, outputs)
    del late["png-is-the-log"]
    late["png-is-the-out"] = lambda out: [*base, "--out", out, "--png", out]
    return Setup(
        argv=lambda out: [*base, *outputs(out), "--truth", str(p["truth"])],
        inputs=[p["log"], p["truth"]],
        late=late,
    )


CASES = [
    Case("map", "file", _map, suffix=".npz", late=LATE),
    Case(
        "map-png",
        "file",
        _map_png,
        suffix=".png",
        option="--png",
        late=("all-nan-truth", "truth-elsewhere", "negative-cov", "png-is-the-out"),
    ),
]
