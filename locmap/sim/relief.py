"""The pieces a world's height function is made of, all deterministic from the world seed.

- :func:`world_rng`: one independent random stream per component of a world (fractal
  octaves, craters, rocks, anchors, beacons, shadowing, the mars delta);
- lattices of coefficients evaluated with cubic B-spline (or bilinear) bases, as sparse
  basis matrices over a grid (``B_y C B_x^T``) or pointwise;
- :class:`Craters` and :class:`Rocks` with their power-law sizes and :func:`crater_profile`;
- the martian delta fan (terraces, lobes, ridges) sampled on a lattice.

:class:`~locmap.sim.terrain.Terrain` puts them together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Craters", "Rocks", "crater_profile", "world_rng"]

# Sub-stream tags of the world seed (np.random.SeedSequence entropy words).
_TAG_FRACTAL = 1
_TAG_CRATERS = 2
_TAG_ROCKS = 3
_TAG_ANCHORS = 4
_TAG_BEACONS = 5
_TAG_SHADOWING = 6
_TAG_MARS = 7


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
        """No craters."""
        z = np.zeros(0)
        return cls(z, z, z, z, 0.25)


@dataclass(frozen=True)
class Rocks:
    """Rocks: partly buried spheres (v0) or boulders with flat faces (v1).

    A **sphere** of ``diameter`` (cheap for pybullet; the cap above the ground gives the
    height-to-diameter ratio of ~0.6): its centre sits ``height - diameter / 2`` above the
    ground at the rock's centre. A **boulder** is a superellipsoid standing on the ground:
    footprint semi-axes ``semi_x`` / ``semi_y`` (rotated by ``angle``), profile
    ``z = height * (1 - r**p) ** (1 / p)`` with ``r = (|u / a|**p + |v / b|**p) ** (1 / p)``
    and ``p = exponent``: a flat top and steep faces for ``p > 2`` (2 would be an ellipsoid).

    Attributes
    ----------
    x, y : (M,) float64
        Centres.
    diameter : (M,) float64
        Footprint diameter (a boulder's ``2 sqrt(semi_x semi_y)``).
    height : (M,) float64
        Height of the top above the ground at the centre.
    z_center : (M,) float64
        Sphere: z of its centre (below the ground); boulder: the ground at its centre.
    semi_z : (M,) float64
        Vertical semi-axis; the top is at ``z_center + semi_z``.
    semi_x, semi_y, angle : (M,) float64 or None
        Boulders only: footprint semi-axes (m) and the rotation of ``semi_x`` from the
        x axis (rad). None for spheres.
    exponent : float
        Boulders: the superellipsoid exponent ``p``.
    """

    x: np.ndarray
    y: np.ndarray
    diameter: np.ndarray
    height: np.ndarray
    z_center: np.ndarray
    semi_z: np.ndarray
    semi_x: np.ndarray | None = None
    semi_y: np.ndarray | None = None
    angle: np.ndarray | None = None
    exponent: float = 2.0

    def __len__(self) -> int:
        return int(self.x.size)

    @property
    def boulders(self) -> bool:
        """Whether the rocks are boulders (else spheres)."""
        return self.semi_x is not None

    @property
    def reach(self) -> np.ndarray:
        """(M,) radius of the circle around each centre that holds the rock's footprint."""
        if self.boulders:
            return np.maximum(self.semi_x, self.semi_y)
        return 0.5 * self.diameter

    @property
    def sphere_z_center(self) -> np.ndarray:
        """(M,) centre z of the sphere of ``diameter`` that a whole world's body uses."""
        if self.boulders:
            return self.z_center + self.height - 0.5 * self.diameter
        return self.z_center

    def top(self, k: int, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """Rock ``k``'s top surface at offsets ``dx``, ``dy`` from its centre; -inf outside."""
        if not self.boulders:
            a = 0.5 * self.diameter[k]
            q2 = (dx * dx + dy * dy) / (a * a)
            top = self.z_center[k] + self.semi_z[k] * np.sqrt(np.maximum(1.0 - q2, 0.0))
            return np.where(q2 < 1.0, top, -np.inf)
        c, s = np.cos(self.angle[k]), np.sin(self.angle[k])
        p = self.exponent
        rp = np.abs((c * dx + s * dy) / self.semi_x[k]) ** p
        rp = rp + np.abs((-s * dx + c * dy) / self.semi_y[k]) ** p
        top = self.z_center[k] + self.semi_z[k] * np.maximum(1.0 - rp, 0.0) ** (1.0 / p)
        return np.where(rp < 1.0, top, -np.inf)

    @classmethod
    def empty(cls) -> Rocks:
        """No rocks."""
        z = np.zeros(0)
        return cls(z, z, z, z, z, z)

    def subset(self, mask: np.ndarray) -> Rocks:
        """The rocks where ``mask`` (M,) bool is True."""
        fields = ("x", "y", "diameter", "height", "z_center", "semi_z")
        extra = {}
        if self.boulders:
            extra = {f: getattr(self, f)[mask] for f in ("semi_x", "semi_y", "angle")}
        return Rocks(*(getattr(self, f)[mask] for f in fields), **extra, exponent=self.exponent)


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
