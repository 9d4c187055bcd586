"""``locmap worlds``, ``locmap simulate``, ``locmap truth`` and ``locmap bench sim``.

Cheap to import: everything heavy is imported inside the handlers. Each writing command
checks its outputs before any work and writes them all at the end, together
(:class:`~locmap.outputs.StagedOutputs`): a failing run leaves old outputs as they were.
"""

from __future__ import annotations

import argparse
import json
import os

from locmap.arguments import positive_float, positive_int, seed

__all__ = [
    "MAX_TRUTH_CELLS",
    "configure_bench_sim",
    "configure_simulate",
    "configure_truth",
    "configure_worlds",
    "world_truth_map",
]

SYNTHETIC_WORLD = "synthetic-loop"

#: The most cells a truth map may have (2**28: 1 GiB of float32 heights).
MAX_TRUTH_CELLS = 2**28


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
    parser.add_argument(
        "--seed", type=seed, default=0, help="sensor-noise seed in [0, 2**32 - 1] (default 0)"
    )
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
    parser.add_argument(
        "--max-time", type=positive_float, help="stop after this many simulated seconds"
    )
    parser.add_argument(
        "--max-lanes", type=positive_int, help="drive only the first lanes of the route"
    )
    parser.add_argument(
        "--workers",
        type=positive_int,
        help="processes rendering the depth frames (same frames, same bytes for any)",
    )
    parser.add_argument(
        "--steps", type=positive_int, default=600, help="steps of synthetic-loop (600)"
    )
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


def _world_file(world: str) -> str | None:
    """``world`` when it names a file (a world TOML), else None (a registered id)."""
    return world if os.path.isfile(world) else None


def _cmd_simulate(args: argparse.Namespace) -> int:
    import sys
    import time

    from locmap.errors import ConfigError
    from locmap.outputs import StagedOutputs, check_output_file
    from locmap.sensorlog import write_sensorlog

    # the outputs first: a bad path is one line before any input is read or work is done
    inputs = {"--world": _world_file(args.world), "--route": args.route, "--config": args.config}
    check_output_file(args.out, option="--out", inputs=inputs)
    if args.preview:
        check_output_file(args.preview, option="--preview", inputs={**inputs, "--out": args.out})

    if args.world == SYNTHETIC_WORLD:
        from locmap.testing import make_synthetic_log

        if args.steps < 2:
            raise ConfigError(f"--steps: must be >= 2, got {args.steps}")
        if args.dry_run:
            print(f"{SYNTHETIC_WORLD}: inputs fine ({args.steps} steps)")
            return 0
        log = make_synthetic_log(seed=args.seed, n_steps=args.steps)
        with StagedOutputs() as outputs:
            write_sensorlog(outputs.file(args.out), log)
        print(
            f"{SYNTHETIC_WORLD}: {log.n_steps} steps, {len(log.landmarks)} landmark "
            f"observations -> {args.out}"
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
            with StagedOutputs() as outputs:
                plot_preview(
                    outputs.file(args.preview), terrain, route, title=f"{spec.id}: planned route"
                )
        print(
            f"{spec.id}: inputs fine; route of {len(route)} waypoints"
            + (f"; preview -> {args.preview}" if args.preview else "")
        )
        return 0
    t0 = time.perf_counter()
    result = explore(terrain, seed=args.seed, config=cfg, route=route, progress=None)
    log = result.log
    with StagedOutputs() as outputs:  # the log and its preview, or neither
        write_sensorlog(outputs.file(args.out), log)
        if args.preview:
            plot_preview(
                outputs.file(args.preview),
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
        + f" -> {args.out} ({time.perf_counter() - t0:.1f} s)"
    )
    sys.stdout.flush()
    return 0


def world_truth_map(
    world, *, seed: int | None = None, resolution: float | None = None, name: str = "resolution"
):
    """The true height map of a world, from ``get_terrain(world).truth()``.

    Parameters
    ----------
    world : str, os.PathLike or WorldSpec
        A registered id (``tiny-v0``), a world TOML file, or a spec (see
        :func:`locmap.sim.registry.world_spec`, which resolves either).
    seed : int, optional
        The world's seed when it differs from the spec's (a collection made with
        ``locmap collect --seed``: its ``world_seed``).
    resolution : float, optional
        Cell size in metres; default the world's ``truth_resolution_m`` (the cached truth).
    name : str
        What the resolution is called in messages (``--resolution`` for the CLI).

    Returns
    -------
    HeightMap
        The whole world; NaN nowhere.

    Raises
    ------
    UnknownNameError
        Not a registered id nor a world file.
    ConfigError
        A bad seed or resolution, or one that would need more than
        :data:`MAX_TRUTH_CELLS` cells (the message gives the count).
    """
    import math

    from locmap.errors import ConfigError
    from locmap.outputs import check_seed
    from locmap.sim.registry import spec_replace, world_spec
    from locmap.sim.terrain import get_terrain

    spec = world_spec(world)
    if seed is not None and check_seed(seed, name="seed") != spec.seed:
        spec = spec_replace(spec, seed=seed)
    res = spec.truth_resolution_m if resolution is None else resolution
    if (
        isinstance(res, bool)
        or not isinstance(res, (int, float))
        or not (math.isfinite(res) and res > 0)
    ):
        raise ConfigError(f"{name}: expected a finite number > 0, got {res!r}")
    terrain = get_terrain(spec)
    r0, r1, c0, c1 = terrain.grid_frame(float(res))
    cells = (r1 - r0) * (c1 - c0)
    if cells > MAX_TRUTH_CELLS:
        w, h = terrain.size_m
        raise ConfigError(
            f"{name}: {res:g} m over the {w:g} x {h:g} m world {spec.id} needs {cells} cells "
            f"(at most {MAX_TRUTH_CELLS}); choose a coarser resolution"
        )
    if float(res) == spec.truth_resolution_m:
        return terrain.truth()
    return terrain.grid(float(res))


def configure_truth(parser: argparse.ArgumentParser):
    """write a world's true height map (.npz, what locmap map --truth reads)"""  # noqa: D400, D403
    parser.description = (
        "Write the true height map of a world (the terrain at cell centres, rocks included) "
        "as a HeightMap .npz: the input of `locmap map --truth` and `locmap strips --map`. "
        "The world is a registered id (locmap worlds) or a world TOML file. Example: "
        "locmap truth --world lunar-small-v0 --out truth.npz --png truth.png"
    )
    parser.add_argument("--world", required=True, help="world id or world .toml file")
    parser.add_argument("--out", required=True, help="HeightMap .npz file to write")
    parser.add_argument(
        "--resolution",
        type=positive_float,
        help="cell size in metres (default: the world's truth resolution)",
    )
    parser.add_argument(
        "--seed",
        type=seed,
        help="world seed in [0, 2**32 - 1] (default the world's; as `locmap collect --seed`)",
    )
    parser.add_argument("--png", help="also write a colour PNG of the map")
    return _cmd_truth


def _cmd_truth(args: argparse.Namespace) -> int:
    from locmap.outputs import StagedOutputs, check_output_file

    inputs = {"--world": _world_file(args.world)}
    check_output_file(args.out, option="--out", inputs=inputs)
    if args.png:
        check_output_file(args.png, option="--png", inputs={**inputs, "--out": args.out})
    hm = world_truth_map(
        args.world, seed=args.seed, resolution=args.resolution, name="--resolution"
    )
    from locmap.sim.registry import world_spec

    wid = world_spec(args.world).id
    if args.seed is not None:
        wid += f" (seed {args.seed})"
    with StagedOutputs() as outputs:
        hm.save(outputs.file(args.out))
        if args.png:
            hm.save_png(
                outputs.file(args.png), mode="color", title=f"{wid} truth ({hm.resolution:g} m)"
            )
    rows, cols = hm.shape
    print(
        f"{wid}: truth {rows} x {cols} cells of {hm.resolution:g} m -> {args.out}"
        + (f"; png -> {args.png}" if args.png else "")
    )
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
