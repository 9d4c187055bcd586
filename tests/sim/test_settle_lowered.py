"""The lowered settle rung (issue 18, lunar-v3): the rover is placed on the terrain, not dropped.

Checked against independent truth: the attitude of the placement against the normal of an
exact tilted plane (closed form), the physics against the placement (the rover placed so
stays where it was put), and the repeats against the jitter they were given (a 2.5 cm move of
the planned start stays a move of about that much once settled, where the 6.5 m drop of the
ladder makes it larger).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.errors import ConfigError
from locmap.sim.registry import DemSpec, spec_replace, world_spec
from locmap.sim.terrain import Terrain
from locmap.sim.world import World
from traversability.data.plan import TrialSpec, jitter_specs
from traversability.data.trials import TrialParams, TrialRunner, _settle

SLOPE_X, SLOPE_Y = 0.1, 0.25  # the plane z = 0.1 x + 0.25 y (15.1 deg)


def _plane_world(tmp_path, **overrides) -> World:
    res, n = 0.05, 200
    c = (np.arange(n) + 0.5) * res - n * res / 2
    X, Y = np.meshgrid(c, c)
    np.save(tmp_path / "p.npy", SLOPE_X * X + SLOPE_Y * Y)
    # tiny-v2's rover, rates and trial procedure on the plane (a DEM world has no rocks)
    spec = spec_replace(
        world_spec("tiny-v2"),
        id="plane-lowered",
        kind="dem",
        dem=DemSpec(path=str(tmp_path / "p.npy"), resolution_m=res),
        **overrides,
    )
    return World(Terrain(spec), region=(-4, 4, -4, 4), collision_resolution_m=res)


def test_the_placement_takes_the_attitude_of_the_plane_under_the_wheels(tmp_path):
    from locmap.geometry import se3_from_xyz_rpy

    grad = math.hypot(SLOPE_X, SLOPE_Y)
    normal = np.array([-SLOPE_X, -SLOPE_Y, 1.0]) / math.hypot(grad, 1.0)
    with _plane_world(tmp_path) as w:
        r = w.rover_params
        for yaw in (0.0, 0.7, -2.4):
            z, roll, pitch = w.terrain_pose(0.0, 0.0, yaw, clearance_m=0.02)
            T = se3_from_xyz_rpy((0.0, 0.0, z), roll, pitch, yaw)
            np.testing.assert_allclose(T[:3, 2], normal, atol=1e-6)
            # each wheel sphere's gap to the plane along its normal: all four the same, at
            # least the clearance, and no more than the clearance plus the rise of the plane
            # across the half-radius disc the ground is taken from
            centres = r.wheel_centers_base() @ T[:3, :3].T + T[:3, 3]
            gap = (centres[:, 2] - SLOPE_X * centres[:, 0] - SLOPE_Y * centres[:, 1]) * normal[2]
            gap -= r.wheel_radius_m
            np.testing.assert_allclose(gap, gap[0], atol=1e-6)
            assert 0.02 <= gap[0] <= 0.02 + 0.5 * r.wheel_radius_m * grad


def test_a_rover_placed_on_a_15_degree_plane_stays_where_it_was_put(tmp_path):
    start = TrialSpec(trial_id=0, cell=(0, 0), heading_index=0, x=0.3, y=-0.2, yaw=0.5)
    params = TrialParams(settle_lowered_m=0.02)
    with _plane_world(tmp_path) as w:
        assert _settle(w, start, params) == 0.02  # the first rung held
        pb = w._p
        pos, quat = pb.getBasePositionAndOrientation(w.rover.body, physicsClientId=w.client)
        yaw = pb.getEulerFromQuaternion(quat)[2]
        # it settles a few centimetres downhill (measured 2.9 cm, 0.36 deg)
        assert math.hypot(pos[0] - start.x, pos[1] - start.y) < 0.04
        assert abs(yaw - start.yaw) < math.radians(0.5)
    with _plane_world(tmp_path) as w:  # the ladder's drops land elsewhere (4 m: 48 cm, 6 deg)
        assert _settle(w, start, TrialParams()) in TrialParams().drop_heights_m
        pos, quat = w._p.getBasePositionAndOrientation(w.rover.body, physicsClientId=w.client)
        assert math.hypot(pos[0] - start.x, pos[1] - start.y) > 0.2


def test_lowered_starts_keep_the_repeat_jitter_small_where_the_drop_amplifies_it():
    """On tiny-v2's rocky terrain, the settled starts of jittered repeats, both procedures."""
    specs = [
        TrialSpec(trial_id=k, cell=(0, k), heading_index=k % 8, x=x, y=y, yaw=k * math.pi / 4)
        for k, (x, y) in enumerate([(-3.0, -3.0), (0.0, -2.0), (2.5, 1.0), (-1.5, 2.5)])
    ]
    moved = jitter_specs(specs, xy_m=0.025, yaw_deg=0.3, seed=5)

    def start_moves(params):
        runner = TrialRunner("tiny-v2", params)
        try:
            out = []
            for a, b in zip(specs, moved, strict=True):
                ra, rb = runner(a), runner(b)
                assert math.isfinite(ra.drop_height_m) and math.isfinite(rb.drop_height_m)
                out.append(np.hypot(*(ra.start_pose[:2] - rb.start_pose[:2])))
            return np.array(out)
        finally:
            runner.close()

    lowered = start_moves(TrialParams(settle_lowered_m=0.02))
    dropped = start_moves(TrialParams())
    planned = np.array([np.hypot(a.x - b.x, a.y - b.y) for a, b in zip(specs, moved)])
    assert np.all(lowered < planned + 0.01)
    assert dropped.mean() > 2.0 * lowered.mean()


def test_the_option_is_validated_and_left_out_of_the_record_at_its_default():
    assert "settle_lowered_m" not in TrialParams().to_dict()
    assert TrialParams(settle_lowered_m=0.02).to_dict()["settle_lowered_m"] == 0.02
    assert TrialParams(settle_lowered_m=math.inf).settle_lowered_m == math.inf
    for bad in (-0.1, math.nan, "0.02", True):
        with pytest.raises(ConfigError, match="trial.settle_lowered_m"):
            TrialParams(settle_lowered_m=bad)
    with pytest.raises(ConfigError, match="world.settle_lowered_m"):
        spec_replace(world_spec("tiny-v2"), settle_lowered_m=-1.0)


@pytest.mark.parametrize("base", ["lunar", "tiny", "lunar-demo"])
def test_v3_is_v2_with_the_lowered_rung_and_more_solver_iterations(base):
    from locmap.sim.worlds import V3_SETTLE_LOWERED_M, V3_SOLVER_ITERATIONS

    v2, v3 = world_spec(f"{base}-v2"), world_spec(f"{base}-v3")
    assert (v2.settle_lowered_m, v3.settle_lowered_m) == (None, V3_SETTLE_LOWERED_M)
    assert (v2.solver_iterations, v3.solver_iterations) == (10, V3_SOLVER_ITERATIONS)
    same = spec_replace(
        v3,
        id=v2.id,
        description=v2.description,
        settle_lowered_m=None,
        solver_iterations=v2.solver_iterations,
    )
    assert same == v2


def test_a_kept_world_settles_the_lowered_rover_as_a_fresh_one():
    """pybullet keeps the last trial's contact manifolds across World.reset (restoreState).

    A rover placed 2 cm above the ground met them at once: lunar-demo-v3's trial 998, run
    after its cell-mate 992 in the same runner, settled 2.4 mm from where a fresh world put it
    (the shipped sets allow 1 mm) and reached the end 0.075 s later. The lowered rung now
    releases them first, so the trial no longer depends on what the process ran before.
    """
    from traversability.data.collection import plan_world
    from traversability.data.trials import TrialRunner, run_trial

    plan = {s.trial_id: s for s in plan_world("lunar-demo-v3")}
    fresh = run_trial("lunar-demo-v3", plan[998])
    for before in (992, 994):
        runner = TrialRunner("lunar-demo-v3")
        runner(plan[before])
        assert runner(plan[998]).equals(fresh)
        runner.close()


def test_v4_is_v3_with_steeper_craters_and_fewer_boulders():
    from locmap.sim.worlds import V4_LUNAR_TERRAIN

    v3, v4 = world_spec("lunar-v3"), world_spec("lunar-v4")
    assert (v4.craters.depth_ratio_min, v4.craters.depth_ratio_max) == (0.20, 0.35)
    assert v4.rocks.density_coefficient < v3.rocks.density_coefficient
    back = {
        k: getattr(v3.craters if k.startswith("craters.") else v3.rocks, k.split(".")[1])
        for k in V4_LUNAR_TERRAIN
    }
    same = spec_replace(v4, id=v3.id, description=v3.description, **back)
    assert same == v3  # the drive, the settle, the solver and the rest of the terrain are v3's


def test_v5_is_v4_with_shallower_large_craters():
    from locmap.sim.worlds import V4_LUNAR_TERRAIN, V5_LUNAR_TERRAIN

    v4, v5 = world_spec("lunar-v4"), world_spec("lunar-v5")
    assert (v5.craters.depth_ratio_min, v5.craters.depth_ratio_max) == (0.20, 0.28)
    assert V5_LUNAR_TERRAIN == {**V4_LUNAR_TERRAIN, "craters.depth_ratio_max": 0.28}
    assert v5.rocks == v4.rocks and v5.seed == v4.seed and v5.rover == v4.rover
    back = spec_replace(v5, id=v4.id, description=v4.description, **V4_LUNAR_TERRAIN)
    assert back == v4  # only the steepest walls change
