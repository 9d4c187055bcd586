"""The grid backend: scatter point heights straight into height-map cells.

Per cell it keeps the number of points, the lowest and highest point (``np.minimum.at`` /
``np.maximum.at``) and a variance-weighted height with its variance.

Height variance (after elevation_mapping, Fankhauser et al. 2014)
------------------------------------------------------------------
A point measured from a pose that is off by a small translation ``dt`` and rotation ``dw``
(a world-frame rotation vector about the base) lands at ``p + dt + dw x r``, with ``r`` the
lever arm from the base to the point. What the map gets wrong is the height *at a fixed
place*: with the local terrain gradient ``g = (dz/dx, dz/dy)`` the error is
``e = m . (dt + dw x r)`` with ``m = (-g_x, -g_y, 1)``, i.e.
``e = a . (dt, dw)`` with ``a = (m, r x m)``. A yaw error therefore changes nothing on flat
ground and a lot on a slope far from the rover, and a position error only matters on slopes.
The pose part of a point's variance is ``a Sigma a^T`` (``Sigma`` the 6x6 pose covariance),
the sensor part ``((m . ray) sigma_depth(d))^2`` for a depth error along the viewing ray.

Within one cell the pose errors of its points are not independent (they share the pose),
so the cell does not let them average out: the sensor part shrinks with the number of
points, the pose part is carried as fully correlated. With weights
``w_i = 1 / (s_i^2 + p_i^2 + floor)`` (``s`` sensor, ``p`` pose standard deviation)::

    height   = sum(w z) / sum(w)
    variance = sum(w^2 s^2) / sum(w)^2 + (sum(w p) / sum(w))^2

All four sums are plain scatter-adds, so frames can be integrated in any order or in chunks
with the same result. Treating the pose part as fully correlated across frames is
conservative (a revisit after a loop closure has a nearly independent error): the map
errs on the side of saying it is unsure.
"""

from __future__ import annotations

import math

import numpy as np

from locmap.errors import InputError

__all__ = [
    "R200_DEPTH_SIGMA",
    "GridAccumulator",
    "check_bounds",
    "grid_shape",
    "point_height_variances",
    "pose_cov_to_world",
    "pose_height_sigma",
    "sensor_height_variance",
]

#: Depth noise of an R200-class camera, ``sigma(d) = a + b (d - c)^2`` metres, as (a, b, c).
R200_DEPTH_SIGMA = (0.00242, 0.00663, 0.772)

_HEIGHT_MODES = ("weighted", "max", "min")


def check_bounds(bounds) -> tuple[float, float, float, float]:
    """``(x_min, x_max, y_min, y_max)`` as floats, finite with min < max, or InputError."""
    try:
        b = tuple(float(v) for v in bounds)
    except (TypeError, ValueError):
        raise InputError(f"bounds: expected (x_min, x_max, y_min, y_max), got {bounds!r}") from None
    if len(b) != 4 or not all(math.isfinite(v) for v in b) or b[0] >= b[1] or b[2] >= b[3]:
        raise InputError(
            f"bounds: expected finite (x_min, x_max, y_min, y_max) with min < max, got {bounds!r}"
        )
    return b  # type: ignore[return-value]


def grid_shape(bounds, resolution: float) -> tuple[int, int]:
    """(rows, cols) of the grid that covers ``bounds`` from its lower-left corner."""
    x0, x1, y0, y1 = check_bounds(bounds)
    res = float(resolution)
    if not (math.isfinite(res) and res > 0):
        raise InputError(f"resolution: must be finite and > 0, got {resolution!r}")
    # a bound that is a whole number of cells away must not gain a sliver cell from rounding
    cols = max(1, math.ceil((x1 - x0) / res - 1e-9))
    rows = max(1, math.ceil((y1 - y0) / res - 1e-9))
    return rows, cols


# ----------------------------------------------------------------------------- variance model


def pose_cov_to_world(pose_cov, T_world_base) -> np.ndarray:
    """A pose covariance as the 6x6 covariance of ``(dt, dw)`` in the world frame.

    Parameters
    ----------
    pose_cov : (3, 3) or (6, 6) array_like
        (3, 3): ``x, y, yaw`` (what a planar localizer gives; z, roll and pitch exact).
        (6, 6): ``x, y, z, roll, pitch, yaw``.
    T_world_base : (4, 4) array_like
        The pose the covariance belongs to (its attitude turns roll and pitch errors, which
        are about the body axes, into world-frame rotations).

    Returns
    -------
    (6, 6) float64
        Covariance of the world translation error and the world rotation vector.
    """
    P = np.asarray(pose_cov, dtype=np.float64)
    if P.shape == (3, 3):
        full = np.zeros((6, 6))
        idx = [0, 1, 5]
        full[np.ix_(idx, idx)] = P
        P = full
    if P.shape != (6, 6) or not np.all(np.isfinite(P)):
        raise InputError(f"pose_cov: expected a finite (3, 3) or (6, 6) matrix, got {P.shape}")
    T = np.asarray(T_world_base, dtype=np.float64)
    R = T[:3, :3]
    yaw = math.atan2(R[1, 0], R[0, 0])
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    # R = Rz(yaw) Ry(pitch) Rx(roll): d roll turns about Rz Ry e_x, d pitch about Rz e_y,
    # d yaw about e_z (all in the world frame)
    J = np.eye(6)
    J[3:, 3] = (cy * cp, sy * cp, -sp)
    J[3:, 4] = (-sy, cy, 0.0)
    J[3:, 5] = (0.0, 0.0, 1.0)
    out = J @ P @ J.T
    return 0.5 * (out + out.T)


def pose_height_sigma(
    points: np.ndarray, pivot, cov_world: np.ndarray, slopes: np.ndarray | None = None
) -> np.ndarray:
    """Standard deviation ``(N,)`` of each point's height error caused by the pose error.

    Parameters
    ----------
    points : (N, 3) float64
        World points.
    pivot : (3,) array_like
        Where the rotation error acts (the base position).
    cov_world : (6, 6) float64
        From :func:`pose_cov_to_world`.
    slopes : (N, 2) float64, optional
        Terrain gradient at each point; None = flat.
    """
    px, py, pz = (float(v) for v in np.asarray(pivot, dtype=np.float64))
    rx, ry, rz = points[:, 0] - px, points[:, 1] - py, points[:, 2] - pz
    # a = (m, r x m) with m = (-g_x, -g_y, 1); kept as columns (or scalars) so that the
    # quadratic form skips the zero entries of the covariance and needs no BLAS call
    # (OpenBLAS threads on an (N, 6) x (6, 6) product cost more than they save)
    if slopes is None:
        a: list = [0.0, 0.0, 1.0, ry, -rx, 0.0]
    else:
        mx, my = -slopes[:, 0], -slopes[:, 1]
        a = [mx, my, 1.0, ry - rz * my, rz * mx - rx, rx * my - ry * mx]
    C = np.asarray(cov_world, dtype=np.float64)
    var = np.zeros(len(points))
    for i in range(6):
        for j in range(i, 6):
            c = C[i, j] if i == j else C[i, j] + C[j, i]
            if (
                c == 0.0
                or (np.isscalar(a[i]) and a[i] == 0.0)
                or (np.isscalar(a[j]) and a[j] == 0.0)
            ):
                continue
            var += c * (a[i] * a[j])
    return np.sqrt(np.maximum(var, 0.0))


def sensor_height_variance(
    depth_m: np.ndarray,
    dirs: np.ndarray,
    depth_sigma: tuple[float, float, float] | None = R200_DEPTH_SIGMA,
    slopes: np.ndarray | None = None,
) -> np.ndarray | None:
    """Variance ``(N,)`` of each point's height from the depth noise, or None when noiseless.

    A depth error ``dd`` moves the point by ``ray * dd`` (unit-depth ray); its effect on the
    height at a fixed place is ``(m . ray) dd`` with ``m = (-g_x, -g_y, 1)``.
    """
    if depth_sigma is None:
        return None
    a, b, c = depth_sigma
    sigma = a + b * (depth_m - c) ** 2
    lever = dirs[:, 2].copy()
    if slopes is not None:
        lever -= slopes[:, 0] * dirs[:, 0] + slopes[:, 1] * dirs[:, 1]
    return (lever * sigma) ** 2


#: Signs that turn ``a = (m, r x m)`` with ``m = (-g_x, -g_y, 1)`` into the sign-free
#: ``(g_x, g_y, 1, r_y + r_z g_y, r_x + r_z g_x, r_y g_x - r_x g_y)``; the covariance takes
#: them instead (``D C D``), so no per-point negation is needed.
_A_SIGNS = np.array([-1.0, -1.0, 1.0, 1.0, -1.0, 1.0])


def point_height_variances(
    points: np.ndarray,
    pivot,
    cov_world: np.ndarray | None,
    slopes: np.ndarray | None = None,
    *,
    depth_m: np.ndarray | None = None,
    dirs: np.ndarray | None = None,
    depth_sigma: tuple[float, float, float] | None = R200_DEPTH_SIGMA,
    dtype=np.float32,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Both parts of the height-variance model in one pass (a frame's hot path).

    The same quantities as :func:`sensor_height_variance` and :func:`pose_height_sigma`
    (which stay as the plain references), computed with in-place operations on contiguous
    ``dtype`` buffers: the pose part as ``sum_i a_i (C_ii a_i + 2 sum_{j>i} C_ij a_j)``
    over the non-zero entries of the covariance, the constant ``a_z = 1`` folded into the
    coefficients. float32 (the default) keeps relative errors near 1e-7 of the sum of
    the absolute terms, far below what the variance model itself can claim; the map's
    heights are accumulated in float64 either way.

    Parameters
    ----------
    points : (N, 3) float64
        World points.
    pivot : (3,) array_like
        Where the rotation error acts (the base position).
    cov_world : (6, 6) float64 or None
        From :func:`pose_cov_to_world`; None = no pose part.
    slopes : (N, 2) float64, optional
        Terrain gradient per point; None = flat.
    depth_m : (N,) float64, optional
        Depth along the optical axis (needed for the sensor part).
    dirs : (N, 3) float64, optional
        World unit-depth rays (needed for the sensor part).
    depth_sigma : (a, b, c) or None
        Depth noise model; None = no sensor part.
    dtype : numpy dtype
        Working precision (float32 or float64).

    Returns
    -------
    var_sensor : (N,) dtype or None
    sigma_pose : (N,) dtype or None
    """
    n = len(points)
    dtype = np.dtype(dtype)
    gx = gy = None
    if slopes is not None:
        gx = np.asarray(slopes[:, 0], dtype=dtype)
        gy = np.asarray(slopes[:, 1], dtype=dtype)

    var_s = None
    if depth_sigma is not None and depth_m is not None and dirs is not None:
        sa, sb, sc = (float(v) for v in depth_sigma)
        sig = np.empty(n, dtype)
        np.subtract(depth_m, sc, out=sig, casting="same_kind")
        sig *= sig
        sig *= sb
        sig += sa
        lever = np.asarray(dirs[:, 2], dtype=dtype).copy()
        if gx is not None:
            tmp = np.empty(n, dtype)
            np.multiply(gx, dirs[:, 0], out=tmp, casting="same_kind")
            lever -= tmp
            np.multiply(gy, dirs[:, 1], out=tmp, casting="same_kind")
            lever -= tmp
        lever *= sig
        lever *= lever
        var_s = lever

    sig_p = None
    if cov_world is not None:
        # Python floats: a numpy float64 scalar would promote every float32 pass to float64
        # with a cast (NEP 50)
        Cw = np.asarray(cov_world, dtype=np.float64)
        C = (0.5 * (Cw + Cw.T) * np.outer(_A_SIGNS, _A_SIGNS)).tolist()  # a C a^T: symmetric
        px, py, pz = (float(v) for v in np.asarray(pivot, dtype=np.float64))
        # differences in float64 (world coordinates are large), stored in ``dtype``
        rx, ry = np.empty(n, dtype), np.empty(n, dtype)
        np.subtract(points[:, 0], px, out=rx, casting="same_kind")
        np.subtract(points[:, 1], py, out=ry, casting="same_kind")
        nonzero = [any(c != 0.0 for c in C[i]) for i in range(6)]
        a: list = [None, None, None, ry, rx, None]  # index 2 is the constant 1
        if gx is not None:
            # only the components the covariance reaches (a planar x, y, yaw covariance
            # needs neither a_3 nor a_4)
            a[0], a[1] = gx, gy
            if nonzero[3] or nonzero[4]:
                rz = np.empty(n, dtype)
                np.subtract(points[:, 2], pz, out=rz, casting="same_kind")
                if nonzero[3]:
                    a[3] = np.multiply(rz, gy)
                    a[3] += ry
                if nonzero[4]:
                    a[4] = np.multiply(rz, gx)
                    a[4] += rx
            if nonzero[5]:
                a5 = np.multiply(ry, gx)
                a5 -= np.multiply(rx, gy, out=np.empty(n, dtype))
                a[5] = a5
        active = [i for i in range(6) if a[i] is not None and nonzero[i]]
        var = np.empty(n, dtype)
        var.fill(C[2][2])
        t = np.empty(n, dtype)
        tmp = np.empty(n, dtype)
        for k, i in enumerate(active):
            # t = C_ii a_i + 2 C_i2 + 2 sum_{j > i} C_ij a_j ; var += a_i t
            Ci = C[i]
            np.multiply(a[i], Ci[i], out=t)
            if Ci[2] != 0.0:
                t += 2.0 * Ci[2]
            for j in active[k + 1 :]:
                if Ci[j] != 0.0:
                    np.multiply(a[j], 2.0 * Ci[j], out=tmp)
                    t += tmp
            t *= a[i]
            var += t
        np.maximum(var, 0.0, out=var)
        sig_p = np.sqrt(var, out=var)
    return var_s, sig_p


# ----------------------------------------------------------------------------- accumulator


class GridAccumulator:
    """Per-cell sums of point heights over a fixed grid (the grid backend's state).

    Parameters
    ----------
    bounds : (x_min, x_max, y_min, y_max)
        World area covered; the grid starts at the lower-left corner.
    resolution : float
        Cell size in metres.
    z_range : (float, float)
        Points with heights outside are counted as out of bounds.
    min_variance : float
        Floor added to each point's variance (m^2); keeps weights finite for noiseless input.

    Notes
    -----
    Each call to :meth:`add` works on the smallest window of cells its points touch (a
    frame covers a few square metres), so its cost does not grow with the map's size.
    """

    def __init__(
        self,
        bounds,
        resolution: float,
        *,
        z_range: tuple[float, float] = (-1e3, 1e3),
        min_variance: float = 1e-6,
    ) -> None:
        self.bounds = check_bounds(bounds)
        self.resolution = float(resolution)
        self.rows, self.cols = grid_shape(self.bounds, self.resolution)
        self.z_range = (float(z_range[0]), float(z_range[1]))
        if not self.z_range[0] < self.z_range[1]:
            raise InputError(f"z_range: need min < max, got {z_range!r}")
        if not (min_variance > 0 and math.isfinite(min_variance)):
            raise InputError(f"min_variance: must be finite and > 0, got {min_variance!r}")
        self.min_variance = float(min_variance)
        shape = (self.rows, self.cols)
        self._w = np.zeros(shape)  # sum w
        self._wz = np.zeros(shape)  # sum w z
        self._ws = np.zeros(shape)  # sum w^2 s^2
        self._wp = np.zeros(shape)  # sum w p
        self._count = np.zeros(shape, np.int64)
        self._zmin = np.full(shape, np.inf)
        self._zmax = np.full(shape, -np.inf)
        self.points_in = 0
        self.points_out = 0
        self.points_invalid = 0

    @property
    def origin_xy(self) -> tuple[float, float]:
        """World ``x, y`` of the lower-left corner of cell (0, 0), in metres."""
        return (self.bounds[0], self.bounds[2])

    def _cell_coords(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fractional columns, rows and the inside mask of world points ``(N, 3)``.

        Non-finite points and points outside the bounds or ``z_range`` are outside (NaN
        compares False), and the float comparisons come before any integer cast, so that a
        point at 1e300 is counted, not wrapped.
        """
        u = (points[:, 0] - self.bounds[0]) * (1.0 / self.resolution)
        v = (points[:, 1] - self.bounds[2]) * (1.0 / self.resolution)
        z = points[:, 2]
        inside = (
            (u >= 0)
            & (u < self.cols)
            & (v >= 0)
            & (v < self.rows)
            & (z >= self.z_range[0])
            & (z <= self.z_range[1])
        )
        return u, v, inside

    def add(
        self,
        points,
        var_sensor: np.ndarray | None = None,
        sigma_pose: np.ndarray | None = None,
    ) -> tuple[int, int]:
        """Scatter points into the grid.

        Parameters
        ----------
        points : (N, 3) array_like
            World points.
        var_sensor : (N,) float64, optional
            Height variance of each point from the sensor (independent between points).
        sigma_pose : (N,) float64, optional
            Height standard deviation of each point from the pose (correlated).

        Returns
        -------
        n_in, n_out : int
            Points integrated and points outside the bounds (non-finite points are counted
            in :attr:`points_invalid`, in neither).
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"points: expected shape (N, 3), got {pts.shape}")
        n = len(pts)
        for name, arr in (("var_sensor", var_sensor), ("sigma_pose", sigma_pose)):
            if arr is not None and np.shape(arr) != (n,):
                raise InputError(f"{name}: expected shape ({n},), got {np.shape(arr)}")
        if n == 0:
            return 0, 0
        with np.errstate(invalid="ignore", over="ignore"):
            u, v, inside = self._cell_coords(pts)
        n_in = int(np.count_nonzero(inside))
        n_invalid = 0
        if n_in < n:
            n_invalid = int(n - np.count_nonzero(np.isfinite(pts).all(axis=1)))
        n_out = n - n_in - n_invalid
        self.points_invalid += n_invalid
        self.points_out += n_out
        self.points_in += n_in
        if n_in == 0:
            return 0, n_out
        z = pts[:, 2]
        if n_in < n:
            u, v, z = u[inside], v[inside], z[inside]
            var_sensor = None if var_sensor is None else np.asarray(var_sensor)[inside]
            sigma_pose = None if sigma_pose is None else np.asarray(sigma_pose)[inside]
        # u, v >= 0 here, so truncation is floor
        self._scatter(v.astype(np.intp), u.astype(np.intp), z, var_sensor, sigma_pose)
        return n_in, n_out

    def _scatter(self, rows, cols, z, var_sensor, sigma_pose) -> None:
        r0, r1 = int(rows.min()), int(rows.max()) + 1
        c0, c1 = int(cols.min()), int(cols.max()) + 1
        wr, wc = r1 - r0, c1 - c0
        if wr * wc <= max(4 * len(z), 1 << 16):
            # a compact window (a frame covers a few square metres): dense bincounts over
            # it, added into the map's slice
            idx = (rows - r0) * wc + (cols - c0)
            size = wr * wc
            where: tuple = (slice(r0, r1), slice(c0, c1))
            shape: tuple = (wr, wc)
        else:
            # scattered points (far apart): work on the touched cells only
            uniq, idx = np.unique(rows * self.cols + cols, return_inverse=True)
            size = len(uniq)
            where = np.unravel_index(uniq, (self.rows, self.cols))
            shape = (size,)

        def add_to(target, values=None):
            target[where] += np.bincount(idx, weights=values, minlength=size).reshape(shape)

        cnt = np.bincount(idx, minlength=size).reshape(shape)
        self._count[where] += cnt
        lo = np.full(size, np.inf)
        hi = np.full(size, -np.inf)
        np.minimum.at(lo, idx, z)
        np.maximum.at(hi, idx, z)
        self._zmin[where] = np.minimum(self._zmin[where], lo.reshape(shape))
        self._zmax[where] = np.maximum(self._zmax[where], hi.reshape(shape))

        n = len(z)
        if var_sensor is None and sigma_pose is None:
            # every point weighs 1 / floor: the sums are the plain ones, scaled
            w0 = 1.0 / self.min_variance
            zsum = np.bincount(idx, weights=z, minlength=size).reshape(shape)
            self._w[where] += cnt * w0
            self._wz[where] += zsum * w0
            self._ws[where] += cnt * (w0 * w0 * self.min_variance)
            return
        # float64 from the first pass on (the variance model may hand float32): bincount
        # would convert each float32 weight array anyway; buffers are reused in place
        s2 = np.empty(n)
        if var_sensor is None:
            s2.fill(self.min_variance)
        else:
            np.add(var_sensor, self.min_variance, out=s2)
        w = np.empty(n)
        if sigma_pose is None:
            np.copyto(w, s2)
        else:
            np.multiply(sigma_pose, sigma_pose, out=w, dtype=np.float64)
            w += s2
        np.divide(1.0, w, out=w)
        buf = np.empty(n)
        add_to(self._w, w)
        add_to(self._wz, np.multiply(w, z, out=buf))
        s2 *= w
        s2 *= w
        add_to(self._ws, s2)
        if sigma_pose is not None:
            add_to(self._wp, np.multiply(w, sigma_pose, out=buf, dtype=np.float64))

    def layers(self, height: str = "weighted") -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The height grid and the layers ``variance``, ``count``, ``min_z``, ``max_z``.

        Parameters
        ----------
        height : {"weighted", "max", "min"}
            What ``z`` holds: the variance-weighted height, or the highest / lowest point.

        Returns
        -------
        z : (rows, cols) float32
        layers : dict of (rows, cols) arrays
        """
        if height not in _HEIGHT_MODES:
            raise InputError(f"height: expected one of {_HEIGHT_MODES}, got {height!r}")
        known = self._count > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            weighted = np.where(known, self._wz / self._w, np.nan)
            var = np.where(known, self._ws / self._w**2 + (self._wp / self._w) ** 2, np.nan).astype(
                np.float32
            )
        zmin = np.where(known, self._zmin, np.nan).astype(np.float32)
        zmax = np.where(known, self._zmax, np.nan).astype(np.float32)
        z = {"weighted": weighted.astype(np.float32), "max": zmax, "min": zmin}[height]
        count = np.minimum(self._count, np.iinfo(np.int32).max).astype(np.int32)
        return z, {"variance": var, "count": count, "min_z": zmin, "max_z": zmax}
