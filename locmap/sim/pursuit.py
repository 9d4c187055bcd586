"""Pure-pursuit steering along a route (polyline) with monotone progress."""

from __future__ import annotations

import math

import numpy as np

from locmap.geometry import wrap_angle

__all__ = ["PurePursuit"]


class PurePursuit:
    """Pure-pursuit steering along a polyline with monotone progress.

    The rover's position is projected onto the route within a window just ahead of the
    progress made so far (so that a neighbouring lane is never taken for the current one);
    the target is ``lookahead_m`` further along; the curvature ``2 sin(alpha) / l`` gives the
    turn rate, limited to ``max_yaw_rate`` and to the rover's minimum turn radius.

    Parameters
    ----------
    waypoints : (K, 2) array_like
    lookahead_m, speed_m_s, max_yaw_rate : float
    min_turn_radius_m : float
    goal_tolerance_m : float
    """

    def __init__(
        self,
        waypoints,
        lookahead_m: float = 1.5,
        speed_m_s: float = 1.0,
        max_yaw_rate: float = 0.6,
        min_turn_radius_m: float = 1.0,
        goal_tolerance_m: float = 0.3,
    ):
        w = np.asarray(waypoints, dtype=float)
        keep = np.ones(len(w), bool)
        keep[1:] = np.any(np.diff(w, axis=0) != 0, axis=1)
        self.waypoints = w[keep]
        seg = np.diff(self.waypoints, axis=0)
        self._seg = seg
        self._len = np.hypot(seg[:, 0], seg[:, 1])
        self._s = np.concatenate([[0.0], np.cumsum(self._len)])
        self.length = float(self._s[-1])
        self.lookahead = float(lookahead_m)
        self.speed = float(speed_m_s)
        self.max_yaw_rate = float(max_yaw_rate)
        self.max_curvature = 1.0 / float(min_turn_radius_m)
        self.tolerance = float(goal_tolerance_m)
        self.progress = 0.0

    def point_at(self, s: float) -> np.ndarray:
        """The route point (2,) at arc length ``s`` (clipped to the route)."""
        s = min(max(s, 0.0), self.length)
        k = int(np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._len) - 1))
        f = (s - self._s[k]) / self._len[k] if self._len[k] > 0 else 0.0
        return self.waypoints[k] + f * self._seg[k]

    def project(self, x: float, y: float) -> float:
        """Arc length of the closest route point in ``[progress - 0.5, progress + l + 1]``."""
        lo = max(0.0, self.progress - 0.5)
        hi = min(self.length, self.progress + self.lookahead + 1.0)
        k0 = int(np.clip(np.searchsorted(self._s, lo, side="right") - 1, 0, len(self._len) - 1))
        k1 = int(np.clip(np.searchsorted(self._s, hi, side="right") - 1, 0, len(self._len) - 1))
        best_s, best_d = self.progress, math.inf
        p = np.array([x, y])
        for k in range(k0, k1 + 1):
            L = self._len[k]
            if L <= 0:
                continue
            f = float(np.clip(np.dot(p - self.waypoints[k], self._seg[k]) / (L * L), 0.0, 1.0))
            s = self._s[k] + f * L
            s = min(max(s, lo), hi)
            q = self.point_at(s)
            d = float(np.hypot(*(p - q)))
            if d < best_d:
                best_d, best_s = d, s
        return best_s

    def skip(self, distance_m: float) -> None:
        """Advance the progress (give up on a stretch)."""
        self.progress = min(self.length, self.progress + float(distance_m))

    @property
    def done(self) -> bool:
        """Whether the progress is within the goal tolerance of the route's end."""
        return self.length - self.progress <= self.tolerance

    def command(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(speed, yaw rate) towards the look-ahead point; (0, 0) at the end."""
        self.progress = max(self.progress, self.project(x, y))
        if self.done:
            return 0.0, 0.0
        target = self.point_at(self.progress + self.lookahead)
        dx, dy = target[0] - x, target[1] - y
        dist = math.hypot(dx, dy)
        if dist < 1e-9:
            return 0.0, 0.0
        alpha = wrap_angle(math.atan2(dy, dx) - yaw)
        v = self.speed
        remaining = self.length - self.progress
        v = min(v, max(0.2, math.sqrt(2.0 * 0.5 * remaining)))
        if abs(alpha) > math.pi / 2:
            v = min(v, 0.3)  # facing away: turn on the spot-ish at walking pace
        kappa = 2.0 * math.sin(alpha) / max(dist, 1e-6)
        kappa = float(np.clip(kappa, -self.max_curvature, self.max_curvature))
        w = float(np.clip(v * kappa, -self.max_yaw_rate, self.max_yaw_rate))
        return v, w
