"""Data association: nearest neighbour rules, JCBB against exhaustive search."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import chi2

from locmap.errors import ConfigError
from slam.association import (
    DEFAULT_GATE,
    DISCARD,
    NEW,
    check_association,
    distinct_new,
    gaussian_innovations,
    gaussian_joint_nis,
    jcbb,
    mahalanobis_sq,
    nearest_neighbor,
)
from slam.models import observation_model


def test_default_gate_is_chi2_95_for_2_dof():
    assert DEFAULT_GATE == pytest.approx(5.991, abs=1e-3)


def test_mahalanobis_matches_solve():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((20, 2, 2))
    S = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(2)
    nu = rng.standard_normal((20, 2))
    ref = np.einsum("ni,ni->n", nu, np.linalg.solve(S, nu[..., None])[..., 0])
    np.testing.assert_allclose(mahalanobis_sq(nu, S), ref, rtol=1e-12)


def test_nearest_neighbor_greedy_exclusive_and_new_discard():
    d2 = np.array(
        [
            [0.5, 3.0, 50.0],  # best pair overall -> landmark 0
            [1.0, 2.0, 50.0],  # wants 0 too, gets 1
            [40.0, 40.0, 40.0],  # far from all -> NEW
            [9.0, 50.0, 50.0],  # outside the gate, not far enough to be new -> DISCARD
        ]
    )
    out = nearest_neighbor(d2, gate=5.99, new_threshold=20.0)
    assert out.tolist() == [0, 1, NEW, DISCARD]


def test_nearest_neighbor_batched_equals_one_by_one():
    rng = np.random.default_rng(1)
    d2 = rng.exponential(8.0, size=(7, 5, 6))
    d2[2, :, 4] = np.inf
    batch = nearest_neighbor(d2, gate=5.99, new_threshold=15.0)
    for p in range(7):
        np.testing.assert_array_equal(
            batch[p], nearest_neighbor(d2[p], gate=5.99, new_threshold=15.0)
        )


def test_nearest_neighbor_with_no_landmarks_makes_everything_new():
    assert nearest_neighbor(np.zeros((3, 0))).tolist() == [NEW] * 3


def _brute_force(d2, joint_nis, gate, prob):
    """Every hypothesis of individually compatible, exclusive pairings: the largest jointly
    compatible one, ties broken by the lower joint NIS."""
    m, k = d2.shape
    options = [[None] + [j for j in range(k) if d2[i, j] <= gate] for i in range(m)]
    best, best_nis = (), np.inf
    for combo in itertools.product(*options):
        used = [j for j in combo if j is not None]
        if len(set(used)) != len(used):
            continue
        pairs = [(i, j) for i, j in enumerate(combo) if j is not None]
        if not pairs:
            continue
        obs, lms = np.array(pairs).T
        nis = joint_nis(obs, lms)
        if nis > chi2.ppf(prob, 2 * len(pairs)):
            continue
        if len(pairs) > len(best) or (len(pairs) == len(best) and nis < best_nis):
            best, best_nis = tuple(pairs), nis
    return best


def _gaussian_scene(seed):
    """A pose with a large, correlated uncertainty among closely spaced landmarks."""
    rng = np.random.default_rng(seed)
    lms = np.array([[6.0, 0.0], [6.0, 0.8], [6.0, 1.6], [7.0, -0.8], [5.0, 2.4]])
    k = len(lms)
    mean = np.concatenate([[0.0, 0.0, 0.0], lms.ravel()])
    P = np.eye(3 + 2 * k) * 0.01
    P[:3, :3] = np.array([[0.3, 0.1, 0.0], [0.1, 0.3, 0.02], [0.0, 0.02, 0.01]])
    R = np.diag([0.05**2, 0.01**2])
    true_pose = rng.multivariate_normal(mean[:3], P[:3, :3])
    seen = rng.choice(k, size=3, replace=False)
    z = observation_model(true_pose, lms[seen])[0] + rng.normal(0, [0.05, 0.01], (3, 2))
    return mean, P, R, z


@pytest.mark.parametrize("seed", range(6))
def test_jcbb_equals_exhaustive_search(seed):
    mean, P, R, z = _gaussian_scene(seed)
    nu, _, d2 = gaussian_innovations(mean, P, z, R)
    joint = gaussian_joint_nis(mean, P, R, nu)
    out = jcbb(d2, joint, gate=DEFAULT_GATE, new_threshold=50.0, prob=0.95)
    best = _brute_force(d2, joint, DEFAULT_GATE, 0.95)
    got = tuple((i, int(j)) for i, j in enumerate(out) if j >= 0)
    assert got == best


def test_gaussian_innovations_match_dense_formula():
    mean, P, R, z = _gaussian_scene(0)
    nu, S, d2 = gaussian_innovations(mean, P, z, R)
    for j in range(5):
        _, Hx, Hl = observation_model(mean[:3], mean[3 + 2 * j : 5 + 2 * j])
        H = np.zeros((2, mean.size))
        H[:, :3] = Hx
        H[:, 3 + 2 * j : 5 + 2 * j] = Hl
        np.testing.assert_allclose(S[j], H @ P @ H.T + R, rtol=1e-12)
        for i in range(len(z)):
            assert d2[i, j] == pytest.approx(nu[i, j] @ np.linalg.solve(S[j], nu[i, j]))


def test_joint_nis_of_one_pair_is_its_individual_distance():
    mean, P, R, z = _gaussian_scene(1)
    nu, _, d2 = gaussian_innovations(mean, P, z, R)
    joint = gaussian_joint_nis(mean, P, R, nu)
    assert joint(np.array([1]), np.array([2])) == pytest.approx(d2[1, 2])


def test_distinct_new_drops_a_second_sighting_of_the_same_point():
    R = np.diag([0.05**2, 0.01**2])
    z = np.array([[5.0, 0.3], [5.01, 0.301], [5.0, -0.5]])
    assert distinct_new(np.zeros(3), z, R, 27.6).tolist() == [0, 2]


@pytest.mark.parametrize(
    "args",
    [("maybe", 5.99, 13.8), ("nn", -1.0, 13.8), ("nn", 5.99, 2.0), ("nn", "x", 13.8)],
)
def test_bad_association_parameters_are_config_errors(args):
    with pytest.raises(ConfigError):
        check_association(*args)
