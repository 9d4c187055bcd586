"""The ``locmap`` command: a thin layer over the library's typed functions.

User errors (:class:`~locmap.errors.LocmapError`) print one line on stderr and exit with
code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from locmap.arguments import OneLineArgumentParser, install_sigterm_handler, positive_float, seed
from locmap.errors import LocmapError, NotAvailableError

__all__ = ["build_parser", "main"]

# Subcommands that a domain package provides: command -> (module, what it needs). The module
# defines ``configure_<command>(parser) -> handler`` (command with '-' as '_'): it adds its
# arguments to ``parser`` and returns ``handler(args) -> int``. The module must be cheap to
# import (heavy imports go inside the handler). While a module does not exist the command
# exits 2 with one line saying what is missing.
_PROVIDED = {
    "worlds": ("locmap.sim.cli", "the pybullet simulation (locmap.sim)"),
    "simulate": ("locmap.sim.cli", "the pybullet simulation (locmap.sim)"),
    "truth": ("locmap.sim.cli", "the pybullet simulation's terrain (locmap.sim)"),
    "map": ("mapping.cli", "the mapping stack (mapping)"),
    "collect": (
        "traversability.data.cli",
        "traversability trial collection (traversability.data.collection)",
    ),
    "strips": ("traversability.data.cli", "traversability strips (traversability.data.strips)"),
    "repeat": (
        "traversability.data.cli",
        "trial repeatability (traversability.data.repeat)",
    ),
    "train": ("traversability.learn.cli", "the traversability models (traversability.learn.train)"),
    "baselines": (
        "traversability.learn.cli",
        "the traversability baselines (traversability.learn.baselines)",
    ),
    "compare": (
        "traversability.learn.cli",
        "the CNN-against-baselines comparison (traversability.learn.compare)",
    ),
    "study": ("locmap.study.cli", "the study pipeline (locmap.study)"),
}

# kept for the tests and messages: commands whose provider is missing right now
_PENDING: dict[str, str] = {}


def _provider(module: str, func: str):
    """``module.func`` or None while the module is not built (a bug inside it still raises)."""
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (module == exc.name or module.startswith(exc.name + ".")):
            return None
        raise
    return getattr(mod, func, None)


def _cmd_localizers(args: argparse.Namespace) -> int:
    from locmap.localization import available_localizers, localizer_info

    infos = [localizer_info(n) for n in available_localizers()]
    if args.json:
        print(json.dumps(infos, indent=2, default=str))
        return 0
    width = max(len(i["name"]) for i in infos)
    for info in infos:
        print(f"{info['name']:<{width}}  {info['summary']}")
        if args.verbose and info["params"]:
            for k, v in info["params"].items():
                print(f"{'':<{width}}    {k} = {v!r}")
    return 0


def _cmd_localize(args: argparse.Namespace) -> int:
    from locmap.config import parse_params
    from locmap.localization import check_localizer_params, make_localizer, run_localizer
    from locmap.metrics import ate
    from locmap.outputs import StagedOutputs, check_output_file
    from locmap.sensorlog import read_sensorlog
    from locmap.trajectory import read_tum, write_tum

    inputs = {"--log": args.log, "--reference": args.reference}
    check_output_file(args.out, option="--out", inputs=inputs)
    if args.cov_out:
        check_output_file(args.cov_out, option="--cov-out", inputs={**inputs, "--out": args.out})
    params = parse_params(args.param)
    # the localizer and its parameters before any file is read (an unknown name, a bad value)
    check_localizer_params(args.localizer, params)
    log = read_sensorlog(args.log, frames=False)
    # read the reference before any work, so that a bad file fails fast and writes nothing
    reference = read_tum(args.reference) if args.reference else log.truth_trajectory()
    localizer = make_localizer(args.localizer, log=log, **params)
    traj, covs = run_localizer(log, localizer, seed=args.seed)
    result = ate(traj, reference, max_dt=args.max_dt)  # scoring may fail: before any write
    header = f"locmap localize --localizer {args.localizer} --log {args.log} seed={args.seed}"
    with StagedOutputs() as outputs:
        write_tum(outputs.file(args.out), traj, header=header)
        if args.cov_out:
            import numpy as np

            np.save(outputs.file(args.cov_out, suffix=".npy"), covs, allow_pickle=False)
    out = args.out
    summary = {
        "localizer": args.localizer,
        "steps": len(traj),
        "reference": args.reference or "log truth",
        "ate_rmse_m": result.translation.rmse,
        "ate_max_m": result.translation.max,
        "yaw_rmse_rad": result.yaw.rmse,
        "out": str(out),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{args.localizer}: {len(traj)} poses -> {out}; "
            f"ATE RMSE {result.translation.rmse:.4f} m "
            f"(max {result.translation.max:.4f} m), yaw RMSE {result.yaw.rmse:.4f} rad"
        )
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from locmap.sensorlog import write_sensorlog
    from locmap.testing import make_synthetic_log

    if args.world != "synthetic-loop":
        raise NotAvailableError(
            f"world {args.world!r}: the pybullet simulation is not built yet; "
            "only the synthetic test world 'synthetic-loop' is available"
        )
    log = make_synthetic_log(seed=args.seed, n_steps=args.steps)
    out = write_sensorlog(args.out, log)
    print(
        f"synthetic-loop: {log.n_steps} steps, {len(log.landmarks)} landmark observations -> {out}"
    )
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from locmap.study.cli import run_from_args

    return run_from_args(args)


def _cmd_bench_all(args: argparse.Namespace) -> int:
    from locmap.bench import run_benchmarks

    run_benchmarks(quick=args.quick, skip=args.skip or ())
    return 0


def _run_bench(name: str):
    """The handler of a benchmark without options of its own (``--quick`` only)."""

    def run(args: argparse.Namespace) -> int:
        from locmap.bench import BENCHMARKS, json_line

        for row in BENCHMARKS.get(name)(quick=args.quick):
            print(json_line(row), flush=True)
        return 0

    return run


def _pending(name: str, what: str):
    def run(args: argparse.Namespace) -> int:
        raise NotAvailableError(f"'locmap {name}' needs {what}, which is not built yet")

    return run


def _add_provided(sub, name: str, module: str, what: str) -> None:
    """Add subcommand ``name`` from its provider module, or a 'not built yet' stub."""
    configure = _provider(module, f"configure_{name.replace('-', '_')}")
    label = name
    if configure is None:
        # no option prefix: whatever follows (``--config x``) is swallowed as positionals, so
        # the command reaches its one-line message instead of an argparse error
        p = sub.add_parser(
            name, help=f"(not built yet: needs {what})", prefix_chars="\x00", add_help=False
        )
        p.add_argument("args", nargs="*", help=argparse.SUPPRESS)
        p.set_defaults(func=_pending(label, what))
        _PENDING[label] = what
    else:
        p = sub.add_parser(name, help=(configure.__doc__ or "").strip().split("\n")[0])
        p.set_defaults(func=configure(p))


def _add_synthetic_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="write an exploration SensorLog",
        description="Write an exploration SensorLog. Until the pybullet worlds exist, only "
        "the synthetic test world is available: "
        "locmap simulate --world synthetic-loop --out run.h5",
    )
    p.add_argument("--world", required=True, help="world id, e.g. synthetic-loop")
    p.add_argument("--out", required=True, help="SensorLog HDF5 file to write")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--steps", type=int, default=600, help="number of steps (synthetic world)")
    p.set_defaults(func=_cmd_simulate)


def _add_bench(sub) -> None:
    """``locmap bench WHAT|all``: one subcommand per registered benchmark, and ``all``."""
    from locmap.bench import BENCHMARKS

    bench = sub.add_parser(
        "bench",
        help="benchmarks; each prints one JSON object per line",
        description="Benchmarks, one JSON object per line. `locmap bench all` runs every one "
        "with its defaults (or --quick: small sizes) and prints JSON lines only. "
        "Examples: locmap bench localize --log run.h5; locmap bench all --quick",
    )

    def one_line_error(message: str):  # an unknown WHAT: one line, exit 2, no usage
        bench.exit(2, f"locmap bench: error: {message}\n")

    bench.error = one_line_error
    what = bench.add_subparsers(dest="what", metavar="WHAT")
    what.required = True
    p = what.add_parser(
        "all",
        help="every benchmark below with its defaults; JSON lines only",
        description="Run every registered benchmark with its default options (or --quick) "
        "and print its rows as JSON lines; whatever a benchmark prints itself goes to stderr.",
    )
    p.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    p.add_argument("--skip", action="append", metavar="WHAT", help="do not run (repeatable)")
    p.set_defaults(func=_cmd_bench_all)
    for name in BENCHMARKS.names():
        meta = BENCHMARKS.metadata(name)
        summary = meta.get("summary", "")
        module = meta.get("cli")
        if module is None:
            p = what.add_parser(name, help=summary, description=summary)
            p.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
            p.set_defaults(func=_run_bench(name))
            continue
        configure = _provider(module, f"configure_bench_{name.replace('-', '_')}")
        if configure is None:
            needs = meta.get("needs", module)
            p = what.add_parser(
                name,
                help=f"(not built yet: needs {needs})",
                prefix_chars="\x00",
                add_help=False,
            )
            p.add_argument("args", nargs="*", help=argparse.SUPPRESS)
            p.set_defaults(func=_pending(f"bench {name}", needs))
            _PENDING[f"bench {name}"] = needs
        else:
            p = what.add_parser(name, help=summary)
            p.set_defaults(func=configure(p))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``locmap`` command."""
    from locmap import __version__

    parser = OneLineArgumentParser(
        prog="locmap",
        description="Localization error -> map error -> traversability: a research framework.",
    )
    parser.add_argument("--version", action="version", version=f"locmap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    _PENDING.clear()

    p = sub.add_parser(
        "demo",
        help="run the demo study (lunar-demo-v3, the true map and seven localizers, compact CNN, "
        "baselines, 95 %% intervals)",
        description="Run the demo study: the built-in study-demo (data/configs/study-demo.toml "
        "spells it out) on lunar-demo-v3 with its shipped trials (a sample re-simulated first), "
        "print its summary table, where the plots are and the headline: the CNN on the true map "
        "against the worst localizer's map, and the CNN's lead over the best baseline on the "
        "true map scored 5-fold. "
        "A re-run reuses every finished stage. Example: locmap demo --set seeds=[0,1]",
    )
    from locmap.study.cli import add_study_arguments

    add_study_arguments(p, config_required=False)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("localizers", help="list the registered localizers")
    p.add_argument("-v", "--verbose", action="store_true", help="show parameters and defaults")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_localizers)

    p = sub.add_parser(
        "localize",
        help="run a localizer over a SensorLog, write a TUM trajectory, print its ATE",
        description="Run a localizer over a SensorLog (HDF5) and write its trajectory as a "
        "TUM file. Example: locmap localize --log run.h5 --localizer perturbed-truth "
        "--param drift_xy_per_m=0.05 --out traj.tum",
    )
    p.add_argument("--log", required=True, help="SensorLog HDF5 file")
    p.add_argument("--localizer", required=True, help="registered name (see `locmap localizers`)")
    p.add_argument("--out", required=True, help="TUM trajectory to write")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="localizer parameter")
    p.add_argument("--seed", type=seed, default=0, help="seed in [0, 2**32 - 1] (0)")
    p.add_argument("--cov-out", help="also write the (N, 3, 3) covariances as .npy")
    p.add_argument("--reference", help="TUM trajectory to score against (default: the log's truth)")
    p.add_argument(
        "--max-dt",
        type=positive_float,
        default=0.01,
        help="timestamp matching tolerance in s (0.01)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_cmd_localize)

    _add_bench(sub)
    if _provider(_PROVIDED["simulate"][0], "configure_simulate") is None:
        _add_synthetic_simulate(sub)
    for name, (module, what) in _PROVIDED.items():
        if name not in sub.choices:
            _add_provided(sub, name, module, what)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``locmap`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    install_sigterm_handler()
    try:
        return int(args.func(args) or 0)
    except LocmapError as exc:
        # one line, whatever a wrapped library message holds
        message = " ".join(str(exc).split())
        print(f"locmap {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("locmap: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
