"""Benchmarks of the mapping stack: the ``mapping`` benchmark (``locmap bench mapping``).

Each function returns JSON-ready dicts; :func:`bench_mapping` runs them (or some of them).
The speed benchmarks use synthetic input: depth frames ray-cast from :mod:`mapping.synthetic`
over the synthetic loop world's terrain (plus Gaussian bumps off the path), and the
lunar-v0-sized numbers are for a map of that size, not for the lunar world itself.
:func:`bench_drift_sim` runs the simulator (a short lunar-small-v0 exploration) for the
drift-to-map-error table.

- ``mapping_grid``: grid backend points/s of ``integrate_frame`` on 320 x 240 depth frames,
  back-projection and the camera-to-world transform included (target >= 5 M points/s),
  without and with the pose-uncertainty variance model.
- ``mapping_octree``: octree backend (3 cm voxels) integration and Algorithm 2 read-out
  points/s, numpy engine and the Open3D traversal.
- ``mapping_octree_tile``: one Open3D submap of 1 M voxels (time, memory), projected to
  lunar-v0 at 3 cm.
- ``mapping_fill``: Algorithm 4 (fast) on a lunar-v0-sized map at 5 cm; the reference on a
  100 x 100 crop, checked equal.
- ``mapping_drift``: map RMSE against perturbed-truth drift on the synthetic loop terrain.
- ``mapping_drift_sim``: the same on lunar-small-v0: a short kinematic exploration (the
  quick exploration setting, first 4 lanes) simulated with ``locmap.sim.explore``,
  perturbed truth at drift_xy_per_m 0, 0.01, 0.03, 0.1 (yaw a tenth), ATE RMSE and map
  RMSE / bias / p95 / coverage against the world's truth height map.

Every row carries ``peak_rss_mb``, the process's peak resident memory during its part.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from locmap.bench import best_of, peak_rss_mb, reset_peak_rss

__all__ = [
    "PARTS",
    "bench_drift",
    "bench_drift_sim",
    "bench_fill",
    "bench_grid",
    "bench_mapping",
    "bench_octree",
    "bench_octree_tile",
]

#: lunar-v0 (DESIGN.md): 145.5 m x 126 m.
LUNAR_V0_SIZE_M = (145.5, 126.0)

#: The parts of :func:`bench_mapping`, in the order they run.
PARTS = ("grid", "octree", "octree_tile", "fill", "drift", "drift_sim")


def _frames(n: int, shape: tuple[int, int], seed: int = 0):
    """``n`` depth frames (uint16 mm) with their poses, K and T_base_cam, on the loop terrain."""
    from locmap.geometry import se3_from_xyz_rpy
    from mapping.synthetic import AnalyticTerrain, default_camera, render_depth, to_depth_mm

    rng = np.random.default_rng(seed)
    K, T_bc = default_camera(shape[1], shape[0])
    terrain = AnalyticTerrain()
    out = []
    for _ in range(n):
        x, y, yaw = rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-np.pi, np.pi)
        T_wb = se3_from_xyz_rpy([x, y, float(terrain(x, y))], 0.0, 0.0, yaw)
        d = render_depth(terrain, K, T_wb @ T_bc, shape, max_depth=5.0, n_coarse=48)
        out.append((to_depth_mm(d), T_wb))
    return out, K, T_bc


def bench_grid(n_frames: int = 20, shape: tuple[int, int] = (240, 320)) -> list[dict]:
    """Grid backend: points/s of ``integrate_frame`` (back-projection and transform included)."""
    from mapping.builder import HeightMapBuilder

    frames, K, T_bc = _frames(n_frames, shape)
    rows = []
    for label, cov in (("no_pose_cov", None), ("pose_cov", np.diag([4e-4, 4e-4, 1e-4]))):

        def run(cov=cov):
            b = HeightMapBuilder((-15, 15, -15, 15), 0.05, "grid", min_depth=0.5, max_depth=5.0)
            for d, T_wb in frames:
                b.integrate_frame(d, K, T_wb @ T_bc, cov, T_world_base=T_wb)
            return b

        b = run()
        dt, cpu = best_of(run, 3, cpu=True)
        n_pts = b.stats["points_in"] + b.stats["points_out_of_bounds"]
        rows.append(
            {
                "bench": "mapping_grid",
                "variant": label,
                "frames": n_frames,
                "image": list(shape),
                "points": n_pts,
                "seconds": dt,
                "points_per_s": n_pts / dt,
                "points_per_cpu_s": n_pts / cpu,
                "target_points_per_s": 5e6,
                "peak_rss_mb": peak_rss_mb(),
            }
        )
    # the variance model's cost, measured in the same run (the machine may be shared)
    base = rows[0]
    for r in rows[1:]:
        r["ratio_vs_no_pose_cov"] = r["points_per_s"] / base["points_per_s"]
        r["cpu_ratio_vs_no_pose_cov"] = r["points_per_cpu_s"] / base["points_per_cpu_s"]
    return rows


def bench_octree(
    n_frames: int = 10, shape: tuple[int, int] = (240, 320), small_budget_mb: float = 1.0
) -> list[dict]:
    """Octree backend: integration and Algorithm 2 read-out (both engines), 3 cm voxels.

    A third run (numpy engine) has a ``small_budget_mb`` memory budget, below what the
    store needs: it spills submaps to disk; its row says whether the map is the same.
    """
    from mapping.builder import HeightMapBuilder

    frames, K, T_bc = _frames(n_frames, shape, seed=1)
    rows = []
    maps = {}
    for engine, budget in (("numpy", 1024.0), ("open3d", 1024.0), ("numpy", small_budget_mb)):
        b = HeightMapBuilder(
            (-15, 15, -15, 15),
            0.03,
            "octree",
            voxel_size=0.03,
            engine=engine,
            min_depth=0.5,
            max_depth=5.0,
            memory_budget_mb=budget,
        )
        t0, c0 = time.perf_counter(), time.process_time()
        for d, T_wb in frames:
            b.integrate_frame(d, K, T_wb @ T_bc)
        t_int, c_int = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        hm = b.height_map()
        t_read, c_read = time.perf_counter() - t0, time.process_time() - c0
        n_pts = b.stats["points_in"] + b.stats["points_out_of_bounds"]
        st = b.backend_stats
        columns = st["voxels"] / max(int(np.count_nonzero(hm.known_mask)), 1)
        row = {
            "bench": "mapping_octree",
            "engine": engine,
            "voxel_size": 0.03,
            "frames": n_frames,
            "points": n_pts,
            "integrate_s": t_int,
            "readout_s": t_read,
            "integrate_points_per_s": n_pts / t_int,
            "points_per_s": n_pts / (t_int + t_read),
            "points_per_cpu_s": n_pts / (c_int + c_read),
            "voxels": st["voxels"],
            "voxels_per_known_cell": columns,
            "nodes": st["nodes"],
            "merged_free_nodes": st["merged_free_nodes"],
            "tiles": st["tiles"],
            "memory_budget_mb": st["memory_budget_mb"],
            "store_peak_mb": st["store_peak_mb"],
            "largest_scan_mb": st["largest_scan_mb"],
            "spills": st["spills"],
            "spilled_mb": st["spilled_mb"],
            "submaps": st["submaps"],
            "peak_rss_mb": peak_rss_mb(),
        }
        if budget != 1024.0:
            ref = maps[engine]
            row["same_map_as_1024_mb"] = bool(
                np.array_equal(hm.z, ref.z, equal_nan=True)
                and all(
                    np.array_equal(hm.layers[k], ref.layers[k], equal_nan=True) for k in ref.layers
                )
            )
        else:
            maps[engine] = hm
        rows.append(row)
    return rows


def bench_octree_tile(n_voxels: int = 1_000_000) -> list[dict]:
    """One Open3D submap of ``n_voxels`` voxels: time and memory, projected to lunar-v0.

    The voxels are a surface with a free band above it (5 free voxels per column, about what
    :func:`bench_octree` sees), built straight into a voxel store.
    """
    from mapping.octree import BYTES_PER_LEAF, OctreeAccumulator

    v = 0.03
    per_column = 6
    side = math.ceil(math.sqrt(n_voxels / per_column))
    acc = OctreeAccumulator((0, side * v, 0, side * v), v, voxel_size=v, z_range=(-2.0, 2.0))
    ix, iy = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    ground = (np.sin(ix / 40.0) * np.cos(iy / 50.0) * 10).astype(np.int64) + 60
    keys, hits, misses = [], [], []
    _, ny, nz = acc.store.shape
    for k in range(per_column):
        keys.append(((ix * ny + iy) * nz + ground + k).ravel())
        hits.append(np.full(ix.size, 1 if k == 0 else 0, np.int32))
        misses.append(np.full(ix.size, 0 if k == 0 else 2, np.int32))
    order = np.argsort(np.concatenate(keys))
    acc.store.keys = np.concatenate(keys)[order]
    acc.store.hits = np.concatenate(hits)[order]
    acc.store.misses = np.concatenate(misses)[order]
    reset_peak_rss()
    rss0 = peak_rss_mb()
    t0, c0 = time.perf_counter(), time.process_time()
    acc.layers()
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(acc.store.keys)
    rss = peak_rss_mb()
    lunar_columns = LUNAR_V0_SIZE_M[0] * LUNAR_V0_SIZE_M[1] / v**2
    lunar_voxels = lunar_columns * per_column
    budget_mb = acc.memory_budget_mb
    return [
        {
            "bench": "mapping_octree_tile",
            "voxels": n,
            "readout_s": dt,
            "voxels_per_s": n / dt,
            "voxels_per_cpu_s": n / cpu,
            "peak_rss_mb": rss,
            "rss_growth_mb": rss - rss0,
            "bytes_per_leaf_assumed": BYTES_PER_LEAF,
            "projection_lunar_v0_3cm": {
                "voxels": lunar_voxels,
                "store_mb": lunar_voxels * 16 / 2**20,
                "octree_mb_total": lunar_voxels * BYTES_PER_LEAF / 2**20,
                "tiles_at_budget": math.ceil(lunar_voxels * BYTES_PER_LEAF / 2**20 / budget_mb),
                "memory_budget_mb": budget_mb,
                "readout_cpu_s": lunar_voxels / (n / cpu),
            },
        }
    ]


def bench_fill(
    size_m: tuple[float, float] = LUNAR_V0_SIZE_M,
    resolution: float = 0.05,
    hole_fraction: float = 0.3,
    seed: int = 0,
    reference_cells: int = 100,
) -> list[dict]:
    """Hole filling on a lunar-v0-sized map at 5 cm (fast), and the reference on a crop.

    Holes: 30 % of the cells, as blobs (shadows behind rocks, gaps between lanes) of up to
    ~0.5 m, plus an unobserved 2 m border.
    """
    from scipy import ndimage

    from mapping.fill import fill_holes, fill_holes_reference

    rng = np.random.default_rng(seed)
    rows, cols = round(size_m[1] / resolution), round(size_m[0] / resolution)
    z = rng.normal(0.0, 0.05, (rows, cols)).astype(np.float32)
    seeds = rng.random((rows, cols)) < hole_fraction / 40.0
    holes = ndimage.binary_dilation(seeds, iterations=3) & (rng.random((rows, cols)) < 0.9)
    border = int(2.0 / resolution)
    holes[:border] = holes[-border:] = True
    holes[:, :border] = holes[:, -border:] = True
    z[holes] = np.nan
    t0 = time.perf_counter()
    _, mask = fill_holes(z)
    t_fast = time.perf_counter() - t0
    crop = z[border - 5 : border - 5 + reference_cells, border - 5 : border - 5 + reference_cells]
    t0 = time.perf_counter()
    ref, ref_mask = fill_holes_reference(crop)
    t_ref = time.perf_counter() - t0
    fast_crop, fast_mask = fill_holes(crop)
    # the reference costs (cells x passes); a pass per cell of chessboard distance to data
    passes_full = int(ndimage.distance_transform_cdt(holes, metric="chessboard").max())
    passes_crop = int(ndimage.distance_transform_cdt(np.isnan(crop), metric="chessboard").max())
    same = bool(
        np.array_equal(ref, fast_crop, equal_nan=True) and np.array_equal(ref_mask, fast_mask)
    )
    return [
        {
            "bench": "mapping_fill",
            "shape": [rows, cols],
            "resolution": resolution,
            "hole_fraction": float(np.mean(holes)),
            "fast_s": t_fast,
            "cells_filled": int(mask.sum()),
            "reference_crop": [reference_cells, reference_cells],
            "reference_crop_s": t_ref,
            "passes": passes_full,
            "reference_projected_s": t_ref
            * (rows * cols * passes_full)
            / (crop.size * max(passes_crop, 1)),
            "fast_equals_reference_on_crop": same,
            "peak_rss_mb": peak_rss_mb(),
        }
    ]


def bench_drift(
    levels: Sequence[float] = (0.0, 0.01, 0.03, 0.1),
    seeds: Sequence[int] = (0, 1, 2),
    n_steps: int = 600,
    every: int = 5,
    shape: tuple[int, int] = (120, 160),
    backends: Sequence[str] = ("grid", "octree"),
) -> list[dict]:
    """Map RMSE against perturbed-truth drift on the synthetic terrain (the study's curve).

    The synthetic loop log (600 steps, 60 m) over ``0.3 sin(x/6) cos(y/9)`` with 25
    Gaussian bumps (0.15-0.4 m) off the path; depth frames every 5 steps rendered from the
    true poses; maps at 5 cm; perturbed truth with ``drift_xy_per_m = level`` and
    ``drift_yaw_per_m = level / 10``, ``drift_yaw_per_rad = level`` (level 0 is the truth).
    Errors over the measured cells (before filling). The octree uses the thesis's 3 cm
    voxels and the numpy engine (bitwise equal to the Open3D traversal, see the tests).
    """
    from locmap.localization import make_localizer, run_localizer
    from locmap.metrics import ate
    from locmap.testing import make_synthetic_log
    from mapping.build import MapConfig, build_map
    from mapping.metrics import map_error
    from mapping.synthetic import AnalyticTerrain, attach_frames, default_camera, random_bumps

    log = make_synthetic_log(seed=0, n_steps=n_steps)
    rng = np.random.default_rng(0)
    bumps = random_bumps(rng, 25, (-14, 14, -14, 14), avoid=log.truth_xyz[:, :2])
    terrain = AnalyticTerrain(bumps=bumps)
    K, T_bc = default_camera(shape[1], shape[0])
    log = attach_frames(log, terrain, every=every, K=K, T_base_cam=T_bc)
    bounds = (-14.0, 14.0, -16.0, 12.0)
    truth = terrain.height_map(bounds, 0.05)
    rows = []
    for backend in backends:
        cfg = MapConfig(
            resolution=0.05,
            backend=backend,
            bounds=bounds,
            fill=False,
            engine="numpy",
            voxel_size=0.03,
        )
        for level in levels:
            errs, ates, vars_ = [], [], []
            for seed in seeds:
                loc = make_localizer(
                    "perturbed-truth",
                    drift_xy_per_m=level,
                    drift_yaw_per_m=level / 10.0,
                    drift_yaw_per_rad=level,
                )
                traj, covs = run_localizer(log, loc, seed=seed, progress=False)
                res = build_map(log, traj, cfg, covariances=covs, progress=False)
                errs.append(map_error(res.height_map, truth, include_filled=False))
                ates.append(ate(traj, log.truth_trajectory()).rmse)
                vars_.append(float(np.nanmean(res.height_map.layers["variance"])))
            rows.append(
                {
                    "bench": "mapping_drift",
                    "backend": backend,
                    "drift_xy_per_m": level,
                    "drift_yaw_per_m": level / 10.0,
                    "drift_yaw_per_rad": level,
                    "seeds": list(seeds),
                    "ate_rmse_m": float(np.mean(ates)),
                    "map_rmse_m": float(np.mean([e.rmse for e in errs])),
                    "map_bias_m": float(np.mean([e.bias for e in errs])),
                    "map_p95_abs_m": float(np.mean([e.p95_abs for e in errs])),
                    "coverage": float(np.mean([e.coverage for e in errs])),
                    "mean_variance_m2": float(np.mean(vars_)),
                    "world": "synthetic-loop + bumps (lunar-small-v0: mapping_drift_sim)",
                }
            )
    return rows


def bench_drift_sim(
    world: str = "lunar-small-v0",
    levels: Sequence[float] = (0.0, 0.01, 0.03, 0.1),
    seeds: Sequence[int] = (0, 1, 2),
    explore_seed: int = 0,
    max_lanes: int = 4,
    explore_config: str | None = None,
    backends: Sequence[str] = ("grid",),
    resolution: float = 0.05,
) -> list[dict]:
    """Map error against perturbed-truth drift on a simulated world (the study's first points).

    A short kinematic exploration of ``world`` (``explore_config``, by default the shipped
    preset ``locmap.sim.explore_preset("quick")``, only its first ``max_lanes`` lanes, no RSSI
    survey) gives the log; perturbed truth with
    ``drift_xy_per_m = level``, ``drift_yaw_per_m = level / 10`` and
    ``drift_yaw_per_rad = level`` (level 0 is the truth) places its depth frames; the map
    (5 cm, over the world's area, not filled) is scored against the world's truth height
    map (3 cm, sampled bilinearly at the map's cell centres by
    :func:`mapping.metrics.map_error`) over the measured cells. ``coverage`` is measured
    cells / the world's cells; ``coverage_seen`` is relative to the cells the truth-posed
    map measured.
    """
    import dataclasses

    from locmap.config import load_config
    from locmap.localization import make_localizer, run_localizer
    from locmap.metrics import ate
    from locmap.sim import ExploreConfig, explore, explore_preset, get_terrain
    from mapping.build import MapConfig, build_map
    from mapping.metrics import map_error

    if explore_config is None:
        cfg = explore_preset("quick")
    else:
        cfg = load_config(explore_config, ExploreConfig)
    cfg = dataclasses.replace(
        cfg, max_lanes=max_lanes, survey=dataclasses.replace(cfg.survey, enabled=False)
    )
    t0 = time.perf_counter()
    run = explore(world, explore_seed, cfg, progress=False)
    t_explore = time.perf_counter() - t0
    log = run.log
    terrain = get_terrain(world)
    truth = terrain.truth()
    x0, y0 = truth.origin_xy
    bounds = (x0, x0 + truth.cols * truth.resolution, y0, y0 + truth.rows * truth.resolution)
    truth_traj = log.truth_trajectory()
    rows = []
    for backend in backends:
        mcfg = MapConfig(
            resolution=resolution,
            backend=backend,
            bounds=bounds,
            fill=False,
            engine="numpy",
            voxel_size=0.03,
        )
        seen = None
        for level in levels:
            errs, errs_seen, ates, vars_, t_maps, covs_seen = [], [], [], [], [], []
            for seed in seeds if level > 0 else seeds[:1]:  # level 0 is deterministic
                loc = make_localizer(
                    "perturbed-truth",
                    drift_xy_per_m=level,
                    drift_yaw_per_m=level / 10.0,
                    drift_yaw_per_rad=level,
                )
                traj, covs = run_localizer(log, loc, seed=seed, progress=False)
                t1 = time.perf_counter()
                res = build_map(log, traj, mcfg, covariances=covs, progress=False)
                t_maps.append(time.perf_counter() - t1)
                hm = res.height_map
                if seen is None:
                    seen = hm.known_mask.copy()  # what the truth-posed map measured
                errs.append(map_error(hm, truth, include_filled=False))
                errs_seen.append(map_error(hm, truth, seen, include_filled=False))
                covs_seen.append(errs_seen[-1].coverage)
                ates.append(ate(traj, truth_traj).rmse)
                vars_.append(float(np.nanmean(hm.layers["variance"])))
            rows.append(
                {
                    "bench": "mapping_drift_sim",
                    "world": world,
                    "backend": backend,
                    "resolution": resolution,
                    "drift_xy_per_m": level,
                    "drift_yaw_per_m": level / 10.0,
                    "drift_yaw_per_rad": level,
                    "seeds": list(seeds if level > 0 else seeds[:1]),
                    "distance_m": run.stats["distance_m"],
                    "frames": run.stats["frames"],
                    "ate_rmse_m": float(np.mean(ates)),
                    "map_rmse_m": float(np.mean([e.rmse for e in errs])),
                    "map_bias_m": float(np.mean([e.bias for e in errs])),
                    "map_p95_abs_m": float(np.mean([e.p95_abs for e in errs])),
                    "coverage": float(np.mean([e.coverage for e in errs])),
                    "coverage_seen": float(np.mean(covs_seen)),
                    "mean_variance_m2": float(np.mean(vars_)),
                    "explore_s": t_explore,
                    "map_s": float(np.mean(t_maps)),
                    "peak_rss_mb": peak_rss_mb(),
                }
            )
    return rows


def bench_mapping(*, quick: bool = False, only: Sequence[str] | None = None) -> list[dict]:
    """Every part of :data:`PARTS` (or ``only`` those), smaller when ``quick``.

    Parameters
    ----------
    quick : bool
        Small sizes (a smoke run): 4 grid frames, 2 octree frames, a 100k-voxel tile, a
        20 m x 20 m fill, two drift levels with one seed, one lane of exploration.
    only : sequence of str, optional
        Parts to run (all by default).

    Returns
    -------
    list of dict
        The parts' rows in the order of :data:`PARTS`; each row's ``peak_rss_mb`` is its own
        part's peak (where the system can reset the count).
    """
    from locmap.errors import ConfigError

    bad = sorted(set(only or ()) - set(PARTS))
    if bad:
        raise ConfigError(f"mapping benchmark: unknown part(s) {bad}; choose from {list(PARTS)}")
    parts = {
        "grid": lambda: bench_grid(n_frames=4 if quick else 20),
        "octree": lambda: bench_octree(n_frames=2 if quick else 10),
        "octree_tile": lambda: bench_octree_tile(100_000 if quick else 1_000_000),
        "fill": lambda: bench_fill(size_m=(20.0, 20.0) if quick else LUNAR_V0_SIZE_M),
        "drift": lambda: (
            bench_drift(levels=(0.0, 0.05), seeds=(0,), n_steps=150, backends=("grid",))
            if quick
            else bench_drift()
        ),
        "drift_sim": lambda: (
            bench_drift_sim(levels=(0.0, 0.03), seeds=(0,), max_lanes=1)
            if quick
            else bench_drift_sim()
        ),
    }
    rows: list[dict] = []
    for name in PARTS:
        if only and name not in only:
            continue
        reset_peak_rss()  # each row's peak_rss_mb is its own part's
        rows += parts[name]()
    return rows
