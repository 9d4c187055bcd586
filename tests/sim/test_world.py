"""The pybullet world: heightfield placement, rocks, determinism, the rover driving."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.sim.world import World, import_pybullet


@pytest.fixture(scope="module")
def flat():
    w = World("flat-v0", start=(-4.0, 0.0, 0.0))
    yield w
    w.close()


def _ray_z(world, x, y):
    pb = import_pybullet()
    hits = pb.rayTestBatch(
        [[a, b, 50.0] for a, b in zip(x, y)],
        [[a, b, -50.0] for a, b in zip(x, y)],
        physicsClientId=world.client,
    )
    return np.array([h[3][2] if h[0] >= 0 else np.nan for h in hits]), [h[0] for h in hits]


def test_heightfield_vertices_on_cell_centres():
    region = (-3.0, 2.0, -1.5, 2.5)
    with World("tiny-v0", region=region, collision_resolution_m=0.05, rocks="baked") as w:
        hm = w.collision_map
        assert hm.equals(w.terrain.grid(0.05, region, rocks=True))
        rng = np.random.default_rng(0)
        r = rng.integers(1, hm.rows - 1, 200)
        c = rng.integers(1, hm.cols - 1, 200)
        x, y = hm.cell_to_world(r, c)
        z, ids = _ray_z(w, x, y)
        hit_ground = np.array(ids) == w.ground_body  # the others hit the rover
        assert hit_ground.sum() > 100
        # at a vertex the triangulated surface is the sample itself (float32)
        assert np.allclose(z[hit_ground], hm.z[r, c][hit_ground], atol=2e-6)


def test_rock_bodies_stand_where_the_truth_says():
    with World("tiny-v0", rocks="bodies") as w:
        rk = w.terrain.rocks
        k = np.array(w.rock_bodies)
        assert k.size > 0 and np.all(rk.diameter[k] >= w.spec.rocks.body_min_diameter_m)
        z, ids = _ray_z(w, rk.x[k], rk.y[k])
        top = rk.z_center[k] + rk.semi_z[k]
        truth = w.terrain.height(rk.x[k], rk.y[k])
        seen = np.array(ids) != w.rover.body  # rocks under the rover are hidden by it
        assert seen.sum() >= 0.7 * k.size
        assert np.allclose(z[seen], top[seen], atol=1e-4)
        assert np.allclose(truth, top, atol=1e-9)
        # the height-to-diameter ratio of the visible rock
        h = top - w.terrain.ground(rk.x[k], rk.y[k])
        assert np.all(h <= 0.9 * rk.diameter[k] + 1e-9) and np.all(h >= 0.3 * rk.diameter[k] - 1e-9)


def test_walls_surround_the_world(flat):
    pb = import_pybullet()
    _x0, x1, _y0, _y1 = flat.terrain.extent
    hit = pb.rayTest([0, 0, 0.5], [x1 + 5.0, 0, 0.5], physicsClientId=flat.client)[0]
    assert hit[0] != -1 and hit[3][0] == pytest.approx(x1, abs=1e-6)


def test_rover_drives_straight_on_flat_ground(flat):
    flat.reset()
    s0 = flat.settle(1.0)
    assert np.abs(s0.lin_vel).max() < 0.01 and abs(s0.rpy[0]) < 1e-3 and abs(s0.rpy[1]) < 1e-3
    assert s0.xyz[2] == pytest.approx(flat.rover_params.base_height_m, abs=0.01)
    flat.rover.drive(1.5, 0.0)
    t0 = flat.time_s
    y_wheels = []
    while True:
        flat.step(1)
        s = flat.rover_state()
        y_wheels.append(s.wheel_positions[:, 1])
        if s.xyz[0] - s0.xyz[0] >= 4.614 or flat.time_s - t0 > 6.0:
            break
    elapsed = flat.time_s - t0
    assert s.xyz[0] - s0.xyz[0] >= 4.614
    assert elapsed <= 5.0
    # within a 4 m wide strip centred on the start line
    assert np.all(np.abs(np.array(y_wheels) - s0.xyz[1]) <= 2.0)
    assert abs(s.rpy[2]) < math.radians(2.0)
    assert s.lin_vel_base[0] == pytest.approx(1.5, abs=0.05)


def test_turning_radius_follows_the_command(flat):
    flat.reset()
    flat.settle(0.5)
    v, w = 1.0, 0.4
    flat.rover.drive(v, w)
    flat.run_for(2.0)  # steering and speed settle
    pts = []
    for _ in range(60):
        flat.step(5)
        pts.append(flat.rover_state().xyz[:2])
    pts = np.array(pts)
    # circle fit (algebraic): x^2 + y^2 + D x + E y + F = 0
    A = np.column_stack([pts, np.ones(len(pts))])
    b = -(pts**2).sum(axis=1)
    D, E, F = np.linalg.lstsq(A, b, rcond=None)[0]
    radius = math.sqrt(D * D / 4 + E * E / 4 - F)
    assert radius == pytest.approx(v / w, rel=0.08)


def test_same_commands_same_trajectory_bit_for_bit(flat):
    def run(world):
        world.reset()
        world.teleport(-3.0, -1.0, 0.3, drop_height_m=0.2)
        world.settle(0.5)
        out = []
        for k in range(40):
            world.rover.drive(1.2, 0.5 * math.sin(0.2 * k))
            world.step(3)
            st = world.rover_state()
            out.append(np.concatenate([st.xyz, st.quat_xyzw, st.wheel_speed_rad_s]))
        return np.array(out)

    a = run(flat)
    b = run(flat)
    with World("flat-v0", start=(-4.0, 0.0, 0.0)) as fresh:
        c = run(fresh)
    assert np.array_equal(a, b)
    assert np.array_equal(a, c)


def test_teleport_drops_onto_the_terrain():
    with World.local("tiny-v0", (1.0, -1.0), (6.0, 4.0), yaw=0.7) as w:
        w.teleport(1.0, -1.0, 0.7, drop_height_m=0.3)
        s = w.settle(3.0)
        assert np.abs(s.lin_vel).max() < 0.02
        assert abs(s.rpy[2] - 0.7) < 0.05
        ground = w.surface_height(s.wheel_positions[:, 0], s.wheel_positions[:, 1])
        # the wheel centres rest about one radius above the surface below them (a sphere on
        # a slope of up to 30 degrees: r / cos(30 deg) = 1.155 r)
        gap = s.wheel_positions[:, 2] - ground
        r = w.rover_params.wheel_radius_m
        assert np.all(gap > r - 0.02) and np.all(gap < 1.16 * r)
