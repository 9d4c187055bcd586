"""iSAM2's batched updates (``update_every``): the same graph and optimum, consistent estimates."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.errors import ConfigError
from locmap.localization import iter_steps, run_localizer
from locmap.metrics import ate
from locmap.testing import make_synthetic_log
from slam.evaluate import landmark_errors
from slam.isam import ISAM2Slam
from slam.scenarios3d import terrain_loop_log

from ._isam_nees import assert_in_chi2_bounds, causal_pose_nees


def _factor_keys(loc) -> list[tuple]:
    graph = loc._isam.getFactorsUnsafe()
    return sorted(tuple(graph.at(i).keys()) for i in range(graph.size()) if graph.exists(i))


@pytest.mark.parametrize("n", [5, 50])
def test_batched_updates_keep_the_graph_and_its_optimum(n):
    """The same factors on the same variables, and finalize's batch solve lands on the same
    trajectory (measured within 2e-6 m); the per-step estimates between handovers are blind
    steps', so they differ, and the handover steps' are iSAM2's again."""
    log = terrain_loop_log(3, n_steps=300)
    every = ISAM2Slam(noise=log.noise)
    batched = ISAM2Slam(noise=log.noise, update_every=n)
    ta, _ = run_localizer(log, every)
    tb, _ = run_localizer(log, batched)
    assert _factor_keys(batched) == _factor_keys(every)
    np.testing.assert_allclose(tb.xyz, ta.xyz, rtol=0, atol=2e-5)
    ca, cb = every.causal_trajectory(), batched.causal_trajectory()
    assert np.abs(cb.xyz - ca.xyz).max() > 1e-4
    truth = log.truth_trajectory()
    assert ate(cb, truth).rmse < 2 * ate(ca, truth).rmse + 0.01


def test_one_at_a_time_is_the_default_to_the_byte():
    log = terrain_loop_log(5, n_steps=150)
    runs = []
    for params in ({}, {"update_every": 1}):
        loc = ISAM2Slam(noise=log.noise, **params)
        traj, covs = run_localizer(log, loc)
        runs.append((traj.xyz.tobytes(), covs.tobytes(), loc.causal_trajectory().xyz.tobytes()))
    assert runs[0] == runs[1]


def test_batched_pose_nees_over_10_runs_lies_in_chi2_bounds():
    """Between handovers the estimate leaves the waiting observations out: less information,
    none counted twice, so the causal 4-DoF estimates stay consistent."""
    assert_in_chi2_bounds(causal_pose_nees(range(100, 110), 300, update_every=10), 0.8)


def test_an_unknown_association_updates_at_every_step():
    """A step associated by its innovations needs the smoother's pose of the step before, so
    it is never batched: the same bytes as one at a time, and the same map."""
    log = terrain_loop_log(9, n_steps=300, known_association=False)
    out = []
    for n in (1, 10):
        loc = ISAM2Slam(noise=log.noise, association="nn", update_every=n)
        traj, covs = run_localizer(log, loc)
        m = landmark_errors(loc.landmark_map()[0][:, :2], log.world_landmarks[:, :2])
        out.append((traj.xyz.tobytes(), covs.tobytes(), m.n_estimated, m.n_spurious))
    assert out[1] == out[0] and out[0][3] == 0


def test_relinearisation_checks_follow_the_batches():
    """iSAM2 counts its relinearisation skip in updates: with n observing steps an update the
    check comes every skip // n updates (at least every one), so about as often per step."""
    log = terrain_loop_log(2, n_steps=30)
    for n, skip, expected in ((1, 10, 10), (5, 10, 2), (50, 10, 1), (4, 1, 1)):
        loc = ISAM2Slam(noise=log.noise, update_every=n, relinearize_skip=skip)
        run_localizer(log, loc)
        assert loc._isam.params().relinearizeSkip == expected
    planar = ISAM2Slam(update_every=5)  # planar mode batches nothing: iSAM2's own skip
    planar.step(next(iter_steps(make_synthetic_log(seed=0, n_steps=5))))
    assert planar._isam.params().relinearizeSkip == 10


@pytest.mark.parametrize("value", [0, 201, 2.5, True, "10"])
def test_bad_update_every_is_a_config_error(value):
    with pytest.raises(ConfigError, match="update_every"):
        ISAM2Slam(update_every=value)
