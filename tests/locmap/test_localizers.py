import numpy as np
import pytest

from locmap.localization import make_localizer, run_localizer
from locmap.metrics import ate, chi2_bounds, pose_nees
from locmap.sensorlog import SensorNoise
from locmap.testing import make_synthetic_log


def test_dead_reckoning_noiseless_converges_to_truth():
    log = make_synthetic_log(seed=0, n_steps=300, noiseless=True)
    traj, _ = run_localizer(log, make_localizer("dead-reckoning", log=log))
    assert ate(traj, log.truth_trajectory()).rmse < 1e-9


def _mean_nees(make_log, make_loc, n_runs):
    """(n_runs, N-1) NEES of each run and step (step 0 has zero covariance)."""
    out = []
    for k in range(n_runs):
        log = make_log(k)
        traj, covs = run_localizer(log, make_loc(log), seed=k)
        out.append(pose_nees(traj.se2[1:], covs[1:], log.truth_trajectory().se2[1:]))
    return np.array(out)


def _assert_consistent(nees_runs):
    # Random-walk errors are correlated along a run, so the per-step means are not
    # independent tests: check the last step (the largest error) and a few spread out steps,
    # each against the two-sided 95 % bounds of the mean of n_runs chi2(3) variables.
    n_runs = nees_runs.shape[0]
    lo, hi = chi2_bounds(3, n_runs=n_runs)
    mean = nees_runs.mean(axis=0)
    for i in (len(mean) // 3, 2 * len(mean) // 3, len(mean) - 1):
        assert lo <= mean[i] <= hi, (
            f"step {i + 1}: mean NEES {mean[i]:.2f} not in [{lo:.2f}, {hi:.2f}]"
        )


def test_dead_reckoning_covariance_is_consistent():
    """Mean NEES over 100 seeded runs lies inside the 95 % chi-square bounds (3 dof)."""
    noise = SensorNoise(odom_xy_per_m=0.05, odom_yaw_per_rad=0.05, odom_yaw_per_m=0.01)
    nees_runs = _mean_nees(
        lambda k: make_synthetic_log(
            seed=100 + k, n_steps=100, n_landmarks=0, n_anchors=0, noise=noise
        ),
        lambda log: make_localizer("dead-reckoning", log=log),
        n_runs=100,
    )
    _assert_consistent(nees_runs)


def test_dead_reckoning_with_wrong_noise_model_is_inconsistent():
    """The same check fails when the filter assumes 3x less noise than the log has."""
    noise = SensorNoise(odom_xy_per_m=0.05, odom_yaw_per_rad=0.05, odom_yaw_per_m=0.01)
    optimistic = SensorNoise(
        odom_xy_per_m=0.05 / 3, odom_yaw_per_rad=0.05 / 3, odom_yaw_per_m=0.01 / 3
    )
    nees_runs = _mean_nees(
        lambda k: make_synthetic_log(
            seed=100 + k, n_steps=100, n_landmarks=0, n_anchors=0, noise=noise
        ),
        lambda log: make_localizer("dead-reckoning", noise=optimistic),
        n_runs=100,
    )
    with pytest.raises(AssertionError, match="mean NEES"):
        _assert_consistent(nees_runs)


def test_dead_reckoning_error_grows_with_noise():
    ates = []
    for scale in (0.01, 0.05):
        noise = SensorNoise(odom_xy_per_m=scale, odom_yaw_per_rad=scale, odom_yaw_per_m=scale / 5)
        vals = []
        for seed in range(5):
            log = make_synthetic_log(
                seed=seed, n_steps=300, noise=noise, n_landmarks=0, n_anchors=0
            )
            traj, _ = run_localizer(log, make_localizer("dead-reckoning", log=log))
            vals.append(ate(traj, log.truth_trajectory()).rmse)
        ates.append(np.mean(vals))
    assert ates[1] > 2 * ates[0]


def test_perturbed_truth_at_zero_is_ground_truth(short_log):
    gt, _ = run_localizer(short_log, make_localizer("ground-truth"))
    zero = make_localizer(
        "perturbed-truth", drift_xy_per_m=0, drift_yaw_per_m=0, drift_yaw_per_rad=0
    )
    traj, covs = run_localizer(short_log, zero, seed=3)
    np.testing.assert_allclose(traj.xyz, gt.xyz, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(traj.quat_xyzw * gt.quat_xyzw, axis=1)), 1, atol=1e-9)
    assert np.all(covs == 0)


def test_perturbed_truth_dial_orders_error_and_is_consistent(short_log):
    truth = short_log.truth_trajectory()
    means = []
    for drift in (0.005, 0.02, 0.08):
        vals = [
            ate(
                run_localizer(
                    short_log,
                    make_localizer(
                        "perturbed-truth", drift_xy_per_m=drift, drift_yaw_per_m=drift / 10
                    ),
                    seed=s,
                )[0],
                truth,
            ).rmse
            for s in range(5)
        ]
        means.append(np.mean(vals))
    assert means[0] < means[1] < means[2]
    # the reported covariance matches the error actually drawn (NEES ~ chi2(3)) over seeds
    short = make_synthetic_log(seed=0, n_steps=60)
    nees_runs = _mean_nees(
        lambda k: short,
        lambda log: make_localizer(
            "perturbed-truth", drift_xy_per_m=0.05, white_xy_m=0.05, white_yaw_rad=0.01
        ),
        n_runs=60,
    )
    _assert_consistent(nees_runs)


def test_perturbed_truth_keeps_height_and_attitude(short_log):
    traj, _ = run_localizer(
        short_log, make_localizer("perturbed-truth", drift_xy_per_m=0.1), seed=1
    )
    truth = short_log.truth_trajectory()
    np.testing.assert_allclose(traj.xyz[:, 2], truth.xyz[:, 2], atol=1e-12)
    np.testing.assert_allclose(traj.rpy[:, :2], truth.rpy[:, :2], atol=1e-9)
    assert ate(traj, truth).rmse > 1e-3


def test_seed_changes_perturbation(short_log):
    a, _ = run_localizer(short_log, make_localizer("perturbed-truth"), seed=1)
    b, _ = run_localizer(short_log, make_localizer("perturbed-truth"), seed=2)
    assert not a.equals(b)


def test_noise_parameter_forms():
    from locmap.errors import ConfigError

    assert make_localizer("dead-reckoning", noise={"odom_xy_per_m": 0.5}).noise.odom_xy_per_m == 0.5
    with pytest.raises(ConfigError):
        make_localizer("dead-reckoning", noise={"bogus": 1})
    with pytest.raises(ConfigError):
        make_localizer("dead-reckoning", noise=3)
    with pytest.raises(ConfigError):
        make_localizer("perturbed-truth", white_xy_m="a")
