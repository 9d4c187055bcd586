"""The accuracy side of the SLAM benchmark: Monte Carlo runs over the scenarios.

:func:`bench_accuracy` and :func:`bench_log` (re-exported by :mod:`slam.bench`, which
documents the benchmark), the scenarios they run (:data:`SCENARIOS`) and the step-by-step
runner that the cost benchmarks share (:func:`run_steps`).
"""

from __future__ import annotations

import time

import numpy as np

from locmap.errors import ConfigError
from locmap.localization import initial_estimate, iter_steps
from locmap.metrics import chi2_bounds
from locmap.parallel import map_tasks, spawn_seeds
from locmap.sensorlog import SensorLog, SensorNoise
from locmap.trajectory import Trajectory

__all__ = [
    "ACCURACY_LOCALIZERS",
    "DEFAULT_SCENARIOS",
    "SCENARIOS",
    "SLAM_LOCALIZERS",
    "bench_accuracy",
    "bench_log",
    "run_steps",
    "scenario_log",
]

#: The SLAM localizers (and the dead-reckoning reference) the benchmarks compare.
SLAM_LOCALIZERS = ("dead-reckoning", "ekf-slam", "fastslam1", "fastslam2", "isam2")
#: What the accuracy benchmark compares: beside them, EKF-SLAM with first-estimates
#: Jacobians (``ekf-slam-fej``: ``EKFSlam(fej=True)``), for its consistency.
ACCURACY_LOCALIZERS = (*SLAM_LOCALIZERS[:2], "ekf-slam-fej", *SLAM_LOCALIZERS[2:])

#: Scenarios of :func:`bench_accuracy` (see :mod:`slam.scenarios`): PythonRobotics' EKF-SLAM
#: example as it runs it (first observation after the first move, no lateral odometry
#: noise), the same with the landmarks also observed at step 0 from the exactly known start,
#: this benchmark's scenario before issue 19 (step 0 observed and lateral odometry noise: the
#: earlier rows, bit for bit), and the FastSLAM examples' scenario.
SCENARIOS = ("pythonrobotics", "pythonrobotics-step0", "pythonrobotics-v1", "fastslam")

#: What :func:`bench_accuracy` runs by default.
DEFAULT_SCENARIOS = ("pythonrobotics", "pythonrobotics-step0", "fastslam")


def _make(name: str, noise: SensorNoise, association: str):
    if name == "dead-reckoning":
        from locmap.localizers import DeadReckoning

        return DeadReckoning(noise=noise)
    if name in ("ekf-slam", "ekf-slam-fej"):
        from slam.ekf import EKFSlam

        return EKFSlam(noise=noise, association=association, fej=name == "ekf-slam-fej")
    if name in ("fastslam1", "fastslam2"):
        from slam.fastslam import FastSLAM1, FastSLAM2

        cls = FastSLAM1 if name == "fastslam1" else FastSLAM2
        return cls(noise=noise, association=association)
    if name == "isam2":
        from slam.isam import ISAM2Slam

        return ISAM2Slam(noise=noise, association=association)
    raise ValueError(name)


def run_steps(log: SensorLog, loc, seed: int):
    """Run ``loc`` over ``log`` step by step, as :func:`locmap.localization.run_localizer`.

    Returns the trajectory (a smoother's refined one when ``finalize`` gives it, else the
    per-step estimates, with their height when they have one), the per-step (causal)
    estimates ``(N, 3)`` and covariances ``(N, 3, 3)`` that ``step`` returned, and the
    wall-clock and CPU seconds of each step ``(N,)``.
    """
    loc.reset(initial_estimate(log), seed=seed)
    n = log.n_steps
    est = np.zeros((n, 3))
    z = np.zeros(n)
    covs = np.zeros((n, 3, 3))
    times = np.zeros(n)
    cpu = np.zeros(n)
    for st in iter_steps(log):
        t0, c0 = time.perf_counter(), time.process_time()
        e = loc.step(st)
        times[st.index] = time.perf_counter() - t0
        cpu[st.index] = time.process_time() - c0
        est[st.index] = e.se2
        covs[st.index] = e.cov
        if e.z is not None:
            z[st.index] = e.z
    traj = loc.finalize()
    if traj is None:
        traj = Trajectory.from_se2(
            log.t, est, z=z, roll_rad=log.imu_rpy[:, 0], pitch_rad=log.imu_rpy[:, 1]
        )
    return traj, est, covs, times, cpu


def _score(log: SensorLog, name: str, association: str, seed: int, true_lm) -> dict:
    from slam.evaluate import score_run

    loc = _make(name, log.noise, association)
    traj, est, covs, times, _ = run_steps(log, loc, seed)
    lm = loc.landmark_map()[0] if hasattr(loc, "landmark_map") else None
    # est: the per-step (causal) estimates; traj: the smoothed trajectory of a smoother
    row = score_run(log, traj, covs, lm, true_landmarks=true_lm, filtered_se2=est)
    if lm is None:  # no map (dead reckoning): the same columns, empty
        for key in ("lm_rmse_m", "lm_matched", "lm_spurious", "lm_estimated"):
            row[key] = float("nan")
        row["lm_true"] = len(true_lm)
    row["ms_per_step"] = 1e3 * float(np.mean(times))
    return row


def scenario_log(scenario: str, seed: int, *, known_association: bool = True) -> SensorLog:
    """The log of one of :data:`SCENARIOS` for ``seed``."""
    from slam import scenarios as sc

    if scenario == "pythonrobotics":
        return sc.pythonrobotics_log(seed, known_association=known_association)
    if scenario == "pythonrobotics-step0":
        return sc.pythonrobotics_log(
            seed, known_association=known_association, observe_at_start=True
        )
    if scenario == "pythonrobotics-v1":
        return sc.pythonrobotics_log(
            seed, known_association=known_association, observe_at_start=True, lateral_noise=True
        )
    if scenario == "fastslam":
        return sc.fastslam_log(seed, known_association=known_association)
    raise ConfigError(f"slam benchmark: unknown scenario {scenario!r}; choose from {SCENARIOS}")


def _accuracy_task(item) -> list[dict]:
    from slam.evaluate import observed_landmarks

    seed, association, names, scenario = item
    log = scenario_log(scenario, seed, known_association=association == "known")
    ref = log if association == "known" else scenario_log(scenario, seed)
    true_lm = observed_landmarks(log, ref)
    rows = []
    for name in names:
        assoc = "known" if association == "known" else "nn"
        row = _score(log, name, assoc, seed, true_lm)
        row.update(localizer=name, association=association, seed=seed, scenario=scenario)
        rows.append(row)
    return rows


def bench_accuracy(
    n_runs: int = 50,
    *,
    seed: int = 0,
    associations=("known", "nn"),
    localizers=ACCURACY_LOCALIZERS,
    scenarios=DEFAULT_SCENARIOS,
    workers: int = 1,
    progress: bool | None = None,
) -> list[dict]:
    """Monte Carlo accuracy on the PythonRobotics-like scenarios (see :mod:`slam.scenarios`).

    Parameters
    ----------
    n_runs : int
        Monte Carlo runs (seeds) per scenario and association; every localizer runs on the
        same logs.
    seed : int
    associations : sequence of {"known", "nn"}
    localizers : sequence of str
        Of :data:`ACCURACY_LOCALIZERS`.
    scenarios : sequence of str
        Of :data:`SCENARIOS`.
    workers : int
    progress : bool, optional

    Returns
    -------
    list of dict
        One row per (scenario, association, localizer): means over the runs of ``ate_m``
        (the localizer's trajectory: iSAM2's smoothed one), ``ate_causal_m`` (its per-step
        estimates), their SE(2)-aligned ``ate_se2_m`` and ``ate_se2_causal_m``, ``rpe_m``,
        ``lm_rmse_m``, ``lm_spurious``, ``nees`` (per-run mean pose NEES of the per-step
        estimates, whose 95 % band for a consistent filter over ``n_runs`` runs is
        ``nees_lo``..``nees_hi``), ``ms_per_step``, and ``ate_vs_dr`` (dead reckoning's
        mean ATE over this one's), with ``smoothed`` saying whether ``ate_m`` is of a
        smoothed trajectory.
    """
    bad = sorted(set(scenarios) - set(SCENARIOS))
    if bad:
        raise ConfigError(f"slam benchmark: unknown scenario(s) {bad}; choose from {SCENARIOS}")
    seeds = spawn_seeds(seed, n_runs)
    items = [(s, a, tuple(localizers), sc) for sc in scenarios for a in associations for s in seeds]
    results = map_tasks(_accuracy_task, items, workers=workers, progress=progress, desc="slam mc")
    flat = [r for rows in results for r in rows]
    lo, hi = chi2_bounds(3, n_runs)
    out = []
    for sc in scenarios:
        for a in associations:
            group = [r for r in flat if r["association"] == a and r["scenario"] == sc]
            out += _aggregate(group, sc, a, localizers, lo, hi)
    return out


#: Columns of :func:`bench_accuracy` averaged over the runs.
_MEAN_KEYS = (
    "ate_m",
    "ate_causal_m",
    "ate_se2_m",
    "ate_se2_causal_m",
    "rpe_m",
    "lm_rmse_m",
    "lm_spurious",
    "nees",
)


def _aggregate(group: list[dict], scenario: str, association: str, localizers, lo, hi):
    dr = [r["ate_m"] for r in group if r["localizer"] == "dead-reckoning"]
    out = []
    for name in localizers:
        rows = [r for r in group if r["localizer"] == name]
        agg = {"bench": "slam_accuracy", "scenario": scenario, "association": association}
        agg.update(localizer=name, runs=len(rows), smoothed=name == "isam2")
        for key in _MEAN_KEYS:
            vals = np.array([r[key] for r in rows if key in r], dtype=float)
            ok = vals[np.isfinite(vals)]  # NaN where a run has none (dead reckoning's map)
            agg[key] = float(ok.mean()) if ok.size else float("nan")
        agg["lm_true"] = float(np.mean([r.get("lm_true", 0) for r in rows]))
        agg["nees_lo"], agg["nees_hi"] = lo, hi
        agg["ms_per_step"] = float(np.mean([r["ms_per_step"] for r in rows]))
        agg["ate_vs_dr"] = float(np.mean(dr) / agg["ate_m"]) if dr else float("nan")
        out.append(agg)
    return out


def bench_log(log: SensorLog, *, seed: int = 0, localizers=SLAM_LOCALIZERS) -> list[dict]:
    """Accuracy of each localizer on one SensorLog (association: known if ids, else nn)."""
    from slam.evaluate import observed_landmarks

    association = "known" if np.all(log.landmarks.id >= 0) else "nn"
    true_lm = observed_landmarks(log)
    rows = []
    for name in localizers:
        row = {"bench": "slam_log", "world": log.world_id, "association": association}
        row["localizer"] = name
        row.update(_score(log, name, association, seed, true_lm))
        rows.append(row)
    return rows
