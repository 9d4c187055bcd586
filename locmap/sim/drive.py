"""The drive loops of an exploration run: the rover follows a :class:`PurePursuit` route.

- ``kinematic``: the planar pose follows the commands exactly (acceleration and turn-rate
  limited); height, roll and pitch follow the terrain under the four wheels
  (:func:`_kinematic_pose`);
- ``physics``: the rover drives in a pybullet :class:`~locmap.sim.world.World`; a rover that
  makes no progress is stuck: it backs up and tries again, and after
  ``stuck.max_recoveries`` attempts it skips ahead along the route.

Both return the true trajectory ``(xyz (N, 3), quat_xyzw (N, 4))`` at the log rate, the
stuck events and why the drive ended.
"""

from __future__ import annotations

import math

import numpy as np

from locmap.geometry import quat_from_rpy, wrap_angle
from locmap.sim.explore_config import ExploreConfig
from locmap.sim.pursuit import PurePursuit
from locmap.sim.rover import RoverParams

__all__ = ["drive_route"]


def drive_route(
    terrain,
    pp: PurePursuit,
    cfg: ExploreConfig,
    params: RoverParams,
    *,
    progress: bool | None = None,
    desc: str = "drive",
) -> tuple[np.ndarray, np.ndarray, list, str]:
    """Drive the route ``pp`` follows in the mode ``cfg.mode``.

    Parameters
    ----------
    terrain : Terrain
    pp : PurePursuit
        The route's follower (its progress advances as the rover drives).
    cfg : ExploreConfig
    params : RoverParams
    progress : bool, optional
        A tqdm bar over the route's length (None: when stderr is a terminal).
    desc : str
        The bar's label.

    Returns
    -------
    xyz : (N, 3) float64
        True base positions at ``cfg.rate_hz``.
    quat_xyzw : (N, 4) float64
        True orientations.
    events : list of dict
        Stuck, recovery and skip events (physics mode): ``{"t", "kind", "s"}``.
    ended : str
        Why the drive ended (``"route complete"``, ``"max_time_s"``, ...).
    """
    bar = _Bar(pp.length, progress, desc)
    # a run that cannot finish (stuck for good) still ends: 3x the time the route needs
    limits = _Limits(cfg, hard_s=3.0 * pp.length / cfg.speed_m_s + 60.0)
    try:
        drive = _drive_physics if cfg.mode == "physics" else _drive_kinematic
        return drive(terrain, pp, cfg, params, bar, limits)
    finally:
        bar.close()


def _kinematic_pose(truth, params: RoverParams, x: float, y: float, yaw: float):
    """Height, roll and pitch of the rover on the terrain at a planar pose.

    Each wheel rests on the highest truth point under its tyre (five points along and
    across the contact patch); the chassis takes the least-squares plane through the four
    wheel centres.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    wheels = params.wheel_centers_base()[:, :2]
    r = params.wheel_radius_m
    hw = 0.5 * params.tyre_width_m
    offs = np.array([[0.0, 0.0], [0.6 * r, 0.0], [-0.6 * r, 0.0], [0.0, hw], [0.0, -hw]])
    local = wheels[:, None, :] + offs[None]
    wx = x + c * local[..., 0] - s * local[..., 1]
    wy = y + s * local[..., 0] + c * local[..., 1]
    h = truth.height_at(wx, wy, method="bilinear")  # NaN off the map
    with np.errstate(all="ignore"):
        contact = np.nanmax(np.where(np.isfinite(h), h, -np.inf), axis=1)
    if not np.all(np.isfinite(contact)):  # a wheel off the map: level with the others
        known = contact[np.isfinite(contact)]
        contact = np.where(np.isfinite(contact), contact, known.mean() if known.size else 0.0)
    zc = contact + r
    L = params.wheelbase_m
    T = params.steering_track_m
    # FL, FR, RL, RR: slope along the heading and across it
    a = ((zc[0] + zc[1]) - (zc[2] + zc[3])) / (2.0 * L)
    b = ((zc[0] + zc[2]) - (zc[1] + zc[3])) / (2.0 * T)
    pitch = -math.atan(a)
    roll = math.atan(b * math.cos(pitch))
    axle_mid = float(zc.mean())
    # base = axle centre plus the axle-to-base offset along the tilted body z axis
    off = params.base_height_m - r
    R_up = np.array(
        [
            math.cos(yaw) * math.sin(pitch) * math.cos(roll) + math.sin(yaw) * math.sin(roll),
            math.sin(yaw) * math.sin(pitch) * math.cos(roll) - math.cos(yaw) * math.sin(roll),
            math.cos(pitch) * math.cos(roll),
        ]
    )
    return np.array([x, y, axle_mid]) + off * R_up, roll, pitch


def _drive_kinematic(terrain, pp: PurePursuit, cfg: ExploreConfig, params, bar, limits):
    truth = terrain.truth()
    dt = 1.0 / cfg.rate_hz
    x, y = (float(v) for v in pp.waypoints[0])
    d0 = pp.waypoints[min(1, len(pp.waypoints) - 1)] - pp.waypoints[0]
    yaw = math.atan2(d0[1], d0[0])
    v = 0.0
    xyz, quat = [], []
    i = 0
    t = 0.0
    dist = 0.0
    ended = "route complete"
    while True:
        p, roll, pitch = _kinematic_pose(truth, params, x, y, yaw)
        xyz.append(p)
        quat.append(quat_from_rpy(roll, pitch, yaw))
        if pp.done and v < 1e-3:
            break
        if limits(t, dist):
            ended = limits.reason
            break
        v_cmd, w = pp.command(x, y, yaw)
        dv = np.clip(v_cmd - v, -cfg.max_accel_m_s2 * dt, cfg.max_accel_m_s2 * dt)
        v = float(v + dv)
        if pp.done:
            v = 0.0
            w = 0.0
        w = float(np.clip(w, -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s))
        if abs(w) > 1e-9:
            x += v / w * (math.sin(yaw + w * dt) - math.sin(yaw))
            y -= v / w * (math.cos(yaw + w * dt) - math.cos(yaw))
        else:
            x += v * dt * math.cos(yaw)
            y += v * dt * math.sin(yaw)
        yaw = float(wrap_angle(yaw + w * dt))
        dist += abs(v) * dt
        i += 1
        t = i * dt
        bar.update_to(pp.progress)
    return np.array(xyz), np.array(quat), [], ended


def _drive_physics(terrain, pp: PurePursuit, cfg: ExploreConfig, params, bar, limits):
    from locmap.sim.world import World

    dt = 1.0 / cfg.rate_hz
    x, y = (float(v) for v in pp.waypoints[0])
    d0 = pp.waypoints[min(1, len(pp.waypoints) - 1)] - pp.waypoints[0]
    yaw0 = math.atan2(d0[1], d0[0])
    world = World(
        terrain,
        collision_resolution_m=cfg.collision_resolution_m,
        physics_hz=cfg.physics_hz,
        rover=params,
        start=(x, y, yaw0),
    )
    events = []
    try:
        sub = max(1, round(dt / world.dt))
        world.settle(1.0)
        world.time_s = 0.0
        xyz, quat = [], []
        i = 0
        t = 0.0
        dist = 0.0
        v = 0.0
        hist: list[tuple[float, float]] = []
        reverse_until = -1.0
        recoveries = 0
        last_xy = None
        ended = "route complete"
        st = cfg.stuck
        while True:
            s = world.rover_state()
            xyz.append(s.xyz)
            quat.append(s.quat_xyzw)
            if last_xy is not None:
                dist += float(np.hypot(*(s.xyz[:2] - last_xy)))
            last_xy = s.xyz[:2].copy()
            if abs(s.rpy[0]) > math.radians(60) or abs(s.rpy[1]) > math.radians(60):
                events.append({"t": t, "kind": "overturned", "s": float(pp.progress)})
                ended = "overturned"
                break
            if pp.done and abs(s.lin_vel_base[0]) < 0.05:
                break
            if limits(t, dist):
                ended = limits.reason
                break
            x, y, yaw = s.se2
            if t < reverse_until:
                v_cmd, w = -st.reverse_speed_m_s, 0.0
            else:
                v_cmd, w = pp.command(x, y, yaw)
                hist.append((t, pp.progress))
                # keep the newest entry at least a window old as the reference
                while len(hist) > 1 and hist[1][0] <= t - st.window_s + 1e-9:
                    hist.pop(0)
                if t - hist[0][0] >= st.window_s - 1e-9 and not pp.done:
                    if pp.progress - hist[0][1] < st.min_progress_m:
                        if recoveries < st.max_recoveries:
                            recoveries += 1
                            reverse_until = t + st.reverse_s
                            events.append({"t": t, "kind": "stuck", "s": float(pp.progress)})
                        else:
                            pp.skip(st.skip_m)
                            recoveries = 0
                            events.append({"t": t, "kind": "skip", "s": float(pp.progress)})
                        hist.clear()
                    elif pp.progress - hist[0][1] > 2 * st.min_progress_m:
                        recoveries = 0
            dv = np.clip(v_cmd - v, -cfg.max_accel_m_s2 * dt, cfg.max_accel_m_s2 * dt)
            v = float(v + dv)
            world.rover.drive(v, float(np.clip(w, -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s)))
            world.step(sub)
            i += 1
            t = i * dt
            bar.update_to(pp.progress)
        return np.array(xyz), np.array(quat), events, ended
    finally:
        world.close()


class _Limits:
    """When a drive stops early: ``max_time_s`` (or the hard limit) or ``max_distance_m``."""

    def __init__(self, cfg: ExploreConfig, hard_s: float):
        self.max_time = cfg.max_time_s if cfg.max_time_s is not None else hard_s
        self.max_dist = cfg.max_distance_m
        self.reason = ""

    def __call__(self, t: float, dist: float) -> bool:
        if t >= self.max_time - 1e-9:
            self.reason = "max_time_s"
            return True
        if self.max_dist is not None and dist >= self.max_dist:
            self.reason = "max_distance_m"
            return True
        return False


class _Bar:
    """A tqdm bar over the route's length in metres, updated every half metre.

    ``progress`` None leaves it to tqdm (on when stderr is a terminal).
    """

    def __init__(self, total: float, progress: bool | None, desc: str):
        from tqdm import tqdm

        disable = None if progress is None else not progress
        self._bar = tqdm(total=round(total, 1), desc=desc, unit="m", leave=False, disable=disable)
        self._n = 0.0

    def update_to(self, value: float) -> None:
        if value - self._n >= 0.5:
            self._bar.update(round(value - self._n, 1))
            self._n = value

    def close(self) -> None:
        self._bar.close()
