"""Shipped trial sets: a world's labels as package data, checked against the physics.

A trial's outcome depends only on the terrain, the rover and the procedure (the world id
fixes all three), so a collection made once can ship with the package and spare a demo its
collection time. It ships without the odometry traces (a study reads starts, outcomes and
times only). Before a shipped set is used, :func:`verify_trials` re-simulates a random
sample of its trials on this machine and refuses the file when any differs: a tampered file,
a changed world, or a physics build that does not reproduce the labels.

Shipped sets live in ``traversability/shipped/<world id>.trials.h5``; ``locmap collect``
makes one (then :func:`strip_for_shipping`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np

from locmap.errors import ConfigError, InputError

__all__ = [
    "SHIPPED_DIR",
    "TIME_TOLERANCE_S",
    "shipped_trials_path",
    "strip_for_shipping",
    "verify_trials",
]

#: Where the package's shipped trial sets are.
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "shipped"

#: A re-simulated time may differ from the file's by this much (a different CPU may round a
#: contact differently; the outcomes must agree exactly).
TIME_TOLERANCE_S = 0.05

#: Start poses may differ by this much (m, rad).
POSE_TOLERANCE = 1e-3


def shipped_trials_path(world_id: str) -> Path:
    """The shipped trial set of a registered world (raises when there is none)."""
    path = SHIPPED_DIR / f"{world_id}.trials.h5"
    if not path.is_file():
        have = sorted(p.name.removesuffix(".trials.h5") for p in SHIPPED_DIR.glob("*.trials.h5"))
        raise ConfigError(
            f"trials.shipped: no shipped trial set for world {world_id!r} (shipped: "
            f"{', '.join(have) or 'none'}); collect its trials instead (trials.shipped = 'never')"
        )
    return path


def strip_for_shipping(trialset):
    """The TrialSet without its odometry traces (what a shipped set holds)."""
    n = len(trialset)
    return dataclasses.replace(
        trialset,
        odom_offsets=np.zeros(n + 1, np.int64),
        odometry=np.zeros((0, trialset.odometry.shape[1]), np.float64),
    )


def verify_trials(
    trialset,
    world,
    *,
    n: int = 12,
    seed: int = 0,
    params=None,
    source: str | os.PathLike = "trials",
) -> dict:
    """Re-simulate ``n`` random trials of ``trialset`` and compare them with the file.

    Parameters
    ----------
    trialset : TrialSet
    world : str, os.PathLike or WorldSpec
        The world the trials claim (its id must be ``trialset.world_id``).
    n : int
        Trials to re-simulate (all when the set is smaller); 0 checks nothing.
    seed : int
        Picks the sample.
    params : TrialParams, optional
    source : path
        Named in the error.

    Returns
    -------
    dict
        ``checked`` (trial ids), ``max_time_diff_s``.

    Raises
    ------
    InputError
        Naming the file and the first trial that differs (outcome, failure type, start pose
        or time beyond :data:`TIME_TOLERANCE_S`), or a world that is not the file's.
    """
    from locmap.sim.registry import world_spec
    from traversability.data.collection import plan_world
    from traversability.data.trials import TrialRunner

    spec = world_spec(world)
    if trialset.world_id != spec.id:
        raise InputError(f"{source}: trials of world {trialset.world_id!r}, not {spec.id!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise InputError(f"verify: expected an integer >= 0, got {n!r}")
    planned = {s.trial_id: s for s in plan_world(spec)}
    unknown = [int(t) for t in trialset.trial_id if int(t) not in planned]
    if unknown:
        raise InputError(f"{source}: trial {unknown[0]} is not in world {spec.id!r}'s plan")
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(len(trialset), size=min(n, len(trialset)), replace=False))
    runner = TrialRunner(spec, params)
    worst = 0.0
    names = trialset.fail_type_names
    try:
        for i in rows:
            tid = int(trialset.trial_id[i])
            got = runner(planned[tid])
            want = (bool(trialset.success[i]), str(names[i]))
            if (got.success, got.fail_type) != want:
                raise InputError(
                    f"{source}: trial {tid} re-simulated as {_outcome(got.success, got.fail_type)}"
                    f", the file says {_outcome(*want)}: the trials are not this world's "
                    "(tampered, or another physics); collect them instead"
                )
            pose_diff = float(np.max(np.abs(np.asarray(got.start_pose) - trialset.start_pose[i])))
            if pose_diff > POSE_TOLERANCE:
                raise InputError(
                    f"{source}: trial {tid} started {pose_diff:.3g} away from the file's start "
                    "pose; the trials are not this world's"
                )
            t_file, t_sim = float(trialset.time_s[i]), float(got.time_s)
            if math.isfinite(t_file) or math.isfinite(t_sim):
                d = abs(t_sim - t_file)
                if not math.isfinite(d) or d > TIME_TOLERANCE_S:
                    raise InputError(
                        f"{source}: trial {tid} took {t_sim:.3f} s re-simulated, the file says "
                        f"{t_file:.3f} s; the trials are not this world's"
                    )
                worst = max(worst, d)
    finally:
        runner.close()
    return {"checked": [int(trialset.trial_id[i]) for i in rows], "max_time_diff_s": worst}


def _outcome(success: bool, fail_type: str) -> str:
    return "traversable" if success else f"a failure ({fail_type})"


def ship(trials_path: str | os.PathLike) -> Path:
    """Write a collection's TrialSet, stripped, as its world's shipped set; returns the path.

    ``python -m traversability.data.shipped <collection>/trials.h5`` (after ``locmap collect
    --world <id> --out <collection>``).
    """
    from traversability.data.trialset_io import read_trialset, write_trialset

    ts = read_trialset(trials_path)
    out = SHIPPED_DIR / f"{ts.world_id}.trials.h5"
    SHIPPED_DIR.mkdir(exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    write_trialset(tmp, strip_for_shipping(ts))
    os.replace(tmp, out)
    return out


if __name__ == "__main__":  # pragma: no cover - the maintainers' tool
    import sys

    if len(sys.argv) != 2:
        sys.exit("usage: python -m traversability.data.shipped <collection>/trials.h5")
    print(ship(sys.argv[1]))
