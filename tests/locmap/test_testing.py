import numpy as np

from locmap.geometry import se2_compose, wrap_angle
from locmap.testing import make_synthetic_log


def test_same_seed_same_log_and_different_seed_differs():
    a, b = make_synthetic_log(seed=5, n_steps=50), make_synthetic_log(seed=5, n_steps=50)
    for name in ("odom_delta", "imu_rpy", "world_landmarks", "rssi_dbm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = make_synthetic_log(seed=6, n_steps=50)
    assert not np.array_equal(a.odom_delta, c.odom_delta)


def test_noiseless_measurements_equal_the_truth():
    log = make_synthetic_log(seed=0, n_steps=100, noiseless=True, known_association=True)
    truth = log.truth_trajectory().se2
    # odometry integrates exactly to the truth
    pose = truth[0]
    for i in range(1, log.n_steps):
        pose = se2_compose(pose, log.odom_delta[i])
    np.testing.assert_allclose(pose, truth[-1], atol=1e-9)
    # landmark observations are the true range and bearing
    lm = log.landmarks
    p = truth[lm.step]
    d = log.world_landmarks[lm.id] - p[:, :2]
    np.testing.assert_allclose(lm.range_m, np.linalg.norm(d, axis=1), atol=1e-12)
    brg = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - p[:, 2] - lm.bearing_rad)
    np.testing.assert_allclose(brg, 0.0, atol=1e-12)
    assert np.all(lm.range_m <= 8.0) and np.all(np.abs(lm.bearing_rad) <= np.pi / 2 + 1e-12)
    # imu roll/pitch are the truth's
    np.testing.assert_allclose(log.imu_rpy[:, :2], log.truth_trajectory().rpy[:, :2], atol=1e-9)


def test_unknown_association_and_rssi_model():
    log = make_synthetic_log(seed=0, n_steps=60, known_association=False, noiseless=True)
    assert np.all(log.landmarks.id == -1) and len(log.landmarks) > 0
    # RSSI decreases with distance to the anchor
    d = np.linalg.norm(log.truth_xyz[:, None, :] - log.rssi_anchors[None], axis=2)
    heard = ~np.isnan(log.rssi_dbm)
    order = np.argsort(d[heard])
    assert np.all(np.diff(log.rssi_dbm[heard][order]) <= 1e-9)
