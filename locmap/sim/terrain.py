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

DEM import: ``.npy`` grids, ``.png`` images with a height scale and ``.stl`` meshes
(Clough-Tocher interpolation onto a grid, as the thesis did for its Mars model).
"""

from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locmap.errors import DatasetFormatError, InputError
from locmap.heightmap import HeightMap
from locmap.sim.registry import WorldSpec, world_spec

__all__ = [
    "Craters",
    "Rocks",
    "Terrain",
    "crater_profile",
    "get_terrain",
    "load_dem",
    "read_stl",
]

# Sub-stream tags of the world seed (np.random.SeedSequence entropy words).
_TAG_FRACTAL = 1
_TAG_CRATERS = 2
_TAG_ROCKS = 3
_TAG_ANCHORS = 4
_TAG_BEACONS = 5
_TAG_SHADOWING = 6
_TAG_MARS = 7

_BLOCK_CELLS = 1 << 21  # cells per evaluation block: bounds the float64 temporaries to ~16 MB


def world_rng(seed: int, tag: int, *extra: int) -> np.random.Generator:
    """The generator of one component of a world (independent streams of one seed)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(tag), *map(int, extra)]))


# ---------------------------------------------------------------------------- lattices


@dataclass(frozen=True)
class _Lattice:
    """Coefficients ``coef[j, i]`` at ``(x0 + i * spacing, y0 + j * spacing)``."""

    coef: np.ndarray
    x0: float
    y0: float
    spacing: float
    amplitude: float
    order: int  # 1 (bilinear hat) or 3 (cubic B-spline)


def _weights(u: np.ndarray, n: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Node indices (P, k) and weights (P, k) of the basis at lattice coordinates ``u``."""
    i = np.floor(u)
    t = u - i
    i = i.astype(np.int64)
    if order == 3:
        t2 = t * t
        t3 = t2 * t
        w = np.stack(
            [
                (1.0 - t) ** 3 / 6.0,
                (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
                (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
                t3 / 6.0,
            ],
            axis=-1,
        )
        idx = np.stack([i - 1, i, i + 1, i + 2], axis=-1)
    else:
        w = np.stack([1.0 - t, t], axis=-1)
        idx = np.stack([i, i + 1], axis=-1)
    return np.clip(idx, 0, n - 1), w


def _basis(u: np.ndarray, n: int, order: int):
    """Sparse (P, n) basis matrix: row p holds the weights of point ``u[p]``."""
    from scipy import sparse

    idx, w = _weights(u, n, order)
    k = idx.shape[1]
    rows = np.repeat(np.arange(u.size), k)
    return sparse.csr_matrix((w.ravel(), (rows, idx.ravel())), shape=(u.size, n))


def _lattice_grid(lat: _Lattice, xs: np.ndarray, ys: np.ndarray, x_basis=None) -> np.ndarray:
    """``amplitude * S(x, y)`` on the grid ``ys x xs``, shape (len(ys), len(xs))."""
    ny, nx = lat.coef.shape
    bx = x_basis if x_basis is not None else _basis((xs - lat.x0) / lat.spacing, nx, lat.order)
    by = _basis((ys - lat.y0) / lat.spacing, ny, lat.order)
    # (ny, W): the lattice interpolated along x at every column, then along y per row.
    tx = np.ascontiguousarray((bx @ lat.coef.T).T)
    return lat.amplitude * (by @ tx)


def _lattice_points(lat: _Lattice, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    ny, nx = lat.coef.shape
    ix, wx = _weights((x - lat.x0) / lat.spacing, nx, lat.order)
    iy, wy = _weights((y - lat.y0) / lat.spacing, ny, lat.order)
    out = np.zeros(x.shape)
    for a in range(iy.shape[-1]):
        row = np.zeros(x.shape)
        for b in range(ix.shape[-1]):
            row += wx[..., b] * lat.coef[iy[..., a], ix[..., b]]
        out += wy[..., a] * row
    return lat.amplitude * out


# ----------------------------------------------------------------------------- features


@dataclass(frozen=True)
class Craters:
    """Craters, sorted by diameter (largest first).

    Attributes
    ----------
    x, y : (K,) float64
        Centres.
    diameter : (K,) float64
        Rim-to-rim diameters D.
    depth_ratio : (K,) float64
        Rim crest to floor depth over D.
    rim_fraction : float
        Rim height over the depth.
    """

    x: np.ndarray
    y: np.ndarray
    diameter: np.ndarray
    depth_ratio: np.ndarray
    rim_fraction: float

    def __len__(self) -> int:
        return int(self.x.size)

    @classmethod
    def empty(cls) -> Craters:
        z = np.zeros(0)
        return cls(z, z, z, z, 0.25)


@dataclass(frozen=True)
class Rocks:
    """Rocks as spheres of ``diameter``, partly buried so their tops stand ``height`` tall.

    A sphere (rather than a flatter ellipsoid) because pybullet collides spheres cheaply
    and the cap above the ground already gives the height-to-diameter ratio of ~0.6: the
    centre sits ``height - diameter / 2`` above the ground at the rock's centre.

    Attributes
    ----------
    x, y : (M,) float64
        Centres.
    diameter : (M,) float64
    height : (M,) float64
        Height of the top above the ground at the centre.
    z_center : (M,) float64
        z of the ellipsoid centre (below the ground: the rock is partly buried).
    semi_z : (M,) float64
        Vertical semi-axis (the radius); the top is at ``z_center + semi_z``.
    """

    x: np.ndarray
    y: np.ndarray
    diameter: np.ndarray
    height: np.ndarray
    z_center: np.ndarray
    semi_z: np.ndarray

    def __len__(self) -> int:
        return int(self.x.size)

    @classmethod
    def empty(cls) -> Rocks:
        z = np.zeros(0)
        return cls(z, z, z, z, z, z)

    def subset(self, mask: np.ndarray) -> Rocks:
        return Rocks(
            *(
                getattr(self, f)[mask]
                for f in ("x", "y", "diameter", "height", "z_center", "semi_z")
            )
        )


def crater_profile(r, diameter, depth_ratio, rim_fraction: float = 0.25) -> np.ndarray:
    """Height change of a crater at distance ``r`` from its centre.

    A parabolic bowl from the floor (``rim - depth``) at the centre up to the rim crest
    (``rim_fraction * depth``) at ``r = D / 2``, then an ejecta blanket falling off as
    ``r^-3``, shifted to reach zero at ``r = D``; zero beyond.

    Parameters
    ----------
    r : array_like
        Distances in metres.
    diameter, depth_ratio : float or array_like
        ``D`` and ``depth / D``.
    rim_fraction : float

    Returns
    -------
    ndarray of float64
    """
    r = np.asarray(r, dtype=float)
    R = 0.5 * np.asarray(diameter, dtype=float)
    depth = np.asarray(depth_ratio, dtype=float) * 2.0 * R
    rim = rim_fraction * depth
    floor = rim - depth
    q = r / R
    inner = floor + (rim - floor) * q * q
    with np.errstate(divide="ignore", invalid="ignore"):
        outer = rim * (np.minimum(1.0 / np.maximum(q, 1e-12), 1.0) ** 3 - 0.125) / 0.875
    return np.where(q <= 1.0, inner, np.where(q < 2.0, outer, 0.0))


def _power_law_sizes(rng, n: int, lo: float, hi: float, exponent: float) -> np.ndarray:
    """Sizes with cumulative ``N(>d) ~ d^-exponent`` truncated to ``[lo, hi]`` (inverse CDF)."""
    a = lo**-exponent
    b = hi**-exponent
    u = rng.random(n)
    return (a - u * (a - b)) ** (-1.0 / exponent)


def _jittered_grid(rng, n: int, origin, size, inner: float = 0.6) -> np.ndarray:
    """``n`` points, one in each of the first ``n`` cells of a grid shaped like the area."""
    if n == 0:
        return np.zeros((0, 2))
    w, h = size
    cols = max(1, round(math.sqrt(n * w / h)))
    rows = math.ceil(n / cols)
    k = np.arange(n)
    cx = (k % cols + 0.5) / cols
    cy = (k // cols + 0.5) / rows
    jit = (rng.random((n, 2)) - 0.5) * inner
    x = origin[0] + (cx + jit[:, 0] / cols) * w
    y = origin[1] + (cy + jit[:, 1] / rows) * h
    return np.column_stack([x, y])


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
    landmarks : (L, 2) float64
        What the landmark sensor sees: rock centres of at least the landmark size, or
        beacons in a world without rocks. Row index = landmark id.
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
        return Rocks(xy[:, 0], xy[:, 1], d, height, ground + height - radius, radius)

    def _make_landmarks(self) -> tuple[np.ndarray, str]:
        if len(self.rocks):
            keep = self.rocks.diameter >= self.spec.landmarks.min_rock_diameter_m
            return np.column_stack([self.rocks.x[keep], self.rocks.y[keep]]), "rocks"
        n = self.spec.landmarks.beacons or max(4, round(self.size_m[0] * self.size_m[1] / 400.0))
        rng = world_rng(self.spec.seed, _TAG_BEACONS)
        return _jittered_grid(rng, n, self.origin_xy, self.size_m), "beacons"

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
            for k in range(len(rk)):
                a = 0.5 * rk.diameter[k]
                q2 = ((x - rk.x[k]) ** 2 + (y - rk.y[k]) ** 2) / (a * a)
                inside = q2 < 1.0
                if inside.any():
                    top = rk.z_center[k] + rk.semi_z[k] * np.sqrt(1.0 - q2[inside])
                    z[inside] = np.maximum(z[inside], top)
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
        half = 0.5 * float(rk.diameter.max())
        sy = rk.y[order]
        lo, hi = np.searchsorted(sy, [ys[0] - half, ys[-1] + half])
        for k in order[lo:hi]:
            a = 0.5 * rk.diameter[k]
            ca, cb = np.searchsorted(xs, [rk.x[k] - a, rk.x[k] + a])
            ra, rb = np.searchsorted(ys, [rk.y[k] - a, rk.y[k] + a])
            if ca >= cb or ra >= rb:
                continue
            dx = xs[ca:cb] - rk.x[k]
            dy = ys[ra:rb, None] - rk.y[k]
            q2 = (dx * dx + dy * dy) / (a * a)
            top = rk.z_center[k] + rk.semi_z[k] * np.sqrt(np.maximum(1.0 - q2, 0.0))
            top = np.where(q2 < 1.0, top, -np.inf)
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


# ---------------------------------------------------------------------------------- mars


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mars_fan(X, Y, origin, size, m, rng) -> np.ndarray:
    """The delta fan (apex height 1) with terraces, lobes and ridges on a node grid."""
    w, h = size
    ax = origin[0] + m.apex[0] * w
    ay = origin[1] + m.apex[1] * h
    dx = X - ax
    dy = Y - ay
    rho = np.hypot(dx, dy)
    theta = np.arctan2(dy, dx)
    r0 = m.radius_fraction * math.hypot(w, h)
    phase = rng.uniform(0, 2 * math.pi)
    radius = r0 * (1.0 + m.lobe_amplitude * np.sin(m.lobes * theta + phase))
    e = np.clip(1.0 - rho / radius, 0.0, 1.0)
    if m.terraces > 0:
        s = e * m.terraces
        k = np.floor(s)
        f = s - k
        riser = _smoothstep((f - (1.0 - m.riser_fraction)) / m.riser_fraction)
        stepped = (k + riser) / m.terraces
        # treads keep a fifth of the fan's slope, as layered deposits do
        e = 0.8 * stepped + 0.2 * e
    fan = e.copy()
    centre_dir = math.atan2(origin[1] + 0.5 * h - ay, origin[0] + 0.5 * w - ax)
    for _ in range(m.ridges):
        th = centre_dir + rng.uniform(-0.9, 0.9)
        ph = rng.uniform(0, 2 * math.pi)
        ang = np.angle(np.exp(1j * (theta - th)))
        lateral = rho * ang - m.ridge_meander_m * np.sin(
            2 * math.pi * rho / m.ridge_wavelength_m + ph
        )
        ridge = np.exp(-((lateral / m.ridge_width_m) ** 2))
        ridge *= _smoothstep(rho / 10.0) * (rho < radius) * (np.abs(ang) < math.pi / 2)
        fan += m.ridge_height * ridge
    return fan


# ----------------------------------------------------------------------------------- DEM


def load_dem(
    path: str | os.PathLike,
    *,
    resolution_m: float = 0.1,
    height_scale_m: float = 1.0,
    height_offset_m: float = 0.0,
    xy_scale: float = 1.0,
) -> tuple[np.ndarray, float]:
    """Read a user DEM into a grid of heights in metres.

    Parameters
    ----------
    path : str or os.PathLike
        ``.npy`` (2-D float array, row 0 = south), ``.png`` (8/16-bit greyscale, row 0 =
        north) or ``.stl`` (triangle mesh, binary or ASCII).
    resolution_m : float
        Cell size of the ``.npy`` / ``.png`` grid, or of the grid an ``.stl`` is
        interpolated onto (Clough-Tocher).
    height_scale_m, height_offset_m : float
        Height = value * scale + offset (``.npy``, ``.png``); ``.stl`` z values are multiplied
        by the scale and shifted by the offset.
    xy_scale : float
        Horizontal scale of an ``.stl`` mesh (a rescaled model).

    Returns
    -------
    z : (rows, cols) float64
        Row index grows northwards.
    resolution : float

    Raises
    ------
    DatasetFormatError
        Missing, unreadable or malformed file (the message names it).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.exists():
        raise DatasetFormatError("DEM file not found", path=p)
    if suffix == ".npy":
        try:
            z = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise DatasetFormatError(f"not a readable .npy array ({exc})", path=p) from None
        if z.ndim != 2 or z.dtype.kind not in "fiu" or min(z.shape) < 2:
            raise DatasetFormatError(
                f"expected a 2-D numeric array of at least 2 x 2, got {z.dtype} {z.shape}", path=p
            )
        z = z.astype(np.float64)
        if not np.all(np.isfinite(z)):
            raise DatasetFormatError("contains NaN or infinite heights", path=p)
        return z * height_scale_m + height_offset_m, float(resolution_m)
    if suffix == ".png":
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(p) as img:
                mode = img.mode
                if mode not in ("L", "I;16", "I;16B", "I;16L", "I"):
                    raise DatasetFormatError(
                        f"expected an 8- or 16-bit greyscale PNG, got mode {mode!r}", path=p
                    )
                a = np.asarray(img)
        except (UnidentifiedImageError, OSError) as exc:
            raise DatasetFormatError(f"not a readable PNG ({exc})", path=p) from None
        if a.ndim != 2 or min(a.shape) < 2:
            raise DatasetFormatError(f"expected a 2-D image, got shape {a.shape}", path=p)
        z = a[::-1].astype(np.float64)  # image row 0 is the north edge
        return z * height_scale_m + height_offset_m, float(resolution_m)
    if suffix == ".stl":
        tri = read_stl(p)
        v = tri.reshape(-1, 3) * np.array([xy_scale, xy_scale, height_scale_m])
        v[:, 2] += height_offset_m
        return _stl_to_grid(v, float(resolution_m), p), float(resolution_m)
    raise DatasetFormatError(f"unknown DEM format {suffix!r} (expected .npy, .png or .stl)", path=p)


_STL_VERTEX = re.compile(rb"^\s*vertex\s+(\S+)\s+(\S+)\s+(\S+)\s*$")


def read_stl(path: str | os.PathLike) -> np.ndarray:
    """Triangles of an STL file (binary or ASCII), shape (T, 3, 3) float64.

    Hand-written: the format is 50 bytes a triangle (binary) or ``vertex x y z`` lines
    (ASCII); the one library here that reads it (Open3D) belongs to the mapping package.

    Raises
    ------
    DatasetFormatError
        A truncated binary file, a malformed ASCII line (with its line number), or no
        triangles.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise DatasetFormatError(f"cannot read ({exc.strerror or exc})", path=p) from None
    if len(data) >= 84:
        n = int(np.frombuffer(data[80:84], dtype="<u4")[0])
        if len(data) == 84 + 50 * n and n > 0:
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            tris = np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].astype(np.float64)
            if not np.all(np.isfinite(tris)):
                raise DatasetFormatError("non-finite vertex coordinates", path=p)
            return tris
    if not data.lstrip().lower().startswith(b"solid"):
        raise DatasetFormatError("neither a binary STL (size mismatch) nor an ASCII STL", path=p)
    verts = []
    for lineno, line in enumerate(data.splitlines(), start=1):
        s = line.strip().lower()
        if not s.startswith(b"vertex"):
            continue
        mt = _STL_VERTEX.match(line.strip())
        try:
            if mt is None:
                raise ValueError
            verts.append([float(mt.group(i)) for i in (1, 2, 3)])
        except ValueError:
            raise DatasetFormatError(
                f"malformed vertex line {line.strip()[:60]!r}", path=p, line=lineno
            ) from None
    if not verts or len(verts) % 3:
        raise DatasetFormatError(
            f"expected triangles (3 vertices each), got {len(verts)} vertices", path=p
        )
    tris = np.asarray(verts, dtype=np.float64).reshape(-1, 3, 3)
    if not np.all(np.isfinite(tris)):
        raise DatasetFormatError("non-finite vertex coordinates", path=p)
    return tris


def _stl_to_grid(vertices: np.ndarray, res: float, path: Path) -> np.ndarray:
    """Clough-Tocher interpolation of mesh vertices onto cell centres over the mesh's extent."""
    from scipy.interpolate import CloughTocher2DInterpolator, NearestNDInterpolator

    v = np.unique(vertices, axis=0)
    xy, z = v[:, :2], v[:, 2]
    # a vertical wall gives one xy with two heights: keep the highest surface
    order = np.lexsort((-z, xy[:, 1], xy[:, 0]))
    xy, z = xy[order], z[order]
    first = np.ones(len(xy), bool)
    first[1:] = np.any(np.diff(xy, axis=0) != 0, axis=1)
    xy, z = xy[first], z[first]
    if len(xy) < 3:
        raise DatasetFormatError("fewer than 3 distinct vertices", path=path)
    lo = xy.min(axis=0)
    hi = xy.max(axis=0)
    cols = max(2, math.floor((hi[0] - lo[0]) / res))
    rows = max(2, math.floor((hi[1] - lo[1]) / res))
    gx = lo[0] + (np.arange(cols) + 0.5) * res
    gy = lo[1] + (np.arange(rows) + 0.5) * res
    X, Y = np.meshgrid(gx, gy)
    try:
        ct = CloughTocher2DInterpolator(xy, z)
    except Exception as exc:  # qhull errors for degenerate (collinear) meshes
        raise DatasetFormatError(
            f"cannot triangulate the mesh's vertices ({exc})", path=path
        ) from None
    out = ct(X, Y)
    holes = ~np.isfinite(out)
    if holes.any():  # outside the convex hull: nearest vertex height
        out[holes] = NearestNDInterpolator(xy, z)(X[holes], Y[holes])
    return out
