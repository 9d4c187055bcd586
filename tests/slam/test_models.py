"""Motion and observation models: Jacobians against central finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.geometry import se2_compose, wrap_angle
from slam.models import inverse_observation, motion_model, observation_model

EPS = 1e-6


def _num_jac(f, x, eps=EPS, angle_rows=()):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        d = np.zeros_like(x)
        d[k] = eps
        diff = f(x + d) - f(x - d)
        for r in angle_rows:
            diff[r] = wrap_angle(diff[r])
        cols.append(diff / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.fixture
def cases():
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-20, 20, (8, 2)), rng.uniform(-np.pi, np.pi, 8)])
    us = np.column_stack(
        [rng.uniform(-0.5, 1.0, 8), rng.uniform(-0.2, 0.2, 8), rng.normal(0, 0.3, 8)]
    )
    lms = poses[:, :2] + rng.uniform(1, 15, (8, 1)) * np.column_stack(
        [np.cos(rng.uniform(0, 2 * np.pi, 8)), np.sin(rng.uniform(0, 2 * np.pi, 8))]
    )
    return poses, us, lms


def test_motion_model_matches_se2_compose_and_finite_differences(cases):
    poses, us, _ = cases
    new, F, G = motion_model(poses, us)
    np.testing.assert_allclose(new, se2_compose(poses, us), atol=1e-12)
    for x, u, Fi, Gi in zip(poses, us, F, G):
        nF = _num_jac(lambda p, u=u: motion_model(p, u)[0], x, angle_rows=(2,))
        nG = _num_jac(lambda v, x=x: motion_model(x, v)[0], u, angle_rows=(2,))
        np.testing.assert_allclose(Fi, nF, atol=1e-6)
        np.testing.assert_allclose(Gi, nG, atol=1e-6)


def test_observation_model_jacobians(cases):
    poses, _, lms = cases
    z, Hx, Hl = observation_model(poses, lms)
    d = lms - poses[:, :2]
    np.testing.assert_allclose(z[:, 0], np.hypot(d[:, 0], d[:, 1]), atol=1e-12)
    for x, lm, hx, hl in zip(poses, lms, Hx, Hl):
        nx = _num_jac(lambda p, lm=lm: observation_model(p, lm)[0], x, angle_rows=(1,))
        nl = _num_jac(lambda q, x=x: observation_model(x, q)[0], lm, angle_rows=(1,))
        np.testing.assert_allclose(hx, nx, atol=1e-6)
        np.testing.assert_allclose(hl, nl, atol=1e-6)


def test_inverse_observation_round_trip_and_jacobians(cases):
    poses, _, lms = cases
    z = observation_model(poses, lms)[0]
    back, Gx, Gz = inverse_observation(poses, z)
    np.testing.assert_allclose(back, lms, atol=1e-9)
    for x, zi, gx, gz in zip(poses, z, Gx, Gz):
        nx = _num_jac(lambda p, zi=zi: inverse_observation(p, zi)[0], x)
        nz = _num_jac(lambda v, x=x: inverse_observation(x, v)[0], zi)
        np.testing.assert_allclose(gx, nx, atol=1e-6)
        np.testing.assert_allclose(gz, nz, atol=1e-6)


def test_models_broadcast_over_particles(cases):
    poses, _, lms = cases
    z, Hx, Hl = observation_model(poses[:, None, :], lms[None, :, :])
    assert z.shape == (8, 8, 2) and Hx.shape == (8, 8, 2, 3) and Hl.shape == (8, 8, 2, 2)
    np.testing.assert_allclose(z[3, 5], observation_model(poses[3], lms[5])[0])
