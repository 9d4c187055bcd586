"""``locmap worlds``, ``locmap simulate`` and ``locmap bench sim``.

Cheap to import: everything heavy is imported inside the handlers.
"""

from __future__ import annotations

import argparse
import json

__all__ = ["configure_bench_sim", "configure_simulate", "configure_worlds"]

SYNTHETIC_WORLD = "synthetic-loop"


def configure_worlds(parser: argparse.ArgumentParser):
    # the docstring's first line is the subcommand's help: lower case, no period
    """list the registered worlds (size, resolution, features)"""  # noqa: D400, D403
    parser.description = (
        "List the registered simulation worlds with their size, resolutions and features. "
        "Example: locmap worlds -v"
    )
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="also count craters, rocks, landmarks and anchors (builds each world's features)",
    )
    return _cmd_worlds


def _cmd_worlds(args: argparse.Namespace) -> int:
    from locmap.sim.registry import available_worlds, world_spec, world_summary

    rows = []
    for wid in available_worlds():
        info = world_summary(world_spec(wid))
        if args.verbose:
            from locmap.sim.terrain import Terrain

            info["counts"] = Terrain(wid).summary()
        rows.append(info)
    rows.append(
        {
            "id": SYNTHETIC_WORLD,
            "kind": "synthetic",
            "size_m": None,
            "features": ["locmap.testing.make_synthetic_log: loop drive, no terrain, no frames"],
        }
    )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    width = max(len(r["id"]) for r in rows)
    for r in rows:
        if r["size_m"] is None:
            size = "-"
            res = ""
        else:
            size = f"{r['size_m'][0]:g} x {r['size_m'][1]:g} m"
            res = (
                f"truth {r['truth_resolution_m']:g} m, collision {r['collision_resolution_m']:g} m"
            )
        print(f"{r['id']:<{width}}  {size:<18} {res:<34} {'; '.join(r['features'])}")
        if args.verbose and "counts" in r:
            c = r["counts"]
            print(
                f"{'':<{width}}  craters {c['craters']}, rocks {c['rocks']}, landmarks "
                f"{c['landmarks']} ({c['landmark_kind']}), anchors {c['anchors']}"
            )
    return 0


def configure_simulate(parser: argparse.ArgumentParser):
    """write an exploration SensorLog (HDF5) of a simulated world"""  # noqa: D400, D403
    parser.description = (
        "Drive the scout rover through a world and write what it senses as a SensorLog "
        "(HDF5). Example: locmap simulate --world lunar-small-v0 --seed 1 --mode kinematic "
        "--out run.h5 --preview run.png. The world is a registered id (locmap worlds), a "
        "world TOML file, or 'synthetic-loop' (locmap.testing's loop log, --steps)."
    )
    parser.add_argument("--world", required=True, help="world id, world .toml, or synthetic-loop")
    parser.add_argument("--out", required=True, help="SensorLog HDF5 file to write")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument(
        "--mode", choices=["kinematic", "physics"], default=None, help="default: kinematic"
    )
    parser.add_argument(
        "--route", help="CSV of x,y waypoints (metres) instead of the coverage route"
    )
    parser.add_argument("--preview", help="PNG of the terrain, route, path, landmarks, anchors")
    parser.add_argument("--config", help="TOML file of exploration settings (ExploreConfig)")
    parser.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="exploration setting, e.g. speed_m_s=1.5 or sensors.camera.enabled=false",
    )
    parser.add_argument("--survey", action="store_true", help="add the RSSI fingerprint survey")
    parser.add_argument("--max-time", type=float, help="stop after this many simulated seconds")
    parser.add_argument("--max-lanes", type=int, help="drive only the first lanes of the route")
    parser.add_argument(
        "--workers", type=int, help="processes rendering the depth frames (same frames for any)"
    )
    parser.add_argument("--steps", type=int, default=600, help="steps of synthetic-loop (600)")
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="check every input and write the preview, but simulate nothing",
    )
    return _cmd_simulate


def _explore_config(args: argparse.Namespace):
    from locmap.config import load_config, parse_override, replace
    from locmap.sim.explore_config import ExploreConfig

    cfg = load_config(args.config, ExploreConfig) if args.config else ExploreConfig()
    over: dict = {}
    for item in args.param or ():
        key, value = parse_override(item)
        over[key] = value
    if args.mode is not None:
        over["mode"] = args.mode
    if args.route is not None:
        over["route_csv"] = args.route
    if args.survey:
        over["survey.enabled"] = True
    if args.max_time is not None:
        over["max_time_s"] = args.max_time
    if args.max_lanes is not None:
        over["max_lanes"] = args.max_lanes
    if args.workers is not None:
        over["workers"] = args.workers
    return replace(cfg, **over) if over else cfg


def _cmd_simulate(args: argparse.Namespace) -> int:
    import sys
    import time

    from locmap.errors import ConfigError
    from locmap.sensorlog import write_sensorlog

    if args.world == SYNTHETIC_WORLD:
        from locmap.testing import make_synthetic_log

        if args.steps < 2:
            raise ConfigError(f"--steps: must be >= 2, got {args.steps}")
        if args.dry_run:
            print(f"{SYNTHETIC_WORLD}: inputs fine ({args.steps} steps)")
            return 0
        log = make_synthetic_log(seed=args.seed, n_steps=args.steps)
        out = write_sensorlog(args.out, log)
        print(
            f"{SYNTHETIC_WORLD}: {log.n_steps} steps, {len(log.landmarks)} landmark "
            f"observations -> {out}"
        )
        return 0

    from locmap.sim.exploration import explore
    from locmap.sim.preview import plot_preview
    from locmap.sim.registry import world_spec
    from locmap.sim.routes import resolve_route
    from locmap.sim.terrain import get_terrain

    # every input is checked before the simulation starts: world, settings, DEM, route
    spec = world_spec(args.world)
    cfg = _explore_config(args)
    terrain = get_terrain(spec)
    route = resolve_route(terrain, cfg)
    if args.dry_run:
        if args.preview:
            plot_preview(args.preview, terrain, route, title=f"{spec.id}: planned route")
        print(
            f"{spec.id}: inputs fine; route of {len(route)} waypoints"
            + (f"; preview -> {args.preview}" if args.preview else "")
        )
        return 0
    t0 = time.perf_counter()
    result = explore(terrain, seed=args.seed, config=cfg, route=route, progress=None)
    log = result.log
    out = write_sensorlog(args.out, log)
    if args.preview:
        plot_preview(
            args.preview,
            terrain,
            result.route,
            log.truth_xyz,
            title=f"{spec.id} ({cfg.mode}, seed {args.seed})",
        )
    st = result.stats
    print(
        f"{spec.id} ({cfg.mode}, seed {args.seed}): {log.n_steps} steps, "
        f"{st['distance_m']:.1f} m in {st['duration_s']:.1f} s simulated, {st['frames']} depth "
        f"frames, {len(log.landmarks)} landmark observations, ended: {st['ended']}"
        + (f", {len(result.events)} stuck/skip events" if result.events else "")
        + f" -> {out} ({time.perf_counter() - t0:.1f} s)"
    )
    sys.stdout.flush()
    return 0


def configure_bench_sim(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench sim``; return its handler."""
    parser.description = (
        "Benchmarks of the simulation (JSON lines): physics steps per second and real-time "
        "factor on lunar-v0 terrain, world build time and peak memory (lunar-v0, mars-v0), "
        "kinematic exploration of lunar-small-v0, depth frames per second."
    )
    parser.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    parser.add_argument(
        "--only",
        action="append",
        choices=["physics", "build", "explore", "depth"],
        help="run only these parts (repeatable)",
    )
    return _cmd_bench_sim


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from locmap.sim.bench import bench_sim

    for row in bench_sim(quick=args.quick, only=args.only):
        print(json.dumps(row), flush=True)
    return 0
