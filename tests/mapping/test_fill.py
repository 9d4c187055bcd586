"""Hole filling: the fast Algorithm 4 equals the reference, bit for bit; closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locmap.errors import InputError
from locmap.heightmap import HeightMap
from mapping.fill import fill_height_map, fill_holes, fill_holes_reference


def _holey(rng, shape, fraction, blobs=True):
    z = rng.normal(0.0, 1.0, shape)
    holes = rng.random(shape) < fraction
    if blobs:
        r, c = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        holes[max(0, r - 4) : r + 4, max(0, c - 6) : c + 6] = True
    z[holes] = np.nan
    return z


@pytest.mark.parametrize("seed", range(6))
def test_fast_fill_equals_the_reference_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    z = _holey(rng, (23, 31), fraction=[0.1, 0.5, 0.9][seed % 3])
    mask = None if seed % 2 else rng.random(z.shape) < 0.8
    max_it = None if seed < 3 else int(rng.integers(1, 5))
    a, fa = fill_holes_reference(z, max_iterations=max_it, mask=mask)
    b, fb = fill_holes(z, max_iterations=max_it, mask=mask)
    assert np.array_equal(a, b, equal_nan=True)
    assert np.array_equal(fa, fb)
    assert np.array_equal(fa, np.isnan(z) & ~np.isnan(a))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 9),
    st.integers(1, 9),
    st.floats(0.0, 1.0),
    st.integers(0, 2**32 - 1),
)
def test_fast_fill_equals_the_reference_on_any_small_grid(rows, cols, fraction, seed):
    rng = np.random.default_rng(seed)
    z = _holey(rng, (rows, cols), fraction, blobs=False)
    a, fa = fill_holes_reference(z)
    b, fb = fill_holes(z)
    assert np.array_equal(a, b, equal_nan=True) and np.array_equal(fa, fb)


def test_one_hole_gets_the_mean_of_its_eight_neighbours():
    z = np.arange(25, dtype=float).reshape(5, 5) ** 2
    z[2, 2] = np.nan
    out, filled = fill_holes(z)
    neighbours = [z[r, c] for r in (1, 2, 3) for c in (1, 2, 3) if (r, c) != (2, 2)]
    assert out[2, 2] == np.mean(neighbours)
    assert filled.sum() == 1 and filled[2, 2]
    # on a plane the mean of the 8 neighbours is exact
    y, x = np.mgrid[0:5, 0:5]
    plane = 0.3 * x - 0.7 * y + 2.0
    holed = plane.copy()
    holed[2, 2] = np.nan
    assert fill_holes(holed)[0][2, 2] == pytest.approx(plane[2, 2])


def test_passes_reach_as_far_as_allowed_and_unreachable_holes_stay_unknown():
    z = np.full((1, 10), np.nan)
    z[0, 0] = 1.0
    out, filled = fill_holes(z, max_iterations=3)
    assert filled.tolist()[0] == [False, True, True, True] + [False] * 6
    assert np.isnan(out[0, 4:]).all()
    everything, _ = fill_holes(z)
    np.testing.assert_array_equal(everything, np.ones((1, 10)))
    # a mask wall: holes behind it are never reached
    mask = np.ones((1, 10), bool)
    mask[0, 5] = False
    walled, wf = fill_holes(z, mask=mask)
    assert wf[0, 1:5].all() and not wf[0, 5:].any()
    assert np.isnan(walled[0, 5:]).all()
    # nothing known at all: nothing to fill
    none, nf = fill_holes(np.full((3, 3), np.nan))
    assert np.isnan(none).all() and not nf.any()


def test_fill_height_map_sets_the_layers():
    z = np.ones((4, 4), np.float32)
    z[1, 1] = np.nan
    var = np.full((4, 4), 0.01, np.float32)
    var[1, 1] = np.nan
    hm = HeightMap(z, (0.0, 0.0), 0.1, {"variance": var, "count": np.ones((4, 4), np.int32)})
    out = fill_height_map(hm)
    assert out.z[1, 1] == 1.0 and out.layers["filled"][1, 1] and out.layers["filled"].sum() == 1
    assert out.layers["variance"][1, 1] == pytest.approx(0.01)
    assert out.layers["count"][1, 1] == 1  # untouched
    assert np.isnan(hm.z[1, 1])  # the input is not modified
    ref = fill_height_map(hm, method="reference")
    assert ref.equals(out)
    with pytest.raises(InputError, match="method"):
        fill_height_map(hm, method="magic")
    with pytest.raises(InputError, match="mask"):
        fill_holes(z, mask=np.ones((2, 2), bool))
