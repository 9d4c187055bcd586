"""The depth camera: an R200-class camera rendered by pybullet's TinyRenderer.

320 x 240, ~56 x 43 deg, 0.5-5 m, on the chassis front looking 45 deg down; metric depth
from the depth buffer, ``z = far near / (far - (far - near) buf)``; axial noise
``0.00242 + 0.00663 (z - 0.772)^2`` m and lateral noise ``0.0022 z`` m; NaN outside the range.
The pinhole model (``K``, rays, mount) is :mod:`locmap.camera`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from locmap.camera import backproject, forward_mount, intrinsics, pixel_rays
from locmap.errors import ConfigError
from locmap.sim.registry import _non_negative, _positive
from locmap.sim.rover import RoverParams

__all__ = [
    "CameraConfig",
    "DepthCamera",
    "backproject",
    "camera_extrinsics",
    "camera_footprint_width",
    "camera_intrinsics",
    "depth_to_mm",
]


# Heightfield cells the render client may build between resets (~0.9 kB each, so ~0.3 GB).
_CELL_BUDGET = 300_000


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


def camera_intrinsics(cfg: CameraConfig) -> np.ndarray:
    """Pinhole K (3, 3) of the renderer: square pixels, principal point at the image centre.

    Pixel ``(u, v)`` = (column, row) index; the centre of pixel (0, 0) is at (0, 0), so the
    principal point is ``((W - 1) / 2, (H - 1) / 2)`` (:func:`locmap.camera.intrinsics`).
    """
    return intrinsics(cfg.width, cfg.height, vfov_deg=cfg.vfov_deg)


def camera_extrinsics(cfg: CameraConfig, rover: RoverParams | None = None) -> np.ndarray:
    """T_base_cam (4, 4): the optical frame (z forward, x right, y down) in the base frame."""
    p = rover or RoverParams()
    if cfg.mount_xyz_m is None:
        mount = (0.5 * p.length_m, 0.0, 0.5 * p.chassis_height_m)
    else:
        mount = cfg.mount_xyz_m
    return forward_mount(mount, cfg.pitch_down_deg)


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
    rays = pixel_rays(K, U, V)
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
        """Tiles under the view, by separating axes.

        Those within 0.5 m of the polygon spanned by the camera and its frustum's far
        corners (at the maximum range).
        """
        rng = self.config.max_range_m
        w, h = self.width - 1, self.height - 1
        corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
        rays = pixel_rays(self.K, corners[:, 0], corners[:, 1]) * rng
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
