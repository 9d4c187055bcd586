"""``locmap study`` and ``locmap demo`` (providers for :mod:`locmap.cli`; cheap to import)."""

from __future__ import annotations

import argparse

from locmap.arguments import positive_int, seed

__all__ = ["add_study_arguments", "configure_study", "run_from_args"]


def add_study_arguments(p: argparse.ArgumentParser, *, config_required: bool) -> None:
    """Add the options that ``locmap study`` and ``locmap demo`` share to ``p``."""
    p.add_argument(
        "--config",
        required=config_required,
        help="study TOML (data/configs/study-*.toml)"
        + ("" if config_required else "; default: the built-in study-demo"),
    )
    p.add_argument(
        "--results",
        default="results",
        help="results folder (default: results): the study writes only <results>/<name>/ "
        "and the stage cache <results>/cache/ in it; an earlier run's folders continue",
    )
    p.add_argument(
        "--cache", help="stage cache folder (default: <results>/cache, shared by studies)"
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into a <results>/<name>/ folder that is not a study's results, or a "
        "cache folder that holds files (only the study's own files are replaced)",
    )
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key")
    p.add_argument(
        "--workers", type=positive_int, help="processes (overrides the config's workers)"
    )
    p.add_argument("--scheduler", help="Dask scheduler address, or 'local-cluster' (overrides)")
    p.add_argument("--seed", type=seed, action="append", help="seed(s) (overrides seeds)")


def configure_study(parser: argparse.ArgumentParser):
    """Run a study: worlds x localizers x seeds -> maps -> traversability, cached"""  # noqa: D400 (the CLI help line)
    parser.description = (
        "Run a study (or resume it: finished stages are reused from the cache) and write "
        "<results>/<name>/table.csv, summary.md and plots. Example: locmap study --config "
        "data/configs/study-demo.toml --set trials.max_trials=100 --workers 2"
    )
    add_study_arguments(parser, config_required=True)
    return run_from_args


def run_from_args(args: argparse.Namespace) -> int:
    """Run the study the parsed arguments name, print its summary; returns the exit code."""
    from locmap.config import from_dict, load_config, parse_override, replace
    from locmap.study.config import StudyConfig, resolve_study
    from locmap.study.run import check_results_dir, run_study

    config = load_config(args.config, StudyConfig) if args.config else from_dict(StudyConfig, {})
    overrides = dict(parse_override(item) for item in args.set or ())
    if args.workers is not None:
        overrides["workers"] = args.workers
    if args.scheduler is not None:
        overrides["scheduler"] = args.scheduler
    if args.seed:
        overrides["seeds"] = list(args.seed)
    if overrides:
        config = replace(config, **overrides)
    # the output folders first, then every name and value of the study: all before any work
    inputs = {"--config": args.config}
    inputs.update(
        {f"worlds[{i}]": w for i, w in enumerate(config.worlds) if str(w).endswith(".toml")}
    )
    check_results_dir(
        args.results, config.name, cache_dir=args.cache, force=args.force, inputs=inputs
    )
    resolve_study(config)
    result = run_study(config, args.results, cache_dir=args.cache, progress=None, force=args.force)
    print(result.summary)
    reused, computed = sum(result.cache_hits.values()), sum(result.cache_misses.values())
    print(
        f"\n{config.name}: {len(result.rows)} rows in {result.seconds:.0f} s "
        f"({computed} stages computed, {reused} reused from the cache)"
    )
    if result.stage_seconds:
        spent = sorted(result.stage_seconds.items(), key=lambda kv: -kv[1])
        print("compute by stage (summed over workers): "
              + ", ".join(f"{k} {v:.0f} s" for k, v in spent))  # fmt: skip
    print(f"table:   {result.files['table']}")
    print(f"summary: {result.files['summary']}")
    for name, path in result.files["plots"].items():
        print(f"plot:    {path}  ({name})")
    # the answer in one line per world, last, where a user looks
    for line in result.headlines:
        print(f"\n{line}")
    return 0
