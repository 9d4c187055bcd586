"""The built-in worlds (registered when the world registry is first used).

Versions (Gymnasium style): a changed terrain or physics is a new version; the old one stays
as it was, so its collections and studies reproduce.

- **v0**: the first worlds. The rover's wheels are velocity motors (150 N*m, speed reached
  at once), so every drive starts with about a second of wheel spin on 1.62 m/s^2, and a
  zero command creeps at 0.008-0.014 m/s on 20-25 deg slopes; no wait after a drop.
- **v1**: :data:`EFFORT_ROVER` (an effort-limited drive with a speed ramp and a holding
  brake), the thesis's 5 s wait after a drop before the settle checks (``settle_wait_s``),
  a blocked drive ended early (:data:`V1_BLOCKED_AFTER_S`), physics at
  :data:`V1_PHYSICS_HZ`, and on the lunar worlds :data:`V1_LUNAR_ROCKS`: boulders with flat
  faces, and a size-frequency law with 5.6x the rocks above the wheel radius. Measured on a
  295-trial sample of lunar-v1 (``python -m traversability.data.calibrate lunar-v1 --cells
  40 --repeats 1``): 8.5 % of the driven trials fail (thesis 9.1 %), 21 of 25 blocked
  (timeout), and 98.0 % of the outcomes repeat from starts moved by 2.5 cm and 0.3 deg
  (lunar-v0's sample: 2.9 %, 4 of 4 lateral drift, 93.5 %). docs/experiments.md has the
  whole calibration.
- **v2**: v1 with a cheaper settle (the drive and the terrain are v1's): the rover settles at
  :data:`V2_SETTLE_HZ` (the drive stays at 120 Hz), the settle checks run from the drop so
  the still run may begin during the wait (the verdict still no earlier than 5 s after the
  drop), and a rung is given up once the pose has been out of bounds for 1 s, at rest or not
  (a rover that landed on its back rocks for up to the whole 15 s rung otherwise). A trial
  costs about 55 % of a v1 trial (the settle a third; 65 trials of the lunar sample, same
  process and load), and the whole lunar-v2 plan runs in 28 min on 2 cores (v1: about 58
  min extrapolated). The full lunar-v2 collection: 11.3 % of the 7999 driven trials fail, 82
  % of them blocked (docs/experiments.md).
- **v3** (lunar-v3, tiny-v3): v2 with the rover lowered onto the terrain before the drop
  ladder (:data:`V3_SETTLE_LOWERED_M`): it starts where the plan put it, and a start moved
  by 2.5 cm and 0.3 deg stays moved by that much, where the ladder's 6.5 m fall bounced it
  5 cm and 0.9 deg further (median); and pybullet's contact solver at 50 iterations
  (:data:`V3_SOLVER_ITERATIONS`). On a 727-trial sample of the lunar plan (100 cells, a
  jittered repeat each) the outcomes that repeat go from 96.7 % (23 flips) to 98.1 % (14)
  with the lowered rung and 98.8 % (9) with both. The full lunar-v3 collection (made again
  after the lowered rung learnt to release the last trial's contacts): 11.0 % of the 8117
  driven trials fail (84 % blocked; 15 starts never settled, lunar-v2: 133), and over two
  jittered repeats 98.9 % of its 1624 test trials repeat (lunar-v2, one repeat: 96.75 %),
  time noise 0.11 s (0.30 s).
- **v4** (lunar-v4): v3's drive, settle and solver on a terrain with steeper crater walls and
  two thirds of the boulders (:data:`V4_LUNAR_TERRAIN`): fewer failures that the roughness
  indicator sees, more that a slope shows (docs/experiments.md, "lunar-v4").
- **v5** (lunar-v5): lunar-v4 with the largest craters' walls less steep (depth/diameter up
  to 0.28 instead of 0.35, :data:`V5_LUNAR_TERRAIN`), for a failure rate inside the issue's
  8-15 % (docs/experiments.md, "lunar-v5").
"""

from __future__ import annotations

from locmap.sim.registry import (
    CraterSpec,
    FractalSpec,
    LandmarkSpec,
    RadioSpec,
    RockSpec,
    WorldSpec,
    register_world,
    spec_replace,
)
from locmap.sim.rover import RoverParams

__all__ = [
    "EFFORT_ROVER",
    "THESIS_SETTLE_WAIT_S",
    "V1_BLOCKED_AFTER_S",
    "V1_LUNAR_ROCKS",
    "V1_PHYSICS_HZ",
    "V2_SETTLE_HZ",
    "V3_SETTLE_LOWERED_M",
    "V3_SOLVER_ITERATIONS",
    "V4_LUNAR_TERRAIN",
    "V5_LUNAR_TERRAIN",
]

#: The v1 rover: the scout's geometry and masses with an effort-limited drive. Each value
#: is set against a cue of the thesis (measured with ``tests/sim/test_drive_physics.py``):
EFFORT_ROVER = RoverParams(
    drive_model="effort",
    # Stall torque per wheel: 22 N*m is 80 N at the 0.275 m rim, below the ~105 N that a
    # wheel's share of 260 kg at 1.62 m/s^2 holds with friction 1.0, so a loaded wheel
    # cannot spin at the launch (the v0 150 N*m was 545 N: a second of full spin); it still
    # climbs 25 deg (12 N*m a wheel) at about half speed. (Times below at the v1 120 Hz.)
    max_wheel_torque_nm=22.0,
    # The DC motor's torque falls to 0 at 7 rad/s (1.9 m/s at the rim): 22 % of the stall
    # torque is left at the 1.5 m/s cruise, so the speed drops on slopes and over rocks and
    # the traversal time depends on the terrain (4.3 s flat, 5.0 s at 10 deg, 6.5 s at 20
    # deg, 8.1 s at 25 deg uphill, against 3.55-4.13 s for v0; thesis: 3-10 s).
    motor_no_load_speed_rad_s=7.0,
    # Commanded-speed ramp 0.75 m/s^2, below the 1.2 m/s^2 the stall torque gives on flat
    # ground, so the wheel targets do not run ahead of the body (launch slip 0.08 m/s at
    # most, against 1.43 m/s for v0).
    speed_ramp_m_s2=0.75,
    # Holding brake at a zero command: 100 N*m a wheel, 8x the 12 N*m that holds the rover
    # on 25 deg (it rests there at < 1e-4 m/s; the v0 zero-speed motor creeps at 0.008-0.015).
    brake_torque_nm=100.0,
)

#: The thesis's wait after the drop before the settle checks (section 5.4).
THESIS_SETTLE_WAIT_S = 5.0

#: A v1 drive that advanced less than 5 cm in this long ends as blocked (``timeout``) at once
#: rather than at the 15 s limit: on the lunar-v1 sample every label stays the same and the
#: sample runs 8 % faster (253.9 s against 275.7 s, same machine, back to back).
V1_BLOCKED_AFTER_S = 3.0

#: Physics rate of the v1 worlds. Rock contacts at 60 Hz decide too many outcomes by chance:
#: on the lunar-v1 sample, 96.3 % of the outcomes repeat from a start moved by 2.5 cm and
#: 0.3 deg at 60 Hz, 98.0 % at 120 Hz (the flips left are grazing contacts with a boulder's
#: corner: stuck or past). Twice the steps per trial.
V1_PHYSICS_HZ = 120.0

#: The rocks of the lunar v1 worlds. Boulders (flat tops, steep faces: a wheel cannot climb
#: a face taller than its radius, the chassis cannot pass one taller than its 0.45 m
#: clearance) and a flatter size-frequency law, ``N(>d) = 0.003 d^-1.7`` per m^2 up to 2 m:
#: about as many rocks as v0 in all (8927 drawn on lunar-v1 against 9308; the small ones cost
#: the truth map its time), 5.6x as many above the wheel radius (d > 0.46 m: 202 against 36)
#: and 13x above the clearance (d > 0.75 m: 77 against 6). Chosen on a sample of the plan so that
#: 8-15 % of the driven trials fail (0.003: 8.5 %; 0.004: 12.3 %, 0.005: 15.1 % at 60 Hz,
#: with more lateral drift and less repeatable outcomes).
V1_LUNAR_ROCKS = {
    "rocks.shape": "boulder",
    "rocks.density_coefficient": 0.003,
    "rocks.exponent": 1.7,
    "rocks.max_diameter_m": 2.0,
}


#: Physics rate of the v2 worlds while a trial settles. The drop, the landing and the 5 s at
#: rest only decide where the rover starts from; the rock contacts that made 60 Hz outcomes
#: chaotic (V1_PHYSICS_HZ) happen in the drive, which stays at 120 Hz. The v0 worlds settled
#: at 60 Hz too. On 65 trials of the lunar sample the settle took 0.12 s of a core per trial
#: at 60 Hz (0.36-0.41 s at 120 Hz without the other v2 changes), the drive 0.17 s.
V2_SETTLE_HZ = 60.0


def _next_version(base_id: str, version: int, description: str, **overrides) -> WorldSpec:
    """``base_id``'s spec as ``name-v<version>`` with ``overrides`` (dotted keys for tables)."""
    from locmap.sim.registry import world_spec

    name = base_id.rsplit("-v", 1)[0]
    return spec_replace(
        world_spec(base_id), id=f"{name}-v{version}", description=description, **overrides
    )


def _v1(v0_id: str, description: str, **overrides) -> WorldSpec:
    return _next_version(
        v0_id,
        1,
        description,
        rover=EFFORT_ROVER,
        settle_wait_s=THESIS_SETTLE_WAIT_S,
        blocked_after_s=V1_BLOCKED_AFTER_S,
        physics_hz=V1_PHYSICS_HZ,
        **overrides,
    )


register_world(
    WorldSpec(
        id="lunar-v0",
        kind="lunar",
        size_m=(145.5, 126.0),
        seed=1,
        description="thesis lunar world (SRC phase 2 scale): craters and rocks",
        z_range_m=(-3.2, 6.0),
        collision_resolution_m=0.15,
        fractal=FractalSpec(octaves=9, base_wavelength_m=60.0, persistence=0.5),
        craters=CraterSpec(min_diameter_m=1.0, max_diameter_m=30.0),
        rocks=RockSpec(max_diameter_m=1.5),
    )
)
register_world(
    WorldSpec(
        id="mars-v0",
        kind="mars",
        size_m=(208.2, 188.6),
        seed=1,
        description="thesis martian world: a rescaled Jezero-like delta, no rocks",
        z_range_m=(5.6, 26.0),
        collision_resolution_m=0.2,
        fractal=FractalSpec(octaves=7, base_wavelength_m=100.0, persistence=0.45, weight=0.35),
        craters=CraterSpec(enabled=False),
        rocks=RockSpec(enabled=False),
    )
)
register_world(
    WorldSpec(
        id="lunar-small-v0",
        kind="lunar",
        size_m=(40.0, 40.0),
        seed=1,
        description="demo world: lunar features, gentler relief",
        z_range_m=(-1.0, 1.8),
        collision_resolution_m=0.1,
        fractal=FractalSpec(octaves=8, base_wavelength_m=30.0, persistence=0.5),
        craters=CraterSpec(min_diameter_m=1.0, max_diameter_m=12.0),
        rocks=RockSpec(max_diameter_m=1.0),
    )
)
register_world(
    WorldSpec(
        id="tiny-v0",
        kind="lunar",
        size_m=(12.0, 12.0),
        seed=1,
        description="test world: lunar features at small scale",
        z_range_m=(-0.3, 0.5),
        collision_resolution_m=0.05,
        fractal=FractalSpec(octaves=6, base_wavelength_m=8.0, persistence=0.5),
        craters=CraterSpec(min_diameter_m=0.6, max_diameter_m=3.0),
        rocks=RockSpec(max_diameter_m=0.6),
        landmarks=LandmarkSpec(min_rock_diameter_m=0.1),
        radio=RadioSpec(anchors=6),
    )
)
register_world(
    WorldSpec(
        id="flat-v0",
        kind="flat",
        size_m=(12.0, 12.0),
        seed=1,
        description="test world: flat ground at z = 0 with beacons",
        collision_resolution_m=0.1,
        craters=CraterSpec(enabled=False),
        rocks=RockSpec(enabled=False),
        landmarks=LandmarkSpec(beacons=12),
        radio=RadioSpec(anchors=6),
    )
)

_V1_TEXT = "v1: effort-limited drive, brake, 5 s settle wait, 120 Hz"
register_world(_v1("lunar-v0", f"thesis lunar world, {_V1_TEXT}, boulders", **V1_LUNAR_ROCKS))
register_world(_v1("mars-v0", f"thesis martian world, {_V1_TEXT}"))
register_world(_v1("lunar-small-v0", f"demo world, {_V1_TEXT}, boulders", **V1_LUNAR_ROCKS))
# the test world keeps its small rocks (12 m across), as boulders
register_world(_v1("tiny-v0", f"test world, {_V1_TEXT}", **{"rocks.shape": "boulder"}))


def _v2(v1_id: str, description: str) -> WorldSpec:
    return _next_version(
        v1_id,
        2,
        description,
        settle_hz=V2_SETTLE_HZ,
        settle_from_drop=True,
        settle_abandon="misplaced",
    )


_V2_TEXT = "v2: v1 with a 60 Hz settle, checks from the drop, misplaced rungs given up"
register_world(_v2("lunar-v1", f"thesis lunar world, {_V2_TEXT}"))
register_world(_v2("mars-v1", f"thesis martian world, {_V2_TEXT}"))
register_world(_v2("lunar-small-v1", f"demo world, {_V2_TEXT}"))
register_world(_v2("tiny-v1", f"test world, {_V2_TEXT}"))

#: Clearance of the v3 worlds' first settle rung (``WorldSpec.settle_lowered_m``): the rover
#: is placed on the plane of the terrain under its wheels this far above it and settles from
#: there. 2 cm is a fall of 0.16 s at 1.62 m/s^2 (0.23 m/s at the ground), enough that the
#: wheel spheres and the chassis start clear of a surface they were fitted to only
#: approximately (the highest ground within half a wheel radius). On a lunar-v2 sample the
#: settled start moved from the plan by 2.2 cm (median; with the 6.5 m drop 17 cm), and a
#: 2.5 cm, 0.3 deg jitter of the plan by 2.1 cm and 0.23 deg (drop: 5.0 cm and 0.87 deg).
V3_SETTLE_LOWERED_M = 0.02


#: pybullet's contact solver iterations in the v3 worlds (v0-v2: 10; pybullet's default is
#: 50). With the lowered rung, on the 727-trial lunar sample the outcomes that flip under a
#: jittered start go from 14 at 10 iterations to 9 at 50, and the sample ran no slower
#: (481 s against 589 s, back to back on 2 cores; why it is not slower was not measured): a
#: better-converged contact between a wheel and a boulder's face decides fewer grazing
#: contacts by chance (14 against 9 flips alone is within the sampling noise; the full
#: collection's test trials repeat 98.9 % over two repeats).
V3_SOLVER_ITERATIONS = 50


def _v3(v2_id: str, description: str) -> WorldSpec:
    return _next_version(
        v2_id,
        3,
        description,
        settle_lowered_m=V3_SETTLE_LOWERED_M,
        solver_iterations=V3_SOLVER_ITERATIONS,
    )


_V3_TEXT = "v3: v2 with the rover lowered onto the terrain first, 50 solver iterations"
register_world(_v3("lunar-v2", f"thesis lunar world, {_V3_TEXT}"))
register_world(_v3("tiny-v2", f"test world, {_V3_TEXT}"))

#: The lunar-v4 terrain: lunar-v3's drive, settle and solver with craters whose walls decide
#: outcomes and two thirds of the boulders. In v0-v3 the depth/diameter ratio grows from 0.10
#: (1 m craters) to 0.21 (30 m; the fresh simple crater's 0.2): walls the effort drive climbs
#: (25 deg at half speed), so 84 % of lunar-v3's failures are boulders, which the roughness
#: indicator sees (AUC 0.95 on a 60-cell sample, 4.4 points over always-traversable; the
#: thesis's best baseline was 2.6 over). Here it grows from 0.20 to 0.35, deeper than an
#: average lunar crater (steeper than the Moon, on purpose: the walls are the obstacle the
#: issue asks for), and the boulders' density coefficient is 0.002 (v1-v3: 0.003). On the
#: same 60-cell sample (``python -m traversability.data.calibrate lunar-v4 --cells 60
#: --repeats 1 --strips --workers 2``): 11.7 % of the 419 driven trials fail (35 blocked, 9
#: overturned, 5 lateral), 98.8 % of the outcomes repeat under the 2.5 cm / 0.3 deg jitter
#: (lunar-v3's 727-trial sample: 98.8 %), and roughness scores AUC 0.886, 1.4 points over
#: always-traversable (best threshold on the sample itself): failures a slope, not a
#: roughness, shows. The full collection fails more than the sample: 16.2 % of the 7969
#: driven trials [15.4, 17.0] (69 % blocked, 15 % overturned, 16 % lateral; 163 starts never
#: settled), above the 8-15 % target; 40 min 31 s on 2 cores. On its true map the compact CNN
#: leads every baseline by 5.1 points and 0.054 AUC (stratified split; region split 3.4 and
#: 0.055), and 98.9 % of its test outcomes repeat (docs/experiments.md, "lunar-v4").
V4_LUNAR_TERRAIN = {
    "craters.depth_ratio_min": 0.20,
    "craters.depth_ratio_max": 0.35,
    "rocks.density_coefficient": 0.002,
}
register_world(
    _next_version(
        "lunar-v3",
        4,
        "thesis lunar world, v4: v3 with steeper crater walls and two thirds of the boulders",
        **V4_LUNAR_TERRAIN,
    )
)

#: The lunar-v5 terrain: lunar-v4 with crater walls a little less steep, depth/diameter 0.20-0.28
#: instead of 0.20-0.35 (the boulders as lunar-v4's). lunar-v4's full collection fails 16.2 %
#: of its driven trials, above the issue's 8-15 % (the thesis: 9.1 %). Calibrated on a 200-cell
#: sample (``python -m traversability.data.calibrate``'s draw with ``--seed 1 --cells 200``):
#: lunar-v4's own collection fails 15.2 % of that sample's trials against 16.2 % of all, and
#: walls of 0.20-0.30 fail 13.4 % of it (1463 driven; 128 blocked, 24 overturned, 44
#: lateral), about 14.3 % of a whole collection by the same ratio: too near the target's
#: edge, so the walls stop at 0.28. The full collection fails 13.8 % of its 8050 driven
#: trials [13.1, 14.6] (72 % blocked, 8 % overturned, 20 % lateral; 82 starts never settled),
#: inside the target; its trials ship. Over two jittered repeats 98.7 % of its 1610 test
#: outcomes repeat (docs/experiments.md, "lunar-v5").
V5_LUNAR_TERRAIN = {**V4_LUNAR_TERRAIN, "craters.depth_ratio_max": 0.28}
register_world(
    _next_version(
        "lunar-v3",
        5,
        "thesis lunar world, v5: v4 with crater walls 0.20-0.28 deep over diameter",
        **V5_LUNAR_TERRAIN,
    )
)

#: The demo world's boulders: twice lunar-v1's density coefficient (V1_LUNAR_ROCKS), the same
#: size law. Measured on lunar-small-v2's 536 starts (4 m cells): 0.003 leaves 8.4 % of them
#: failing (45, 35 of them blocked), too few for a 10-minute demo's test part to tell a good map
#: from a bad one; 0.006 fails 28.7 % (154: 116 blocked, 26 lateral, 12 never settled). A demo
#: world, failure-rich on purpose; the thesis worlds keep the thesis's failure rate.
DEMO_ROCKS = {**V1_LUNAR_ROCKS, "rocks.density_coefficient": 0.006}

#: Start cells of the demo world's plan: 2 m instead of the thesis's 4 m, four times the starts
#: on the same 40 m x 40 m (neighbouring strips overlap more; the region split keeps them apart).
DEMO_PLAN_CELL_M = 2.0


def _demo_world() -> WorldSpec:
    from locmap.sim.registry import world_spec

    return spec_replace(
        world_spec("lunar-small-v2"),
        id="lunar-demo-v2",
        description="demo world: lunar-small-v2 with twice the boulders and starts every 2 m",
        plan_cell_m=DEMO_PLAN_CELL_M,
        **DEMO_ROCKS,
    )


register_world(_demo_world())
# the demo world with v3's settle and solver: lunar-demo-v2's terrain and plan, the world
# `locmap demo` runs on since stop 39 (its trials ship:
# traversability/shipped/lunar-demo-v3.trials.h5; lunar-demo-v2 stays registered and shipped,
# and study-terrain-height still runs on it)
register_world(
    _v3(
        "lunar-demo-v2",
        "demo world: lunar-demo-v2 with the rover lowered onto the terrain first, "
        "50 solver iterations",
    )
)
