"""The four-wheel-steering conversion (closed-form geometry) and the rover in pybullet."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from locmap.errors import ConfigError
from locmap.sim.rover import RoverParams, four_wheel_steering, rover_urdf

P = RoverParams()


def _icr_lines(cmd, params):
    """For each wheel: a point (its position) and the direction of its axle line."""
    xy = params.wheel_xy()
    a = cmd.steering_rad
    axle_dir = np.column_stack([-np.sin(a), np.cos(a)])  # perpendicular to the rolling direction
    return xy, axle_dir


def test_table_5_3_geometry():
    assert (P.length_m, P.width_m, P.wheel_radius_m) == (2.286, 2.2098, 0.275)
    assert (P.track_m, P.wheelbase_m, P.wheel_steering_y_offset_m) == (1.87325, 1.5748, 0.0)
    assert P.tyre_width_m == pytest.approx(2.2098 - 1.87325)
    xy = P.wheel_xy()
    assert np.allclose(np.abs(xy), [0.7874, 0.936625])


@pytest.mark.parametrize("v", [0.3, 1.5, -1.0])
def test_straight_line_equal_speeds_zero_angles(v):
    cmd = four_wheel_steering(v, 0.0, P)
    assert np.array_equal(cmd.steering_rad, np.zeros(4))
    assert np.allclose(cmd.wheel_speed_rad_s, v / P.wheel_radius_m)


@pytest.mark.parametrize(("v", "w"), [(1.0, 0.3), (1.5, -0.5), (0.5, 0.4), (-0.8, 0.2)])
def test_turn_has_one_instantaneous_centre(v, w):
    cmd = four_wheel_steering(v, w, P)
    xy, axle = _icr_lines(cmd, P)
    icr = np.array([0.0, v / w])
    for k in range(4):
        # the centre lies on every wheel's axle line: (icr - p) parallel to the axle
        d = icr - xy[k]
        cross = d[0] * axle[k, 1] - d[1] * axle[k, 0]
        assert abs(cross) < 1e-12 * max(1.0, np.linalg.norm(d))
        # and every wheel rolls at yaw rate times its distance to the centre
        assert abs(cmd.wheel_speed_rad_s[k]) * P.wheel_radius_m == pytest.approx(
            abs(w) * np.linalg.norm(d), rel=1e-12
        )
        assert np.sign(cmd.wheel_speed_rad_s[k]) == np.sign(v)
    # front and rear steer symmetrically
    assert np.allclose(cmd.steering_rad[2:], -cmd.steering_rad[:2])


@pytest.mark.parametrize("w", [3.0, -3.0])
def test_in_place_limit_gives_right_angles(w):
    v = 0.5  # |2 v| = 1.0 <= |w| * track = 5.6: the centre would lie between the wheels
    cmd = four_wheel_steering(v, w, P)
    s = math.copysign(math.pi / 2, w)
    assert np.allclose(cmd.steering_rad, [s, s, -s, -s])


def test_zero_command_keeps_steering_and_stops():
    prev = np.array([0.1, 0.2, -0.1, -0.2])
    cmd = four_wheel_steering(0.0, 0.5, P, previous_steering_rad=prev)
    assert np.array_equal(cmd.steering_rad, prev)
    assert np.array_equal(cmd.wheel_speed_rad_s, np.zeros(4))


def test_bad_parameters():
    with pytest.raises(ConfigError, match="wheel_radius_m"):
        RoverParams(wheel_radius_m=0.0)
    with pytest.raises(ConfigError, match="finite"):
        four_wheel_steering(float("nan"), 0.0)


def test_urdf_numbers_are_plain_floats():
    text = rover_urdf(P)
    assert "np." not in text
    for val in re.findall(r'(?:xyz|size|value|radius|length)="([^"]+)"', text):
        [float(x) for x in val.split()]
    assert text.count("<joint ") == 8


def test_loaded_rover_wheels_at_table_positions():
    from locmap.sim.rover import Rover
    from locmap.sim.world import import_pybullet

    pb = import_pybullet()
    c = pb.connect(pb.DIRECT)
    try:
        r = Rover.load(pb, c, P, position=(1.0, 2.0, 3.0))
        pos = r.wheel_positions()
        expect = P.wheel_centers_base() + np.array([1.0, 2.0, 3.0])
        assert np.allclose(pos, expect, atol=1e-9)
    finally:
        pb.disconnect(c)
