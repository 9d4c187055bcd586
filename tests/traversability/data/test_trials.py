"""Tests of traversability.data.trials (one physics trial, the settle ladder) and .collection.

Outcomes are checked against what physics says independently of the trial code: the drive
time on flat ground against the closed form of a friction-limited start, a wall against a
stall, a pit against a nose-dive, a 60 degree slope (steeper than the 45 degree friction
angle) against a rover that can never come to rest, a drop whose free fall alone outlasts
the settle window against the ladder moving on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.sim.registry import CraterSpec, DemSpec, RockSpec, WorldSpec, world_spec
from locmap.sim.world import World
from traversability.data.collection import plan_world, strips_from_trials
from traversability.data.plan import TrialSpec
from traversability.data.strips import cut_strips
from traversability.data.trials import DROP_HEIGHTS_M, TrialParams, TrialRunner, run_trial
from traversability.data.trialset import TrialResult, TrialSet

V = 1.5
D = 4.614
RES = 0.05
N = 240  # 12 m x 12 m test DEMs at 5 cm
START = TrialSpec(trial_id=0, cell=(0, 0), heading_index=0, x=-3.0, y=0.0, yaw=0.0)


def _dem_world(tmp_path, name: str, z: np.ndarray) -> WorldSpec:
    path = tmp_path / f"{name}.npy"
    np.save(path, z.astype(np.float64))
    return WorldSpec(
        id=name,
        kind="dem",
        dem=DemSpec(path=str(path), resolution_m=RES),
        walls=False,
        craters=CraterSpec(enabled=False),
        rocks=RockSpec(enabled=False),
    )


def _grid():
    xs = -6.0 + (np.arange(N) + 0.5) * RES
    return np.meshgrid(xs, xs)


@pytest.fixture(scope="module")
def flat_results():
    """Three headings of one flat-v0 start, run by one runner (its world reused)."""
    specs = [s for s in plan_world("flat-v0") if s.cell == (0, 0)][:3]
    runner = TrialRunner("flat-v0")
    results = [runner(s) for s in specs]
    runner.close()
    return specs, results


def test_flat_ground_succeeds_in_closed_form_time(flat_results):
    specs, results = flat_results
    g = world_spec("flat-v0").gravity_m_s2
    mu = 1.0 * world_spec("flat-v0").friction  # pybullet multiplies wheel and ground
    # cruise time plus what a start at the friction limit mu * g loses: v / (2 mu g)
    expected = D / V + V / (2.0 * mu * g)
    for spec, r in zip(specs, results):
        assert r.success and r.fail_type == "none"
        assert r.drop_height_m == DROP_HEIGHTS_M[0]
        assert r.time_s > D / V
        assert abs(r.time_s - expected) < 0.08, (r.time_s, expected)
        # settled where planned, then drove 4.614 m along the settled heading
        assert math.hypot(r.start_pose[0] - spec.x, r.start_pose[1] - spec.y) < 0.15
        assert abs(r.start_pose[2] - spec.yaw) < math.radians(1.0)
        fwd = np.array([math.cos(r.start_pose[2]), math.sin(r.start_pose[2])])
        advance = (r.end_pose[:2] - r.start_pose[:2]) @ fwd
        assert D <= advance < D + V / 60.0 + 1e-9
        # the 20 Hz odometry trace starts at the settled pose, t from the start of the drive
        odo = r.odometry
        assert np.allclose(odo[0, 1:], r.start_pose)
        assert np.allclose(np.diff(odo[:-1, 0]), 0.05)
        assert odo[-1, 0] >= r.time_s - 1e-9 and odo[-1, 0] - r.time_s < 1.0 / 60.0


def test_reused_world_gives_the_trial_of_a_fresh_one(flat_results):
    specs, results = flat_results
    again = run_trial("flat-v0", specs[2])  # fresh world, no other trial before it
    assert again.equals(results[2])


def test_unpickled_runners_hand_the_cell_world_on(flat_results):
    """Process backends unpickle one runner per task: the cell's world still serves them all."""
    import gc
    import pickle

    import traversability.data.trials as collect

    specs, results = flat_results
    blob = pickle.dumps(TrialRunner("flat-v0"))
    first = pickle.loads(blob)
    assert first(specs[0]).equals(results[0])
    world = first._world
    del first
    gc.collect()
    second = pickle.loads(blob)  # as the next task of the same worker process
    assert second(specs[1]).equals(results[1])
    assert second._world is world  # reset, not rebuilt
    # a runner with other parameters does not take it over: it is closed, a new one built
    other = pickle.loads(pickle.dumps(TrialRunner("flat-v0", TrialParams(speed_m_s=1.0))))
    del second
    gc.collect()
    other(specs[2])
    assert other._world is not world and world.client is None
    # while its runner lives, a world is not taken over (a scheduler may call it again)
    third = pickle.loads(blob)
    third(specs[2])
    assert third._world is not other._world and other._world.client is not None
    for r in (other, third):
        r.close()
    assert not collect._PROCESS_WORLD


def test_wall_in_the_path_stalls_to_timeout(tmp_path):
    X, _ = _grid()
    w = _dem_world(tmp_path, "wall", np.where((X > 0.5) & (X < 1.0), 1.5, 0.0))
    r = TrialRunner(w)(START)
    assert r.fail_type == "timeout" and not r.success
    assert r.time_s == pytest.approx(15.0)
    # stopped against the wall's face: front wheel centres (0.787 m ahead) one radius short
    assert r.end_pose[0] < 0.5 - 0.787
    assert r.end_pose[0] > 0.5 - 0.787 - 0.275 - 0.3


def test_deep_pit_in_the_path_overturns(tmp_path):
    X, _ = _grid()
    w = _dem_world(tmp_path, "pit", np.where((X > -0.5) & (X < 2.5), -3.0, 0.0))
    r = TrialRunner(w)(START)
    assert r.fail_type == "overturn" and not r.success
    # it tipped over the edge, before the pit's far side
    assert -1.5 < r.end_pose[0] < 2.5
    assert r.time_s < D / V + 1.0


def test_slope_steeper_than_friction_never_settles(tmp_path):
    _, Y = _grid()
    w = _dem_world(tmp_path, "steep", math.tan(math.radians(60.0)) * Y)
    r = TrialRunner(w)(START)
    assert r.fail_type == "settle_failed" and not r.success
    assert math.isnan(r.time_s) and math.isnan(r.drop_height_m)
    assert np.array_equal(r.start_pose, START.pose) and len(r.odometry) == 0


def test_ladder_moves_on_when_the_fall_outlasts_the_settle_window():
    # A 50 m drop in lunar gravity falls for sqrt(2 * 50 / 1.62) = 7.9 s: 5 s at rest no
    # longer fit into the 10 s window, so the next rung (0.5 m) must be the one used.
    fall = math.sqrt(2 * 50.0 / world_spec("flat-v0").gravity_m_s2)
    assert fall + 5.0 > 10.0
    spec = plan_world("flat-v0")[0]
    r = run_trial("flat-v0", spec, TrialParams(drop_heights_m=(50.0, 0.5)))
    assert r.success and r.drop_height_m == 0.5


def _ready_run_s(world: World, spec: TrialSpec, h: float) -> float:
    """Longest run of checks (every 0.5 s for 10 s) meeting every readiness criterion."""
    world.reset()
    world.teleport(spec.x, spec.y, spec.yaw, drop_height_m=h)
    run = best = 0
    for _ in range(20):
        world.run_for(0.5)
        s = world.rover_state()
        ok = (
            np.all(np.abs(s.lin_vel) < 0.01)
            and np.all(np.degrees(np.abs(s.ang_vel)) < 1.0)
            and np.all(np.degrees(np.abs(s.rpy[:2])) <= 45.0)
            and math.hypot(s.xyz[0] - spec.x, s.xyz[1] - spec.y) <= 1.0
            and abs(math.remainder(s.rpy[2] - spec.yaw, 2 * math.pi)) <= math.radians(10)
        )
        run = run + 1 if ok else 0
        best = max(best, run)
    return 0.5 * best


def test_thesis_ladder_on_real_terrain():
    """A tiny-v0 start where the thesis' first drop height fails and a lower one settles."""
    from traversability.data.trials import _cell_region

    runner = TrialRunner("tiny-v0")
    chosen = None
    for spec in plan_world("tiny-v0"):
        r = runner(spec)
        if r.fail_type != "settle_failed" and r.drop_height_m < DROP_HEIGHTS_M[0]:
            chosen = spec, r
            break
    runner.close()
    assert chosen is not None, "no tiny-v0 start needed a lower drop height"
    spec, r = chosen
    # giving a rung up early (at rest, pose out of bounds) changes nothing here
    plain = run_trial("tiny-v0", spec, TrialParams(abandon_at_rest_s=math.inf))
    assert plain.equals(r)
    used = DROP_HEIGHTS_M.index(r.drop_height_m)
    # checked with the world's own state, independently of the trial code: every higher
    # rung misses 5 s at rest, the rung used has them
    with World(
        "tiny-v0", region=_cell_region(spec, TrialParams()), start=(spec.x, spec.y, 0.0)
    ) as w:
        for h in DROP_HEIGHTS_M[:used]:
            assert _ready_run_s(w, spec, h) < 5.0
        assert _ready_run_s(w, spec, DROP_HEIGHTS_M[used]) >= 5.0


def test_strips_from_trials_labels_and_heights(tmp_path, flat_results):
    from locmap.sim.terrain import get_terrain

    _specs, results = flat_results
    failed = TrialResult.settle_failed(
        TrialSpec(trial_id=99, cell=(2, 2), heading_index=0, x=0.0, y=0.0, yaw=0.0)
    )
    ts = TrialSet.from_results([*results, failed], world_id="flat-v0", world_seed=1)
    hm = get_terrain("flat-v0").truth()
    kw = {"method": "bilinear", "map_id": "m", "localizer": "truth"}
    ds = strips_from_trials(ts, hm, **kw, keep_settle_failed=True)
    assert len(ds) == 4 and ds.map_id == "m" and ds.localizer == "truth"
    assert ds.success.tolist() == [True, True, True, False]
    assert np.isnan(ds.time_s[3]) and np.allclose(ds.time_s[:3], [r.time_s for r in results])
    assert np.array_equal(ds.strips, cut_strips(hm, ts.start_pose, "bilinear"), equal_nan=True)
    # by default the start that never settled is left out (the thesis abandons it); the
    # TrialSet keeps it
    driven = strips_from_trials(ts, hm, **kw)
    assert driven.trial_id.tolist() == ds.trial_id[:3].tolist() and len(ts) == 4
    assert np.array_equal(driven.strips, ds.strips[:3], equal_nan=True)
    assert np.allclose(ds.strips[:3], 0.0)  # flat ground at z = 0
