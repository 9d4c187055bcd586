"""locmap.stats against closed forms: t quantiles, exact binomial tails, normal-theory means."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.errors import ConfigError, InputError
from locmap.stats import binomial_interval, mcnemar_exact, mean_interval, paired_bootstrap


def test_mean_interval_of_three_seeds_uses_the_t_quantile():
    r = mean_interval([1.0, 2.0, 3.0])
    # sd = 1; with 2 degrees of freedom the t CDF is 1/2 + t / (2 sqrt(2 + t^2)), so the
    # 0.975 quantile solves t / sqrt(2 + t^2) = 0.95: t^2 = 2 * 0.95^2 / (1 - 0.95^2)
    t = math.sqrt(2.0 * 0.95**2 / (1.0 - 0.95**2))
    half = t / math.sqrt(3.0)
    assert r["mean"] == 2.0 and r["std"] == pytest.approx(1.0)
    assert r["low"] == pytest.approx(2.0 - half, rel=1e-12)
    assert r["high"] == pytest.approx(2.0 + half, rel=1e-12)
    assert r["n"] == 3 and r["n_nan"] == 0


def test_mean_interval_leaves_nan_out_and_needs_two_values():
    r = mean_interval([4.0, float("nan")])
    assert r["mean"] == 4.0 and math.isnan(r["low"]) and r["n"] == 1 and r["n_nan"] == 1
    assert math.isnan(mean_interval([])["mean"])


def test_binomial_interval_matches_the_closed_forms_at_the_edges():
    # k = 0: upper = 1 - (alpha/2)^(1/n); k = n: lower = (alpha/2)^(1/n)
    lo, hi = binomial_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(1.0 - 0.025 ** (1 / 10), rel=1e-9)
    lo, hi = binomial_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 10), rel=1e-9)


def test_binomial_interval_covers_at_the_stated_rate():
    # an exact interval covers the true p in at least 95 % of draws (Clopper-Pearson is
    # conservative); checked on 400 draws of n = 60 at p = 0.1
    rng = np.random.default_rng(0)
    ks = rng.binomial(60, 0.1, size=400)
    covered = [lo <= 0.1 <= hi for lo, hi in (binomial_interval(int(k), 60) for k in ks)]
    assert np.mean(covered) >= 0.95


def test_mcnemar_exact_is_the_binomial_tail_of_the_discordant_rows():
    a = np.array([1, 1, 1, 1, 1, 1, 0, 0, 1, 0], bool)
    b = np.array([0, 0, 0, 0, 0, 1, 1, 0, 1, 0], bool)
    r = mcnemar_exact(a, b)
    assert (r["a_only"], r["b_only"]) == (5, 1)
    # two-sided: 2 * P(X <= 1), X ~ Bin(6, 1/2) = 2 * (1 + 6) / 64
    assert r["p_value"] == pytest.approx(2 * 7 / 64, rel=1e-12)
    assert mcnemar_exact(a, a)["p_value"] == 1.0


def test_mcnemar_exact_refuses_unpaired_rows():
    with pytest.raises(InputError, match="same rows"):
        mcnemar_exact([True, False], [True])


def test_paired_bootstrap_of_a_mean_matches_normal_theory():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, size=2000)
    r = paired_bootstrap(np.mean, x, n_boot=1000, rng=5)
    half = 1.959964 * x.std(ddof=1) / math.sqrt(x.size)
    assert r["estimate"] == pytest.approx(x.mean())
    assert r["low"] == pytest.approx(x.mean() - half, abs=0.25 * half)
    assert r["high"] == pytest.approx(x.mean() + half, abs=0.25 * half)
    # the same seed gives the same interval; pairs are resampled together
    assert paired_bootstrap(np.mean, x, n_boot=1000, rng=5) == r
    d = paired_bootstrap(lambda a, b: float(np.mean(a - b)), x, x, n_boot=200)
    assert d["low"] == d["high"] == 0.0


def test_paired_bootstrap_counts_undefined_resamples():
    y = np.array([0, 0, 0, 1])  # many resamples hold one class only

    def auc_like(v):
        return float("nan") if v.min() == v.max() else float(v.mean())

    r = paired_bootstrap(auc_like, y, n_boot=300, rng=0)
    assert 0 < r["n_undefined"] < 300


@pytest.mark.parametrize("conf", [0.0, 1.0, 1.5])
def test_a_bad_confidence_is_refused(conf):
    with pytest.raises(ConfigError, match="confidence"):
        mean_interval([1.0, 2.0], confidence=conf)
