"""Intervals and paired tests for research numbers (numpy; scipy inside the functions).

- :func:`mean_interval`: mean of a few runs (seeds) with a Student-t 95 % interval.
- :func:`binomial_interval`: a rate ``k / n`` with its exact (Clopper-Pearson) interval.
- :func:`mcnemar_exact`: are two classifiers' mistakes on the same rows different? The exact
  McNemar test, a two-sided binomial test on the rows where exactly one of them is right.
- :func:`paired_bootstrap`: a statistic of paired rows (e.g. AUC of A minus AUC of B on the
  same test strips) with a percentile bootstrap interval over the rows.

scipy does the distributions (``scipy.stats.t``, ``binomtest``); what is written here is only
the bookkeeping around them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from locmap.errors import ConfigError, InputError

__all__ = ["binomial_interval", "mcnemar_exact", "mean_interval", "paired_bootstrap"]


def _confidence(confidence: float) -> float:
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise ConfigError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    return c


def mean_interval(values: Sequence[float], confidence: float = 0.95) -> dict:
    """Mean of independent runs with a Student-t interval.

    Parameters
    ----------
    values : sequence of float
        One number per run (NaN values are left out and counted in ``n_nan``).
    confidence : float

    Returns
    -------
    dict
        ``mean``, ``low``, ``high``, ``std`` (sample, ddof 1), ``n`` and ``n_nan``. With
        fewer than two finite values the interval is NaN.
    """
    from scipy import stats

    c = _confidence(confidence)
    v = np.asarray(values, dtype=np.float64).ravel()
    finite = v[np.isfinite(v)]
    n = int(finite.size)
    out = {"n": n, "n_nan": int(v.size - n)}
    if n == 0:
        return {
            **out,
            "mean": float("nan"),
            "low": float("nan"),
            "high": float("nan"),
            "std": float("nan"),
        }
    mean = float(finite.mean())
    if n < 2:
        return {**out, "mean": mean, "low": float("nan"), "high": float("nan"), "std": float("nan")}
    sd = float(finite.std(ddof=1))
    half = float(stats.t.ppf(0.5 + c / 2.0, n - 1)) * sd / np.sqrt(n)
    return {**out, "mean": mean, "low": mean - half, "high": mean + half, "std": sd}


def binomial_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a proportion ``k / n``."""
    from scipy import stats

    c = _confidence(confidence)
    k, n = int(k), int(n)
    if n < 1 or not 0 <= k <= n:
        raise InputError(f"binomial_interval: expected 0 <= k <= n and n >= 1, got {k}, {n}")
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=c, method="exact")
    return float(ci.low), float(ci.high)


def mcnemar_exact(correct_a, correct_b) -> dict:
    """Exact McNemar test of two classifiers scored on the same rows.

    Parameters
    ----------
    correct_a, correct_b : (N,) bool
        Whether each classifier got each row right.

    Returns
    -------
    dict
        ``a_only`` (rows only A got right), ``b_only`` and ``p_value``: the two-sided
        binomial probability of a split at least as uneven as ``a_only : b_only`` when
        each discordant row is a fair coin (1.0 when there is none).
    """
    from scipy import stats

    a = np.asarray(correct_a, dtype=bool).ravel()
    b = np.asarray(correct_b, dtype=bool).ravel()
    if a.shape != b.shape:
        raise InputError(f"mcnemar_exact: {a.size} and {b.size} rows; expected the same rows")
    a_only = int(np.sum(a & ~b))
    b_only = int(np.sum(~a & b))
    n = a_only + b_only
    p = 1.0 if n == 0 else float(stats.binomtest(a_only, n, 0.5).pvalue)
    return {"a_only": a_only, "b_only": b_only, "p_value": min(p, 1.0)}


def paired_bootstrap(
    statistic: Callable[..., float],
    *arrays,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng: np.random.Generator | int | None = 0,
) -> dict:
    """A statistic of paired rows with a percentile bootstrap interval.

    Parameters
    ----------
    statistic : callable
        ``statistic(*arrays_resampled) -> float``; every array is resampled with the same
        row indices, so pairs stay pairs.
    *arrays : array_like
        Same first dimension.
    n_boot : int
        Resamples.
    confidence : float
    rng : numpy.random.Generator or int or None
        Seed or generator of the resampling (same seed, same interval).

    Returns
    -------
    dict
        ``estimate`` (on the rows as given), ``low``, ``high``, ``n_boot`` and
        ``n_undefined`` (resamples whose statistic was not finite, left out).
    """
    c = _confidence(confidence)
    if not arrays:
        raise InputError("paired_bootstrap: expected at least one array")
    arrs = [np.asarray(a) for a in arrays]
    n = len(arrs[0])
    if n < 1 or any(len(a) != n for a in arrs):
        raise InputError("paired_bootstrap: expected non-empty arrays of one length")
    if int(n_boot) < 1:
        raise ConfigError(f"paired_bootstrap: n_boot must be >= 1, got {n_boot!r}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    estimate = float(statistic(*arrs))
    values = np.empty(int(n_boot))
    for i in range(int(n_boot)):
        idx = gen.integers(0, n, n)
        values[i] = statistic(*(a[idx] for a in arrs))
    ok = values[np.isfinite(values)]
    if ok.size == 0:
        low = high = float("nan")
    else:
        low, high = (float(q) for q in np.quantile(ok, [0.5 - c / 2.0, 0.5 + c / 2.0]))
    return {
        "estimate": estimate,
        "low": low,
        "high": high,
        "n_boot": int(n_boot),
        "n_undefined": int(values.size - ok.size),
    }
