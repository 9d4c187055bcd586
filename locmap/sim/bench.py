"""Simulation benchmarks: the ``sim`` benchmark (``locmap bench sim``), one dict per result.

:func:`bench_sim` runs the parts (``physics``, ``build``, ``explore``, ``depth``):

- ``sim_physics``: physics steps per second and real-time factor of the rover driving
  straight at 1.5 m/s on lunar-v0 terrain, in the whole world (0.15 m ground grid, rocks as
  spheres) and in a trial-sized local world (5 cm grid, rocks baked);
- ``sim_build``: build time and peak memory (max RSS of a fresh process) of the truth map
  and the physics world of lunar-v0 and mars-v0;
- ``sim_collision_error``: height RMSE of the collision surface against the 3 cm truth;
- ``sim_explore``: wall time of the kinematic exploration of lunar-small-v0 (whole coverage
  route, all sensors);
- ``sim_depth``: depth frames per second (320 x 240, with noise) on lunar-small-v0.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence

import numpy as np

from locmap.bench import peak_rss_mb

__all__ = [
    "bench_build",
    "bench_collision_error",
    "bench_depth",
    "bench_explore",
    "bench_physics",
    "bench_sim",
]

#: The parts of :func:`bench_sim`, in the order they run.
PARTS = ("physics", "build", "explore", "depth")


def _starts(terrain, n: int, margin: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = terrain.extent
    return np.column_stack(
        [
            rng.uniform(x0 + margin, x1 - margin, n),
            rng.uniform(y0 + margin, y1 - margin, n),
            rng.integers(0, 8, n) * math.pi / 4,
        ]
    )


def _drive_runs(world, starts, seconds: float) -> tuple[int, float, list]:
    steps = 0
    wall = 0.0
    dist = []
    for x, y, yaw in starts:
        world.teleport(float(x), float(y), float(yaw), drop_height_m=0.1)
        world.settle(1.0)
        p0 = world.rover_state().xyz
        world.rover.drive(1.5, 0.0)
        n = round(seconds / world.dt)
        t0 = time.perf_counter()
        world.step(n)
        wall += time.perf_counter() - t0
        steps += n
        dist.append(float(np.hypot(*(world.rover_state().xyz[:2] - p0[:2]))))
    return steps, wall, dist


def bench_physics(
    world_id: str = "lunar-v0", *, runs: int = 4, seconds: float = 10.0
) -> Iterator[dict]:
    """Rover driving straight at 1.5 m/s from random starts; steps/s and real-time factor."""
    from locmap.sim.terrain import get_terrain
    from locmap.sim.world import World

    terrain = get_terrain(world_id)
    margin = min(8.0, 0.5 * min(terrain.size_m) - 1.0)
    starts = _starts(terrain, runs, margin=margin)
    t0 = time.perf_counter()
    with World(terrain) as w:
        build = time.perf_counter() - t0
        steps, wall, dist = _drive_runs(w, starts, seconds)
        yield {
            "bench": "sim_physics",
            "world": world_id,
            "setup": f"whole world, {w.collision_map.resolution:g} m ground grid, "
            f"{len(w.rock_bodies)} rock spheres, {1 / w.dt:g} Hz",
            "build_s": build,
            "steps": steps,
            "steps_per_s": steps / wall,
            "real_time_factor": steps * w.dt / wall,
            "mean_distance_m": float(np.mean(dist)),
        }
    # trial-sized local worlds: the 8.5 m x 4 m strip plus 2 m around it
    for res, rocks in ((0.05, "baked"), (0.1, "bodies")):
        steps = wall = 0.0
        builds = []
        dist = []
        for x, y, yaw in starts:
            t0 = time.perf_counter()
            cx = x + 0.5 * 4.614 * math.cos(yaw)
            cy = y + 0.5 * 4.614 * math.sin(yaw)
            with World.local(
                terrain,
                (cx, cy),
                (12.5, 8.0),
                yaw=float(yaw),
                collision_resolution_m=res,
                rocks=rocks,
            ) as w:
                builds.append(time.perf_counter() - t0)
                s, wl, d = _drive_runs(w, [(x, y, yaw)], seconds)
                steps += s
                wall += wl
                dist += d
                dt = w.dt
        yield {
            "bench": "sim_physics",
            "world": world_id,
            "setup": f"local 12.5 x 8 m world, {res:g} m grid, rocks {rocks}, {1 / dt:g} Hz",
            "build_s": float(np.mean(builds)),
            "steps": int(steps),
            "steps_per_s": steps / wall,
            "real_time_factor": steps * dt / wall,
            "mean_distance_m": float(np.mean(dist)),
        }


def _build_child(world_id: str, queue) -> None:  # runs in a fresh process
    from locmap.sim.terrain import Terrain
    from locmap.sim.world import World

    out = {"world": world_id}
    t0 = time.perf_counter()
    terrain = Terrain(world_id)
    out["features_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    truth = terrain.truth()
    out["truth_s"] = time.perf_counter() - t0
    out["truth_cells"] = int(truth.z.size)
    out["truth_range_m"] = [float(truth.z.min()), float(truth.z.max())]
    out["peak_rss_after_truth_mb"] = peak_rss_mb()
    t0 = time.perf_counter()
    with World(terrain) as w:
        out["physics_world_s"] = time.perf_counter() - t0
        out["collision_cells"] = int(w.collision_map.z.size)
        out["collision_resolution_m"] = w.collision_map.resolution
        out["rock_bodies"] = len(w.rock_bodies)
    out["peak_rss_mb"] = peak_rss_mb()
    queue.put(out)


def _get_from(proc, queue) -> dict:
    """The child's result; an error (not a hang) when the child dies without one."""
    import queue as queue_module

    while True:
        try:
            return queue.get(timeout=1.0)
        except queue_module.Empty:
            if not proc.is_alive():
                raise RuntimeError(
                    f"sim_build: the build process exited with code {proc.exitcode} "
                    "without a result"
                ) from None


def bench_build(world_ids=("lunar-v0", "mars-v0")) -> Iterator[dict]:
    """Build time (features, 3 cm truth, physics world) and peak memory, each in a new process."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    for wid in world_ids:
        q = ctx.Queue()
        proc = ctx.Process(target=_build_child, args=(wid, q))
        t0 = time.perf_counter()
        proc.start()
        out = _get_from(proc, q)
        proc.join()
        out["total_s"] = time.perf_counter() - t0
        yield {"bench": "sim_build", **out}


def bench_collision_error(world_id: str = "lunar-v0", *, samples: int = 200_000) -> Iterator[dict]:
    """Height RMSE of the collision surfaces against the truth (random truth cells)."""
    from locmap.sim.terrain import get_terrain

    terrain = get_terrain(world_id)
    spec = terrain.spec
    truth = terrain.truth()
    rng = np.random.default_rng(0)
    r = rng.integers(0, truth.rows, samples)
    c = rng.integers(0, truth.cols, samples)
    x, y = truth.cell_to_world(r, c)
    zt = truth.z[r, c].astype(float)
    zg = terrain.grid(spec.truth_resolution_m, rocks=False).z[r, c].astype(float)
    coarse = terrain.grid(spec.collision_resolution_m, rocks=False)
    zc = coarse.height_at(x, y, method="bilinear")
    # rock spheres of body size stand on the coarse grid in the physics world
    rk = terrain.rocks
    zc_rocks = zc.copy()
    big = np.flatnonzero(rk.diameter >= spec.rocks.body_min_diameter_m)
    for k in big:
        a = 0.5 * rk.diameter[k]
        q2 = ((x - rk.x[k]) ** 2 + (y - rk.y[k]) ** 2) / (a * a)
        m = q2 < 1
        if m.any():
            zc_rocks[m] = np.fmax(zc_rocks[m], rk.z_center[k] + rk.semi_z[k] * np.sqrt(1 - q2[m]))
    ok = np.isfinite(zc)
    yield {
        "bench": "sim_collision_error",
        "world": world_id,
        "grid": f"whole world {spec.collision_resolution_m:g} m",
        "rmse_ground_m": float(np.sqrt(np.mean((zc - zg)[ok] ** 2))),
        "rmse_with_rocks_m": float(np.sqrt(np.mean((zc_rocks - zt)[ok] ** 2))),
        "max_abs_with_rocks_m": float(np.max(np.abs(zc_rocks - zt)[ok])),
    }
    fine = terrain.grid(0.05, rocks=True)
    zf = fine.height_at(x, y, method="bilinear")
    ok = np.isfinite(zf)
    yield {
        "bench": "sim_collision_error",
        "world": world_id,
        "grid": "local 0.05 m, rocks baked",
        "rmse_with_rocks_m": float(np.sqrt(np.mean((zf - zt)[ok] ** 2))),
        "max_abs_with_rocks_m": float(np.max(np.abs(zf - zt)[ok])),
    }


def bench_explore(
    world_id: str = "lunar-small-v0", *, max_lanes: int | None = None
) -> Iterator[dict]:
    """Wall time of a kinematic exploration run with every sensor on."""
    from locmap.sim.exploration import explore
    from locmap.sim.explore_config import ExploreConfig

    t0 = time.perf_counter()
    res = explore(world_id, seed=1, config=ExploreConfig(max_lanes=max_lanes), progress=False)
    wall = time.perf_counter() - t0
    st = res.stats
    yield {
        "bench": "sim_explore",
        "world": world_id,
        "mode": "kinematic",
        "wall_s": wall,
        "steps": st["steps"],
        "sim_s": st["duration_s"],
        "distance_m": st["distance_m"],
        "frames": st["frames"],
        "landmark_observations": st["landmark_observations"],
        "real_time_factor": st["duration_s"] / wall,
    }


def bench_depth(world_id: str = "lunar-small-v0", *, frames: int = 100) -> Iterator[dict]:
    """Depth frames per second along a straight 0.5-m-spaced path (tile loading included)."""
    from locmap.geometry import se3_from_xyz_rpy
    from locmap.sim.depth_camera import CameraConfig, DepthCamera
    from locmap.sim.rover import RoverParams
    from locmap.sim.terrain import get_terrain

    terrain = get_terrain(world_id)
    h = RoverParams().base_height_m
    x0, x1, _y0, _y1 = terrain.extent
    rng = np.random.default_rng(0)
    with DepthCamera(terrain, CameraConfig()) as cam:
        xs = np.linspace(x0 + 3, min(x1 - 3, x0 + 3 + 0.5 * frames), frames)
        poses = [
            se3_from_xyz_rpy([x, 0.0, float(terrain.height(x, 0.0)) + h], 0.0, 0.0, 0.0) for x in xs
        ]
        t0 = time.perf_counter()
        valid = 0.0
        for T in poses:
            d = cam.render(T, rng)
            valid += float(np.isfinite(d).mean())
        wall = time.perf_counter() - t0
        yield {
            "bench": "sim_depth",
            "world": world_id,
            "size": f"{cam.width}x{cam.height}",
            "frames": frames,
            "frames_per_s": frames / wall,
            "ms_per_frame": 1000.0 * wall / frames,
            "tiles_built": cam.tiles_built,
            "valid_fraction": valid / frames,
        }


def bench_sim(*, quick: bool = False, only: Sequence[str] | None = None) -> list[dict]:
    """Every part of :data:`PARTS` in turn (or ``only`` those).

    Parameters
    ----------
    quick : bool
        Small worlds and sizes (tiny-v0, one 1 s drive, 20k error samples, 2 lanes, 10 frames).
    only : sequence of str, optional
        Parts to run (all by default).

    Returns
    -------
    list of dict
        ``sim_physics``, ``sim_build``, ``sim_collision_error``, ``sim_explore`` and
        ``sim_depth`` rows, in that order.
    """
    from locmap.errors import ConfigError

    bad = sorted(set(only or ()) - set(PARTS))
    if bad:
        raise ConfigError(f"sim benchmark: unknown part(s) {bad}; choose from {list(PARTS)}")
    parts = set(only or PARTS)
    rows: list[dict] = []
    if "physics" in parts:
        if quick:
            rows += bench_physics("tiny-v0", runs=1, seconds=1.0)
        else:
            rows += bench_physics("lunar-v0")
    if "build" in parts:
        rows += bench_build(("tiny-v0",) if quick else ("lunar-v0", "mars-v0"))
        rows += bench_collision_error(
            "tiny-v0" if quick else "lunar-v0", samples=20_000 if quick else 200_000
        )
    if "explore" in parts:
        rows += bench_explore(
            "tiny-v0" if quick else "lunar-small-v0", max_lanes=2 if quick else None
        )
    if "depth" in parts:
        rows += bench_depth("tiny-v0" if quick else "lunar-small-v0", frames=10 if quick else 100)
    return rows
