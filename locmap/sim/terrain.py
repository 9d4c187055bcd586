"""Procedural and imported terrain, returned as ground-truth :class:`~locmap.heightmap.HeightMap`.

A :class:`Terrain` is a height function over the world, deterministic from the world seed:

- **base relief**: a sum of cubic B-spline lattices (random lattices for the fractal octaves,
  a prefiltered sampled delta for mars, the file's grid for a DEM), scaled to the world's
  ``z_range_m``;
- **craters** (lunar): a power-law size distribution, parabolic bowls with raised rims whose
  ejecta fall off as ``r^-3`` out to two radii, added to the base;
- **rocks** (lunar): partly buried spheres standing ``~0.6 d`` tall; the truth is the maximum
  of the ground and the rock tops.

Every grid is evaluated cell by cell from the cell's world coordinates, with a fixed order
of operations, so :meth:`Terrain.grid` over a window gives *exactly* (bit for bit) the crop
of the whole map: a local world around a strip costs only its own cells. The lattices are
evaluated with sparse basis matrices (``B_y C B_x^T``), four products per axis and cell.

Why hand-written: scipy's ``map_coordinates`` evaluates B-splines at scattered points (16
gathers a point, no window guarantee), ``RectBivariateSpline`` needs a knot vector per lattice
and offers no exact window evaluation; the separable sparse product is both faster and exact.

The pieces (seeded streams, lattices, crater and rock features, the mars fan) are in
:mod:`locmap.sim.relief`; DEM import (``.npy``, ``.png``, ``.stl``) is :mod:`locmap.sim.dem`.
"""

from __future__ import annotations

import functools
import math
import os

import numpy as np

from locmap.errors import InputError
from locmap.heightmap import HeightMap
from locmap.sim.dem import load_dem
from locmap.sim.registry import WorldSpec, world_spec
from locmap.sim.relief import (
    _TAG_ANCHORS,
    _TAG_BEACONS,
    _TAG_CRATERS,
    _TAG_FRACTAL,
    _TAG_MARS,
    _TAG_ROCKS,
    Craters,
    Rocks,
    _basis,
    _jittered_grid,
    _Lattice,
    _lattice_grid,
    _lattice_points,
    _mars_fan,
    _power_law_sizes,
    crater_profile,
    world_rng,
)

__all__ = ["BEACON_MAST_HEIGHT_M", "Terrain", "get_terrain"]

#: Height (m) of a beacon's target above the ground: 0.4 m above the rover's base origin
#: (0.6 m, :attr:`~locmap.sim.rover.RoverParams.base_height_m`). Near the sensor's own
#: height the elevation stays close to 0, where it tells the most about the base height
#: (d elevation / dz = cos^2(elevation) / range), while the target stands clear of the
#: decimetre bumps between it and the rover.
BEACON_MAST_HEIGHT_M = 1.0

_BLOCK_CELLS = 1 << 21  # cells per evaluation block: bounds the float64 temporaries to ~16 MB


# ------------------------------------------------------------------------------- terrain


class Terrain:
    """The height function of a world and its features.

    Build it with :func:`get_terrain` (cached per spec) or ``Terrain(spec)``.

    Parameters
    ----------
    spec : WorldSpec or str
        A spec, a registered id or a TOML file.

    Attributes
    ----------
    spec : WorldSpec
    origin_xy : (float, float)
        Lower-left corner of the world.
    size_m : (float, float)
        Width and height.
    craters : Craters
    rocks : Rocks
    landmarks : (L, 3) float64
        What the landmark sensor sees: rocks of at least the landmark size (x, y of the
        centre, z of the top), or beacons in a world without rocks (z = the ground plus
        :data:`BEACON_MAST_HEIGHT_M`). Row index = landmark id.
    landmark_kind : {"rocks", "beacons"}
    anchors : (A, 3) float64
        Radio anchor positions.
    """

    def __init__(self, spec: WorldSpec | str):
        spec = world_spec(spec)
        self.spec = spec
        self._lattices: list[_Lattice] = []
        self._affine = (0.0, 0.0)
        self._truth: HeightMap | None = None
        if spec.kind == "dem":
            self._init_dem()
        else:
            w, h = spec.size_m
            self.size_m = (float(w), float(h))
            self.origin_xy = (-0.5 * float(w), -0.5 * float(h))
            if spec.kind in ("lunar", "mars"):
                self._init_fractal()
            if spec.kind == "mars":
                self._init_mars()
            self._normalise()
        self.craters = self._make_craters() if spec.has_craters else Craters.empty()
        self.rocks = self._make_rocks() if spec.has_rocks else Rocks.empty()
        self._rock_order = np.argsort(self.rocks.y, kind="stable")
        self.landmarks, self.landmark_kind = self._make_landmarks()
        self.anchors = self._make_anchors()

    # ---- base relief

    def _init_fractal(self) -> None:
        f = self.spec.fractal
        if f.weight == 0:
            return
        ox, oy = self.origin_xy
        w, h = self.size_m
        for k in range(f.octaves):
            lam = f.base_wavelength_m / f.lacunarity**k
            nx = math.ceil(w / lam) + 7
            ny = math.ceil(h / lam) + 7
            coef = world_rng(self.spec.seed, _TAG_FRACTAL, k).standard_normal((ny, nx))
            self._lattices.append(
                _Lattice(coef, ox - 3 * lam, oy - 3 * lam, lam, f.persistence**k, 3)
            )

    def _norm_grid(self) -> tuple[np.ndarray, np.ndarray]:
        w, h = self.size_m
        step = max(w, h) / 512.0
        xs = self.origin_xy[0] + (np.arange(int(w / step)) + 0.5) * step
        ys = self.origin_xy[1] + (np.arange(int(h / step)) + 0.5) * step
        return xs, ys

    def _raw_grid(self, xs, ys, lattices=None) -> np.ndarray:
        out = np.zeros((ys.size, xs.size))
        for lat in self._lattices if lattices is None else lattices:
            out += _lattice_grid(lat, xs, ys)
        return out

    def _init_mars(self) -> None:
        from scipy import ndimage

        m = self.spec.mars
        xs, ys = self._norm_grid()
        # the fractal part first gets a unit range, so that fractal.weight is its share
        if self._lattices:
            raw = self._raw_grid(xs, ys)
            span = float(raw.max() - raw.min()) or 1.0
            scale = self.spec.fractal.weight / span
            self._lattices = [
                _Lattice(lt.coef, lt.x0, lt.y0, lt.spacing, lt.amplitude * scale, lt.order)
                for lt in self._lattices
            ]
        if m.fan_weight == 0:
            return
        lam = m.lattice_m
        ox, oy = self.origin_xy
        w, h = self.size_m
        nx = math.ceil(w / lam) + 7
        ny = math.ceil(h / lam) + 7
        x0, y0 = ox - 3 * lam, oy - 3 * lam
        X, Y = np.meshgrid(x0 + np.arange(nx) * lam, y0 + np.arange(ny) * lam)
        fan = _mars_fan(X, Y, self.origin_xy, self.size_m, m, world_rng(self.spec.seed, _TAG_MARS))
        # prefiltered coefficients: the cubic B-spline then interpolates the sampled fan
        coef = ndimage.spline_filter(fan, order=3, mode="mirror")
        self._lattices.append(_Lattice(coef, x0, y0, lam, m.fan_weight, 3))

    def _normalise(self) -> None:
        lo, hi = (float(v) for v in self.spec.z_range_m)
        if not self._lattices:
            self._affine = (0.0, 0.5 * (lo + hi))
            return
        raw = self._raw_grid(*self._norm_grid())
        rmin, rmax = float(raw.min()), float(raw.max())
        if rmax - rmin <= 0:
            self._affine = (0.0, 0.5 * (lo + hi))
            return
        a = (hi - lo) / (rmax - rmin)
        self._affine = (a, lo - a * rmin)

    def _init_dem(self) -> None:
        d = self.spec.dem
        z, res = load_dem(
            d.path,
            resolution_m=d.resolution_m,
            height_scale_m=d.height_scale_m,
            height_offset_m=d.height_offset_m,
            xy_scale=d.xy_scale,
        )
        rows, cols = z.shape
        self.size_m = (cols * res, rows * res)
        self.origin_xy = (-0.5 * cols * res, -0.5 * rows * res)
        # bilinear through the DEM's cell centres: exact at the samples, no overshoot
        self._lattices.append(
            _Lattice(
                np.ascontiguousarray(z, dtype=np.float64),
                self.origin_xy[0] + 0.5 * res,
                self.origin_xy[1] + 0.5 * res,
                res,
                1.0,
                1,
            )
        )
        self._affine = (1.0, 0.0)

    # ---- features

    def _area_km2(self) -> float:
        return self.size_m[0] * self.size_m[1] / 1e6

    def _make_craters(self) -> Craters:
        c = self.spec.craters
        rng = world_rng(self.spec.seed, _TAG_CRATERS)
        mean = (
            self._area_km2()
            * c.density_per_km2
            * (c.min_diameter_m**-c.exponent - c.max_diameter_m**-c.exponent)
        )
        n = int(rng.poisson(mean))
        d = _power_law_sizes(rng, n, c.min_diameter_m, c.max_diameter_m, c.exponent)
        xy = rng.random((n, 2)) * np.array(self.size_m) + np.array(self.origin_xy)
        if c.max_diameter_m > c.min_diameter_m:
            t = np.log(d / c.min_diameter_m) / math.log(c.max_diameter_m / c.min_diameter_m)
        else:
            t = np.zeros(n)
        ratio = c.depth_ratio_min + (c.depth_ratio_max - c.depth_ratio_min) * t
        ratio = ratio + (rng.random(n) * 2.0 - 1.0) * c.depth_ratio_jitter
        ratio = np.clip(ratio, c.depth_ratio_min, c.depth_ratio_max)
        order = np.argsort(-d, kind="stable")
        return Craters(xy[order, 0], xy[order, 1], d[order], ratio[order], c.rim_fraction)

    def _make_rocks(self) -> Rocks:
        r = self.spec.rocks
        rng = world_rng(self.spec.seed, _TAG_ROCKS)
        mean = (
            self.size_m[0]
            * self.size_m[1]
            * r.density_coefficient
            * (r.min_diameter_m**-r.exponent - r.max_diameter_m**-r.exponent)
        )
        n = int(rng.poisson(mean))
        d = _power_law_sizes(rng, n, r.min_diameter_m, r.max_diameter_m, r.exponent)
        xy = rng.random((n, 2)) * np.array(self.size_m) + np.array(self.origin_xy)
        height = r.height_ratio * d * np.exp(r.height_jitter * rng.standard_normal(n))
        # between a third and nine tenths of the diameter: a sphere standing taller would
        # balance on a point
        height = np.clip(height, 0.3 * d, 0.9 * d)
        ground = self.ground(xy[:, 0], xy[:, 1])
        radius = 0.5 * d
        if r.shape == "sphere":
            return Rocks(xy[:, 0], xy[:, 1], d, height, ground + height - radius, radius)
        # boulders: drawn after the sphere fields, so the sizes and places are the same
        aspect = rng.uniform(r.aspect_min, 1.0, n)  # minor / major footprint axis
        angle = rng.uniform(0.0, np.pi, n)
        return Rocks(
            xy[:, 0],
            xy[:, 1],
            d,
            height,
            ground,
            height,
            semi_x=radius / np.sqrt(aspect),
            semi_y=radius * np.sqrt(aspect),
            angle=angle,
            exponent=r.boulder_exponent,
        )

    def _make_landmarks(self) -> tuple[np.ndarray, str]:
        if len(self.rocks):
            rk = self.rocks
            keep = rk.diameter >= self.spec.landmarks.min_rock_diameter_m
            # the rock's top: the point of it a range-bearing-elevation sensor resolves
            top = rk.z_center[keep] + rk.semi_z[keep]
            return np.column_stack([rk.x[keep], rk.y[keep], top]), "rocks"
        n = self.spec.landmarks.beacons or max(4, round(self.size_m[0] * self.size_m[1] / 400.0))
        rng = world_rng(self.spec.seed, _TAG_BEACONS)
        xy = _jittered_grid(rng, n, self.origin_xy, self.size_m)
        z = self.height(xy[:, 0], xy[:, 1]) + BEACON_MAST_HEIGHT_M
        return np.column_stack([xy, z]), "beacons"

    def _make_anchors(self) -> np.ndarray:
        rs = self.spec.radio
        rng = world_rng(self.spec.seed, _TAG_ANCHORS)
        xy = _jittered_grid(rng, rs.anchors, self.origin_xy, self.size_m)
        if xy.size == 0:
            return np.zeros((0, 3))
        z = self.height(xy[:, 0], xy[:, 1]) + rs.anchor_height_m
        return np.column_stack([xy, z])

    # ---- evaluation

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the world."""
        ox, oy = self.origin_xy
        return (ox, ox + self.size_m[0], oy, oy + self.size_m[1])

    def contains(self, x, y, margin: float = 0.0):
        """True for points at least ``margin`` inside the world's boundary."""
        x0, x1, y0, y1 = self.extent
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        return (x >= x0 + margin) & (x <= x1 - margin) & (y >= y0 + margin) & (y <= y1 - margin)

    def ground(self, x, y) -> np.ndarray:
        """Ground height (base relief and craters, no rocks) at points, float64.

        ``x`` and ``y`` broadcast; the result has their shape (a 0-d array for scalars).
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        x, y = x.reshape(-1), y.reshape(-1)
        raw = np.zeros(x.shape)
        for lat in self._lattices:
            raw += _lattice_points(lat, x, y)
        a, b = self._affine
        z = np.asarray(a * raw + b, dtype=float)
        c = self.craters
        for k in range(len(c)):
            r = np.hypot(x - c.x[k], y - c.y[k])
            near = r < c.diameter[k]
            if near.any():
                z[near] += crater_profile(r[near], c.diameter[k], c.depth_ratio[k], c.rim_fraction)
        return z.reshape(shape)

    def height(self, x, y, rocks: bool = True) -> np.ndarray:
        """True surface height at points (ground, and rock tops where higher), float64."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        x, y = x.reshape(-1), y.reshape(-1)
        z = self.ground(x, y)
        if rocks and len(self.rocks):
            rk = self.rocks
            reach = rk.reach
            for k in range(len(rk)):
                if not rk.boulders:
                    a = 0.5 * rk.diameter[k]
                    q2 = ((x - rk.x[k]) ** 2 + (y - rk.y[k]) ** 2) / (a * a)
                    inside = q2 < 1.0
                    if inside.any():
                        top = rk.z_center[k] + rk.semi_z[k] * np.sqrt(1.0 - q2[inside])
                        z[inside] = np.maximum(z[inside], top)
                    continue
                dx, dy = x - rk.x[k], y - rk.y[k]
                near = dx * dx + dy * dy < reach[k] ** 2
                if near.any():
                    z[near] = np.maximum(z[near], rk.top(k, dx[near], dy[near]))
        return z.reshape(shape)

    def grid_frame(
        self, resolution: float, region: tuple[float, float, float, float] | None = None
    ) -> tuple[int, int, int, int]:
        """Global cell index ranges ``(r0, r1, c0, c1)`` (half-open) of a grid.

        The grid of ``resolution`` is anchored at the world's lower-left corner. With a
        ``region`` ``(x_min, x_max, y_min, y_max)`` it is the cells whose centres lie inside
        (edges included, as :meth:`HeightMap.crop`); the region may reach beyond the world.
        """
        res = float(resolution)
        if not (math.isfinite(res) and res > 0):
            raise InputError(f"resolution: must be a finite number > 0, got {resolution!r}")
        ox, oy = self.origin_xy
        if region is None:
            cols = math.floor(self.size_m[0] / res + 0.5)
            rows = math.floor(self.size_m[1] / res + 0.5)
            return 0, max(rows, 1), 0, max(cols, 1)
        x0, x1, y0, y1 = (float(v) for v in region)
        if not (x0 <= x1 and y0 <= y1):
            raise InputError(f"region: need x_min <= x_max and y_min <= y_max, got {region!r}")

        def span(lo, hi, o):
            a = math.floor((lo - o) / res - 0.5) - 1
            b = math.ceil((hi - o) / res - 0.5) + 1
            idx = np.arange(a, b + 1)
            centres = o + (idx + 0.5) * res
            keep = idx[(centres >= lo) & (centres <= hi)]
            if keep.size == 0:
                raise InputError(f"region {region!r} holds no cell centre at {res} m")
            return int(keep[0]), int(keep[-1]) + 1

        c0, c1 = span(x0, x1, ox)
        r0, r1 = span(y0, y1, oy)
        return r0, r1, c0, c1

    def grid(
        self,
        resolution: float | None = None,
        region: tuple[float, float, float, float] | None = None,
        *,
        rocks: bool = True,
        min_rock_diameter_m: float = 0.0,
        progress: bool = False,
    ) -> HeightMap:
        """The terrain sampled at cell centres, as a HeightMap.

        Parameters
        ----------
        resolution : float, optional
            Cell size; default the world's truth resolution.
        region : (x_min, x_max, y_min, y_max), optional
            Only the cells whose centres lie inside (see :meth:`grid_frame`); the result
            equals the crop of the whole grid bit for bit.
        rocks : bool
            Include rock tops (the truth); False gives the ground alone.
        min_rock_diameter_m : float
            Only rocks of at least this diameter (with ``rocks``).
        progress : bool
            Show a tqdm bar over the row blocks.

        Returns
        -------
        HeightMap
            float32 heights, no unknown cells.
        """
        res = float(self.spec.truth_resolution_m if resolution is None else resolution)
        r0, r1, c0, c1 = self.grid_frame(res, region)
        ox, oy = self.origin_xy
        xs = ox + (np.arange(c0, c1) + 0.5) * res
        out = np.empty((r1 - r0, c1 - c0), np.float32)
        x_bases = [
            _basis((xs - lt.x0) / lt.spacing, lt.coef.shape[1], lt.order) for lt in self._lattices
        ]
        block = max(1, _BLOCK_CELLS // max(xs.size, 1))
        starts = range(r0, r1, block)
        if progress:
            from tqdm import tqdm

            starts = tqdm(starts, desc="terrain", leave=False, disable=None)
        rk = self.rocks
        if rocks and len(rk) and min_rock_diameter_m > 0:
            rk = rk.subset(rk.diameter >= min_rock_diameter_m)
        rk_order = np.argsort(rk.y, kind="stable") if rocks else np.zeros(0, np.int64)
        for b0 in starts:
            b1 = min(b0 + block, r1)
            ys = oy + (np.arange(b0, b1) + 0.5) * res
            z = np.zeros((ys.size, xs.size))
            for lt, bx in zip(self._lattices, x_bases, strict=True):
                z += _lattice_grid(lt, xs, ys, x_basis=bx)
            a, b = self._affine
            z = a * z + b
            self._add_craters(z, xs, ys, res)
            if rocks and len(rk):
                self._max_rocks(z, xs, ys, res, rk, rk_order)
            out[b0 - r0 : b1 - r0] = z
        origin = (ox + c0 * res, oy + r0 * res)
        return HeightMap(out, origin, res)

    def _add_craters(self, z, xs, ys, res) -> None:
        c = self.craters
        if not len(c):
            return
        y_lo, y_hi = ys[0], ys[-1]
        cand = np.flatnonzero((c.y + c.diameter >= y_lo) & (c.y - c.diameter <= y_hi))
        for k in cand:  # in the global (size) order, whatever the window
            reach = c.diameter[k]
            ca, cb = np.searchsorted(xs, [c.x[k] - reach, c.x[k] + reach])
            ra, rb = np.searchsorted(ys, [c.y[k] - reach, c.y[k] + reach])
            if ca >= cb or ra >= rb:
                continue
            dx = xs[ca:cb] - c.x[k]
            dy = ys[ra:rb, None] - c.y[k]
            r = np.sqrt(dx * dx + dy * dy)
            z[ra:rb, ca:cb] += crater_profile(r, c.diameter[k], c.depth_ratio[k], c.rim_fraction)

    def _max_rocks(self, z, xs, ys, res, rk: Rocks, order: np.ndarray) -> None:
        reach = rk.reach
        half = float(reach.max())
        sy = rk.y[order]
        lo, hi = np.searchsorted(sy, [ys[0] - half, ys[-1] + half])
        for k in order[lo:hi]:
            a = reach[k]
            ca, cb = np.searchsorted(xs, [rk.x[k] - a, rk.x[k] + a])
            ra, rb = np.searchsorted(ys, [rk.y[k] - a, rk.y[k] + a])
            if ca >= cb or ra >= rb:
                continue
            top = rk.top(k, xs[ca:cb] - rk.x[k], ys[ra:rb, None] - rk.y[k])
            np.maximum(z[ra:rb, ca:cb], top, out=z[ra:rb, ca:cb])

    def truth(self, progress: bool = False) -> HeightMap:
        """The whole world at its truth resolution (computed once, then cached)."""
        if self._truth is None:
            self._truth = self.grid(self.spec.truth_resolution_m, progress=progress)
        return self._truth

    def z_bounds(self) -> tuple[float, float]:
        """(min, max) of the terrain, from a 0.25-m-or-coarser grid plus rock tops."""
        res = max(0.25, self.spec.truth_resolution_m)
        g = self.grid(res, rocks=False)
        lo, hi = float(g.z.min()), float(g.z.max())
        if len(self.rocks):
            hi = max(hi, float((self.rocks.z_center + self.rocks.semi_z).max()))
        return lo, hi

    def summary(self) -> dict:
        """Counts of the world's features."""
        return {
            "craters": len(self.craters),
            "rocks": len(self.rocks),
            "landmarks": int(self.landmarks.shape[0]),
            "landmark_kind": self.landmark_kind,
            "anchors": int(self.anchors.shape[0]),
        }


@functools.lru_cache(maxsize=4)
def _cached_terrain(spec: WorldSpec) -> Terrain:
    return Terrain(spec)


def get_terrain(world: str | os.PathLike | WorldSpec) -> Terrain:
    """The :class:`Terrain` of a world, built once per spec in this process (cached)."""
    return _cached_terrain(world_spec(world))
