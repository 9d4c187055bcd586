"""Tests of traversability.data.repeat: agreement, Bayes bounds, time noise, alignment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.errors import InputError, UnknownNameError
from traversability.data.plan import TrialSpec
from traversability.data.repeat import (
    bayes_accuracy_bounds,
    label_repeatability,
    repeatability_of,
)
from traversability.data.trialset import TrialResult, TrialSet


def test_hand_counted_table():
    # 4 trials x 3 outcomes (column 0 the original)
    s = np.array(
        [
            [True, True, True],  # unanimous
            [True, True, False],  # 1 of 3 pairs agree
            [False, False, True],  # 1 of 3
            [False, False, False],  # unanimous
        ]
    )
    t = np.array([[4.0, 4.2, np.nan], [3.0, 3.4, np.nan], [np.nan] * 3, [np.nan] * 3])
    t[0, 2], t[2, 2] = 4.4, 5.0
    r = label_repeatability(s, t)
    assert r["n_trials"] == 4 and r["n_outcomes"] == 3
    assert r["pairwise_agreement"] == pytest.approx((1 + 1 / 3 + 1 / 3 + 1) / 4)
    assert r["agreement_with_original"] == pytest.approx(6 / 8)
    assert r["failure_reproduced"] == pytest.approx(3 / 4)
    assert r["success_reproduced"] == pytest.approx(3 / 4)
    assert r["unanimous_fraction"] == 0.5
    assert r["success_rate"] == 0.5
    # sample variances 0.04 (4.0, 4.2, 4.4) and 0.08 (3.0, 3.4)
    assert r["time_noise_rmse_s"] == pytest.approx(math.sqrt(0.06))
    assert r["time_noise_n_trials"] == 2


def test_deterministic_outcomes_give_perfect_agreement():
    s = np.repeat(np.array([True, False, True, True])[:, None], 3, axis=1)
    t = np.where(s, 3.5, np.nan)
    r = label_repeatability(s, t)
    assert r["pairwise_agreement"] == 1.0
    assert (r["bayes_accuracy_lower"], r["bayes_accuracy_upper"]) == (1.0, 1.0)
    assert r["time_noise_rmse_s"] == 0.0


def test_coin_flip_labels_bound_the_accuracy_at_one_half():
    assert bayes_accuracy_bounds(0.5) == (0.5, 0.5)
    assert bayes_accuracy_bounds(0.48)[1] == 0.5  # sampling noise below 1/2 is clipped
    with pytest.raises(InputError):
        bayes_accuracy_bounds(math.nan)


@pytest.mark.parametrize("dist", ["beta", "mixture"])
def test_bounds_hold_the_true_bayes_accuracy_of_simulated_labels(dist):
    rng = np.random.default_rng(7)
    n, k = 200_000, 3
    if dist == "beta":
        q = rng.beta(0.6, 0.2, n)
    else:  # mostly clear-cut trials plus a noisy tenth
        q = np.where(rng.random(n) < 0.9, rng.choice([0.0, 1.0], n, p=[0.05, 0.95]), 0.6)
    s = rng.random((n, k)) < q[:, None]
    r = label_repeatability(s)
    bayes = np.maximum(q, 1 - q).mean()
    assert r["pairwise_agreement"] == pytest.approx((q**2 + (1 - q) ** 2).mean(), abs=2e-3)
    assert r["bayes_accuracy_lower"] - 2e-3 <= bayes <= r["bayes_accuracy_upper"] + 2e-3
    assert "time_noise_rmse_s" not in r


def test_time_noise_estimates_the_conditional_spread():
    rng = np.random.default_rng(3)
    n, k, sigma = 20_000, 3, 0.2
    mean = rng.uniform(3.0, 6.0, n)[:, None]
    t = mean + rng.normal(0.0, sigma, (n, k))
    r = label_repeatability(np.ones((n, k), bool), t)
    assert r["time_noise_rmse_s"] == pytest.approx(sigma, rel=0.02)


def test_bad_arrays():
    with pytest.raises(InputError, match="shape"):
        label_repeatability(np.ones((4,), bool))
    with pytest.raises(InputError, match="shape"):
        label_repeatability(np.ones((4, 1), bool))
    with pytest.raises(InputError, match="bool"):
        label_repeatability(np.ones((4, 2)))
    with pytest.raises(InputError, match="time_s"):
        label_repeatability(np.ones((4, 2), bool), np.ones((4, 3)))
    with pytest.raises(InputError, match="finite"):
        label_repeatability(np.ones((2, 2), bool), np.array([[3.0, np.nan], [3.0, 3.0]]))


def _trials(outcomes: dict[int, str], order=None) -> TrialSet:
    results = []
    for tid in order or sorted(outcomes):
        spec = TrialSpec(trial_id=tid, cell=(0, tid), heading_index=0, x=float(tid), y=0.0, yaw=0.0)
        if outcomes[tid] == "settle_failed":
            results.append(TrialResult.settle_failed(spec))
            continue
        results.append(
            TrialResult(
                trial_id=tid,
                cell=spec.cell,
                heading_index=0,
                start_pose=spec.pose,
                success=outcomes[tid] == "none",
                fail_type=outcomes[tid],
                time_s=3.5 + 0.1 * tid,
                end_pose=spec.pose,
                drop_height_m=1.0,
                odometry=np.zeros((1, 4)),
            )
        )
    return TrialSet.from_results(results, world_id="w")


def test_trialsets_are_lined_up_by_trial_id():
    orig = _trials({1: "none", 2: "left", 3: "settle_failed", 4: "none"})
    # the repeat lists its trials in another order; trial 2 succeeds this time
    rep = _trials({1: "none", 2: "none", 3: "settle_failed", 4: "right"}, order=[4, 2, 1, 3])
    r = repeatability_of(orig, [rep])
    assert r["agreement_with_original"] == pytest.approx(2 / 4)
    assert r["by_fail_type"] == {
        "left": {"n": 1, "reproduced": 0.0},
        "settle_failed": {"n": 1, "reproduced": 1.0},
    }
    assert r["repeat_fail_types"] == {"none": 2, "right": 1, "settle_failed": 1}
    assert r["time_noise_n_trials"] == 1  # only trial 1 got through twice


def test_repeats_of_other_trials_are_refused():
    orig = _trials({1: "none", 2: "left"})
    with pytest.raises(InputError, match=r"repeats\[0\].*1 missing, 1 extra"):
        repeatability_of(orig, [_trials({1: "none", 3: "left"})])
    with pytest.raises(InputError, match="at least one"):
        repeatability_of(orig, [])
    with pytest.raises(InputError, match="TrialSet"):
        repeatability_of(orig, [np.zeros(2)])


def test_repeat_trials_bad_inputs(tmp_path):
    from traversability.data.repeat import repeat_trials

    orig = _trials({1: "none", 2: "left"})
    with pytest.raises(InputError, match="TrialSet"):
        repeat_trials([1, 2], tmp_path)
    with pytest.raises(InputError, match="repeats"):
        repeat_trials(orig, tmp_path, repeats=0)
    with pytest.raises(InputError, match="no trials"):
        repeat_trials(orig.subset(np.zeros(0, np.int64)), tmp_path)
    with pytest.raises(UnknownNameError, match="unknown world 'w'"):
        repeat_trials(orig, tmp_path)
    assert not any(tmp_path.iterdir())  # nothing was written
