"""Fixtures of the SLAM tests: the localizers registered under their names."""

from __future__ import annotations

import pytest

from locmap.localization import register


@pytest.fixture(scope="session", autouse=True)
def _slam_registered():
    # the entry points of pyproject.toml do this in an installed tree; the modules also
    # register on import, which this makes explicit (with their family: the registry keeps
    # this entry for the rest of the session, and test_study reads the family)
    from slam.ekf import EKFSlam
    from slam.fastslam import FastSLAM1, FastSLAM2
    from slam.isam import ISAM2Slam

    for cls in (EKFSlam, FastSLAM1, FastSLAM2, ISAM2Slam):
        register(cls.name, cls, overwrite=True, family="slam")
