"""The causal 4-DoF NEES of 3-D iSAM2 runs over ``terrain_loop_log`` seeds (shared by tests)."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from locmap.geometry import yaw_from_quat
from locmap.localization import initial_estimate, iter_steps
from locmap.metrics import chi2_bounds, nees
from slam.isam import ISAM2Slam
from slam.scenarios3d import terrain_loop_log


def every_4th_step_observes(log):
    """The log with landmark observations on every 4th step only (as a 20 Hz coverage log
    whose landmark sensor runs at 5 Hz)."""
    from locmap.sensorlog import LandmarkObservations

    lm = log.landmarks
    k = lm.step % 4 == 0
    log.landmarks = LandmarkObservations(
        lm.step[k], lm.range_m[k], lm.bearing_rad[k], lm.id[k], lm.elevation_rad[k]
    )
    return log


def causal_pose_nees(
    seeds: Iterable[int],
    n_steps: int,
    *,
    thin: bool = False,
    check: Callable[[ISAM2Slam], None] | None = None,
    **params,
) -> np.ndarray:
    """Per-run, per-step 4-DoF NEES ``(runs, n_steps - 1)`` of ``ISAM2Slam(**params)``'s
    per-step (causal) estimates (``thin``: landmarks observed at every 4th step only;
    ``check(loc)`` runs after each run)."""
    out = []
    for seed in seeds:
        log = terrain_loop_log(seed, n_steps=n_steps)
        if thin:
            log = every_4th_step_observes(log)
        loc = ISAM2Slam(noise=log.noise, **params)
        loc.reset(initial_estimate(log))
        est, covs = [], []
        for st in iter_steps(log):
            e = loc.step(st)
            est.append([e.x, e.y, e.z, e.yaw])
            covs.append(loc.pose_cov4)
        if check is not None:
            check(loc)
        truth = np.column_stack([log.truth_xyz, yaw_from_quat(log.truth_quat_xyzw)])
        err = np.array(est)[1:] - truth[1:]
        out.append(nees(err, np.array(covs)[1:], angle_indices=(3,)))
    return np.array(out)


def assert_in_chi2_bounds(per_run: np.ndarray, inside: float) -> None:
    """The mean NEES over runs inside the 95 % chi-square bounds (4 dof), on average and at
    ``inside`` of the steps or more."""
    per_step = per_run.mean(axis=0)
    lo, hi = chi2_bounds(4, per_run.shape[0])
    assert lo <= per_step.mean() <= hi
    assert np.mean((per_step >= lo) & (per_step <= hi)) >= inside
