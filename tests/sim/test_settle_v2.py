"""The v2 settle (issue 18): a 60 Hz settle, checks from the drop, misplaced rungs given up.

What is checked against independent truth: the verdict time against the procedure's
arithmetic on flat ground (a free fall of known length, then rest), the rate switch against
the world's built rate, a reused world against a fresh one, and the rover's skipped motor
commands against sending every one of them (the same trajectory bytes).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.errors import ConfigError
from locmap.sim.registry import WorldSpec, spec_replace, world_spec
from locmap.sim.rover import Rover
from locmap.sim.world import World
from locmap.sim.worlds import V2_SETTLE_HZ
from traversability.data.collection import plan_world
from traversability.data.plan import TrialSpec
from traversability.data.trials import TrialParams, TrialRunner, _settle, run_trial

START = TrialSpec(trial_id=0, cell=(0, 0), heading_index=0, x=0.0, y=0.0, yaw=0.0)


def _flat(**overrides) -> WorldSpec:
    """flat-v0 with the v2 rover, rate and trial procedure (and ``overrides``)."""
    v2 = world_spec("tiny-v2")
    fields = dict(
        id="flat-v2-test",
        rover=v2.rover,
        physics_hz=v2.physics_hz,
        settle_wait_s=v2.settle_wait_s,
        blocked_after_s=v2.blocked_after_s,
        settle_hz=v2.settle_hz,
        settle_from_drop=v2.settle_from_drop,
        settle_abandon=v2.settle_abandon,
    )
    fields.update(overrides)
    return spec_replace(world_spec("flat-v0"), **fields)


def _settle_time(spec: WorldSpec, params: TrialParams, start: TrialSpec = START):
    """(drop height that settled or None, simulated seconds the settle took, dt after it)."""
    with World(spec, region=(-4, 4, -4, 4), collision_resolution_m=0.1) as w:
        h = _settle(w, start, params)
        return h, w.time_s, w.dt


@pytest.mark.parametrize("base", ["lunar", "mars", "lunar-small", "tiny"])
def test_v2_is_v1_with_the_cheaper_settle(base):
    v1, v2 = world_spec(f"{base}-v1"), world_spec(f"{base}-v2")
    assert (v2.settle_hz, v2.settle_from_drop, v2.settle_abandon) == (
        V2_SETTLE_HZ,
        True,
        "misplaced",
    )
    assert (v1.settle_hz, v1.settle_from_drop, v1.settle_abandon) == (None, False, "rest")
    same = spec_replace(v2, id=v1.id, description=v1.description, settle_hz=None)
    assert spec_replace(same, settle_from_drop=False, settle_abandon="rest") == v1


@pytest.mark.parametrize(
    "field, value",
    [
        ("settle_hz", 0.0),
        ("settle_hz", -60.0),
        ("settle_abandon", "never"),
        ("settle_from_drop", 1),
    ],
)
def test_bad_v2_world_fields_are_refused(field, value):
    with pytest.raises(ConfigError, match=field):
        spec_replace(world_spec("tiny-v2"), **{field: value})


@pytest.mark.parametrize(
    "field, value",
    [
        ("settle_hz", 0.0),
        ("settle_hz", math.inf),
        ("settle_abandon", "sometimes"),
        ("settle_from_drop", "yes"),
    ],
)
def test_bad_v2_trial_fields_are_refused(field, value):
    with pytest.raises(ConfigError, match=f"trial.{field}"):
        TrialParams(**{field: value})


def test_the_rate_switch_and_reset_return_to_the_built_rate():
    with World("flat-v0", region=(-3, 3, -3, 3), collision_resolution_m=0.1) as w:
        assert w.dt == pytest.approx(1.0 / 60.0)
        w.set_physics_hz(30.0)
        assert w.dt == pytest.approx(1.0 / 30.0)
        t = w.step(3)
        assert t == pytest.approx(0.1)
        w.reset()
        assert w.dt == pytest.approx(1.0 / 60.0) and w.time_s == 0.0
        w.set_physics_hz(30.0)
        w.set_physics_hz(None)
        assert w.dt == pytest.approx(1.0 / 60.0)
        with pytest.raises(ConfigError, match="physics_hz"):
            w.set_physics_hz(0.0)


def test_checks_from_the_drop_give_the_verdict_after_the_wait_and_before_the_old_one():
    params = TrialParams(drop_heights_m=(1.0,))
    wait, still, check = 5.0, params.settle_still_s, params.settle_check_s
    # checks after the wait: the verdict is exactly wait + still on flat ground
    h_old, t_old, _ = _settle_time(_flat(settle_from_drop=False), params)
    assert h_old == 1.0 and t_old == pytest.approx(wait + still)
    # from the drop: the still run starts once the rover lands (a 1 m fall at 1.62 m/s^2
    # lasts 1.11 s), so the verdict comes at the first check after the wait, not later
    h_new, t_new, dt = _settle_time(_flat(), params)
    fall_s = math.sqrt(2.0 * 1.0 / world_spec("flat-v0").gravity_m_s2)
    assert h_new == 1.0
    assert wait <= t_new < t_old
    assert t_new == pytest.approx(max(wait, math.ceil((fall_s + still) / check) * check), abs=1.0)
    # the drive that follows runs at the world's physics rate, not the settle rate
    assert dt == pytest.approx(1.0 / world_spec("tiny-v2").physics_hz)


def test_a_long_fall_settles_after_landing_and_a_too_long_one_fails():
    # a 30 m fall lasts 6.1 s, longer than the wait: the verdict needs the full still run
    # after the landing, within the rung's wait + timeout (15 s)
    params = TrialParams(drop_heights_m=(30.0,))
    h, t, _ = _settle_time(_flat(), params)
    fall_s = math.sqrt(2.0 * 30.0 / world_spec("flat-v0").gravity_m_s2)
    assert h == 30.0 and fall_s + params.settle_still_s <= t < 15.0
    # a 150 m fall (13.6 s) outlasts wait + timeout (5 + 6 s): the rung fails, within it
    short = TrialParams(drop_heights_m=(150.0,), settle_timeout_s=6.0, settle_still_s=3.0)
    h, t, _ = _settle_time(_flat(), short)
    assert h is None and t <= 5.0 + 6.0


def test_a_misplaced_rung_is_given_up_without_waiting_for_rest():
    # an offset bound no landing can meet: every rung fails on placement
    params = TrialParams(drop_heights_m=(1.0,), max_start_offset_m=1e-9)
    h_rest, t_rest, _ = _settle_time(_flat(settle_abandon="rest"), params)
    h_any, t_any, _ = _settle_time(_flat(settle_abandon="misplaced"), params)
    assert h_rest is None and h_any is None
    assert t_any < t_rest
    # "misplaced" ends the rung abandon_at_rest_s after the landing moved the rover
    fall_s = math.sqrt(2.0 / world_spec("flat-v0").gravity_m_s2)
    assert t_any <= fall_s + params.abandon_at_rest_s + 2 * params.settle_check_s


def test_a_reused_v2_world_gives_the_trial_of_a_fresh_one():
    specs = [s for s in plan_world("tiny-v2") if s.cell == plan_world("tiny-v2")[0].cell][:2]
    runner = TrialRunner("tiny-v2")
    try:
        runner(specs[0])
        reused = runner(specs[1])
    finally:
        runner.close()
    assert reused.equals(run_trial("tiny-v2", specs[1]))


def test_skipped_motor_commands_change_no_trajectory(monkeypatch):
    """Unchanged set points are not re-sent; sending every one gives the same bytes."""
    spec = plan_world("tiny-v1")[3]
    cached = run_trial("tiny-v1", spec)
    update = Rover.update

    def send_everything(self, dt):
        self._sent_steer, self._braking = None, False
        update(self, dt)

    monkeypatch.setattr(Rover, "update", send_everything)
    resent = run_trial("tiny-v1", spec)
    assert resent.equals(cached)
    assert np.array_equal(resent.odometry, cached.odometry)
