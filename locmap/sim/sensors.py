"""The rover's sensors, each with its noise parameters and an off switch.

- :class:`DepthCamera`: an R200-class depth camera rendered by pybullet's TinyRenderer
  (320 x 240, ~56 x 43 deg, 0.5-5 m, on the chassis front looking 45 deg down); metric depth
  from the depth buffer, ``z = far near / (far - (far - near) buf)``; axial noise
  ``0.00242 + 0.00663 (z - 0.772)^2`` m and lateral noise ``0.0022 z`` m; NaN outside the range.
- :func:`odometry_increments`: wheel odometry ``(dx, dy, dyaw)`` in the previous base frame
  from the true motion, with the ``alpha1..alpha4`` noise of the odometry motion model
  (Thrun et al. 2005, table 5.6) and an optional yaw-rate bias.
- :func:`imu_readings`: roll and pitch (noisy, drift-free), body angular rates, and the yaw
  the IMU integrates from them (drifts).
- :func:`landmark_observations`: range and bearing to landmarks within a range and field of
  view, Gaussian noise, ids known or hidden (-1).
- :class:`RadioModel`: RSSI of the world's anchors, log-distance path loss with spatially
  correlated log-normal shadowing fixed by the world seed, per-reading noise, NaN below the
  receiver's sensitivity.

Every stochastic function takes an ``np.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from locmap.errors import ConfigError
from locmap.geometry import rpy_from_quat, se2_relative, wrap_angle
from locmap.sensorlog import LandmarkObservations, SensorNoise
from locmap.sim.registry import _non_negative, _positive
from locmap.sim.rover import RoverParams

__all__ = [
    "CameraConfig",
    "DepthCamera",
    "ImuConfig",
    "LandmarkConfig",
    "OdometryConfig",
    "RadioConfig",
    "RadioModel",
    "SensorsConfig",
    "backproject",
    "camera_extrinsics",
    "camera_footprint_width",
    "camera_intrinsics",
    "depth_to_mm",
    "imu_readings",
    "landmark_observations",
    "odometry_increments",
    "sensor_noise",
]


# Heightfield cells the render client may build between resets (~0.9 kB each, so ~0.3 GB).
_CELL_BUDGET = 300_000

# ------------------------------------------------------------------------------- configs


@dataclass(frozen=True)
class CameraConfig:
    """The depth camera.

    Parameters
    ----------
    enabled : bool
    width, height : int
        Image size in pixels.
    vfov_deg : float
        Vertical field of view; square pixels, so the horizontal one follows from the
        aspect ratio (55.5 deg at 320 x 240).
    min_range_m, max_range_m : float
        Depths outside are no return (NaN, 0 in millimetres).
    mount_xyz_m : (float, float, float) or None
        Optical centre in the base frame; None = the chassis's front top edge.
    pitch_down_deg : float
        Tilt of the optical axis below the base's x axis.
    noise : bool
        Apply the noise model below.
    axial_a_m, axial_b_per_m, axial_z0_m : float
        Axial standard deviation ``a + b (z - z0)^2``.
    lateral_per_m : float
        Lateral standard deviation ``lateral_per_m * z`` (applied as a pixel shift).
    render_resolution_m : float
        Cell size of the terrain the renderer draws (the truth surface sampled there).
    tile_size_m : float
        The renderer loads the terrain in square tiles of this size around the view.
    """

    enabled: bool = True
    width: int = 320
    height: int = 240
    vfov_deg: float = 43.0
    min_range_m: float = 0.5
    max_range_m: float = 5.0
    mount_xyz_m: tuple[float, float, float] | None = None
    pitch_down_deg: float = 45.0
    noise: bool = True
    axial_a_m: float = 0.00242
    axial_b_per_m: float = 0.00663
    axial_z0_m: float = 0.772
    lateral_per_m: float = 0.0022
    render_resolution_m: float = 0.05
    tile_size_m: float = 2.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 2:
                raise ConfigError(f"camera.{name}: must be an int >= 2, got {v!r}")
        _positive(
            "camera",
            vfov_deg=self.vfov_deg,
            min_range_m=self.min_range_m,
            max_range_m=self.max_range_m,
            render_resolution_m=self.render_resolution_m,
            tile_size_m=self.tile_size_m,
        )
        _non_negative(
            "camera",
            axial_a_m=self.axial_a_m,
            axial_b_per_m=self.axial_b_per_m,
            lateral_per_m=self.lateral_per_m,
        )
        if self.vfov_deg >= 170:
            raise ConfigError(f"camera.vfov_deg: must be < 170, got {self.vfov_deg!r}")
        if self.max_range_m <= self.min_range_m:
            raise ConfigError("camera.max_range_m: must exceed camera.min_range_m")
        if self.max_range_m > 65.0:
            raise ConfigError("camera.max_range_m: at most 65 m (uint16 millimetres)")


@dataclass(frozen=True)
class OdometryConfig:
    """Wheel odometry noise: the ``alpha1..alpha4`` of the odometry motion model.

    The increment of a step is split into a rotation ``rot1`` towards the direction of
    travel, a translation ``trans`` and a rotation ``rot2``; each gets zero-mean Gaussian
    noise with variance ``alpha1 rot^2 + alpha2 trans^2`` (rotations) and
    ``alpha3 trans^2 + alpha4 (rot1^2 + rot2^2)`` (translation). ``yaw_rate_bias_rad_s`` adds
    ``bias * dt`` to every yaw increment.
    """

    noise: bool = True
    alpha1: float = 8e-4
    alpha2: float = 1.25e-5
    alpha3: float = 4e-4
    alpha4: float = 1e-4
    yaw_rate_bias_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _non_negative(
            "odometry",
            alpha1=self.alpha1,
            alpha2=self.alpha2,
            alpha3=self.alpha3,
            alpha4=self.alpha4,
        )
        if not math.isfinite(self.yaw_rate_bias_rad_s):
            raise ConfigError("odometry.yaw_rate_bias_rad_s: must be finite")


@dataclass(frozen=True)
class ImuConfig:
    """IMU noise: roll/pitch and gyro standard deviations, gyro bias (rad/s, base frame)."""

    noise: bool = True
    rp_std_rad: float = 0.002
    gyro_std_rad_s: float = 0.002
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _non_negative("imu", rp_std_rad=self.rp_std_rad, gyro_std_rad_s=self.gyro_std_rad_s)


@dataclass(frozen=True)
class LandmarkConfig:
    """The range-bearing landmark sensor."""

    enabled: bool = True
    rate_hz: float = 10.0
    max_range_m: float = 10.0
    fov_deg: float = 180.0
    noise: bool = True
    range_std_m: float = 0.05
    bearing_std_rad: float = 0.01
    known_ids: bool = True

    def __post_init__(self) -> None:
        _positive(
            "landmarks", rate_hz=self.rate_hz, max_range_m=self.max_range_m, fov_deg=self.fov_deg
        )
        _non_negative(
            "landmarks", range_std_m=self.range_std_m, bearing_std_rad=self.bearing_std_rad
        )
        if self.fov_deg > 360:
            raise ConfigError(f"landmarks.fov_deg: at most 360, got {self.fov_deg!r}")


@dataclass(frozen=True)
class RadioConfig:
    """The RSSI receiver and the propagation model.

    ``P = p0_dbm - 10 exponent log10(d / 1 m) + shadowing + noise``; readings below
    ``sensitivity_dbm`` are NaN (not heard). Shadowing (standard deviation and decorrelation
    distance) is a property of the world (``WorldSpec.radio``); ``shadowing`` switches it off.
    """

    enabled: bool = True
    rate_hz: float = 2.0
    p0_dbm: float = -40.0
    exponent: float = 2.5
    noise: bool = True
    noise_db: float = 2.0
    shadowing: bool = True
    sensitivity_dbm: float = -100.0
    antenna_height_m: float = 1.0

    def __post_init__(self) -> None:
        _positive("radio", rate_hz=self.rate_hz, exponent=self.exponent)
        _non_negative("radio", noise_db=self.noise_db, antenna_height_m=self.antenna_height_m)


@dataclass(frozen=True)
class SensorsConfig:
    """All sensors; ``noise = False`` switches every noise source off at once."""

    noise: bool = True
    camera: CameraConfig = field(default_factory=CameraConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    landmarks: LandmarkConfig = field(default_factory=LandmarkConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)


def sensor_noise(cfg: SensorsConfig) -> SensorNoise:
    """The :class:`~locmap.sensorlog.SensorNoise` closest to the noise a config draws.

    SensorNoise's odometry model is per step ``std_xy = odom_xy_per_m d + floor`` and
    ``std_yaw = odom_yaw_per_rad |dyaw| + odom_yaw_per_m d + floor``. With the small turns of a
    20 Hz step (``rot1 ~ rot2 ~ dyaw / 2``) the alpha model gives ``var(dyaw) = alpha1 dyaw^2 / 2
    + 2 alpha2 d^2`` and ``var(trans) = alpha3 d^2 + alpha4 dyaw^2 / 2``, so
    ``odom_yaw_per_rad = sqrt(alpha1 / 2)``, ``odom_yaw_per_m = sqrt(2 alpha2)``,
    ``odom_xy_per_m = sqrt(alpha3)``; the ``alpha4`` term (translation noise from turning) has
    no field and is left out; the floors are 0 (no noise without motion). The sum of
    standard deviations SensorNoise uses is an upper bound of the alpha model's root sum of
    squares. Radio shadowing is part of the world, not of the reading noise.
    """
    on = cfg.noise
    od = cfg.odometry
    odom_on = on and od.noise
    imu_on = on and cfg.imu.noise
    lm_on = on and cfg.landmarks.noise
    radio_on = on and cfg.radio.noise
    return SensorNoise(
        odom_xy_per_m=math.sqrt(od.alpha3) if odom_on else 0.0,
        odom_yaw_per_rad=math.sqrt(od.alpha1 / 2.0) if odom_on else 0.0,
        odom_yaw_per_m=math.sqrt(2.0 * od.alpha2) if odom_on else 0.0,
        odom_floor_m=0.0,
        odom_floor_rad=0.0,
        imu_rp_rad=cfg.imu.rp_std_rad if imu_on else 0.0,
        gyro_rad_s=cfg.imu.gyro_std_rad_s if imu_on else 0.0,
        landmark_range_m=cfg.landmarks.range_std_m if lm_on else 0.0,
        landmark_bearing_rad=cfg.landmarks.bearing_std_rad if lm_on else 0.0,
        rssi_db=cfg.radio.noise_db if radio_on else 0.0,
    )


# -------------------------------------------------------------------------------- camera


def camera_intrinsics(cfg: CameraConfig) -> np.ndarray:
    """Pinhole K (3, 3) of the renderer: square pixels, principal point at the image centre.

    Pixel ``(u, v)`` = (column, row) index; the centre of pixel (0, 0) is at (0, 0), so the
    principal point is ``((W - 1) / 2, (H - 1) / 2)``.
    """
    f = 0.5 * cfg.height / math.tan(math.radians(cfg.vfov_deg) / 2.0)
    return np.array(
        [[f, 0.0, 0.5 * (cfg.width - 1)], [0.0, f, 0.5 * (cfg.height - 1)], [0.0, 0.0, 1.0]]
    )


def camera_extrinsics(cfg: CameraConfig, rover: RoverParams | None = None) -> np.ndarray:
    """T_base_cam (4, 4): the optical frame (z forward, x right, y down) in the base frame."""
    p = rover or RoverParams()
    if cfg.mount_xyz_m is None:
        mount = (0.5 * p.length_m, 0.0, 0.5 * p.chassis_height_m)
    else:
        mount = cfg.mount_xyz_m
    a = math.radians(cfg.pitch_down_deg)
    z_cam = np.array([math.cos(a), 0.0, -math.sin(a)])
    x_cam = np.array([0.0, -1.0, 0.0])
    y_cam = np.cross(z_cam, x_cam)
    T = np.eye(4)
    T[:3, 0] = x_cam
    T[:3, 1] = y_cam
    T[:3, 2] = z_cam
    T[:3, 3] = mount
    return T


def backproject(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Points (P, 3) in the camera frame of the finite pixels of a depth image (H, W)."""
    _h, _w = depth_m.shape
    v, u = np.nonzero(np.isfinite(depth_m) & (depth_m > 0))
    z = depth_m[v, u].astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    return np.column_stack([x, y, z])


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (NaN = no return) to uint16 millimetres (0 = no return)."""
    d = np.where(np.isfinite(depth_m), np.rint(depth_m * 1000.0), 0.0)
    return np.clip(d, 0, 65535).astype(np.uint16)


def camera_footprint_width(cfg: CameraConfig, rover: RoverParams | None = None) -> float:
    """Width of the ground swath the camera sees on flat ground (within its range), metres."""
    p = rover or RoverParams()
    T = camera_extrinsics(cfg, p)
    K = camera_intrinsics(cfg)
    h = p.base_height_m + T[2, 3]
    u = np.linspace(0, cfg.width - 1, 33)
    v = np.linspace(0, cfg.height - 1, 25)
    U, V = np.meshgrid(u, v)
    rays = np.stack([(U - K[0, 2]) / K[0, 0], (V - K[1, 2]) / K[1, 1], np.ones_like(U)], -1)
    d = rays @ T[:3, :3].T  # directions in the base frame, z = 1 in the camera
    down = -d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(down > 1e-9, h / down, np.inf)  # optical-axis depth at the ground
    ok = (depth >= cfg.min_range_m) & (depth <= cfg.max_range_m)
    if not ok.any():
        return 0.0
    lateral = np.abs(d[..., 1] * depth)[ok]
    return float(2.0 * lateral.max())


class DepthCamera:
    """The depth camera, rendered from the truth terrain by pybullet's TinyRenderer.

    The renderer has its own pybullet client holding only terrain: square tiles of
    ``tile_size_m`` sampled from the truth (rocks included) at ``render_resolution_m``,
    loaded for the area a view can reach and dropped when out of reach. TinyRenderer draws
    every triangle of the client, so a whole world per frame would cost seconds at lunar-v0
    size. The rover's own body is not drawn: the camera on the chassis front looking down
    does not see it. Terrain beyond the world's boundary gives no return.

    Parameters
    ----------
    terrain : Terrain
    config : CameraConfig, optional
    rover : RoverParams, optional
        For the default mount.
    """

    def __init__(
        self, terrain, config: CameraConfig | None = None, rover: RoverParams | None = None
    ):
        from locmap.sim.world import import_pybullet

        self._p = import_pybullet()
        self.terrain = terrain
        self.config = config or CameraConfig()
        self.K = camera_intrinsics(self.config)
        self.T_base_cam = camera_extrinsics(self.config, rover)
        self.width = self.config.width
        self.height = self.config.height
        self._near = 0.05
        self._far = max(4.0 * self.config.max_range_m, 20.0)
        self._proj = self._p.computeProjectionMatrixFOV(
            self.config.vfov_deg, self.width / self.height, self._near, self._far
        )
        self.client = self._p.connect(self._p.DIRECT)
        self._tiles: dict[tuple[int, int], int] = {}
        self._since_reset = 0
        res = self.config.render_resolution_m
        self._cells_per_tile = max(2, round(self.config.tile_size_m / res))
        self.tiles_built = 0

    def close(self) -> None:
        """Disconnect the render client (idempotent)."""
        if self.client is not None:
            try:
                self._p.disconnect(physicsClientId=self.client)
            except Exception:  # already gone at interpreter exit
                pass
            self.client = None

    def __enter__(self) -> DepthCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- tiles

    def _tile_index_range(self, x0, x1, y0, y1):
        res = self.config.render_resolution_m
        n = self._cells_per_tile
        ox, oy = self.terrain.origin_xy
        w, h = self.terrain.size_m
        cols = math.floor(w / res + 0.5)
        rows = math.floor(h / res + 0.5)
        # tile (i, j) spans vertex columns i*n .. i*n + n (one shared edge with the next)
        ntx = max(1, math.ceil((cols - 1) / n))
        nty = max(1, math.ceil((rows - 1) / n))

        def idx(v, o, hi_n):
            if not math.isfinite(v):
                return 0 if v < 0 else hi_n - 1
            return math.floor((v - o) / (n * res))

        i0 = max(0, idx(x0, ox, ntx))
        i1 = min(ntx - 1, idx(x1, ox, ntx))
        j0 = max(0, idx(y0, oy, nty))
        j1 = min(nty - 1, idx(y1, oy, nty))
        return i0, i1, j0, j1, cols, rows

    def _load_tile(self, i: int, j: int, cols: int, rows: int) -> None:
        pb = self._p
        res = self.config.render_resolution_m
        n = self._cells_per_tile
        ox, oy = self.terrain.origin_xy
        c0, c1 = i * n, min(i * n + n, cols - 1)
        r0, r1 = j * n, min(j * n + n, rows - 1)
        eps = 0.25 * res
        region = (
            ox + (c0 + 0.5) * res - eps,
            ox + (c1 + 0.5) * res + eps,
            oy + (r0 + 0.5) * res - eps,
            oy + (r1 + 0.5) * res + eps,
        )
        hm = self.terrain.grid(res, region)
        z = hm.z
        zmin, zmax = float(z.min()), float(z.max())
        shape = pb.createCollisionShape(
            pb.GEOM_HEIGHTFIELD,
            meshScale=[res, res, 1.0],
            heightfieldData=z.ravel().tolist(),
            numHeightfieldRows=hm.cols,
            numHeightfieldColumns=hm.rows,
            physicsClientId=self.client,
        )
        xa, ya = hm.cell_to_world(0, 0)
        xb, yb = hm.cell_to_world(hm.rows - 1, hm.cols - 1)
        body = pb.createMultiBody(
            0,
            shape,
            basePosition=[0.5 * (xa + xb), 0.5 * (ya + yb), 0.5 * (zmin + zmax)],
            physicsClientId=self.client,
        )
        self._tiles[(i, j)] = body
        self.tiles_built += 1
        self._since_reset += z.size

    def _view_tiles(self, T_world_cam: np.ndarray) -> set[tuple[int, int]]:
        """Tiles under the view: those within 0.5 m of the polygon spanned by the camera and
        its frustum's far corners (at the maximum range), by separating axes."""
        rng = self.config.max_range_m
        w, h = self.width - 1, self.height - 1
        corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
        rays = (
            np.column_stack(
                [
                    (corners[:, 0] - self.K[0, 2]) / self.K[0, 0],
                    (corners[:, 1] - self.K[1, 2]) / self.K[1, 1],
                    np.ones(len(corners)),
                ]
            )
            * rng
        )
        pts = rays @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
        poly = np.vstack([pts[:, :2], T_world_cam[:2, 3]])
        c = poly.mean(axis=0)
        poly = poly[np.argsort(np.arctan2(poly[:, 1] - c[1], poly[:, 0] - c[0]))]
        margin = 0.5
        lo, hi = poly.min(axis=0) - margin, poly.max(axis=0) + margin
        i0, i1, j0, j1, _, _ = self._tile_index_range(lo[0], hi[0], lo[1], hi[1])
        tile = self._cells_per_tile * self.config.render_resolution_m
        ox, oy = self.terrain.origin_xy
        I, J = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1))
        I, J = I.ravel(), J.ravel()
        rx0 = ox + I * tile - margin
        ry0 = oy + J * tile - margin
        rx1 = rx0 + tile + 2 * margin
        ry1 = ry0 + tile + 2 * margin
        # bounding boxes overlap (the x and y axes) ...
        hit = (rx0 <= poly[:, 0].max()) & (rx1 >= poly[:, 0].min())
        hit &= (ry0 <= poly[:, 1].max()) & (ry1 >= poly[:, 1].min())
        # ... and no edge normal of the polygon separates the rectangle from it
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        rect = np.stack(
            [
                np.stack([rx0, ry0], -1),
                np.stack([rx1, ry0], -1),
                np.stack([rx1, ry1], -1),
                np.stack([rx0, ry1], -1),
            ],
            axis=1,
        )  # (T, 4, 2)
        for nrm in normals:
            pp = poly @ nrm
            rp = rect @ nrm
            hit &= (rp.min(axis=1) <= pp.max()) & (rp.max(axis=1) >= pp.min())
        return {(int(a), int(b)) for a, b in zip(I[hit], J[hit], strict=True)}

    def _update_tiles(self, T_world_cam: np.ndarray) -> None:
        want = self._view_tiles(T_world_cam)
        _, _, _, _, cols, rows = self._tile_index_range(0.0, 0.0, 0.0, 0.0)
        missing = want - set(self._tiles)
        per_tile = (self._cells_per_tile + 1) ** 2
        if self._since_reset + len(missing) * per_tile > _CELL_BUDGET:
            # pybullet keeps a heightfield's shape (~0.9 kB a cell) after its body is removed;
            # only a reset frees it, so the client is reset every so many cells.
            self._p.resetSimulation(physicsClientId=self.client)
            self._tiles.clear()
            self._since_reset = 0
            missing = want
        for key in sorted(set(self._tiles) - want):
            self._p.removeBody(self._tiles.pop(key), physicsClientId=self.client)
        for key in sorted(missing):
            self._load_tile(*key, cols, rows)

    # ---- rendering

    def render(
        self, T_world_base: np.ndarray, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """One depth image from a base pose.

        Parameters
        ----------
        T_world_base : (4, 4) array_like
        rng : numpy.random.Generator, optional
            Draws the noise when the config has ``noise``; without it no noise is added.

        Returns
        -------
        (H, W) float32
            Depth along the optical axis in metres, NaN = no return (nothing within
            ``[min_range_m, max_range_m]``).
        """
        pb = self._p
        T = np.asarray(T_world_base, dtype=float) @ self.T_base_cam
        self._update_tiles(T)
        eye = T[:3, 3]
        target = eye + T[:3, 2]
        up = -T[:3, 1]
        view = pb.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist())
        _, _, _, buf, _ = pb.getCameraImage(
            self.width,
            self.height,
            view,
            self._proj,
            renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK,
            shadow=0,
            physicsClientId=self.client,
        )
        buf = np.asarray(buf, dtype=np.float64).reshape(self.height, self.width)
        near, far = self._near, self._far
        depth = far * near / (far - (far - near) * buf)
        depth[buf >= 1.0] = np.nan
        cfg = self.config
        if cfg.noise and rng is not None:
            depth = self._noise(depth, rng)
        depth[(depth < cfg.min_range_m) | (depth > cfg.max_range_m)] = np.nan
        return depth.astype(np.float32)

    def _noise(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        h, w = depth.shape
        # lateral noise of l * z metres is a shift of l * f pixels, whatever the depth
        shift = cfg.lateral_per_m * self.K[0, 0]
        dv = np.rint(rng.standard_normal((h, w)) * shift).astype(np.int64)
        du = np.rint(rng.standard_normal((h, w)) * shift).astype(np.int64)
        rows = np.clip(np.arange(h)[:, None] + dv, 0, h - 1)
        cols = np.clip(np.arange(w)[None, :] + du, 0, w - 1)
        shifted = depth[rows, cols]
        sigma = cfg.axial_a_m + cfg.axial_b_per_m * (shifted - cfg.axial_z0_m) ** 2
        return shifted + sigma * rng.standard_normal((h, w))


# ------------------------------------------------------------------ odometry, imu, landmarks


def odometry_increments(
    poses_se2: np.ndarray, dt: float, cfg: OdometryConfig, rng: np.random.Generator | None
) -> np.ndarray:
    """Wheel-odometry increments of a trajectory.

    Parameters
    ----------
    poses_se2 : (N, 3) array_like
        True ``x, y, yaw`` at every step.
    dt : float
        Step duration (for the yaw-rate bias).
    cfg : OdometryConfig
    rng : numpy.random.Generator or None
        None (or ``cfg.noise`` False) gives the true increments (plus the bias).

    Returns
    -------
    (N, 3) float64
        ``dx, dy, dyaw`` from step i-1 to i in the base frame of step i-1; row 0 is zero.
    """
    poses = np.asarray(poses_se2, dtype=float)
    n = poses.shape[0]
    out = np.zeros((n, 3))
    if n < 2:
        return out
    true = se2_relative(poses[:-1], poses[1:])
    if rng is None or not cfg.noise:
        out[1:] = true
    else:
        dx, dy, dth = true.T
        trans = np.hypot(dx, dy)
        rot1 = np.where(trans > 1e-9, np.arctan2(dy, dx), 0.0)
        # driving backwards: the direction of travel is behind the rover
        back = np.abs(rot1) > math.pi / 2
        rot1 = np.where(back, wrap_angle(rot1 - math.pi), rot1)
        trans = np.where(back, -trans, trans)
        rot2 = wrap_angle(dth - rot1)
        a1, a2, a3, a4 = cfg.alpha1, cfg.alpha2, cfg.alpha3, cfg.alpha4
        s_r1 = np.sqrt(a1 * rot1**2 + a2 * trans**2)
        s_t = np.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2))
        s_r2 = np.sqrt(a1 * rot2**2 + a2 * trans**2)
        e = rng.standard_normal((n - 1, 3))
        r1 = rot1 + s_r1 * e[:, 0]
        t = trans + s_t * e[:, 1]
        r2 = rot2 + s_r2 * e[:, 2]
        out[1:, 0] = t * np.cos(r1)
        out[1:, 1] = t * np.sin(r1)
        out[1:, 2] = wrap_angle(r1 + r2)
    if cfg.yaw_rate_bias_rad_s:
        out[1:, 2] = wrap_angle(out[1:, 2] + cfg.yaw_rate_bias_rad_s * dt)
    return out


def imu_readings(
    quat_xyzw: np.ndarray, dt: float, cfg: ImuConfig, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray]:
    """IMU readings of a trajectory.

    Parameters
    ----------
    quat_xyzw : (N, 4) array_like
        True orientations at every step.
    dt : float
    cfg : ImuConfig
    rng : numpy.random.Generator or None
        None (or ``cfg.noise`` False): no noise, bias kept.

    Returns
    -------
    rpy : (N, 3) float64
        Measured roll and pitch; yaw integrated from the measured rates (the true yaw at
        step 0), so it drifts.
    gyro : (N, 3) float64
        Body-frame angular rates, the mean of each step's rotation (row 0 zero), plus noise
        and bias.
    """
    from scipy.spatial.transform import Rotation

    q = np.asarray(quat_xyzw, dtype=float)
    n = q.shape[0]
    rpy_true = np.asarray(rpy_from_quat(q), dtype=float).reshape(n, 3)
    rot = Rotation.from_quat(q)
    gyro = np.zeros((n, 3))
    if n > 1:
        gyro[1:] = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt
    noisy = rng is not None and cfg.noise
    rp = rpy_true[:, :2].copy()
    if noisy:
        rp = rp + cfg.rp_std_rad * rng.standard_normal((n, 2))
        gyro = gyro + cfg.gyro_std_rad_s * rng.standard_normal((n, 3))
    gyro[1:] += np.asarray(cfg.gyro_bias_rad_s, dtype=float)
    # Euler yaw rate from body rates: what an attitude filter integrates
    roll, pitch = rp[:, 0], rp[:, 1]
    yaw_rate = (gyro[:, 1] * np.sin(roll) + gyro[:, 2] * np.cos(roll)) / np.cos(pitch)
    yaw = rpy_true[0, 2] + np.concatenate([[0.0], np.cumsum(yaw_rate[1:] * dt)])
    return np.column_stack([rp, wrap_angle(yaw)]), gyro


def landmark_observations(
    poses_se2: np.ndarray,
    landmarks: np.ndarray,
    steps: np.ndarray,
    cfg: LandmarkConfig,
    rng: np.random.Generator | None,
) -> LandmarkObservations:
    """Range-bearing observations of point landmarks at some steps of a trajectory.

    Parameters
    ----------
    poses_se2 : (N, 3) array_like
        True poses.
    landmarks : (L, 2) array_like
        Landmark positions; the row index is the id.
    steps : (S,) array_like of int
        Steps at which the sensor reads (sorted).
    cfg : LandmarkConfig
    rng : numpy.random.Generator or None

    Returns
    -------
    LandmarkObservations
        Sorted by step, then by id; planar range and bearing (base frame).
    """
    poses = np.asarray(poses_se2, dtype=float)
    lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    steps = np.asarray(steps, dtype=np.int64)
    if not cfg.enabled or lm.shape[0] == 0 or steps.size == 0:
        return LandmarkObservations()
    half_fov = math.radians(cfg.fov_deg) / 2.0
    out_s, out_r, out_b, out_i = [], [], [], []
    chunk = max(1, 2_000_000 // lm.shape[0])
    for k0 in range(0, steps.size, chunk):
        st = steps[k0 : k0 + chunk]
        p = poses[st]
        d = lm[None, :, :] - p[:, None, :2]
        r = np.hypot(d[..., 0], d[..., 1])
        b = wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - p[:, None, 2])
        vis = (r <= cfg.max_range_m) & (np.abs(b) <= half_fov)
        si, li = np.nonzero(vis)
        out_s.append(st[si])
        out_r.append(r[si, li])
        out_b.append(b[si, li])
        out_i.append(li)
    s = np.concatenate(out_s)
    r = np.concatenate(out_r)
    b = np.concatenate(out_b)
    ids = np.concatenate(out_i).astype(np.int64)
    if rng is not None and cfg.noise and s.size:
        r = np.abs(r + cfg.range_std_m * rng.standard_normal(s.size))
        b = wrap_angle(b + cfg.bearing_std_rad * rng.standard_normal(s.size))
    if not cfg.known_ids:
        ids = np.full(s.size, -1, np.int64)
    return LandmarkObservations(step=s, range_m=r, bearing_rad=b, id=ids)


# --------------------------------------------------------------------------------- radio


class RadioModel:
    """RSSI of a world's anchors with log-normal shadowing.

    Shadowing: each anchor has its own zero-mean Gaussian field in dB over the ground plane,
    standard deviation ``shadowing_db`` and correlation ``exp(-distance / decorrelation_m)``
    (Gudmundson's model), drawn once from the world seed as random Fourier features: the
    spectral density of the exponential kernel in 2-D is a bivariate Cauchy, so frequencies
    ``z / (L |g|)`` with ``z ~ N(0, I2)``, ``g ~ N(0, 1)``. Hand-written because the field must be
    evaluable at any point (track and survey agree), which grid-based generators are not,
    and scikit-learn's ``RBFSampler`` only samples the Gaussian kernel.

    Parameters
    ----------
    anchors : (A, 3) array_like
    config : RadioConfig
    shadowing_db, decorrelation_m : float
        From ``WorldSpec.radio``.
    seed : int
        The world seed (fixes the field).
    n_features : int
        Random Fourier features per anchor.
    """

    def __init__(
        self,
        anchors,
        config: RadioConfig | None = None,
        *,
        shadowing_db: float = 4.0,
        decorrelation_m: float = 8.0,
        seed: int = 0,
        n_features: int = 256,
    ):
        from locmap.sim.terrain import _TAG_SHADOWING, world_rng

        self.anchors = np.asarray(anchors, dtype=float).reshape(-1, 3)
        self.config = config or RadioConfig()
        self.shadowing_db = float(shadowing_db) if self.config.shadowing else 0.0
        a = self.anchors.shape[0]
        rng = world_rng(seed, _TAG_SHADOWING)
        z = rng.standard_normal((a, n_features, 2))
        g = np.abs(rng.standard_normal((a, n_features, 1)))
        self._omega = z / (float(decorrelation_m) * np.maximum(g, 1e-12))
        self._phase = rng.uniform(0.0, 2.0 * math.pi, (a, n_features))
        self._scale = math.sqrt(2.0 / n_features)

    @classmethod
    def for_terrain(cls, terrain, config: RadioConfig | None = None) -> RadioModel:
        """The radio model of a :class:`~locmap.sim.terrain.Terrain`'s anchors and seed."""
        rs = terrain.spec.radio
        return cls(
            terrain.anchors,
            config,
            shadowing_db=rs.shadowing_db,
            decorrelation_m=rs.decorrelation_m,
            seed=terrain.spec.seed,
        )

    def shadowing(self, xy) -> np.ndarray:
        """Shadowing (P, A) in dB at ground points ``xy (P, 2)``."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.zeros((xy.shape[0], self.anchors.shape[0]))
        if self.shadowing_db == 0:
            return out
        for k in range(self.anchors.shape[0]):
            arg = xy @ self._omega[k].T + self._phase[k]
            out[:, k] = self._scale * np.cos(arg).sum(axis=1)
        return self.shadowing_db * out

    def mean_dbm(self, xyz) -> np.ndarray:
        """Path loss plus shadowing (P, A) at receiver positions ``xyz (P, 3)``, no noise."""
        xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
        d = np.linalg.norm(xyz[:, None, :] - self.anchors[None], axis=2)
        cfg = self.config
        loss = cfg.p0_dbm - 10.0 * cfg.exponent * np.log10(np.maximum(d, 0.1))
        return loss + self.shadowing(xyz[:, :2])

    def read(self, xyz, rng: np.random.Generator | None) -> np.ndarray:
        """Readings (P, A) in dBm with per-reading noise; NaN below the sensitivity."""
        m = self.mean_dbm(xyz)
        cfg = self.config
        if rng is not None and cfg.noise:
            m = m + cfg.noise_db * rng.standard_normal(m.shape)
        m[m < cfg.sensitivity_dbm] = np.nan
        return m
