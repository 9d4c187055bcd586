"""Terrain-relative height: each depth frame's ground registered to the map built so far.

A localizer that cannot observe height (dead reckoning, RSSI) gives mapping a planar pose.
:func:`~mapping.poses.lift_trajectory` adds the IMU's roll and pitch and a height integrated
from odometry along that attitude, which drifts for structural reasons (the chassis attitude
is not the slope of the path over bumps and in turns: 0.45 m RMS on the demo's coverage
run). :class:`TerrainHeight` corrects that height frame by frame, in the order the frames
were taken:

1. a sparse sample of the frame's pixels (every ``pixel_stride``-th along both axes) is
   back-projected with the current height (the prior's plus the correction so far);
2. of those points, the ones within ``radius_m`` of the base (horizontally) that fall on a
   cell the earlier frames already measured are compared with that cell's mean height;
3. with at least ``min_points`` of them, the frame's height is shifted by minus their
   height difference: the median of the differences (``fit="offset"``, a 1-D
   registration that ignores the few points on occlusion edges or on a rock seen from a
   new side), or the value at the base of a plane fitted to them (``fit="plane"``, a
   linearised ICP in z, roll and pitch: the frame and the reference are each tilted by
   the IMU's roll and pitch noise, which the median would carry to the base over a lever
   arm of 1.5-3 m; the tilt is ridge-regularised to that noise and only the offset is
   kept); with fewer, the correction is kept, i.e. the prior's height increment since the
   last frame is used as it is;
4. the shifted sample joins the reference grid (the map built so far).

The correction carries forward from frame to frame, so the prior only supplies the height
*increments* between frames that cannot be registered, and overlapping passes agree. The
height variance grows by the registration's variance (from the spread of the differences)
at each registered frame and by the prior's increment otherwise.

**Weighted registration** (``z_std_per_m``): a frame whose position is off against the
frames that mapped its reference (another pass, at another position error; or a fix that
jumped since the frame before) meets ground that is not the same, and takes the slope
between the two for a height change; in full, those errors add up frame after frame. So a
registration is weighed against the prior's height increment since the frame before, as a
1-D Kalman update of that increment: the prior's variance ``q = (z_std_per_m * d)^2`` for
``d`` metres driven, the registration's ``R = var_offset + |grad h|^2 * jump^2`` with
``grad h`` the slope of the frame's ground near the base (a plane fitted to its points) and
``jump`` the frame's horizontal displacement against the odometry's since the frame before
(:func:`frame_jumps`), and the correction moves by ``q / (q + R)`` of the offset. At
:class:`~mapping.build.MapConfig`'s default (0.002) that is a twentieth to a tenth of a
frame's offset: the height follows the prior over a few metres and the registrations over tens (a
complementary filter). RSSI fixes move by only centimetres between frames a metre apart,
so their weights come from ``q`` against the registration's own variance, not from the
jump. ``z_std_per_m=None`` (or ``inf``): every registration in full (the behaviour before
the option).
:func:`apply_height_corrections` writes the corrections (interpolated between frames) back
into the trajectory.

**Anchor** (``anchor_m``, off by default): before each frame the correction shrinks by
``exp(-d / anchor_m)`` for ``d`` metres driven, so the height is the prior's over distances
long against ``anchor_m`` and the registrations' over short ones. The prior's (the lift's)
error stays near its size (0.2-0.45 m RMS on the coverage runs), while the registrations'
correction, a chain, can wander by metres on sparse coverage; the anchor trades the strips'
agreement between passes for the absolute height (docs/experiments.md, "Anchored terrain
height").

What it cannot do: without the anchor nothing holds the height but the start and revisited
ground, so the height is still a chain, of registrations instead of odometry increments. On
the demo's lunar-small-v0 coverage run (truth x, y, yaw with the IMU's attitude) the lifted
height is 0.445 m RMS off, the terrain-relative one 0.07 m: what is left comes from the ~8 %
of frames that see no mapped ground (over a crest: they keep the lift's increment, which is
worst exactly there) and from a bias of about +1 mm per registered frame (the simulated
frames' far rows lie ~1 mm higher than their near rows against the truth, even on the
smoothest terrain: a pitch-like error that frame-to-frame registration cannot see). With a
drifting x, y (dead reckoning) the registered height is that of the terrain under the
*estimated* position, which is what makes the map consistent, not the true height.
"""

from __future__ import annotations

import math

import numpy as np

from locmap.errors import InputError
from locmap.trajectory import Trajectory
from mapping.cloud import frame_points
from mapping.grid import check_bounds, grid_shape
from mapping.poses import nearest_steps

__all__ = ["TerrainHeight", "apply_height_corrections", "frame_jumps"]

#: Median absolute deviation to the standard deviation of a normal distribution.
_MAD_TO_STD = 1.4826
#: Variance of the median of n normal samples: (pi / 2) sigma^2 / n.
_MEDIAN_VAR_FACTOR = math.pi / 2.0


class TerrainHeight:
    """Registers each depth frame's ground near the rover, in z, to the frames before it.

    Parameters
    ----------
    bounds : (x_min, x_max, y_min, y_max)
        Area of the reference grid (the map's).
    resolution : float
        Its cell size, metres (the map's).
    radius_m : float
        Only points within this horizontal distance of the base take part (the ground near
        the rover; far points carry the IMU's roll and pitch noise times a long lever).
    min_points : int
        Fewest such points on known cells for a frame to be registered.
    pixel_stride : int
        Pixels sampled for the registration (every n-th along both image axes).
    min_depth, max_depth : float
        Depth range used, metres.
    fit : {"offset", "plane"}
        The median of the height differences, or the base value of a plane fitted to them.
    tilt_std_rad : float
        Prior standard deviation of the tilt between a frame and the reference (the IMU's
        roll and pitch noise of both): the plane fit's regularisation, and the lever-arm
        term of the variance.
    z_std_per_m : float or None
        The prior height's error per metre driven between frames: each registration is
        weighed against it (see the module's docstring; needs ``distance_m`` in
        :meth:`register`). None or ``inf``: every registration in full.
    anchor_m : float
        Metres driven over which the correction decays back to the prior (see the module's
        docstring; needs ``distance_m`` in :meth:`register`). ``inf``: no anchor.

    Attributes
    ----------
    correction_m : float
        Height added to the prior at the last frame (what the next frame starts from).
    frame_t : list of float
        Time of each frame seen so far (as given to :meth:`register`).
    frame_correction_m, frame_var_m2 : list of float
        Each frame's correction and its height variance (NaN without a prior variance).
    frame_points_used : list of int
        Points each frame was registered with (0: not registered).
    frame_weight : list of float
        The share of each frame's offset that was applied (1 without ``z_std_per_m``; 0: not
        registered).
    """

    def __init__(
        self,
        bounds,
        resolution: float,
        *,
        radius_m: float = 4.0,
        min_points: int = 100,
        pixel_stride: int = 4,
        min_depth: float = 0.0,
        max_depth: float = math.inf,
        fit: str = "offset",
        tilt_std_rad: float = 0.003,
        z_std_per_m: float | None = None,
        anchor_m: float = math.inf,
    ) -> None:
        self.bounds = check_bounds(bounds)
        self.resolution = float(resolution)
        self.rows, self.cols = grid_shape(self.bounds, self.resolution)
        if not (radius_m > 0 and math.isfinite(radius_m)):
            raise InputError(f"radius_m: must be finite and > 0, got {radius_m!r}")
        if int(min_points) < 1 or int(pixel_stride) < 1:
            raise InputError(
                f"min_points and pixel_stride must be >= 1, got {min_points}, {pixel_stride}"
            )
        self.radius_m = float(radius_m)
        self.min_points = int(min_points)
        self.pixel_stride = int(pixel_stride)
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        if fit not in ("offset", "plane"):
            raise InputError(f"fit: expected 'offset' or 'plane', got {fit!r}")
        self.fit = fit
        self.tilt_std_rad = float(tilt_std_rad)
        if z_std_per_m is not None and not z_std_per_m >= 0:
            raise InputError(f"z_std_per_m: must be >= 0 (inf) or None, got {z_std_per_m!r}")
        # None and inf: every registration in full
        full = z_std_per_m is None or z_std_per_m == math.inf
        self.z_std_per_m = None if full else float(z_std_per_m)
        if not anchor_m > 0:
            raise InputError(f"anchor_m: must be > 0 (inf: no anchor), got {anchor_m!r}")
        self.anchor_m = float(anchor_m)
        # flat per-cell sums: the mean height of the registered samples is the reference
        self._sum_z = np.zeros(self.rows * self.cols)
        self._count = np.zeros(self.rows * self.cols, np.int32)
        self.correction_m = 0.0
        self._var = 0.0
        self._prior_var_last: float | None = None
        self.frame_t: list[float] = []
        self.frame_correction_m: list[float] = []
        self.frame_var_m2: list[float] = []
        self.frame_points_used: list[int] = []
        self.frame_weight: list[float] = []

    def _cells(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index ``(M,)`` of the points inside the grid, and which ones ``(N,)``."""
        u = (x - self.bounds[0]) * (1.0 / self.resolution)
        v = (y - self.bounds[2]) * (1.0 / self.resolution)
        inside = (u >= 0) & (u < self.cols) & (v >= 0) & (v < self.rows) & np.isfinite(z)
        idx = v[inside].astype(np.int64) * self.cols + u[inside].astype(np.int64)
        return idx, inside

    def offset(self, points, base_xy) -> tuple[float, float, int]:
        """How far ``points`` lie above the reference near ``base_xy``.

        Parameters
        ----------
        points : (N, 3) array_like
            World points of one frame.
        base_xy : (2,) array_like
            The base position.

        Returns
        -------
        offset_m : float
            Height difference (points minus reference) at the base: the median, or the
            plane fit's value; NaN with fewer than ``min_points`` points near the base on
            known cells.
        var_m2 : float
            Its variance: the spread of the differences (median absolute deviation, over
            the distinct cells they fall on, as points in one cell share that cell's
            error), plus the reference's tilt uncertainty times the points' mean squared
            distance from the base.
        n : int
            Points compared.
        """
        pts = np.asarray(points, dtype=np.float64)
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        idx, inside = self._cells(x, y, z)
        return self._offset(x[inside], y[inside], z[inside], idx, base_xy)[:3]

    def _offset(self, x, y, z, idx, base_xy) -> tuple[float, float, int, float]:
        """:meth:`offset` of points inside the grid (``idx``: their cells), and a slope.

        The fourth value is the squared slope ``|grad h|^2`` of the compared points (NaN
        when not registered or without ``z_std_per_m``).
        """
        bx, by = (float(v) for v in np.asarray(base_xy, dtype=np.float64)[:2])
        dx, dy = x - bx, y - by
        use = dx * dx + dy * dy <= self.radius_m**2
        use[use] = self._count[idx[use]] > 0
        n = int(np.count_nonzero(use))
        if n < self.min_points:
            return math.nan, math.nan, n, math.nan
        use = np.flatnonzero(use)
        cell = idx[use]
        dx, dy = dx[use], dy[use]
        diff = z[use] - self._sum_z[cell] / self._count[cell]
        off = float(np.median(diff))
        mad = float(np.median(np.abs(diff - off)))
        lo = int(cell.min())
        n_cells = int(np.count_nonzero(np.bincount(cell - lo)))
        var = _MEDIAN_VAR_FACTOR * (_MAD_TO_STD * mad) ** 2 / n_cells
        if self.fit == "plane":
            off, var = self._plane_offset(dx, dy, diff, off, mad, n_cells)
        # the reference's own roll and pitch errors (the IMU's, at its frames) tilt it
        # about bases a lever arm away: what the spread of this frame's points cannot show
        lever2 = float(np.mean(dx * dx + dy * dy))
        slope2 = _slope2(dx, dy, z[use]) if self.z_std_per_m is not None else math.nan
        return off, var + self.tilt_std_rad**2 * lever2, n, slope2

    def _plane_offset(self, dx, dy, diff, med, mad, n_cells) -> tuple[float, float]:
        """Offset at the base of a plane fitted to the differences, tilt ridge-regularised.

        The new frame and the reference differ by a height offset and a small tilt (the
        IMU's roll and pitch noise of both); the offset at the base itself (no lever arm)
        is what the base height needs. Points beyond 3 sigma of the median are dropped.
        """
        sigma = max(_MAD_TO_STD * mad, 1e-3)
        keep = np.abs(diff - med) <= 3.0 * sigma
        dx, dy, d = dx[keep], dy[keep], diff[keep]
        # points within one cell share its error: each counts n_cells / n
        w = n_cells / max(len(d), 1) / sigma**2
        A = np.empty((3, 3))
        sx, sy = dx.sum(), dy.sum()
        A[0] = (len(d), sx, sy)
        A[1] = (sx, (dx * dx).sum(), (dx * dy).sum())
        A[2] = (sy, A[1, 2], (dy * dy).sum())
        A *= w
        A[1, 1] += 1.0 / self.tilt_std_rad**2
        A[2, 2] += 1.0 / self.tilt_std_rad**2
        b = w * np.array([d.sum(), (dx * d).sum(), (dy * d).sum()])
        cov = np.linalg.inv(A)
        return float((cov @ b)[0]), float(cov[0, 0])

    def add(self, points) -> None:
        """Add world points ``(N, 3)`` to the reference (outside the grid: ignored)."""
        pts = np.asarray(points, dtype=np.float64)
        idx, inside = self._cells(pts[:, 0], pts[:, 1], pts[:, 2])
        self._add(idx, pts[inside, 2])

    def _add(self, idx: np.ndarray, z: np.ndarray) -> None:
        if len(idx) == 0:
            return
        # a bincount over the window of cells the frame touches (a frame covers a few
        # square metres; the grid may hold millions of cells)
        lo = int(idx.min())
        local = idx - lo
        n = int(local.max()) + 1
        self._sum_z[lo : lo + n] += np.bincount(local, weights=z, minlength=n)
        self._count[lo : lo + n] += np.bincount(local, minlength=n).astype(np.int32)

    def register(
        self,
        depth,
        K,
        T_world_base,
        T_base_cam,
        *,
        t: float,
        prior_var_m2: float | None = None,
        distance_m: float | None = None,
        jump_m: float = 0.0,
    ) -> tuple[np.ndarray, float]:
        """Register one frame (in time order) and add it to the reference.

        Parameters
        ----------
        depth : (H, W) uint16 millimetres or float metres
        K : (3, 3) array_like
        T_world_base : (4, 4) array_like
            The prior pose (the lifted one): its height is corrected.
        T_base_cam : (4, 4) array_like
        t : float
            The frame's time (for :func:`apply_height_corrections`).
        prior_var_m2 : float, optional
            The prior's height variance at this frame (its increment since the previous
            frame is what an unregistered frame adds).
        distance_m : float, optional
            Metres driven since the previous frame: with ``z_std_per_m``, the prior
            increment's variance ``(z_std_per_m * distance_m)^2`` that the registration is
            weighed against (None: the registration in full).
        jump_m : float
            The frame's horizontal displacement against the odometry's since the previous
            frame (:func:`frame_jumps`): the slope times it is the registration's error.

        Returns
        -------
        T_world_base : (4, 4) float64
            The pose with the corrected height.
        var_m2 : float
            Its height variance (NaN without ``prior_var_m2``).
        """
        # the anchor: the correction shrinks toward the prior by a = exp(-d / anchor_m)
        a = 1.0
        if self.anchored and distance_m is not None:
            a = math.exp(-float(distance_m) / self.anchor_m)
            self.correction_m *= a
        T = np.array(T_world_base, dtype=np.float64)
        T[2, 3] += self.correction_m
        fp = frame_points(
            depth,
            K,
            T @ np.asarray(T_base_cam, dtype=np.float64),
            min_depth=self.min_depth,
            max_depth=self.max_depth,
            stride=self.pixel_stride,
        )
        P = fp.points  # (N, 3) with contiguous columns
        idx, inside = self._cells(P[:, 0], P[:, 1], P[:, 2])
        z = P[inside, 2]
        off, var_off, n, slope2 = math.nan, math.nan, 0, math.nan
        if len(idx):
            off, var_off, n, slope2 = self._offset(P[inside, 0], P[inside, 1], z, idx, T[:2, 3])
        registered = math.isfinite(off)
        weight, var_reg = 0.0, var_off
        if registered:
            weight = 1.0
            if self.z_std_per_m is not None and distance_m is not None:
                # a Kalman update of the height increment since the previous frame: the
                # prior's (odometry along the IMU attitude) against the registration's,
                # whose error on a slope grows with the frame's jump against the odometry
                q = (self.z_std_per_m * float(distance_m)) ** 2
                r = var_off + slope2 * float(jump_m) ** 2
                weight = q / (q + r) if q + r > 0 else 1.0
                var_reg = q * r / (q + r) if q + r > 0 else 0.0
            shift = weight * off
            self.correction_m -= shift
            T[2, 3] -= shift
            z = z - shift
        if prior_var_m2 is None:
            var = math.nan
        else:
            if registered:
                self._var += var_reg
            elif self._prior_var_last is not None:
                self._var += max(float(prior_var_m2) - self._prior_var_last, 0.0)
            else:  # the first frame: as sure as the prior
                self._var = float(prior_var_m2)
            if a < 1.0:  # the height is now prior + a * correction: the two errors blended
                self._var = a * a * self._var + (1.0 - a * a) * float(prior_var_m2)
            self._prior_var_last = float(prior_var_m2)
            var = self._var
        self._add(idx, z)
        self.frame_t.append(float(t))
        self.frame_correction_m.append(self.correction_m)
        self.frame_var_m2.append(var)
        self.frame_points_used.append(n if registered else 0)
        self.frame_weight.append(weight)
        return T, var

    @property
    def anchored(self) -> bool:
        """Whether the correction decays back to the prior (a finite ``anchor_m``)."""
        return math.isfinite(self.anchor_m)

    @property
    def mean_weight(self) -> float | None:
        """The mean share of a registered frame's offset applied (1: all in full; None: none)."""
        w = [w for w, n in zip(self.frame_weight, self.frame_points_used, strict=True) if n > 0]
        return float(np.mean(w)) if w else None

    @property
    def frames_registered(self) -> int:
        """Frames whose height was registered (the others kept the prior's increment)."""
        return sum(1 for n in self.frame_points_used if n > 0)


def _slope2(dx: np.ndarray, dy: np.ndarray, z: np.ndarray) -> float:
    """``|grad h|^2`` of the least-squares plane ``z = a + gx dx + gy dy`` (0 if degenerate)."""
    mx, my, mz = float(dx.mean()), float(dy.mean()), float(z.mean())
    u, v, w = dx - mx, dy - my, z - mz
    suu, svv, suv = float(u @ u), float(v @ v), float(u @ v)
    det = suu * svv - suv * suv
    if not det > 1e-12 * max(suu * svv, 1e-300):
        return 0.0
    suw, svw = float(u @ w), float(v @ w)
    gx = (svv * suw - suv * svw) / det
    gy = (suu * svw - suv * suw) / det
    return gx * gx + gy * gy


def frame_jumps(log, trajectory: Trajectory, pose_idx) -> tuple[np.ndarray, np.ndarray]:
    """Metres driven and horizontal jump against the odometry, frame to frame.

    Parameters
    ----------
    log : SensorLog
        Its wheel odometry (``odom_delta``, SE(2) increments in the previous heading frame).
    trajectory : Trajectory
        The localizer's poses.
    pose_idx : (F,) array_like of int
        The trajectory pose of each frame, in the order the frames are registered.

    Returns
    -------
    distance_m : (F,) float64
        Odometry path length since the previous frame (0 for the first).
    jump_m : (F,) float64
        ``|dp_loc - dp_odom|``: the localizer's horizontal displacement since the previous
        frame, in that frame's heading, minus the odometry's over the same steps (0 for the
        first). Dead reckoning has none; a fix that jumps by metres has metres.
    """
    pose_idx = np.asarray(pose_idx, dtype=np.int64)
    d = np.asarray(log.odom_delta, dtype=np.float64)
    # dead reckoning from step 0 (only its differences are used): step 0 carries no motion
    yaw = np.concatenate([[0.0], np.cumsum(d[1:, 2])])
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    step_xy = np.column_stack([c * d[1:, 0] - s * d[1:, 1], s * d[1:, 0] + c * d[1:, 1]])
    xy = np.vstack([[0.0, 0.0], np.cumsum(step_xy, axis=0)])
    path = np.concatenate([[0.0], np.cumsum(np.hypot(d[1:, 0], d[1:, 1]))])
    step = nearest_steps(log, trajectory.t[pose_idx])  # as lift_trajectory places a pose
    distance = np.zeros(len(pose_idx))
    jump = np.zeros(len(pose_idx))
    if len(pose_idx) < 2:
        return distance, jump
    a, b = step[:-1], step[1:]
    distance[1:] = np.abs(path[b] - path[a])

    def _local(p, heading, i, j):  # p[j] - p[i] in the heading frame of i
        dp = p[j] - p[i]
        ch, sh = np.cos(heading[i]), np.sin(heading[i])
        return np.column_stack([ch * dp[:, 0] + sh * dp[:, 1], -sh * dp[:, 0] + ch * dp[:, 1]])

    loc_xy, loc_yaw = trajectory.xyz[pose_idx, :2], trajectory.yaw[pose_idx]
    i, j = np.arange(len(pose_idx) - 1), np.arange(1, len(pose_idx))
    dp_loc = _local(loc_xy, loc_yaw, i, j)
    dp_odom = _local(xy, yaw, a, b)
    jump[1:] = np.hypot(*(dp_loc - dp_odom).T)
    return distance, jump


def apply_height_corrections(
    trajectory: Trajectory,
    frame_t,
    correction_m,
    cov6: np.ndarray | None = None,
    var_m2=None,
) -> tuple[Trajectory, np.ndarray | None]:
    """The trajectory with the frames' height corrections, interpolated in time.

    Parameters
    ----------
    trajectory : Trajectory
        The prior (lifted) trajectory.
    frame_t : (F,) array_like
        Times of the frames (:attr:`TerrainHeight.frame_t`), non-decreasing.
    correction_m : (F,) array_like
        Height added at each frame; poses between frames get the linear interpolation,
        poses before the first (after the last) frame that frame's correction.
    cov6 : (N, 6, 6) array_like, optional
        The poses' covariances; their height variance is replaced by ``var_m2``'s
        interpolation.
    var_m2 : (F,) array_like, optional
        The frames' height variances.

    Returns
    -------
    trajectory : Trajectory
    cov6 : (N, 6, 6) float64 or None
    """
    ft = np.asarray(frame_t, dtype=np.float64)
    c = np.asarray(correction_m, dtype=np.float64)
    if ft.ndim != 1 or ft.shape != c.shape or len(ft) == 0:
        raise InputError(f"frame_t, correction_m: expected equal (F,), got {ft.shape}, {c.shape}")
    xyz = trajectory.xyz.copy()
    xyz[:, 2] += np.interp(trajectory.t, ft, c)
    out = Trajectory(trajectory.t.copy(), xyz, trajectory.quat_xyzw.copy())
    if cov6 is None or var_m2 is None:
        return out, cov6
    v = np.asarray(var_m2, dtype=np.float64)
    cov = np.array(cov6, dtype=np.float64)
    if np.all(np.isfinite(v)):
        cov[:, 2, 2] = np.maximum(np.interp(trajectory.t, ft, v), 0.0)
    return out, cov
