"""Boulder rocks (RockSpec.shape = "boulder", the v1 worlds): shape, placement, baking."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.errors import ConfigError
from locmap.sim.registry import RockSpec, spec_replace, world_spec
from locmap.sim.terrain import Terrain


@pytest.fixture(scope="module")
def pair():
    spheres = world_spec("tiny-v0")
    boulders = spec_replace(spheres, id="tiny-boulders-v0", **{"rocks.shape": "boulder"})
    return Terrain(spheres), Terrain(boulders)


def test_boulders_have_the_spheres_sizes_and_places(pair):
    s, b = pair
    assert len(b.rocks) == len(s.rocks) > 10
    for f in ("x", "y", "diameter", "height"):
        assert np.array_equal(getattr(b.rocks, f), getattr(s.rocks, f)), f
    rk = b.rocks
    assert rk.boulders and not s.rocks.boulders
    # footprint area of the sphere's disc, elongated
    assert np.allclose(4 * rk.semi_x * rk.semi_y, rk.diameter**2)
    assert np.all(rk.semi_x >= rk.semi_y) and np.all(rk.semi_y / rk.semi_x >= 0.6 - 1e-12)


def test_a_boulder_has_a_flat_top_and_steep_faces(pair):
    _, b = pair
    rk = b.rocks
    k = int(np.argmax(rk.diameter))
    c, s = np.cos(rk.angle[k]), np.sin(rk.angle[k])
    along = np.linspace(0.0, 0.999, 200) * rk.semi_x[k]
    top = rk.top(k, c * along, s * along) - rk.z_center[k]
    assert top[0] == pytest.approx(rk.height[k])
    half = np.searchsorted(along, 0.5 * rk.semi_x[k])
    assert top[half] > 0.98 * rk.height[k]  # (1 - 0.5**4) ** 0.25 = 0.984: flat top
    # nothing outside the footprint
    assert np.isneginf(
        rk.top(k, np.array([1.01 * rk.semi_x[k] * c]), np.array([1.01 * rk.semi_x[k] * s]))
    )
    # outer tenth of the axis: the face drops by more than 40 % of the height
    assert top[np.searchsorted(along, 0.9 * rk.semi_x[k])] - top[-1] > 0.4 * rk.height[k]


def test_the_baked_grid_is_the_height_function(pair):
    _, b = pair
    rk = b.rocks
    k = int(np.argmax(rk.diameter))
    r = float(rk.reach[k]) + 0.1
    region = (rk.x[k] - r, rk.x[k] + r, rk.y[k] - r, rk.y[k] + r)
    grid = b.grid(0.05, region, rocks=True)
    rows, cols = np.meshgrid(np.arange(grid.rows), np.arange(grid.cols), indexing="ij")
    x, y = grid.cell_to_world(rows.ravel(), cols.ravel())
    assert np.allclose(grid.z.ravel(), b.height(x, y), atol=1e-9)
    assert grid.z.max() == pytest.approx(rk.z_center[k] + rk.height[k], abs=0.05)


@pytest.mark.parametrize(
    "field", [{"shape": "cube"}, {"boulder_exponent": 1.0}, {"aspect_min": 0.0}]
)
def test_bad_boulder_fields_are_refused(field):
    with pytest.raises(ConfigError, match="rocks"):
        RockSpec(**field)
