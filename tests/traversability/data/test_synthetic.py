"""Synthetic strips: determinism, class balance, and labels that follow the rover's geometry."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.errors import ConfigError
from traversability.data.dataset import FAIL_TYPES, RESOLUTION
from traversability.data.synthetic import (
    SyntheticParams,
    label_strips,
    make_separable_strips,
    make_synthetic_strips,
)

X = (np.arange(80) + 0.5) * RESOLUTION
Y = (np.arange(170) + 0.5) * RESOLUTION
LEFT_TRACK_X = 2.0 - 1.87325 / 2
RIGHT_TRACK_X = 2.0 + 1.87325 / 2
# no capability jitter and no time noise: the rules apply exactly
EXACT = SyntheticParams(jitter=0.0, time_noise=0.0)


def _box(z, x0, x1, y0, y1, h):
    z[np.ix_((Y >= y0) & (Y < y1), (X >= x0) & (X < x1))] += h
    return z


def test_same_seed_same_bytes_other_seed_differs():
    a = make_synthetic_strips(30, seed=5, variance=True, unknown_fraction=0.05)
    b = make_synthetic_strips(30, seed=5, variance=True, unknown_fraction=0.05)
    c = make_synthetic_strips(30, seed=6, variance=True, unknown_fraction=0.05)
    assert a.strips.tobytes() == b.strips.tobytes()
    assert np.array_equal(a.variance, b.variance, equal_nan=True)
    assert np.array_equal(a.time_s, b.time_s, equal_nan=True)
    assert a.strips.tobytes() != c.strips.tobytes()
    assert 0.01 < a.unknown_fraction < 0.12


def test_default_balance_and_times():
    ds = make_synthetic_strips(1500, seed=11)
    assert 0.85 <= ds.positive_rate <= 0.95
    t = ds.time_s[ds.success]
    assert t.min() >= 3.0 and 3.5 < np.median(t) < 8.0
    # several failure kinds occur
    assert len(set(ds.fail_type_names[~ds.success])) >= 2


def test_flat_ground_takes_the_straight_drive_time():
    z = np.zeros((1, 170, 80), np.float32)
    ok, t, fail = label_strips(z, params=EXACT)
    assert ok[0] and fail[0] == 0
    assert t[0] == pytest.approx(4.614 / 1.5 + 0.3, abs=1e-3)


def test_wall_across_both_tracks_times_out():
    z = _box(np.zeros((170, 80), np.float32), 0.0, 4.0, 4.0, 4.5, 0.4)[None]
    ok, t, fail = label_strips(z, params=EXACT)
    assert not ok[0] and FAIL_TYPES[fail[0]] == "timeout" and np.isnan(t[0])


def test_rock_in_one_track_deflects_the_heading_but_not_beside_the_tracks():
    rock = _box(
        np.zeros((170, 80), np.float32), LEFT_TRACK_X - 0.15, LEFT_TRACK_X + 0.15, 4, 4.3, 0.3
    )
    beside = _box(np.zeros((170, 80), np.float32), 0.0, 0.3, 4, 4.3, 0.3)  # outside the rover
    under = _box(np.zeros((170, 80), np.float32), 1.9, 2.1, 4, 4.3, 0.3)  # below the clearance
    ok, _, fail = label_strips(np.stack([rock, beside, under]), params=EXACT)
    assert FAIL_TYPES[fail[0]] == "heading"
    assert ok[1] and ok[2]


def test_high_centre_and_tilt():
    belly = _box(np.zeros((170, 80), np.float32), 1.8, 2.2, 4, 4.5, 0.5)
    tilt = np.broadcast_to(np.tan(np.radians(35)) * (X - 2.0), (170, 80)).astype(np.float32)
    _, _, fail = label_strips(np.stack([belly, tilt]), params=EXACT)
    assert [FAIL_TYPES[f] for f in fail] == ["timeout", "overturn"]


def test_uphill_is_slower():
    up = np.broadcast_to(np.tan(np.radians(10)) * Y[:, None], (170, 80)).astype(np.float32)
    _, t, _ = label_strips(np.stack([np.zeros_like(up), up]), params=EXACT)
    slope = np.tan(np.radians(10))
    # slope term, plus each track climbing 0.3 m * slope per wheel contact above 3 cm
    expected = t[0] + 8.0 * slope + 2 * 6.0 * (0.3 * slope - 0.03)
    assert t[1] == pytest.approx(expected, abs=1e-3)


def test_separable_and_bad_params():
    ds = make_separable_strips(6)
    assert list(ds.success) == [True, False] * 3
    with pytest.raises(ConfigError):
        make_synthetic_strips(5, params=SyntheticParams(rock_radius_m=(0.5, 0.1)))
    with pytest.raises(ConfigError):
        make_synthetic_strips(0)
