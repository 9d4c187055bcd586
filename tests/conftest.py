"""Shared fixtures: the synthetic SensorLog of locmap.testing, small enough for every test."""

from __future__ import annotations

import pytest

from locmap.testing import make_synthetic_log


@pytest.fixture(scope="session")
def synthetic_log():
    """A 300-step loop log with landmarks, RSSI anchors and odometry noise (seed 0)."""
    return make_synthetic_log(seed=0)


@pytest.fixture(scope="session")
def short_log():
    """A 120-step loop log (seed 1)."""
    return make_synthetic_log(seed=1, n_steps=120)
