"""Fixtures of the mapping tests: small synthetic logs with ray-cast depth frames."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.testing import make_synthetic_log
from mapping.synthetic import AnalyticTerrain, attach_frames, default_camera


@pytest.fixture(scope="session")
def small_camera():
    """An 80 x 60 camera, 45 deg down from 1 m on the chassis front: (K, T_base_cam, shape)."""
    K, T = default_camera(80, 60)
    return K, T, (60, 80)


@pytest.fixture(scope="session")
def terrain():
    """The synthetic loop world's ground (what make_synthetic_log's truth poses follow)."""
    return AnalyticTerrain()


@pytest.fixture(scope="session")
def framed_log(small_camera, terrain):
    """A noiseless 120-step loop log with a depth frame every 4 steps (30 frames, 80 x 60)."""
    K, T, shape = small_camera
    log = make_synthetic_log(seed=3, n_steps=120, noiseless=True, n_anchors=0, n_landmarks=0)
    return attach_frames(log, terrain, every=4, K=K, T_base_cam=T, shape=shape)


@pytest.fixture(scope="session")
def noisy_framed_log(small_camera, terrain):
    """The same drive with odometry and IMU noise (for localizers), frames from the truth."""
    K, T, shape = small_camera
    log = make_synthetic_log(seed=3, n_steps=120, n_anchors=0, n_landmarks=0)
    return attach_frames(log, terrain, every=4, K=K, T_base_cam=T, shape=shape)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q).as_matrix()
