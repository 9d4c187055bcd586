"""Tests of traversability.data.plan: sample cells, headings, skipped starts, stable ids, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.errors import InputError
from locmap.heightmap import HeightMap
from locmap.parallel import spawn_seeds
from traversability.data.geometry import strip_corners
from traversability.data.plan import (
    TrialSpec,
    headings_for_world,
    jitter_specs,
    plan_grid,
    plan_trials,
    specs_to_arrays,
    trial_seed,
)

# lunar-v0's size (145.5 m x 126 m) centred on the origin.
LUNAR = (-72.75, 72.75, -63.0, 63.0)


@pytest.fixture(scope="module")
def lunar_plan():
    return plan_trials(LUNAR)


@pytest.fixture(scope="module")
def lunar_full():
    return plan_trials(LUNAR, skip_outside=False)


def test_cells_are_aligned_to_the_origin_and_inside_the_bounds(lunar_full):
    x0, y0, n_rows, n_cols = plan_grid(LUNAR)
    # Cell edges at multiples of 4 m: -72 .. 72 (36 columns), -60 .. 60 (30 rows).
    assert (x0, y0, n_rows, n_cols) == (-72.0, -60.0, 30, 36)
    assert len(lunar_full) == 30 * 36 * 8
    xs = np.array([s.x for s in lunar_full])
    ys = np.array([s.y for s in lunar_full])
    np.testing.assert_array_equal(np.mod(xs - 2.0, 4.0), 0.0)  # centres at 4k + 2
    np.testing.assert_array_equal(np.mod(ys - 2.0, 4.0), 0.0)
    assert xs.min() == -70.0 and xs.max() == 70.0 and ys.min() == -58.0 and ys.max() == 58.0
    for s in lunar_full[:50]:
        assert s.x == x0 + (s.cell[1] + 0.5) * 4.0 and s.y == y0 + (s.cell[0] + 0.5) * 4.0
    # Another alignment point shifts the grid.
    x0, y0, _, _ = plan_grid(LUNAR, origin=(1.0, 1.0))
    assert (x0, y0) == (-71.0, -63.0)  # edges at 1 + 4k: -63 is one, on the bound itself


def test_eight_headings_of_pi_over_four_and_four_on_mars():
    specs = plan_trials((-20.0, 20.0, -20.0, 20.0), skip_outside=False)
    by_k = {s.heading_index: s.yaw for s in specs}
    for k in range(8):
        assert math.isclose(math.cos(by_k[k]), math.cos(k * math.pi / 4), abs_tol=1e-12)
        assert math.isclose(math.sin(by_k[k]), math.sin(k * math.pi / 4), abs_tol=1e-12)
        assert -math.pi <= by_k[k] < math.pi
    assert headings_for_world("mars-v0") == 4 and headings_for_world("lunar-v0") == 8
    mars = plan_trials((-20.0, 20.0, -20.0, 20.0), n_headings=4, skip_outside=False)
    yaws = sorted({round(s.yaw, 12) for s in mars})
    assert yaws == sorted(round(v, 12) for v in (0.0, math.pi / 2, -math.pi, -math.pi / 2))


def test_trial_ids_are_stable_and_follow_the_formula(lunar_plan, lunar_full):
    _, _, _, n_cols = plan_grid(LUNAR)
    for s in lunar_full:
        assert s.trial_id == (s.cell[0] * n_cols + s.cell[1]) * 8 + s.heading_index
    ids = [s.trial_id for s in lunar_plan]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    # Skipping changes which trials exist, never what an id means.
    full = {s.trial_id: s for s in lunar_full}
    assert all(full[s.trial_id] == s for s in lunar_plan)
    assert plan_trials(LUNAR) == lunar_plan  # deterministic


def test_starts_whose_strip_leaves_the_world_are_skipped(lunar_plan, lunar_full):
    x_min, x_max, y_min, y_max = LUNAR
    kept = {s.trial_id for s in lunar_plan}

    def inside(s):
        c = strip_corners(s.x, s.y, s.yaw)
        return (
            c[:, 0].min() >= x_min
            and c[:, 0].max() <= x_max
            and c[:, 1].min() >= y_min
            and c[:, 1].max() <= y_max
        )

    for s in lunar_full:
        assert (s.trial_id in kept) == inside(s)
    # As in the thesis, along the axes exactly the last row or column in the driving
    # direction goes (the margins behind the first cells are wide enough here).
    n_rows, n_cols = 30, 36
    last = {0: ("col", n_cols - 1), 2: ("row", n_rows - 1), 4: ("col", 0), 6: ("row", 0)}
    for k, (axis, index) in last.items():
        skipped = [s for s in lunar_full if s.heading_index == k and s.trial_id not in kept]
        assert skipped, k
        assert all(s.cell[0 if axis == "row" else 1] == index for s in skipped)
        assert len(skipped) == (n_cols if axis == "row" else n_rows)
    assert len(lunar_plan) == 8132  # the lunar-v0 plan (thesis: about 8k trials)


def test_bounds_from_a_height_map():
    hm = HeightMap(np.zeros((100, 120), np.float32), (-3.0, -1.0), 0.25)  # 30 m x 25 m
    assert plan_trials(hm) == plan_trials(hm.extent)
    assert plan_trials((0.0, 3.0, 0.0, 3.0)) == []  # smaller than one cell
    assert plan_trials((0.0, 8.0, 0.0, 8.0)) == []  # 2 x 2 cells: no strip fits


def test_trial_seed_is_spawn_seeds_of_the_world_seed():
    seeds = spawn_seeds(11, 50)
    assert [trial_seed(11, i) for i in range(50)] == seeds
    assert trial_seed(12, 3) != trial_seed(11, 3)
    assert len({trial_seed(0, i) for i in range(1000)}) == 1000
    for bad in ((-1, 0), (0, -1), (1.5, 0), (True, 0)):
        with pytest.raises(InputError):
            trial_seed(*bad)


def test_specs_to_arrays():
    specs = plan_trials((-20.0, 20.0, -20.0, 20.0))
    cols = specs_to_arrays(specs)
    assert cols["trial_id"].dtype == np.int64 and cols["cell"].shape == (len(specs), 2)
    assert cols["pose"].shape == (len(specs), 3)
    np.testing.assert_array_equal(cols["pose"][5], specs[5].pose)
    assert isinstance(specs[0], TrialSpec)
    empty = specs_to_arrays([])
    assert empty["cell"].shape == (0, 2) and empty["pose"].shape == (0, 3)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bounds": (0, 1, 2)},
        {"bounds": (5, 1, 0, 10)},
        {"bounds": (0, np.inf, 0, 10)},
        {"bounds": "world"},
        {"bounds": LUNAR, "n_headings": 0},
        {"bounds": LUNAR, "n_headings": 2.5},
        {"bounds": LUNAR, "cell_size": 0},
    ],
)
def test_bad_plan_inputs(kwargs):
    bounds = kwargs.pop("bounds")
    with pytest.raises(InputError):
        plan_trials(bounds, **kwargs)


def test_jitter_specs_moves_starts_within_the_limits_and_keeps_ids(lunar_plan):
    specs = lunar_plan[:200]
    moved = jitter_specs(specs, xy_m=0.025, yaw_deg=0.3, seed=1)
    assert [(s.trial_id, s.cell, s.heading_index) for s in moved] == [
        (s.trial_id, s.cell, s.heading_index) for s in specs
    ]
    d = specs_to_arrays(moved)["pose"] - specs_to_arrays(specs)["pose"]
    d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(d[:, :2]).max() <= 0.025
    assert np.abs(d[:, 2]).max() <= math.radians(0.3) + 1e-12
    # uniform offsets: they fill the box (max near the limit, mean near zero)
    assert np.abs(d[:, :2]).max() > 0.024
    assert abs(d[:, 0].mean()) < 0.003
    # zero limits give the plan back exactly
    assert jitter_specs(specs, xy_m=0.0, yaw_deg=0.0, seed=1) == list(specs)


def test_jitter_specs_is_seeded_per_trial(lunar_plan):
    specs = lunar_plan[:50]
    a = jitter_specs(specs, xy_m=0.025, yaw_deg=0.3, seed=1)
    assert a == jitter_specs(specs, xy_m=0.025, yaw_deg=0.3, seed=1)
    assert a != jitter_specs(specs, xy_m=0.025, yaw_deg=0.3, seed=2)
    # a trial's offset does not depend on which other trials are jittered
    assert jitter_specs(specs[10:20], xy_m=0.025, yaw_deg=0.3, seed=1) == a[10:20]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"xy_m": -0.01, "yaw_deg": 0.3, "seed": 1},
        {"xy_m": math.nan, "yaw_deg": 0.3, "seed": 1},
        {"xy_m": 0.01, "yaw_deg": "1", "seed": 1},
        {"xy_m": 0.01, "yaw_deg": 0.3, "seed": -1},
    ],
)
def test_jitter_specs_bad_inputs(lunar_plan, kwargs):
    with pytest.raises(InputError):
        jitter_specs(lunar_plan[:3], **kwargs)


def test_jitter_specs_refuses_what_is_not_a_spec(lunar_plan):
    with pytest.raises(InputError, match=r"specs\[1\]"):
        jitter_specs([lunar_plan[0], (0.0, 0.0, 0.0)], xy_m=0.01, yaw_deg=0.1, seed=0)
