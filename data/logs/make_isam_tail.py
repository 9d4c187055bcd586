"""Cut ``mars-v2-seed0-tail.h5`` out of the study's mars-v2 coverage log (see README.md).

    python data/logs/make_isam_tail.py PATH/TO/log.h5

``log.h5`` is the exploration stage's output of ``data/configs/study-full.toml`` on mars-v2,
seed 0 (``results/cache/explore/<key>/log.h5``, 208204 steps). The excerpt keeps its last
1404 steps (no depth frames, no RSSI): the odometry of its first step is zeroed, so that it starts
at rest, and its landmark observations are renumbered to the excerpt's steps.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from locmap.sensorlog import LandmarkObservations, read_sensorlog, write_sensorlog

FIRST_STEP = 206800


def main(src: str) -> None:
    """Write the excerpt of the log at ``src`` beside this script."""
    log = read_sensorlog(src, frames=False)
    a, b = FIRST_STEP, log.n_steps
    lm = log.landmarks
    keep = (lm.step >= a) & (lm.step < b)
    landmarks = LandmarkObservations(
        step=lm.step[keep] - a,
        range_m=lm.range_m[keep],
        bearing_rad=lm.bearing_rad[keep],
        id=lm.id[keep],
        elevation_rad=lm.elevation_rad[keep],
    )
    odom = log.odom_delta[a:b].copy()
    odom[0] = 0.0
    tail = dataclasses.replace(
        log,
        t=log.t[a:b],
        truth_xyz=log.truth_xyz[a:b],
        truth_quat_xyzw=log.truth_quat_xyzw[a:b],
        odom_delta=odom,
        imu_rpy=log.imu_rpy[a:b],
        imu_gyro=log.imu_gyro[a:b],
        landmarks=landmarks,
        rssi_dbm=None,  # not needed by the smoother: a smaller file
        rssi_anchors=None,
        survey_xy=None,
        survey_rssi_dbm=None,
        frames=None,
    )
    write_sensorlog(Path(__file__).with_name("mars-v2-seed0-tail.h5"), tail)


if __name__ == "__main__":
    main(sys.argv[1])
