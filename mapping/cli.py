"""``locmap map`` and ``locmap bench mapping`` (the CLI provider of the mapping stack).

Cheap to import: everything heavy is imported inside the handlers. ``locmap map`` checks
its outputs before any work, reads and checks every input (the truth, the covariances)
before the map is built, scores the map, and only then writes the map and its PNG together
(:class:`~locmap.outputs.StagedOutputs`): a failing run leaves old outputs as they were.
"""

from __future__ import annotations

import argparse
import json
import os

from locmap.arguments import finite_float, positive_float, seed

__all__ = ["configure_bench_mapping", "configure_map"]


def configure_map(parser: argparse.ArgumentParser):
    """Build a height map from a SensorLog's depth frames and a localizer's poses"""  # noqa: D400 (the CLI help line)
    parser.description = (
        "Build a height map from the depth frames of a SensorLog, placed with the poses of a "
        "localizer (run here) or of a TUM trajectory. Prints coverage, points in and out of "
        "the bounds, and the map error against a truth map. Example: locmap map --log run.h5 "
        "--localizer perturbed-truth --param drift_xy_per_m=0.05 --resolution 0.05 "
        "--backend grid --out map.npz --png map.png --truth truth.npz"
    )
    parser.add_argument("--log", required=True, help="SensorLog HDF5 file with /frames")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--localizer", help="registered localizer (see `locmap localizers`)")
    src.add_argument("--traj", "--trajectory", dest="traj", help="TUM trajectory of the base")
    parser.add_argument("--param", action="append", metavar="KEY=VALUE", help="localizer param")
    parser.add_argument("--seed", type=seed, default=0, help="localizer seed in [0, 2**32 - 1] (0)")
    parser.add_argument("--cov", help="(N, 3, 3) .npy covariances of the --traj poses")
    parser.add_argument("--config", help="TOML file of MapConfig fields")
    parser.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="MapConfig field, e.g. voxel_size=0.02"
    )
    parser.add_argument("--resolution", type=positive_float, help="cell size in metres (0.05)")
    parser.add_argument("--backend", choices=("grid", "octree"), help="grid (default) or octree")
    parser.add_argument(
        "--bounds",
        type=finite_float,
        nargs=4,
        metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
        help="map area (default: the truth's extent, else the cameras' reach)",
    )
    parser.add_argument("--no-fill", action="store_true", help="do not fill holes")
    parser.add_argument("--out", required=True, help="height map .npz to write")
    parser.add_argument("--png", help="also write a colour PNG of the map")
    parser.add_argument(
        "--truth",
        help="truth height map .npz (locmap truth), or a world id / world .toml whose truth "
        "to use: print the map error against it",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    return _cmd_map


def _load_config(args: argparse.Namespace):
    from locmap.config import load_config, parse_override, replace
    from locmap.errors import ConfigError
    from mapping.build import MapConfig

    cfg = load_config(args.config, MapConfig) if args.config else MapConfig()
    overrides = dict(parse_override(item) for item in args.set or ())
    if args.resolution is not None:
        overrides["resolution"] = args.resolution
    if args.backend is not None:
        overrides["backend"] = args.backend
    if args.bounds is not None:
        overrides["bounds"] = list(args.bounds)
    if args.no_fill:
        overrides["fill"] = False
    try:
        return replace(cfg, **overrides) if overrides else cfg
    except TypeError as exc:  # pragma: no cover - replace reports bad fields as ConfigError
        raise ConfigError(str(exc)) from None


def _read_covariances(path: str, n: int):
    """The ``(n, 3, 3)`` pose covariances of ``--cov``: finite, symmetric, PSD; else one line."""
    import numpy as np

    from locmap._io import load_numpy
    from locmap.errors import DatasetFormatError

    covs = load_numpy(path, what=".npy array")
    if not isinstance(covs, np.ndarray) or covs.shape != (n, 3, 3):
        shape = getattr(covs, "shape", None)
        raise DatasetFormatError(f"expected shape ({n}, 3, 3), got {shape}", path=path)
    if not (np.issubdtype(covs.dtype, np.floating) or np.issubdtype(covs.dtype, np.integer)):
        raise DatasetFormatError(f"expected a float array, got dtype {covs.dtype}", path=path)
    covs = covs.astype(np.float64)

    def refuse(mask, what: str) -> None:
        bad = np.flatnonzero(mask)
        if bad.size:
            more = f" (and {bad.size - 1} more poses)" if bad.size > 1 else ""
            raise DatasetFormatError(what + more, path=path, field=f"pose {bad[0]}")

    refuse(~np.isfinite(covs).all(axis=(1, 2)), "covariance is not finite (NaN or inf)")
    diag = np.diagonal(covs, axis1=1, axis2=2)
    negative = (diag < 0).any(axis=1)
    if negative.any():
        i = int(np.argmax(negative))
        k = int(np.argmax(diag[i] < 0))
        refuse(negative, f"negative variance {diag[i, k]:g} at [{k}, {k}] (x, y, yaw)")
    scale = np.abs(covs).max(axis=(1, 2)) + 1e-300
    refuse(
        np.abs(covs - covs.transpose(0, 2, 1)).max(axis=(1, 2)) > 1e-9 * scale,
        "covariance is not symmetric",
    )
    low = np.linalg.eigvalsh(covs)[:, 0]
    refuse(low < -1e-9 * scale, "covariance is not positive semi-definite (an eigenvalue < 0)")
    return covs


def _truth_file(truth: str | None) -> str | None:
    """``--truth`` when it names a truth map file (not a world file), else None."""
    if truth and os.path.exists(truth) and not truth.endswith(".toml"):
        return truth
    return None


def _read_truth(truth: str):
    """The truth map of ``--truth``: a HeightMap .npz, or a world id / world TOML file.

    Raises
    ------
    DatasetFormatError
        A truth file that is not a map, or one without a single known (not NaN) height.
    UnknownNameError
        Neither an existing file nor a world.
    """
    import numpy as np

    from locmap.errors import DatasetFormatError, UnknownNameError
    from locmap.heightmap import HeightMap

    if _truth_file(truth) is not None or truth.endswith(".npz"):
        hm = HeightMap.load(truth)  # a missing .npz: "no such file"
        if not np.isfinite(hm.z).any():
            raise DatasetFormatError(
                "the truth map holds no known height (every cell is NaN); nothing to score "
                "the map against",
                path=truth,
                field="z",
            )
        return hm
    from locmap.sim.cli import world_truth_map

    try:
        return world_truth_map(truth)
    except UnknownNameError as exc:
        raise UnknownNameError(
            f"--truth {truth}: neither a truth map file nor a world ({exc})"
        ) from None


def _error_dict(err) -> dict:
    """A MapError for JSON: no NaN (no cell compared: the statistics are null)."""
    out = err.as_dict()
    if err.n_cells == 0:
        out.update(rmse=None, bias=None, p95_abs=None, max_abs=None)
    return out


def _cmd_map(args: argparse.Namespace) -> int:
    from locmap.config import parse_params, replace
    from locmap.errors import InputError
    from locmap.localization import make_localizer, run_localizer_full
    from locmap.outputs import StagedOutputs, check_output_file
    from locmap.sensorlog import read_sensorlog
    from locmap.trajectory import read_tum
    from mapping.build import build_map
    from mapping.metrics import map_error

    # the outputs first: a bad path is one line before any input is read or work is done
    inputs = {
        "--log": args.log,
        "--traj": args.traj,
        "--cov": args.cov,
        "--config": args.config,
        "--truth": _truth_file(args.truth),
    }
    check_output_file(args.out, option="--out", inputs=inputs)
    if args.png:
        check_output_file(args.png, option="--png", inputs={**inputs, "--out": args.out})
    cfg = _load_config(args)
    if args.cov and not args.traj:
        raise InputError("--cov goes with --traj (a localizer gives its own covariances)")
    # read everything that can be wrong before any long work, so a bad file fails fast
    truth = _read_truth(args.truth) if args.truth else None
    if truth is not None and cfg.bounds is None:
        cfg = replace(cfg, bounds=list(truth.extent))  # MapConfig checks the cell count
    log = read_sensorlog(args.log)
    if log.frames is None or len(log.frames) == 0:
        raise InputError(f"{args.log}: the log has no depth frames (/frames); nothing to map")
    covs = z_var = None
    if args.traj:
        traj = read_tum(args.traj)
        if args.cov:
            covs = _read_covariances(args.cov, len(traj))
        source = args.traj
    else:
        localizer = make_localizer(args.localizer, log=log, **parse_params(args.param))
        traj, covs, z_var = run_localizer_full(log, localizer, seed=args.seed)
        if not getattr(localizer, "covariance_is_uncertainty", True):
            covs = z_var = None  # a particle filter's spread (FastSLAM): not its error
        source = args.localizer
    result = build_map(log, traj, cfg, covariances=covs, height_variances=z_var)
    hm = result.height_map
    st = result.stats
    error = measured = None
    if truth is not None:  # scoring may fail: before anything is written
        error = map_error(hm, truth)
        measured = map_error(hm, truth, include_filled=False)
        if error.n_cells == 0:
            x0, x1, y0, y1 = st["bounds"]
            raise InputError(
                f"--truth {args.truth}: no cell of the map ({x0:g}..{x1:g} x {y0:g}..{y1:g} m) "
                "is known where the truth is; nothing to score (does the truth belong to "
                "this log's world?)"
            )
    summary = {
        "out": args.out,
        "source": source,
        "backend": cfg.backend,
        "resolution": cfg.resolution,
        "shape": list(hm.shape),
        "bounds": list(st["bounds"]),
        "frames_used": st["frames"],
        "frames_total": st["frames_total"],
        "frames_without_pose": st["frames_without_pose"],
        "frames_empty": st["frames_empty"],
        "points_in": st["points_in"],
        "points_out_of_bounds": st["points_out_of_bounds"],
        "points_invalid": st["points_invalid"],
        "pixels_no_return": st["pixels_no_return"],
        "coverage": st["coverage"],
        "cells_filled": st["cells_filled"],
        "lifted": st["lifted"],
        "terrain_height": st["terrain_height"],
        "terrain_frames_registered": st["terrain_frames_registered"],
        "terrain_mean_weight": st["terrain_mean_weight"],
        # the height of the poses the frames were placed with, against the log's truth
        "z_rmse_m": _z_rmse(log, result.trajectory),
        "seconds": st["total_s"],
    }
    if truth is not None:
        summary["error"] = _error_dict(error)
        summary["error_measured"] = _error_dict(measured)
    with StagedOutputs() as outputs:  # the map and its PNG, or neither
        hm.save(outputs.file(args.out))
        if args.png:
            hm.save_png(
                outputs.file(args.png),
                mode="color",
                title=f"{source} ({cfg.backend}, {cfg.resolution} m)",
            )
    if args.json:
        print(json.dumps(summary))
        return 0
    total = st["points_in"] + st["points_out_of_bounds"]
    out_pct = 100.0 * st["points_out_of_bounds"] / total if total else 0.0
    print(
        f"map {hm.shape[0]} x {hm.shape[1]} cells of {cfg.resolution} m ({cfg.backend}) "
        f"from {st['frames']} of {st['frames_total']} frames -> {args.out}"
    )
    print(
        f"  coverage {100 * st['coverage']:.1f} % measured, {st['cells_filled']} cells filled; "
        f"points in bounds {st['points_in']}, out of bounds {st['points_out_of_bounds']} "
        f"({out_pct:.2f} %), invalid {st['points_invalid']}"
    )
    if st["frames_without_pose"]:
        print(f"  {st['frames_without_pose']} frames had no pose within {cfg.max_dt} s: skipped")
    how = "lifted" if st["lifted"] else "given"
    if st["terrain_height"]:
        how += f", terrain-relative ({st['terrain_frames_registered']} frames registered"
        if st["terrain_mean_weight"] is not None:
            how += f", mean weight {st['terrain_mean_weight']:.2f}"
        how += ")"
    print(f"  heights {how}: RMSE {summary['z_rmse_m']:.4f} m against the log's truth")
    if truth is not None:
        e = error
        only = (
            f"measured cells only: RMSE {measured.rmse:.4f} m"
            if measured.n_cells
            else "no measured cell: every compared cell was filled"
        )
        print(
            f"  error vs {args.truth}: RMSE {e.rmse:.4f} m, bias {e.bias:+.4f} m, "
            f"p95 {e.p95_abs:.4f} m ({only})"
        )
    else:
        print("  no --truth given: map error not computed")
    return 0


def _z_rmse(log, trajectory) -> float:
    import numpy as np

    z_true = np.interp(trajectory.t, log.t, log.truth_xyz[:, 2])
    return float(np.sqrt(np.mean((trajectory.xyz[:, 2] - z_true) ** 2)))


def configure_bench_mapping(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench mapping``; return its handler."""
    parser.description = (
        "Benchmarks of the mapping stack, one JSON object per line: grid and octree points/s "
        "(transform included), hole filling on a lunar-v0-sized map at 5 cm, peak memory, "
        "and map RMSE against perturbed-truth drift on a synthetic terrain and on a short "
        "lunar-small-v0 exploration (drift_sim)."
    )
    parser.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    parser.add_argument(
        "--only",
        action="append",
        choices=("grid", "octree", "octree_tile", "fill", "drift", "drift_sim"),
        help="run only these parts (repeatable)",
    )
    return _cmd_bench


def _cmd_bench(args: argparse.Namespace) -> int:
    from mapping.bench import bench_mapping

    for row in bench_mapping(quick=args.quick, only=args.only):
        print(json.dumps(row), flush=True)
    return 0
