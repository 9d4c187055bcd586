"""The pybullet scene: terrain heightfield, rocks, walls and the rover, in DIRECT mode.

:class:`World` is the physics world that exploration (physics mode) and the traversability
trials drive the rover in::

    with World("tiny-v0", region=(-4, 4, -2, 2), collision_resolution_m=0.05) as w:
        w.teleport(-3.0, 0.0, 0.0)
        w.settle(1.0)
        w.rover.drive(1.5, 0.0)
        w.step(120)
        s = w.rover_state()          # pose, velocities, wheel positions, joint states

Collision grid
--------------
pybullet's heightfield costs about 1.2 kB of memory and 2.4 us of build time per cell
(measured, pybullet 3.2.6), so a whole lunar-v0 at 3 cm (20 M cells) or even 10 cm (1.8 M
cells, 2.2 GB) is out of reach. Two choices, both from the same terrain function:

- a **whole world** uses a coarser grid (``collision_resolution_m`` of the spec: lunar-v0
  0.15 m, mars-v0 0.2 m) of the *ground* (base relief and craters), and rocks of at least
  ``rocks.body_min_diameter_m`` as static spheres (the same spheres as in the truth, 16 to
  a compound body); the surface's height error against the 3 cm truth is what
  ``locmap bench sim`` reports (``sim_collision_error``); rocks below the body size
  (under 6 cm tall) exist only in the truth;
- a **local world** (``region=``) holds only the cells around a strip or a route at a fine
  resolution (5 cm by default) with the rocks baked into the grid: the trials' choice.

Bullet centres a heightfield between its lowest and highest sample; the body is placed so
that every vertex lands on its cell centre (``HeightMap.cell_to_world``). Heightfields get a
tiny visual sphere: without a visual shape pybullet builds a render mesh of every triangle
(as long again as the collision shape) that a physics world never draws.

Physics: lunar gravity and friction 1.0 from the spec (pybullet multiplies the friction
coefficients of a contact, so the wheels have 1.0 and the terrain the spec's value); the
spec's fixed step (v0: 60 Hz, v1-v3: 120 Hz) and solver iterations (v0-v2: 10, v3: 50), no
restitution, the rover's sleeping disabled; static
bodies are rigid bodies (maximal coordinates), which pybullet steps at a fraction of the
cost of static multibodies.

Determinism: a world built with the same arguments and driven with the same commands gives
the same trajectory bit for bit (``deterministicOverlappingPairs``, fixed time step, no
sleeping). :meth:`reset` restores the state saved right after construction and gives the
same trajectories as a fresh world (tested).
"""

from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass
from typing import Literal

import numpy as np

from locmap.errors import ConfigError, InputError
from locmap.geometry import (
    quat_from_rpy,
    rpy_from_quat,
    se3_from_xyz_quat,
    se3_from_xyz_rpy,
    yaw_from_quat,
)
from locmap.heightmap import HeightMap
from locmap.sim.registry import WorldSpec
from locmap.sim.rover import Rover, RoverParams
from locmap.sim.terrain import Terrain, get_terrain

__all__ = ["RoverState", "World", "import_pybullet"]

_PB = None


def import_pybullet():
    """Import pybullet once, without the build-time banner its C code prints on stderr.

    The banner would be a second line before a command's one-line error message.
    """
    global _PB
    if _PB is None:
        import sys

        sys.stderr.flush()
        saved = os.dup(2)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 2)
                import pybullet
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        _PB = pybullet
    return _PB


@dataclass(frozen=True)
class RoverState:
    """What the world knows about the rover at one instant.

    Attributes
    ----------
    t : float
        Simulation time in seconds.
    xyz : (3,) float64
        Base (chassis centre) position in the world.
    quat_xyzw : (4,) float64
    rpy : (3,) float64
        Roll, pitch, yaw in radians.
    lin_vel : (3,) float64
        Base linear velocity in the world frame, m/s.
    ang_vel : (3,) float64
        Base angular velocity in the world frame, rad/s.
    lin_vel_base, ang_vel_base : (3,) float64
        The same in the base frame.
    wheel_positions : (4, 3) float64
        Wheel centres in the world, order FL, FR, RL, RR.
    steering_rad : (4,) float64
        Measured steering angles.
    wheel_speed_rad_s : (4,) float64
        Measured wheel speeds.
    """

    t: float
    xyz: np.ndarray
    quat_xyzw: np.ndarray
    rpy: np.ndarray
    lin_vel: np.ndarray
    ang_vel: np.ndarray
    lin_vel_base: np.ndarray
    ang_vel_base: np.ndarray
    wheel_positions: np.ndarray
    steering_rad: np.ndarray
    wheel_speed_rad_s: np.ndarray

    @property
    def se2(self) -> np.ndarray:
        """(3,) ``x, y, yaw``."""
        return np.array([self.xyz[0], self.xyz[1], self.rpy[2]])

    @property
    def T_world_base(self) -> np.ndarray:
        """(4, 4) base pose."""
        return se3_from_xyz_quat(self.xyz, self.quat_xyzw)


class World:
    """A pybullet physics world of a terrain, with the scout rover in it.

    Parameters
    ----------
    world : str, WorldSpec or Terrain
        Registered id, spec, TOML path or an already built terrain.
    region : (x_min, x_max, y_min, y_max), optional
        Build only this part of the terrain (a local world); default the whole world.
    collision_resolution_m : float, optional
        Heightfield cell size; default the spec's for a whole world, 0.05 m for a region.
    rocks : {"bodies", "baked", "none"}, optional
        ``"bodies"``: ground-only grid plus rocks >= ``rocks.body_min_diameter_m`` as convex
        bodies; ``"baked"``: every rock sampled into the grid; ``"none"``. Default
        ``"bodies"`` for a whole world, ``"baked"`` for a region.
    walls : bool, optional
        Walls along the world's boundary; default the spec's for a whole world, False for a
        region.
    rover : RoverParams, optional
    physics_hz : float, optional
        Default the spec's (60 Hz).
    solver_iterations : int, optional
    start : (x, y, yaw), optional
        Where the rover is placed (resting on the terrain); default the region's centre
        (world origin for a whole world), heading east.

    Attributes
    ----------
    terrain : Terrain
    spec : WorldSpec
    collision_map : HeightMap
        The grid in the heightfield (ground only, or with baked rocks).
    client : int
        pybullet client id.
    rover : Rover
    dt : float
        Physics time step.
    time_s : float
        Simulation time since construction or :meth:`reset`.
    """

    def __init__(
        self,
        world: str | os.PathLike | WorldSpec | Terrain = "tiny-v0",
        *,
        region: tuple[float, float, float, float] | None = None,
        collision_resolution_m: float | None = None,
        rocks: Literal["bodies", "baked", "none"] | None = None,
        walls: bool | None = None,
        rover: RoverParams | None = None,
        physics_hz: float | None = None,
        solver_iterations: int | None = None,
        start: tuple[float, float, float] | None = None,
    ):
        pb = import_pybullet()
        self._p = pb
        self.terrain = world if isinstance(world, Terrain) else get_terrain(world)
        spec = self.spec = self.terrain.spec
        self.region = None if region is None else tuple(float(v) for v in region)
        local = self.region is not None
        res = collision_resolution_m
        if res is None:
            res = 0.05 if local else spec.collision_resolution_m
        if not (isinstance(res, (int, float)) and res > 0 and math.isfinite(res)):
            raise ConfigError(f"collision_resolution_m: must be > 0, got {res!r}")
        self.rocks_mode = rocks or ("baked" if local else "bodies")
        if self.rocks_mode not in ("bodies", "baked", "none"):
            raise ConfigError(
                f"rocks: expected 'bodies', 'baked' or 'none', got {self.rocks_mode!r}"
            )
        self.walls = bool(spec.walls and not local) if walls is None else bool(walls)
        self.rover_params = rover or spec.rover
        hz = float(physics_hz or spec.physics_hz)
        if not (hz > 0 and math.isfinite(hz)):
            raise ConfigError(f"physics_hz: must be > 0, got {physics_hz!r}")
        self.dt = 1.0 / hz
        self.physics_hz = hz  # the rate this world was built with (set_physics_hz changes dt)
        self.solver_iterations = int(solver_iterations or spec.solver_iterations)
        self.time_s = 0.0

        baked = self.rocks_mode == "baked"
        self.collision_map: HeightMap = self.terrain.grid(float(res), self.region, rocks=baked)
        if self.collision_map.rows < 2 or self.collision_map.cols < 2:
            raise InputError(f"region {self.region!r} is too small for a {res} m heightfield")
        self.client = pb.connect(pb.DIRECT)
        try:
            self._build()
            x0, x1, y0, y1 = self.collision_map.extent
            if start is None:
                start = (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0) if local else (0.0, 0.0, 0.0)
            self.start = tuple(float(v) for v in start)
            self.teleport(*self.start)
            self._saved = pb.saveState(physicsClientId=self.client)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------------ building

    def _build(self) -> None:
        pb, c, spec = self._p, self.client, self.spec
        pb.setGravity(0.0, 0.0, -spec.gravity_m_s2, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self.dt,
            numSolverIterations=self.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            enableFileCaching=0,
            physicsClientId=c,
        )
        self._vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.001, physicsClientId=c)
        hm = self.collision_map
        z = hm.z
        zmin, zmax = float(z.min()), float(z.max())
        # Rocks and walls before the heightfield: once a large heightfield exists, pybullet
        # spends ~1 ms per 20k cells on every later shape command (measured: 44 ms for a
        # compound of 16 spheres beside 640k cells, 0.04 ms without).
        self._env_bodies: list[int] = []
        self.rock_bodies: list[int] = []  # indices into terrain.rocks
        if self.rocks_mode == "bodies" and len(self.terrain.rocks):
            self._add_rock_bodies()
        zlo, zhi = zmin, zmax
        if self.rock_bodies:
            rk = self.terrain.rocks
            k = self.rock_bodies
            zhi = max(zhi, float((rk.z_center[k] + rk.semi_z[k]).max()))
        self.z_bounds = (zlo, zhi)
        if self.walls:
            self._add_walls(zlo, zhi)
        shape = pb.createCollisionShape(
            pb.GEOM_HEIGHTFIELD,
            meshScale=[hm.resolution, hm.resolution, 1.0],
            heightfieldData=z.ravel().tolist(),
            numHeightfieldRows=hm.cols,  # pybullet's "rows" run along x
            numHeightfieldColumns=hm.rows,
            physicsClientId=c,
        )
        xa, ya = hm.cell_to_world(0, 0)
        xb, yb = hm.cell_to_world(hm.rows - 1, hm.cols - 1)
        # static rigid bodies (maximal coordinates) cost pybullet less per step than static
        # multibodies
        self.ground_body = pb.createMultiBody(
            0,
            shape,
            self._vis,
            basePosition=[0.5 * (xa + xb), 0.5 * (ya + yb), 0.5 * (zmin + zmax)],
            useMaximalCoordinates=True,
            physicsClientId=c,
        )
        self._env_bodies.insert(0, self.ground_body)
        for b in self._env_bodies:
            pb.changeDynamics(
                b, -1, lateralFriction=spec.friction, restitution=0.0, physicsClientId=c
            )
        # Wheels at 1.0: pybullet multiplies the two friction coefficients of a contact.
        self.rover = Rover.load(
            pb, c, self.rover_params, position=(0.0, 0.0, zhi + 2.0), friction=1.0
        )

    def _add_rock_bodies(self) -> None:
        """Rocks of body size as static spheres, 16 to a compound body.

        pybullet's step costs about 1 us per static multibody and 0.2 us per static rigid
        body (measured), which made lunar-v0's 1650 rocks as single bodies cost more than the
        rover; compounds of spheres (pybullet keeps at most 16 children per compound) of
        neighbouring rocks bring that to ~0.01 us per rock.
        """
        pb, c = self._p, self.client
        rk = self.terrain.rocks
        keep = rk.diameter >= self.spec.rocks.body_min_diameter_m
        if self.region is not None:
            x0, x1, y0, y1 = self.region
            a = 0.5 * rk.diameter
            keep &= (rk.x + a >= x0) & (rk.x - a <= x1) & (rk.y + a >= y0) & (rk.y - a <= y1)
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            return
        # neighbours together: sort by 4 m tiles in serpentine order, then by x
        ty = np.floor(rk.y[idx] / 4.0).astype(np.int64)
        tx = np.floor(rk.x[idx] / 4.0).astype(np.int64)
        tx = np.where(ty % 2 == 0, tx, -tx)
        idx = idx[np.lexsort((rk.x[idx], tx, ty))]
        zc = rk.sphere_z_center  # a boulder's body: the sphere of its footprint diameter
        for k0 in range(0, idx.size, 16):
            group = idx[k0 : k0 + 16]
            shape = pb.createCollisionShapeArray(
                [pb.GEOM_SPHERE] * group.size,
                radii=[float(v) for v in 0.5 * rk.diameter[group]],
                collisionFramePositions=[
                    [float(rk.x[k]), float(rk.y[k]), float(zc[k])] for k in group
                ],
                physicsClientId=c,
            )
            body = pb.createMultiBody(
                0, shape, self._vis, useMaximalCoordinates=True, physicsClientId=c
            )
            self._env_bodies.append(body)
        self.rock_bodies = [int(i) for i in np.sort(idx)]

    def _add_walls(self, zlo: float, zhi: float) -> None:
        pb, c = self._p, self.client
        x0, x1, y0, y1 = self.terrain.extent
        bottom = zlo - 1.0
        top = zhi + self.spec.wall_height_m
        hz = 0.5 * (top - bottom)
        zc = 0.5 * (top + bottom)
        t = 0.5  # half thickness
        w = 0.5 * (x1 - x0) + 2 * t
        h = 0.5 * (y1 - y0) + 2 * t
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        for half, pos in (
            ((w, t, hz), (cx, y0 - t, zc)),
            ((w, t, hz), (cx, y1 + t, zc)),
            ((t, h, hz), (x0 - t, cy, zc)),
            ((t, h, hz), (x1 + t, cy, zc)),
        ):
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(half), physicsClientId=c)
            body = pb.createMultiBody(
                0,
                shape,
                self._vis,
                basePosition=list(pos),
                useMaximalCoordinates=True,
                physicsClientId=c,
            )
            self._env_bodies.append(body)

    # ------------------------------------------------------------------------ control

    def surface_height(self, x, y) -> np.ndarray:
        """Height of the collision surface (grid bilinear, rock bodies' tops) at points."""
        z = np.asarray(self.collision_map.height_at(x, y, method="bilinear"), dtype=float)
        if self.rock_bodies:
            x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
            rk = self.terrain.rocks
            for k in self.rock_bodies:
                a = 0.5 * rk.diameter[k]
                q2 = ((x - rk.x[k]) ** 2 + (y - rk.y[k]) ** 2) / (a * a)
                inside = q2 < 1.0
                if inside.any():
                    top = rk.z_center[k] + rk.semi_z[k] * np.sqrt(1.0 - q2[inside])
                    z[inside] = np.fmax(z[inside], top)
        return z

    def footprint_max_height(self, x: float, y: float, yaw: float, margin_m: float = 0.1) -> float:
        """Highest collision surface under the rover's footprint (plus ``margin_m``) at a pose."""
        p = self.rover_params
        hl = 0.5 * p.length_m + margin_m
        hw = 0.5 * p.width_m + margin_m
        step = 0.5 * self.collision_map.resolution
        u, v = np.meshgrid(np.arange(-hl, hl + 1e-9, step), np.arange(-hw, hw + 1e-9, step))
        c, s = math.cos(yaw), math.sin(yaw)
        px = x + c * u - s * v
        py = y + s * u + c * v
        z = self.surface_height(px.ravel(), py.ravel())
        if np.all(np.isnan(z)):
            raise InputError(f"pose ({x:.3f}, {y:.3f}) is outside this world's terrain")
        return float(np.nanmax(z))

    def terrain_pose(
        self, x: float, y: float, yaw: float, clearance_m: float = 0.02
    ) -> tuple[float, float, float]:
        """Base height, roll and pitch that hold the rover ``clearance_m`` above the terrain.

        The ground under each wheel is the highest collision surface within half a wheel
        radius of the point below its centre; roll and pitch are those of the least-squares
        plane through the four, and the base is then raised until every wheel's lowest point
        and the chassis' underside (over the terrain between the wheels: a rock there holds
        the chassis up) are at least ``clearance_m`` above the surface. Placing the rover so
        and letting it settle lowers it onto the terrain rather than dropping it.
        """
        p = self.rover_params
        res = self.collision_map.resolution
        centres = p.wheel_centers_base()
        c, s = math.cos(yaw), math.sin(yaw)

        def world_xy(u, v):
            return x + c * u - s * v, y + s * u + c * v

        reach = 0.5 * p.wheel_radius_m
        du, dv = np.meshgrid(
            np.arange(-reach, reach + 1e-9, 0.5 * res), np.arange(-reach, reach + 1e-9, 0.5 * res)
        )
        disc = du * du + dv * dv <= reach * reach + 1e-12
        du, dv = du[disc], dv[disc]
        ground = np.empty(4)
        for k, (u, v, _) in enumerate(centres):
            z = self.surface_height(*world_xy(u + du, v + dv))
            if np.all(np.isnan(z)):
                raise InputError(f"pose ({x:.3f}, {y:.3f}) is outside this world's terrain")
            ground[k] = np.nanmax(z)
        design = np.column_stack([np.ones(4), centres[:, 0], centres[:, 1]])
        _, slope_u, slope_v = np.linalg.lstsq(design, ground, rcond=None)[0]
        pitch = -math.atan(slope_u)
        roll = math.atan(slope_v * math.cos(pitch))
        rot = se3_from_xyz_rpy((0.0, 0.0, 0.0), roll, pitch, yaw)[:3, :3]
        z_base = float(np.max(ground + p.wheel_radius_m + clearance_m - (centres @ rot.T)[:, 2]))
        # the chassis' underside over the terrain between the wheels
        hl = 0.5 * p.length_m
        hw = 0.5 * p.track_m - p.wheel_radius_m
        u, v = np.meshgrid(
            np.arange(-hl, hl + 1e-9, 0.5 * res), np.arange(-hw, hw + 1e-9, 0.5 * res)
        )
        under = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, -0.5 * p.chassis_height_m)])
        surface = self.surface_height(*world_xy(under[:, 0], under[:, 1]))
        need = surface + clearance_m - (under @ rot.T)[:, 2]
        if np.any(np.isfinite(need)):
            z_base = max(z_base, float(np.nanmax(need)))
        return z_base, roll, pitch

    def teleport(
        self,
        x: float,
        y: float,
        yaw: float = 0.0,
        *,
        z: float | None = None,
        drop_height_m: float = 0.0,
        roll: float = 0.0,
        pitch: float = 0.0,
    ) -> None:
        """Place the rover at rest at a pose, joints zeroed, commands cleared.

        Parameters
        ----------
        x, y, yaw : float
            Base position and heading.
        z : float, optional
            Base height; default: the wheels' lowest point ``drop_height_m`` above the
            highest terrain under the footprint (:meth:`footprint_max_height`).
        drop_height_m : float
        roll, pitch : float
        """
        pb, c = self._p, self.client
        if z is None:
            z = (
                self.footprint_max_height(x, y, yaw)
                + self.rover_params.base_height_m
                + drop_height_m
            )
        q = quat_from_rpy(roll, pitch, yaw)
        body = self.rover.body
        pb.resetBasePositionAndOrientation(body, [x, y, z], q.tolist(), physicsClientId=c)
        pb.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=c)
        for j in self.rover.steering_joints + self.rover.wheel_joints:
            pb.resetJointState(body, j, 0.0, 0.0, physicsClientId=c)
        self.rover.reset_drive()

    def set_physics_hz(self, hz: float | None = None) -> None:
        """Step at ``hz`` from now on (None: back to the rate the world was built with).

        The trials settle at a world's ``settle_hz`` and drive at its ``physics_hz``;
        :meth:`reset` also returns to the built rate.
        """
        hz = self.physics_hz if hz is None else float(hz)
        if not (hz > 0 and math.isfinite(hz)):
            raise ConfigError(f"physics_hz: must be > 0, got {hz!r}")
        dt = 1.0 / hz
        if dt != self.dt:
            self.dt = dt
            self._p.setPhysicsEngineParameter(fixedTimeStep=dt, physicsClientId=self.client)

    def step(self, n: int = 1) -> float:
        """Advance ``n`` physics steps; returns the simulation time."""
        pb, c, rover, dt = self._p, self.client, self.rover, self.dt
        for _ in range(int(n)):
            rover.update(dt)
            pb.stepSimulation(physicsClientId=c)
        self.time_s += int(n) * self.dt
        return self.time_s

    def run_for(self, seconds: float) -> float:
        """Advance by ``seconds`` of simulation time (rounded to whole steps)."""
        return self.step(round(float(seconds) / self.dt))

    def settle(self, seconds: float = 1.0) -> RoverState:
        """Stop the wheels and let the rover come to rest for ``seconds``; returns its state."""
        self.rover.drive(0.0, 0.0)
        self.run_for(seconds)
        return self.rover_state()

    def release_contacts(self, x: float, y: float, yaw: float, *, clear_m: float) -> None:
        """Lift the rover ``clear_m`` above the ground at ``x, y`` and run one collision pass.

        :meth:`reset` (pybullet's ``restoreState``) keeps the contact manifolds of whatever
        ran before; a rover then placed next to the ground meets them at once and moves
        differently from one in a fresh world. With the bounding boxes apart the pass
        releases them. The rover stays lifted: place it after this.
        """
        self.teleport(x, y, yaw, drop_height_m=clear_m)
        self._p.performCollisionDetection(physicsClientId=self.client)

    def reset(self) -> None:
        """Back to the state right after construction (rover at ``start``, time 0).

        Contact manifolds are kept (see :meth:`release_contacts`).
        """
        self._p.restoreState(self._saved, physicsClientId=self.client)
        self.set_physics_hz(None)
        self.time_s = 0.0
        self.rover.reset_drive()

    def rover_state(self) -> RoverState:
        """The rover's pose, velocities, wheel positions and joint states now."""
        pb, c, b = self._p, self.client, self.rover.body
        pos, quat = pb.getBasePositionAndOrientation(b, physicsClientId=c)
        lin, ang = pb.getBaseVelocity(b, physicsClientId=c)
        q = np.array(quat, dtype=float)
        T = se3_from_xyz_quat(np.array(pos, float), q)
        R = T[:3, :3]
        steer, speed = self.rover.joint_states()
        lin = np.array(lin, float)
        ang = np.array(ang, float)
        rpy = np.asarray(rpy_from_quat(q), dtype=float)
        rpy[2] = float(yaw_from_quat(q))
        return RoverState(
            t=self.time_s,
            xyz=np.array(pos, float),
            quat_xyzw=q,
            rpy=rpy,
            lin_vel=lin,
            ang_vel=ang,
            lin_vel_base=R.T @ lin,
            ang_vel_base=R.T @ ang,
            wheel_positions=self.rover.wheel_positions(),
            steering_rad=steer,
            wheel_speed_rad_s=speed,
        )

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        c = getattr(self, "client", None)
        if c is not None:
            with contextlib.suppress(Exception):
                self._p.disconnect(physicsClientId=c)
            self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        hm = self.collision_map
        return (
            f"World({self.spec.id!r}, region={self.region}, cells={hm.shape}, "
            f"res={hm.resolution}, rocks={self.rocks_mode!r}, rock_bodies={len(self.rock_bodies)})"
        )

    @classmethod
    def local(
        cls,
        world,
        center_xy: tuple[float, float],
        size_m: tuple[float, float],
        yaw: float = 0.0,
        **kwargs,
    ) -> World:
        """A local world around a rectangle of ``size_m`` (along, across ``yaw``) at ``center_xy``.

        The region is the rectangle's axis-aligned bounding box; other arguments go to
        :class:`World` (``collision_resolution_m`` 0.05 m and baked rocks by default).
        """
        L, W = (float(v) for v in size_m)
        c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
        hx = 0.5 * (L * c + W * s)
        hy = 0.5 * (L * s + W * c)
        cx, cy = (float(v) for v in center_xy)
        return cls(world, region=(cx - hx, cx + hx, cy - hy, cy + hy), **kwargs)
