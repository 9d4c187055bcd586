"""The v1 rover drive against the thesis's cues (issue 18): brake, launch, slope, obstacles.

Slopes are made by tilting gravity over flat ground (the same contact physics as a tilted
plane, without building one); obstacles are static boxes placed in the rover's path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.sim.rover import Rover, RoverParams
from locmap.sim.world import World
from locmap.sim.worlds import EFFORT_ROVER, V1_PHYSICS_HZ
from traversability.data.trials import TrialParams, _drive

V0_ROVER = RoverParams()


def _plane(rover: RoverParams, slope_deg: float = 0.0) -> World:
    """Flat ground (a 12 m x 6 m local world) with gravity tilted: uphill along +x.

    At the physics rate of the rover's world version (v0 60 Hz, v1 120 Hz).
    """
    hz = V1_PHYSICS_HZ if rover.drive_model == "effort" else 60.0
    w = World(
        "flat-v0",
        region=(-6, 6, -3, 3),
        collision_resolution_m=0.1,
        rover=rover,
        physics_hz=hz,
    )
    g, th = w.spec.gravity_m_s2, math.radians(slope_deg)
    w._p.setGravity(-g * math.sin(th), 0.0, -g * math.cos(th), physicsClientId=w.client)
    return w


def _speed(w: World) -> float:
    lin, _ = w._p.getBaseVelocity(w.rover.body, physicsClientId=w.client)
    return float(np.linalg.norm(lin))


def _rest_speed(rover: RoverParams, slope_deg: float) -> float:
    """Largest speed over 5 s after 8 s at a zero command on the slope."""
    with _plane(rover, slope_deg) as w:
        w.teleport(-4.0, 0.0, 0.0)
        w.settle(8.0)
        speeds = []
        for _ in range(20):
            w.run_for(0.25)
            speeds.append(_speed(w))
        return max(speeds)


def _launch(rover: RoverParams, slope_deg: float = 0.0, distance_m: float = 4.614):
    """(largest wheel slip in the first 1.5 s [m/s], time to drive ``distance_m`` [s])."""
    with _plane(rover, slope_deg) as w:
        w.teleport(-4.5, 0.0, 0.0)
        w.settle(3.0)
        pb, c, body = w._p, w.client, w.rover.body
        x0 = pb.getBasePositionAndOrientation(body, physicsClientId=c)[0][0]
        w.rover.drive(1.5, 0.0)
        slip, t = 0.0, 0.0
        while t < 15.0:
            w.step(1)
            t += w.dt
            if t <= 1.5:
                _, wheel_speed = w.rover.joint_states()
                rim = float(np.mean(wheel_speed)) * rover.wheel_radius_m
                slip = max(slip, rim - _speed(w))
            if pb.getBasePositionAndOrientation(body, physicsClientId=c)[0][0] - x0 >= distance_m:
                return slip, t
        return slip, math.inf


def test_the_brake_holds_the_rover_on_25_degrees():
    assert _rest_speed(EFFORT_ROVER, 25.0) < 0.002
    # the v0 zero-speed velocity motor creeps at about the 0.01 m/s rest threshold
    assert _rest_speed(V0_ROVER, 25.0) > 0.008


def test_the_launch_does_not_spin_the_wheels_on_flat_ground():
    slip_v1, _ = _launch(EFFORT_ROVER)
    slip_v0, _ = _launch(V0_ROVER)
    assert slip_v1 < 0.15, slip_v1  # stated bound: a tenth of the 1.5 m/s command
    assert slip_v0 > 1.0, slip_v0  # v0: a second of nearly full spin


def test_the_traversal_time_grows_with_the_uphill_slope():
    times = [_launch(EFFORT_ROVER, s)[1] for s in (0.0, 10.0, 20.0)]
    assert times[0] < times[1] < times[2], times
    assert 3.5 < times[0] < 5.5 and times[2] > 1.4 * times[0], times
    v0 = [_launch(V0_ROVER, s)[1] for s in (0.0, 20.0)]
    assert v0[1] < 1.2 * v0[0], v0  # the v0 rover hardly feels the slope


def _drive_at_rock(height_m: float, **params) -> tuple[str, float]:
    """(fail type, time) of a drive with a 1 m wide rock of ``height_m`` between the wheels."""
    with World("flat-v0", region=(-6, 6, -3, 3), rover=EFFORT_ROVER, physics_hz=V1_PHYSICS_HZ) as w:
        pb, c = w._p, w.client
        half = [0.4, 0.5, 0.5 * height_m]  # 0.8 m long, 1 m wide: fits between the tyres
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        pb.createMultiBody(0, shape, basePosition=[0.0, 0.0, half[2]], physicsClientId=c)
        w.teleport(-2.5, 0.0, 0.0)
        w.settle(2.0)
        fail, t, *_ = _drive(w, TrialParams(**{"time_limit_s": 10.0, **params}))
        return fail, t


@pytest.mark.parametrize(("height_m", "expected"), [(0.3, "none"), (0.7, "timeout")])
def test_a_rock_taller_than_the_clearance_blocks_the_chassis(height_m, expected):
    # the wheels pass beside the rock; the chassis bottom is 0.45 m above the ground
    fail, t = _drive_at_rock(height_m, blocked_after_s=math.inf)
    assert fail == expected
    assert t == pytest.approx(10.0) if expected == "timeout" else t < 10.0


def test_a_blocked_drive_ends_early_with_the_same_verdict():
    fail, t = _drive_at_rock(0.7, blocked_after_s=3.0)
    # 2.5 m to the rock at most 1.5 m/s, then 3 s without progress
    assert fail == "timeout" and 4.0 < t < 8.0, t
    assert _drive_at_rock(0.3, blocked_after_s=3.0)[0] == "none"


@pytest.mark.parametrize("value", [0.0, -1.0, "3"])
def test_a_bad_blocked_time_is_refused(value):
    from locmap.errors import ConfigError

    with pytest.raises(ConfigError, match="blocked_after_s"):
        TrialParams(blocked_after_s=value)


def _drive_trace(tiny_world: World) -> tuple[bytes, int]:
    """Pose and velocity bytes of every step of a turn, a straight run and a stop on tiny-v3's
    rough ground; and how many steps computed the wheel set points again."""
    import locmap.sim.rover as rover_module

    calls = 0
    steer = rover_module.four_wheel_steering

    def counted(*args, **kwargs):
        nonlocal calls
        calls += 1
        return steer(*args, **kwargs)

    pb, c = tiny_world._p, tiny_world.client
    out = []
    rover_module.four_wheel_steering = counted
    try:
        tiny_world.teleport(-1.0, 0.0, 0.3)
        for linear, yaw_rate, steps in ((1.0, 0.3, 240), (1.5, 0.0, 600), (0.0, 0.0, 300)):
            tiny_world.rover.drive(linear, yaw_rate)
            for _ in range(steps):
                tiny_world.step(1)
                pos, quat = pb.getBasePositionAndOrientation(
                    tiny_world.rover.body, physicsClientId=c
                )
                lin, ang = pb.getBaseVelocity(tiny_world.rover.body, physicsClientId=c)
                out.append(np.array([*pos, *quat, *lin, *ang]))
    finally:
        rover_module.four_wheel_steering = steer
    return np.concatenate(out).tobytes(), calls


def test_the_effort_drive_skips_an_unchanged_command_without_changing_the_physics(monkeypatch):
    # Independent truth: the same drive with the shortcut turned off (the set points
    # computed and sent again before every step, as before the shortcut existed).
    def world():
        return World("tiny-v3", region=(-5, 5, -5, 5), collision_resolution_m=0.05)

    with world() as w:
        fast, fast_calls = _drive_trace(w)
    original = Rover.update

    def full_update(self, dt):
        self._ramp_sent = None  # never "the command sent last": the full path every step
        original(self, dt)

    monkeypatch.setattr(Rover, "update", full_update)
    with world() as w:
        full, full_calls = _drive_trace(w)
    assert fast == full  # bit for bit
    # the shortcut was taken: once the ramp holds, the set points are not recomputed
    assert full_calls > 1000 and fast_calls < full_calls / 2
