"""The SLAM benchmarks: accuracy over Monte Carlo runs, and cost per update and per step.

Each function returns rows (dicts, JSON-friendly); :func:`bench_slam` (registered as the
``slam`` benchmark: ``locmap bench slam``) runs the selected ones and ``locmap bench slam``
prints them as JSON lines and a table per benchmark. Times are wall-clock
(``*_ms``) and, where it matters, CPU time of this process (``*_cpu_ms``): on a shared,
loaded machine a wall-clock median includes the time the scheduler gave to others.

* :func:`bench_accuracy`: ATE (aligned and not), RPE, landmark error, spurious landmarks and
  mean NEES over Monte Carlo runs of the PythonRobotics-like scenarios (:data:`SCENARIOS`),
  for dead reckoning and the four SLAM localizers, with known and unknown association. The
  ATE is given twice: ``ate_m`` of the localizer's trajectory (iSAM2's smoothed one after
  ``finalize``) and ``ate_causal_m`` of the per-step estimates that ``step`` returned, which
  is what a filter reports and what the smoother knew at each step (equal to ``ate_m`` for
  the filters).
* :func:`bench_log`: the same scores on one given SensorLog (a simulated world's log).
* :func:`bench_ekf_scaling`: EKF update and step cost for K landmarks, with filterpy's dense
  EKF update measured in the same run as the reference.
* :func:`bench_ekf3d_step`: EKF step cost at K landmarks in 3-D mode (range, bearing and
  elevation; state x, y, z, yaw and 3-D landmarks) and in planar mode on the same steps.
* :func:`bench_fastslam_scaling`: FastSLAM cost per step for M particles and K landmarks.
* :func:`bench_isam2`: iSAM2 cost per step over 300-step, 50-landmark logs, planar and 3-D.

The accuracy side (scenarios, Monte Carlo runs, the step-by-step runner) is in
:mod:`slam.bench_mc`.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence

import numpy as np

from locmap.bench import best_of
from locmap.errors import ConfigError
from locmap.localization import LogStep, PoseEstimate
from locmap.sensorlog import SensorLog, SensorNoise
from slam.bench_mc import (
    ACCURACY_LOCALIZERS,
    DEFAULT_SCENARIOS,
    SCENARIOS,
    SLAM_LOCALIZERS,
    bench_accuracy,
    bench_log,
    run_steps,
    scenario_log,
)

__all__ = [
    "ACCURACY_LOCALIZERS",
    "DEFAULT_SCENARIOS",
    "SCENARIOS",
    "SLAM_LOCALIZERS",
    "bench_accuracy",
    "bench_ekf3d_step",
    "bench_ekf_large_log",
    "bench_ekf_scaling",
    "bench_fastslam_scaling",
    "bench_isam2",
    "bench_log",
    "bench_slam",
    "scenario_log",
]

#: The benchmark groups of :func:`bench_slam`.
GROUPS = ("accuracy", "ekf", "fastslam", "isam2")


def _landmark_field(k: int, seed: int):
    """K landmarks around the origin (2..20 m) and their range-bearing observations from it."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(2.0, 20.0, k)
    b = rng.uniform(-np.pi, np.pi, k)
    return np.column_stack([r * np.cos(b), r * np.sin(b)]), np.column_stack([r, b])


def _obs_step(index: int, lms, ids, pose, noise: SensorNoise, rng, odom=(0.1, 0.0, 0.01)):
    from slam.models import observation_model

    z = observation_model(pose, lms[ids])[0]
    z = z + rng.standard_normal(z.shape) * [noise.landmark_range_m, noise.landmark_bearing_rad]
    return LogStep(
        index=index,
        t=0.1 * index,
        odom=np.asarray(odom, dtype=float),
        imu=np.zeros(3),
        landmark_range_m=np.abs(z[:, 0]),
        landmark_bearing_rad=z[:, 1],
        landmark_id=np.asarray(ids, dtype=np.int64),
    )


def bench_ekf_scaling(
    ks=(10, 100, 500, 1000), *, seed: int = 0, obs_per_step: int = 10, filterpy: bool = True
) -> list[dict]:
    """EKF-SLAM cost with K landmarks in the state; filterpy's dense update as the reference.

    The state is built by initialising K landmarks (with full cross-covariance) from an
    uncertain pose, then 10 steps of motion and ``obs_per_step`` updates mix the
    correlations. Timed: one observation update (median of 100), one step (prediction plus
    ``obs_per_step`` updates, median of 20), and filterpy's ``ExtendedKalmanFilter.update``
    on the same state (dense O(n^3) Joseph form, one BLAS thread like the sparse update).
    """
    from slam.ekf import EKFSlam
    from slam.models import observation_model

    noise = SensorNoise()
    rows = []
    for k in ks:
        rng = np.random.default_rng(seed)
        lms, z0 = _landmark_field(k, seed)
        ekf = EKFSlam(noise=noise, association="known")
        ekf.reset(PoseEstimate(0.0, 0.0, 0.0, np.diag([0.05**2, 0.05**2, 0.01**2])))
        ekf.add_landmarks(z0 + rng.standard_normal(z0.shape) * [0.05, 0.01], np.arange(k))
        pose = np.zeros(3)
        for i in range(1, 11):
            ids = rng.choice(k, size=min(obs_per_step, k), replace=False)
            ekf.step(_obs_step(i, lms, ids, pose, noise, rng, odom=(0.0, 0.0, 0.0)))
        n = 3 + 2 * k
        j = rng.integers(0, k, size=100)
        zs = observation_model(pose, lms[j])[0]
        state = (ekf.mean, ekf.cov)
        t_upd, c_upd = [], []
        for a in range(100):
            t0, c0 = time.perf_counter(), time.process_time()
            ekf.update(int(j[a]), zs[a])
            t_upd.append(time.perf_counter() - t0)
            c_upd.append(time.process_time() - c0)
        ekf.set_state(*state, ids=np.arange(k))
        steps = [
            _obs_step(
                100 + i,
                lms,
                rng.choice(k, size=min(obs_per_step, k), replace=False),
                pose,
                noise,
                rng,
                odom=(0.0, 0.0, 0.0),
            )
            for i in range(20)
        ]
        t_step, c_step = [], []
        for st in steps:
            t0, c0 = time.perf_counter(), time.process_time()
            ekf.step(st)
            t_step.append(time.perf_counter() - t0)
            c_step.append(time.process_time() - c0)
        row = {
            "bench": "ekf_scaling",
            "landmarks": k,
            "state_dim": n,
            "update_ms": 1e3 * float(np.median(t_upd)),
            "update_cpu_ms": 1e3 * float(np.median(c_upd)),
            "step_ms": 1e3 * float(np.median(t_step)),
            "step_cpu_ms": 1e3 * float(np.median(c_step)),
            "obs_per_step": min(obs_per_step, k),
        }
        if filterpy:
            row["filterpy_update_ms"] = _filterpy_update_ms(state, lms, noise, 2 if n > 1500 else 5)
            row["speedup"] = row["filterpy_update_ms"] / row["update_ms"]
        rows.append(row)
    return rows


def _ekf_case_steps(k: int, seed: int, obs_per_step: int, noise: SensorNoise):
    """The steps of :func:`bench_ekf_scaling`'s K-landmark case, with synthetic elevations.

    The planar observations are drawn as that case draws them (same generator, same order):
    the K initial observations from the start (here a step 0 instead of ``add_landmarks``),
    10 mixing steps and 20 timed steps of ``obs_per_step`` observations, standing at the
    origin. The landmarks get heights uniform in -2..2 m and each observation the elevation
    ``atan2(h, r)`` plus ``landmark_elevation_rad`` noise, from a second generator (so the
    planar draws stay those of the planar case).

    Returns
    -------
    init, mixing, timed : LogStep, list of LogStep, list of LogStep
        Steps with ``landmark_elevation_rad``; :func:`_planar` drops it.
    update_ids : (100,) int64
        The landmarks of the planar case's 100 single updates.
    update_z : (100, 3) float64
        Their noiseless range, bearing and elevation from the origin.
    """
    rng = np.random.default_rng(seed)
    rng_e = np.random.default_rng([seed, 3])
    lms, z0 = _landmark_field(k, seed)
    heights = rng_e.uniform(-2.0, 2.0, k)
    pose = np.zeros(3)
    still = (0.0, 0.0, 0.0)

    def with_elevation(st: LogStep) -> LogStep:
        r = np.linalg.norm(lms[st.landmark_id] - pose[:2], axis=1)
        e = np.arctan2(heights[st.landmark_id], r)
        e = e + noise.landmark_elevation_rad * rng_e.standard_normal(e.shape)
        return dataclasses.replace(st, landmark_elevation_rad=e)

    z = z0 + rng.standard_normal(z0.shape) * [0.05, 0.01]
    init = LogStep(
        index=0,
        t=0.0,
        odom=np.zeros(3),
        imu=np.zeros(3),
        landmark_range_m=np.abs(z[:, 0]),
        landmark_bearing_rad=z[:, 1],
        landmark_id=np.arange(k, dtype=np.int64),
    )
    m = min(obs_per_step, k)
    mixing = [
        _obs_step(i, lms, rng.choice(k, size=m, replace=False), pose, noise, rng, odom=still)
        for i in range(1, 11)
    ]
    j = rng.integers(0, k, size=100)  # the planar case's single updates
    r_j = np.linalg.norm(lms[j], axis=1)
    z_j = np.column_stack([r_j, np.arctan2(lms[j, 1], lms[j, 0]), np.arctan2(heights[j], r_j)])
    timed = [
        _obs_step(100 + i, lms, rng.choice(k, size=m, replace=False), pose, noise, rng, still)
        for i in range(20)
    ]
    return (
        with_elevation(init),
        [with_elevation(s) for s in mixing],
        [with_elevation(s) for s in timed],
        j,
        z_j,
    )


def _planar(st: LogStep) -> LogStep:
    return dataclasses.replace(st, landmark_elevation_rad=None)


def bench_ekf3d_step(ks=(500,), *, seed: int = 0, obs_per_step: int = 10) -> list[dict]:
    """EKF-SLAM step cost with K landmarks in 3-D mode, and in planar mode on the same steps.

    The case of :func:`bench_ekf_scaling` with synthetic elevations
    (:func:`_ekf_case_steps`): a step 0 maps the K landmarks from an uncertain start, 10
    steps mix the correlations, and 20 steps (prediction plus ``obs_per_step`` updates) are
    timed (median) with :meth:`EKFSlam.step`, as the planar row times it; then 100 single
    :meth:`EKFSlam.update` calls (median, ``update_ms``: the issue's per-update figure).
    ``planar_*`` time the same steps and updates without elevations in the same run (state
    ``3 + 2K`` against ``4 + 3K``).
    """
    from slam.ekf import EKFSlam

    noise = SensorNoise()
    P0 = np.diag([0.05**2, 0.05**2, 0.01**2])
    rows = []
    for k in ks:
        init, mixing, timed, upd_ids, upd_z = _ekf_case_steps(k, seed, obs_per_step, noise)
        row = {"bench": "ekf3d_step", "landmarks": k, "obs_per_step": min(obs_per_step, k)}
        for mode in ("3d", "planar"):
            ekf = EKFSlam(noise=noise, association="known")
            if mode == "3d":
                ekf.reset(PoseEstimate(0.0, 0.0, 0.0, P0, z=0.0, z_var=0.05**2))
                steps = [init, *mixing, *timed]
            else:
                ekf.reset(PoseEstimate(0.0, 0.0, 0.0, P0))
                steps = [_planar(s) for s in (init, *mixing, *timed)]
            est = None
            for st in steps[:11]:
                est = ekf.step(st)
            t_step, c_step = [], []
            for st in steps[11:]:
                t0, c0 = time.perf_counter(), time.process_time()
                est = ekf.step(st)
                t_step.append(time.perf_counter() - t0)
                c_step.append(time.process_time() - c0)
            # a filter without a 3-D mode ignores the elevations: no 3-D timing then
            three_d = est.z is not None
            t_upd = []
            if mode == "planar" or three_d:
                zs = upd_z if three_d else upd_z[:, :2]
                for a in range(len(upd_ids)):  # slot j is landmark j: step 0 mapped them in order
                    t0 = time.perf_counter()
                    ekf.update(int(upd_ids[a]), zs[a])
                    t_upd.append(time.perf_counter() - t0)
            if mode == "3d":
                row["three_d"] = three_d
                row["state_dim"] = int(ekf.mean.size)
                nan = float("nan")
                row["step_ms"] = 1e3 * float(np.median(t_step)) if three_d else nan
                row["step_cpu_ms"] = 1e3 * float(np.median(c_step)) if three_d else nan
                row["update_ms"] = 1e3 * float(np.median(t_upd)) if three_d else nan
            else:
                row["planar_step_ms"] = 1e3 * float(np.median(t_step))
                row["planar_update_ms"] = 1e3 * float(np.median(t_upd))
        rows.append(row)
    return rows


def bench_ekf_large_log(*, seed: int = 0, n_landmarks: int = 500) -> list[dict]:
    """EKF-SLAM over one lap of :func:`slam.scenarios.large_loop_log` (known association).

    Reports milliseconds per step over the whole lap and over its last 200 steps (when the
    map is largest), the observations per step and the landmarks mapped.
    """
    from locmap.metrics import ate
    from slam.ekf import EKFSlam
    from slam.scenarios import large_loop_log

    log = large_loop_log(seed, n_landmarks=n_landmarks)
    ekf = EKFSlam(noise=log.noise, association="known")
    traj, _, _, times, cpu = run_steps(log, ekf, seed)
    n_obs = np.diff(log.landmark_slices())
    return [
        {
            "bench": "ekf_large_log",
            "steps": log.n_steps,
            "landmarks_world": n_landmarks,
            "landmarks_mapped": ekf.n_landmarks,
            "obs_per_step": float(n_obs.mean()),
            "step_ms": 1e3 * float(np.mean(times)),
            "step_ms_last200": 1e3 * float(np.mean(times[-200:])),
            "step_cpu_ms_last200": 1e3 * float(np.mean(cpu[-200:])),
            "update_ms_last200": 1e3 * float(times[-200:].sum() / max(n_obs[-200:].sum(), 1)),
            "ate_m": ate(traj, log.truth_trajectory()).rmse,
        }
    ]


def _filterpy_update_ms(state, lms, noise: SensorNoise, repeats: int) -> float:
    from filterpy.kalman import ExtendedKalmanFilter

    from slam.models import observation_model

    mean, cov = state
    n = mean.size
    f = ExtendedKalmanFilter(dim_x=n, dim_z=2)
    R = np.diag([noise.landmark_range_m**2, noise.landmark_bearing_rad**2])
    j = 0

    def H_jac(x):
        _, Hx, Hl = observation_model(x[:3], x[3 + 2 * j : 5 + 2 * j])
        H = np.zeros((2, n))
        H[:, :3] = Hx
        H[:, 3 + 2 * j : 5 + 2 * j] = Hl
        return H

    def hx(x):
        return observation_model(x[:3], x[3 + 2 * j : 5 + 2 * j])[0]

    z = observation_model(np.zeros(3), lms[0])[0]

    def one():
        f.x = mean.copy()
        f.P = cov.copy()
        f.update(z, H_jac, hx, R=R)

    # one BLAS thread, as the sparse update runs: the comparison is of algorithms, and on a
    # loaded 2-core machine two spinning OpenBLAS threads make small products 100x slower
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return 1e3 * best_of(one, repeats, statistic="median")


def bench_fastslam_scaling(
    particles=(100, 1000),
    ks=(500,),
    *,
    seed: int = 0,
    obs_per_step: int = 10,
    associations=("known", "nn"),
    n_steps: int = 20,
) -> list[dict]:
    """FastSLAM 1.0 / 2.0 milliseconds per step with M particles and K landmarks per particle.

    A first step observes all K landmarks (every particle maps them), then ``n_steps`` steps
    of motion with ``obs_per_step`` observations each are timed (median), resampling included.
    """
    from slam.fastslam import FastSLAM1, FastSLAM2

    noise = SensorNoise()
    rows = []
    for cls in (FastSLAM1, FastSLAM2):
        for assoc in associations:
            for m in particles:
                for k in ks:
                    rng = np.random.default_rng(seed)
                    lms, _ = _landmark_field(k, seed)
                    fs = cls(noise=noise, n_particles=m, association=assoc)
                    fs.reset(PoseEstimate(0.0, 0.0, 0.0, np.zeros((3, 3))), seed=seed)
                    first = _obs_step(0, lms, np.arange(k), np.zeros(3), noise, rng)
                    if assoc != "known":
                        first = _unknown(first)
                    fs.step(first)
                    times, cpu = [], []
                    pose = np.zeros(3)
                    for i in range(1, n_steps + 1):
                        pose = np.array([0.1 * i, 0.0, 0.0])
                        ids = rng.choice(k, size=min(obs_per_step, k), replace=False)
                        st = _obs_step(i, lms, ids, pose, noise, rng, odom=(0.1, 0.0, 0.0))
                        if assoc != "known":
                            st = _unknown(st)
                        t0, c0 = time.perf_counter(), time.process_time()
                        fs.step(st)
                        times.append(time.perf_counter() - t0)
                        cpu.append(time.process_time() - c0)
                    rows.append(
                        {
                            "bench": "fastslam_scaling",
                            "localizer": cls.name,
                            "association": assoc,
                            "particles": m,
                            "landmarks": k,
                            "obs_per_step": min(obs_per_step, k),
                            "step_ms": 1e3 * float(np.median(times)),
                            "step_ms_mean": 1e3 * float(np.mean(times)),
                            "step_cpu_ms": 1e3 * float(np.median(cpu)),
                            "resamples": fs.n_resamples,
                        }
                    )
    return rows


def _unknown(st: LogStep) -> LogStep:
    return LogStep(
        index=st.index,
        t=st.t,
        odom=st.odom,
        imu=st.imu,
        landmark_range_m=st.landmark_range_m,
        landmark_bearing_rad=st.landmark_bearing_rad,
        landmark_id=np.full(st.landmark_id.shape, -1, dtype=np.int64),
    )


def bench_isam2(
    *,
    seed: int = 0,
    n_steps: int = 300,
    n_landmarks: int = 50,
    associations=("known", "nn"),
    modes=("planar", "3d"),
    repeats: int = 5,
) -> list[dict]:
    """iSAM2 milliseconds per step (median, mean, 90th percentile) over synthetic loop logs.

    ``planar``: :func:`~locmap.testing.make_synthetic_log` (Pose2); ``3d``:
    :func:`slam.scenarios3d.terrain_loop_log` (Pose3, landmark elevations), the same number
    of steps and landmarks. The modes run interleaved ``repeats`` times, and each row gives
    the median over the repeats of each run's statistic (the machine is shared); a ``3d``
    row also gives ``ratio_to_planar``, its median CPU time per step over the planar one's
    of the same run.
    """
    from locmap.metrics import ate
    from locmap.testing import make_synthetic_log
    from slam.isam import ISAM2Slam
    from slam.scenarios3d import terrain_loop_log

    rows = []
    for assoc in associations:
        known = assoc == "known"
        make = {"planar": make_synthetic_log, "3d": terrain_loop_log}
        extra = {"planar": {"n_anchors": 0}, "3d": {}}
        logs = {
            m: make[m](
                seed, n_steps=n_steps, n_landmarks=n_landmarks, known_association=known, **extra[m]
            )
            for m in modes
        }
        runs: dict[str, list] = {m: [] for m in modes}
        for _ in range(repeats):
            for mode, log in logs.items():
                loc = ISAM2Slam(noise=log.noise, association="known" if known else "nn")
                traj, _, _, times, cpu = run_steps(log, loc, seed)
                ms = 1e3 * times
                runs[mode].append(
                    (
                        np.median(ms),
                        np.mean(ms),
                        np.percentile(ms, 90),
                        1e3 * np.median(cpu),
                        len(loc.landmark_map()[0]),
                        ate(traj, log.truth_trajectory()).rmse,
                    )
                )
        for mode in modes:
            med = np.median(np.array(runs[mode]), axis=0)
            row = {
                "bench": "isam2_steps",
                "mode": mode,
                "association": assoc,
                "steps": n_steps,
                "landmarks": n_landmarks,
                "repeats": repeats,
                "mapped": int(runs[mode][-1][4]),
                "median_ms": float(med[0]),
                "mean_ms": float(med[1]),
                "p90_ms": float(med[2]),
                "median_cpu_ms": float(med[3]),
                "ate_m": float(runs[mode][-1][5]),
            }
            if mode == "3d" and "planar" in runs:
                row["ratio_to_planar"] = row["median_cpu_ms"] / float(
                    np.median(np.array(runs["planar"]), axis=0)[3]
                )
            rows.append(row)
    return rows


def bench_isam2_growth(
    *,
    seed: int = 0,
    n_steps: int = 4000,
    n_landmarks: int = 100,
    update_every=(1, 50),
) -> list[dict]:
    """iSAM2's cost per step along a long 3-D loop log, one update per step against batches.

    One :func:`slam.scenarios3d.terrain_loop_log`, each ``update_every`` in turn
    (``ISAM2Slam(update_every=n)``). A row: the mean ms per step, that of the log's first and
    last tenth and their ratio (``growth``: 1 is flat), ``ratio_to_first``, its mean over the
    first ``update_every``'s of the same run, and the smoothed ATE (the same graph: equal to
    a few mm).
    """
    from locmap.metrics import ate
    from slam.isam import ISAM2Slam
    from slam.scenarios3d import terrain_loop_log

    log = terrain_loop_log(seed, n_steps=n_steps, n_landmarks=n_landmarks)
    rows: list[dict] = []
    tenth = max(1, n_steps // 10)
    for n in update_every:
        loc = ISAM2Slam(noise=log.noise, update_every=n)
        traj, _, _, times, _ = run_steps(log, loc, seed)
        ms = 1e3 * times
        first, last = float(ms[:tenth].mean()), float(ms[-tenth:].mean())
        rows.append(
            {
                "bench": "isam2_growth",
                "update_every": int(n),
                "steps": n_steps,
                "landmarks": n_landmarks,
                "ms_per_step": float(ms.mean()),
                "first_tenth_ms": first,
                "last_tenth_ms": last,
                "growth": last / first,
                "ratio_to_first": float(ms.mean()) / rows[0]["ms_per_step"] if rows else 1.0,
                "ate_m": ate(traj, log.truth_trajectory()).rmse,
            }
        )
    return rows


def bench_slam(
    *,
    quick: bool = False,
    what: Sequence[str] | None = None,
    runs: int = 50,
    seed: int = 0,
    workers: int = 1,
    log: SensorLog | str | os.PathLike | None = None,
    progress: bool | None = None,
) -> list[dict]:
    """The selected SLAM benchmarks, in order (the ``slam`` benchmark).

    Parameters
    ----------
    quick : bool
        Small sizes (a smoke test, not the reported figures): at most 2 Monte Carlo runs of
        each default scenario with known association (dead reckoning, EKF-SLAM, iSAM2), 10
        and 50 EKF landmarks, 20 FastSLAM particles and landmarks, 60-step iSAM2 logs
        (planar and 3-D, one run each) and a 200-step growth log; the 3-D EKF row at K = 500
        as in the full run (its target, 2 ms per update, is at that size; about 3 s).
    what : sequence of str, optional
        Groups of :data:`GROUPS` (all by default).
    runs : int
        Monte Carlo runs of the accuracy benchmark.
    seed : int
    workers : int
        Processes for the Monte Carlo runs.
    log : SensorLog or path, optional
        Also score every SLAM localizer on this log (rows first).
    progress : bool, optional
        Progress bar of the Monte Carlo runs (off when stderr is not a terminal).

    Returns
    -------
    list of dict
        ``slam_log`` (with ``log``), ``isam2_steps``, ``isam2_growth``, ``ekf_scaling``,
        ``ekf3d_step``,
        ``ekf_large_log``, ``fastslam_scaling`` and ``slam_accuracy`` rows, in that order.

    Raises
    ------
    ConfigError
        ``runs`` or ``workers`` below 1, or an unknown group.
    """
    if runs < 1:
        raise ConfigError(f"--runs must be >= 1, got {runs}")
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    what = tuple(what or GROUPS)
    bad = sorted(set(what) - set(GROUPS))
    if bad:
        raise ConfigError(f"slam benchmark: unknown group(s) {bad}; choose from {list(GROUPS)}")
    if log is not None and not isinstance(log, SensorLog):
        from locmap.sensorlog import read_sensorlog

        log = read_sensorlog(log, frames=False)
    rows: list[dict] = []
    if log is not None:
        rows += bench_log(log, seed=seed)
    if quick:
        if "isam2" in what:
            rows += bench_isam2(seed=seed, n_steps=60, n_landmarks=20, repeats=1)
            rows += bench_isam2_growth(seed=seed, n_steps=200, n_landmarks=20, update_every=(1, 10))
        if "ekf" in what:
            rows += bench_ekf_scaling((10, 50), seed=seed)
            rows += bench_ekf3d_step((500,), seed=seed)
        if "fastslam" in what:
            rows += bench_fastslam_scaling((20,), (20,), seed=seed, n_steps=3)
        if "accuracy" in what:
            rows += bench_accuracy(
                min(runs, 2),
                seed=seed,
                associations=("known",),
                localizers=("dead-reckoning", "ekf-slam", "isam2"),
            )
    else:
        if "isam2" in what:
            rows += bench_isam2(seed=seed)
            rows += bench_isam2_growth(seed=seed)
        if "ekf" in what:
            rows += bench_ekf_scaling(seed=seed)
            rows += bench_ekf3d_step(seed=seed)
            rows += bench_ekf_large_log(seed=seed)
        if "fastslam" in what:
            rows += bench_fastslam_scaling(seed=seed)
        if "accuracy" in what:
            rows += bench_accuracy(runs, seed=seed, workers=workers, progress=progress)
    return rows
