"""Benchmarks: the registry, the one timer and memory helper, and the core's benchmarks.

:data:`BENCHMARKS` is where every ``locmap bench WHAT`` comes from; :func:`best_of` and
:func:`peak_rss_mb` are the timer and the peak-memory helper that every bench module uses.

Convention (one for every package): a package's ``bench.py`` holds functions

    bench_<what>(*, quick: bool = False, **options) -> list[dict]

whose rows are JSON-able and each carry ``"bench"`` (what the row measures). ``quick`` picks
small sizes (a smoke run, not the reported figures); every option has a default, so
``locmap bench all`` runs each with no arguments. A benchmark is registered in
:data:`BENCHMARKS` by name with a lazy ``"module:function"`` reference and a one-line
``summary``; its command-line options, if any, come from ``configure_bench_<what>(parser)``
in the module named by the ``cli`` metadata (a module that is cheap to import), which adds
its arguments and returns ``handler(args) -> int``. A package outside this tree adds a
benchmark through the entry-point group ``locmap.benchmarks``.

This module is cheap to import: numpy and the domain packages load inside the functions.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, TextIO

from locmap.registry import Registry

__all__ = [
    "BENCHMARKS",
    "bench_io",
    "bench_localize",
    "bench_metrics",
    "best_of",
    "configure_bench_localize",
    "format_table",
    "json_line",
    "peak_rss_mb",
    "reset_peak_rss",
    "run_benchmarks",
]

#: Every benchmark by name: lazy ``bench_<what>`` functions with ``summary`` (one line),
#: ``cli`` (the module defining ``configure_bench_<what>``, optional) and ``needs`` (what
#: the benchmark needs, for the message when its package is missing).
BENCHMARKS: Registry[Callable[..., list[dict]]] = Registry(
    "benchmark", entry_point_group="locmap.benchmarks"
)

_BUILTIN = (
    # name, function, summary, cli module, needs
    (
        "collect",
        "traversability.bench:bench_collect",
        "trial collection: trials/s per process and with 2 workers, strip rate, class balance",
        "traversability.bench",
        "traversability trial collection (traversability)",
    ),
    (
        "io",
        "locmap.bench:bench_io",
        "TUM trajectory and SensorLog (HDF5) write and read rates",
        None,
        "the core",
    ),
    (
        "localize",
        "locmap.bench:bench_localize",
        "ms per step and ATE of every registered localizer over a SensorLog",
        "locmap.bench",
        "the core",
    ),
    (
        "mapping",
        "mapping.bench:bench_mapping",
        "grid / octree points/s, hole filling, peak memory, map error against drift",
        "mapping.cli",
        "the mapping stack (mapping)",
    ),
    (
        "metrics",
        "locmap.bench:bench_metrics",
        "ATE (SE(3) alignment) and RPE cost on a 20k-pose trajectory",
        None,
        "the core",
    ),
    (
        "models",
        "traversability.bench_models:bench_models",
        "every traversability CNN and baseline on one split: accuracy, AUC, RMSE, strips/s",
        "traversability.bench",
        "the traversability models (traversability)",
    ),
    (
        "rssi",
        "rssi.bench:bench_rssi",
        "BP, ELM, FPG, EP-FPG, kNN, random forest on UCI Wi-Fi and synthetic BLE",
        "rssi.cli",
        "the RSSI networks (rssi)",
    ),
    (
        "sim",
        "locmap.sim.bench:bench_sim",
        "physics rate, world builds and memory, exploration, depth frames per second",
        "locmap.sim.cli",
        "the pybullet simulation (locmap.sim)",
    ),
    (
        "slam",
        "slam.bench:bench_slam",
        "SLAM accuracy (Monte Carlo), EKF / FastSLAM scaling, iSAM2 step cost",
        "slam.cli",
        "the SLAM localizers (slam)",
    ),
    (
        "strips",
        "traversability.bench:bench_strips",
        "strip cutting: bilinear and Clough-Tocher strips/s and their difference",
        "traversability.bench",
        "traversability strips (traversability)",
    ),
)
for _name, _ref, _summary, _cli, _needs in _BUILTIN:
    BENCHMARKS.register(_name, _ref, lazy=True, summary=_summary, cli=_cli, needs=_needs)
del _name, _ref, _summary, _cli, _needs


# ---------------------------------------------------------------------- shared helpers


def best_of(
    fn: Callable[[], Any], repeats: int = 3, *, cpu: bool = False, statistic: str = "min"
) -> float | tuple[float, float]:
    """Seconds of the fastest of ``repeats`` calls of ``fn()``.

    The fastest call is the steadiest wall-clock figure on a shared machine (the others
    include time the scheduler gave to other processes).

    Parameters
    ----------
    fn : callable
        Called with no arguments; its result is discarded.
    repeats : int
        At least 1.
    cpu : bool
        Also return this process's CPU seconds, each figure its own best over the calls.
    statistic : {"min", "median"}
        "median" for figures that are compared with a median measured elsewhere.

    Returns
    -------
    float or (float, float)
        Wall seconds, or ``(wall, cpu)`` with ``cpu=True``.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    import statistics  # not at the top: 10 ms of imports that the command line does not need

    pick = {"min": min, "median": statistics.median}[statistic]
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return (pick(walls), pick(cpus)) if cpu else pick(walls)


def peak_rss_mb() -> float:
    """Peak resident memory of this process (since the last :func:`reset_peak_rss`), MiB.

    Linux's ``VmHWM``, which, unlike ``ru_maxrss``, is not inherited by a forked child and
    can be reset; ``ru_maxrss`` elsewhere.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def reset_peak_rss() -> bool:
    """Restart the peak-memory count (Linux >= 4.0); False where the system cannot."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _strict(obj: Any) -> Any:
    """``obj`` with numpy values as Python ones and non-finite floats as None."""
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy scalar / array
        return _strict(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def json_line(row: dict) -> str:
    """One row as strict JSON (NaN and infinities as null: "no value")."""
    return json.dumps(_strict(row))


def format_table(rows: list[dict]) -> str:
    """A Markdown table of result rows (floats with 4 significant digits)."""
    if not rows:
        return "(no results)"
    cols = list(rows[0])

    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send whatever is printed to stdout (by Python or by C code: pybullet) to stderr."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)  # the process's stdout, whatever sys.stdout is now
    except OSError:
        saved = None
    if saved is not None:
        _flush_c_stdout()
        os.dup2(2, 1)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        if saved is not None:
            _flush_c_stdout()
            os.dup2(saved, 1)
            os.close(saved)


def _flush_c_stdout() -> None:
    """Flush the C library's stdout buffer (text a C extension printed but not yet wrote)."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


def run_benchmarks(
    names: Sequence[str] | None = None,
    *,
    quick: bool = False,
    skip: Iterable[str] = (),
    file: TextIO | None = None,
) -> int:
    """Run benchmarks with their default options; print their rows as JSON lines.

    Only the rows go to ``file``: what a benchmark prints itself (and the ``# name`` line
    before each one) goes to stderr, so that the output is JSON lines only.

    Parameters
    ----------
    names : sequence of str, optional
        Registered names; all of them, sorted, by default.
    quick : bool
        Small sizes (a smoke run).
    skip : iterable of str
        Names not to run.
    file : text stream, optional
        stdout by default.

    Returns
    -------
    int
        The number of rows printed.

    Raises
    ------
    UnknownNameError
        A name in ``names`` or ``skip`` that is not registered.
    """
    skip = set(skip)
    for name in [*(names or ()), *sorted(skip)]:
        BENCHMARKS.get(name)  # unknown names fail before anything runs
    n = 0
    for name in names or BENCHMARKS.names():
        if name in skip:
            continue
        print(f"# {name}", file=sys.stderr, flush=True)
        with _stdout_to_stderr():
            rows = BENCHMARKS.get(name)(quick=quick)
        out = file or sys.stdout
        for row in rows:
            print(json_line(row), file=out, flush=True)
        n += len(rows)
    return n


# ---------------------------------------------------------------------- core benchmarks


def bench_localize(
    log=None,
    names: list[str] | None = None,
    *,
    quick: bool = False,
    repeats: int | None = None,
    seed: int = 0,
    params: dict | None = None,
) -> list[dict]:
    """Time each localizer over a log: best-of-``repeats`` milliseconds per step and ATE.

    Parameters
    ----------
    log : path, SensorLog or None
        None uses the synthetic loop log (600 steps; 150 with ``quick``).
    names : list of str, optional
        Registered names; all by default.
    quick : bool
        The short synthetic log and one repeat.
    repeats : int, optional
        Runs per localizer (3; 1 with ``quick``).
    seed : int
    params : dict, optional
        Keyword arguments of the one localizer in ``names`` (checked before the log is read;
        the row carries them).

    Returns
    -------
    list of dict
        One ``localize`` row per localizer: ``ms_per_step``, ``ate_rmse_m``.
    """
    from locmap.errors import ConfigError
    from locmap.localization import (
        available_localizers,
        check_localizer_params,
        make_localizer,
        run_localizer,
    )
    from locmap.metrics import ate
    from locmap.outputs import check_seed
    from locmap.sensorlog import SensorLog, read_sensorlog

    if repeats is None:
        repeats = 1 if quick else 3
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ConfigError(f"repeats: expected an integer >= 1, got {repeats!r}")
    seed = check_seed(seed, name="seed")
    params = dict(params or {})
    if params:
        if not names or len(names) != 1:
            raise ConfigError("params: name exactly one localizer to pass parameters to")
        check_localizer_params(names[0], params)
    if log is None:
        from locmap.testing import make_synthetic_log

        log = make_synthetic_log(seed=seed, n_steps=150 if quick else 600)
    elif not isinstance(log, SensorLog):
        log = read_sensorlog(log, frames=False)
    truth = log.truth_trajectory()
    rows = []
    for name in names or available_localizers():
        loc = make_localizer(name, log=log, **params)
        last = {}

        def run(loc=loc, last=last):
            last["traj"], _ = run_localizer(log, loc, seed=seed, progress=False)

        seconds = best_of(run, repeats)
        rows.append(
            {
                "bench": "localize",
                "localizer": name,
                "steps": log.n_steps,
                "ms_per_step": 1e3 * seconds / log.n_steps,
                "ate_rmse_m": ate(last["traj"], truth).translation.rmse,
                **({"params": params} if params else {}),
            }
        )
    return rows


def configure_bench_localize(parser: argparse.ArgumentParser):
    """Add the options of ``locmap bench localize``; return its handler."""
    from locmap.arguments import positive_int

    parser.description = (
        "Time every localizer (or those named) over a SensorLog: best-of-N milliseconds per "
        "step and ATE RMSE, one JSON object per line. Example: locmap bench localize --log run.h5"
    )
    parser.add_argument("--log", help="SensorLog HDF5 file (default: the synthetic loop log)")
    parser.add_argument("--localizer", action="append", help="name (repeatable; default: all)")
    parser.add_argument(
        "--repeats", type=positive_int, help="runs per localizer (3; 1 with --quick)"
    )
    parser.add_argument("--quick", action="store_true", help="a short log and one repeat")
    parser.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="a parameter of the one --localizer (repeatable; TOML values)",
    )

    def run(args: argparse.Namespace) -> int:
        from locmap.config import parse_params

        rows = bench_localize(
            args.log,
            args.localizer or None,
            quick=args.quick,
            repeats=args.repeats,
            params=parse_params(args.param),
        )
        for row in rows:
            print(json.dumps(row))
        return 0

    return run


def _synthetic_log(quick: bool, steps: int | None):
    from locmap.testing import make_synthetic_log

    return make_synthetic_log(seed=0, n_steps=steps or (2000 if quick else 20000), n_landmarks=100)


def bench_io(*, quick: bool = False, steps: int | None = None, repeats: int = 3) -> list[dict]:
    """TUM and SensorLog write / read, best of ``repeats``, on a synthetic loop log.

    Parameters
    ----------
    quick : bool
        2000 steps instead of 20000.
    steps : int, optional
        Length of the log (20000).
    repeats : int

    Returns
    -------
    list of dict
        A ``tum_io`` row (poses/s) and a ``sensorlog_io`` row (seconds, file size).
    """
    import tempfile
    from pathlib import Path

    from locmap.sensorlog import read_sensorlog, write_sensorlog
    from locmap.trajectory import read_tum, write_tum

    log = _synthetic_log(quick, steps)
    traj = log.truth_trajectory()
    with tempfile.TemporaryDirectory() as tmp:
        tum = Path(tmp) / "t.tum"
        h5 = Path(tmp) / "log.h5"
        w = best_of(lambda: write_tum(tum, traj), repeats)
        r = best_of(lambda: read_tum(tum), repeats)
        rows = [
            {
                "bench": "tum_io",
                "poses": len(traj),
                "write_poses_per_s": len(traj) / w,
                "read_poses_per_s": len(traj) / r,
            }
        ]
        w = best_of(lambda: write_sensorlog(h5, log), repeats)
        r = best_of(lambda: read_sensorlog(h5), repeats)
        rows.append(
            {
                "bench": "sensorlog_io",
                "steps": log.n_steps,
                "landmark_obs": len(log.landmarks),
                "write_s": w,
                "read_s": r,
                "file_mb": h5.stat().st_size / 1e6,
            }
        )
    return rows


def bench_metrics(*, quick: bool = False, steps: int | None = None, repeats: int = 3) -> list[dict]:
    """ATE (SE(3) alignment) and RPE (5 m) of a trajectory against itself, best of ``repeats``.

    Parameters
    ----------
    quick : bool
        2000 poses instead of 20000.
    steps : int, optional
        Poses (20000).
    repeats : int

    Returns
    -------
    list of dict
        One ``metrics`` row: ``ate_se3_ms``, ``rpe_5m_ms``.
    """
    from locmap.metrics import ate, rpe

    traj = _synthetic_log(quick, steps).truth_trajectory()
    a = best_of(lambda: ate(traj, traj, align="se3"), repeats)
    b = best_of(lambda: rpe(traj, traj, delta=5.0, delta_unit="m"), repeats)
    return [{"bench": "metrics", "poses": len(traj), "ate_se3_ms": 1e3 * a, "rpe_5m_ms": 1e3 * b}]
