"""How repeatable are the trial labels? The noise floor of any strip-based model.

A strip at 5 cm cannot tell apart starts that differ by less than a cell, nor the sub-cell
shape of the terrain that the physics sees. If re-running a trial from such an
indistinguishable start (:func:`~traversability.data.plan.jitter_specs`) changes its outcome, no
model of the strip can predict that outcome better than chance. Given ``K >= 2`` outcomes per
trial (the original and ``K - 1`` jittered repeats), this module estimates:

* **Pairwise agreement** ``A``: the mean, over trials, of the fraction of agreeing pairs among
  the trial's ``K`` outcomes. With ``q`` the probability that a start jittered this way gets
  through, each trial's fraction is an unbiased estimate of ``q^2 + (1 - q)^2``, so ``A``
  estimates ``E[q^2 + (1 - q)^2]``.
* **Bounds on the best accuracy** any strip-based classifier can reach, the Bayes accuracy
  ``B = E[max(q, 1 - q)]``. With ``m = max(q, 1 - q)`` in [0.5, 1],
  ``q^2 + (1 - q)^2 = 2 m^2 - 2 m + 1 <= m``, so ``A <= B``; and ``m`` is the concave function
  ``(1 + sqrt(2 a - 1)) / 2`` of ``a = 2 m^2 - 2 m + 1``, so by Jensen
  ``B <= (1 + sqrt(2 A - 1)) / 2``. (This treats the strip as showing everything but the
  jitter; a map with less detail only lowers ``B``.)
* **Time noise** (regression): the root of the mean, over trials with at least two
  successful outcomes, of the unbiased variance of their times. No predictor of a success's
  time can have an RMSE below the root of ``E[Var(t | strip)]``, which this estimates.
* **Reproduction per failure type**: how often a repeat of an originally failed trial fails
  too, by the original's failure type, and how often a success stays one.

The core (:func:`label_repeatability`) is numpy only; :func:`repeatability_of` lines up
TrialSets by trial id; :func:`repeat_trials` runs the jittered repeats of a collection
(``locmap repeat`` on the command line).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from locmap.errors import InputError
from traversability.data.trialset import FAIL_TYPES, TrialSet

__all__ = ["bayes_accuracy_bounds", "label_repeatability", "repeat_trials", "repeatability_of"]


def bayes_accuracy_bounds(pairwise_agreement: float) -> tuple[float, float]:
    """Bounds ``A <= B <= (1 + sqrt(2 A - 1)) / 2`` on the Bayes accuracy from agreement ``A``.

    Parameters
    ----------
    pairwise_agreement : float
        In [0.5, 1] (``q^2 + (1 - q)^2 >= 1/2``; a sampled value a little below is clipped).

    Returns
    -------
    (float, float)
        Lower and upper bound.
    """
    a = float(pairwise_agreement)
    if not (math.isfinite(a) and 0.0 <= a <= 1.0):
        raise InputError(f"pairwise_agreement: expected a number in [0, 1], got {a!r}")
    a = max(a, 0.5)
    return a, 0.5 * (1.0 + math.sqrt(2.0 * a - 1.0))


def label_repeatability(success: np.ndarray, time_s: np.ndarray | None = None) -> dict:
    """Agreement statistics of ``K`` outcomes per trial (column 0: the original).

    Parameters
    ----------
    success : (N, K) bool
        ``N >= 1`` trials, ``K >= 2`` outcomes each.
    time_s : (N, K) float, optional
        Time of each outcome; must be finite where ``success`` (other entries are ignored).

    Returns
    -------
    dict
        ``n_trials``, ``n_outcomes`` (K), ``success_rate`` (originals),
        ``always_positive_accuracy`` (of the originals), ``pairwise_agreement``,
        ``bayes_accuracy_lower`` / ``bayes_accuracy_upper``, ``agreement_with_original``,
        ``failure_reproduced`` (P(repeat fails | original failed); NaN without failures),
        ``success_reproduced``, ``unanimous_fraction`` (trials whose K outcomes all agree), and
        with ``time_s``: ``time_noise_rmse_s`` and ``time_noise_n_trials`` (NaN / 0 when no
        trial has two successes).
    """
    s = np.asarray(success)
    if s.ndim != 2 or s.shape[0] < 1 or s.shape[1] < 2:
        raise InputError(f"success: expected shape (N >= 1, K >= 2), got {s.shape}")
    if s.dtype != bool:
        raise InputError(f"success: expected bool, got {s.dtype}")
    n, k = s.shape
    wins = s.sum(1).astype(np.float64)
    losses = k - wins
    agree = (wins * (wins - 1) + losses * (losses - 1)) / (k * (k - 1))
    a = float(agree.mean())
    lo, hi = bayes_accuracy_bounds(a)
    orig, rep = s[:, 0], s[:, 1:]
    out = {
        "n_trials": int(n),
        "n_outcomes": int(k),
        "success_rate": float(orig.mean()),
        "always_positive_accuracy": float(max(orig.mean(), 1.0 - orig.mean())),
        "pairwise_agreement": a,
        "bayes_accuracy_lower": lo,
        "bayes_accuracy_upper": hi,
        "agreement_with_original": float((rep == orig[:, None]).mean()),
        "failure_reproduced": float((~rep[~orig]).mean()) if (~orig).any() else math.nan,
        "success_reproduced": float(rep[orig].mean()) if orig.any() else math.nan,
        "unanimous_fraction": float(((wins == 0) | (wins == k)).mean()),
    }
    if time_s is not None:
        t = np.asarray(time_s, dtype=np.float64)
        if t.shape != s.shape:
            raise InputError(f"time_s: expected shape {s.shape} like success, got {t.shape}")
        if not np.isfinite(t[s]).all():
            raise InputError("time_s: not finite for a successful outcome")
        tt = np.where(s, t, np.nan)
        many = s.sum(1) >= 2
        if many.any():
            var = np.nanvar(tt[many], axis=1, ddof=1)
            out["time_noise_rmse_s"] = float(math.sqrt(var.mean()))
        else:
            out["time_noise_rmse_s"] = math.nan
        out["time_noise_n_trials"] = int(many.sum())
    return out


def repeatability_of(original: TrialSet, repeats: Sequence[TrialSet]) -> dict:
    """:func:`label_repeatability` of TrialSets lined up by trial id, plus failure types.

    Parameters
    ----------
    original : TrialSet
        The trials as collected.
    repeats : sequence of TrialSet
        One or more re-runs (e.g. of :func:`~traversability.data.plan.jitter_specs` plans) holding
        exactly the original's trial ids, in any order.

    Returns
    -------
    dict
        :func:`label_repeatability`'s keys, plus ``by_fail_type``: for each failure type of
        the originals, ``{"n": trials, "reproduced": P(repeat fails too)}``, and
        ``repeat_fail_types``: counts of the repeats' outcomes by type.
    """
    if not isinstance(original, TrialSet):
        raise InputError(f"original: expected a TrialSet, got {type(original).__name__}")
    if len(original) == 0:
        raise InputError("original: no trials")
    repeats = list(repeats)
    if not repeats:
        raise InputError("repeats: need at least one repeated TrialSet")
    ids = original.trial_id
    cols_s, cols_t, cols_f = [original.success], [original.time_s], [original.fail_type]
    for r, ts in enumerate(repeats):
        if not isinstance(ts, TrialSet):
            raise InputError(f"repeats[{r}]: expected a TrialSet, got {type(ts).__name__}")
        if len(ts) != len(ids) or not np.array_equal(np.sort(ts.trial_id), np.sort(ids)):
            missing = np.setdiff1d(ids, ts.trial_id)
            extra = np.setdiff1d(ts.trial_id, ids)
            raise InputError(
                f"repeats[{r}]: trial ids differ from the original's "
                f"({len(missing)} missing, {len(extra)} extra, {len(ts)} rows for {len(ids)})"
            )
        order = np.argsort(ts.trial_id)[np.argsort(np.argsort(ids))]
        cols_s.append(ts.success[order])
        cols_t.append(ts.time_s[order])
        cols_f.append(ts.fail_type[order])
    s, t, f = np.stack(cols_s, 1), np.stack(cols_t, 1), np.stack(cols_f, 1)
    out = label_repeatability(s, t)
    by_type = {}
    for code in np.unique(f[:, 0]):
        if code == 0:
            continue
        rows = f[:, 0] == code
        by_type[FAIL_TYPES[code]] = {
            "n": int(rows.sum()),
            "reproduced": float((~s[rows, 1:]).mean()),
        }
    out["by_fail_type"] = by_type
    codes, counts = np.unique(f[:, 1:], return_counts=True)
    out["repeat_fail_types"] = {FAIL_TYPES[c]: int(m) for c, m in zip(codes, counts)}
    return out


def repeat_trials(
    original: TrialSet,
    out_dir: str | os.PathLike,
    *,
    repeats: int = 2,
    xy_m: float = 0.025,
    yaw_deg: float = 0.3,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool | None = None,
    shard_size: int = 64,
    world=None,
) -> list[TrialSet]:
    """Run every trial of ``original`` again from jittered starts, ``repeats`` times.

    Repeat ``k`` (1, 2, ...) runs :func:`~traversability.data.plan.jitter_specs` of the trials'
    planned starts with seed ``k`` under the original's trial parameters (its ``config``), as a
    resumable collection in ``out_dir/repeat-<k>/``: a stopped run continues where it stopped,
    a finished repeat is read back. A moved start builds its own local world around it (cut
    from the same world-anchored 5 cm collision grid, so the terrain under the rover is the
    same), ~0.55 s a trial on one core.

    Parameters
    ----------
    original : TrialSet
        A collection, e.g. ``locmap collect``'s: of a registered world (``world_id``), or
        of a world file whose spec its config records.
    out_dir : str or os.PathLike
    repeats : int
        >= 1.
    xy_m, yaw_deg : float
        Jitter limits (see :func:`~traversability.data.plan.jitter_specs`; defaults: half a 5 cm
        cell and 0.3 deg, which moves the far end of a strip by about one cell).
    workers, scheduler, progress, shard_size
        See :func:`~traversability.data.shards.collect_trials`.
    world : str, os.PathLike or WorldSpec, optional
        The world of ``original`` when it is neither registered nor recorded in its config
        (see :func:`~traversability.data.collection.trials_world`).

    Returns
    -------
    list of TrialSet
        One per repeat, rows in the order of ``original``'s trial ids.
    """
    from traversability.data.collection import WORLD_KEY, plan_world, trials_world, world_record
    from traversability.data.plan import jitter_specs
    from traversability.data.shards import collect_trials
    from traversability.data.trials import TrialParams, TrialRunner

    if not isinstance(original, TrialSet):
        raise InputError(f"original: expected a TrialSet, got {type(original).__name__}")
    if len(original) == 0:
        raise InputError("original: no trials to repeat")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise InputError(f"repeats: expected an integer >= 1, got {repeats!r}")
    if not original.world_id:
        raise InputError("original: the TrialSet names no world")
    trial = dict((original.config or {}).get("trial", {}))
    if "drop_heights_m" in trial:
        trial["drop_heights_m"] = tuple(trial["drop_heights_m"])
    try:
        params = TrialParams(**trial)
    except TypeError as exc:
        raise InputError(f"original: config.trial holds unknown parameters ({exc})") from exc
    world = trials_world(original, world)  # with its seed, also a world file's collection
    planned = {s.trial_id: s for s in plan_world(world)}
    unknown = [int(i) for i in original.trial_id if int(i) not in planned]
    if unknown:
        raise InputError(
            f"original: {len(unknown)} trial ids are not in {original.world_id}'s plan "
            f"(first {unknown[0]})"
        )
    specs = [planned[int(i)] for i in original.trial_id]
    jitter_specs(specs[:1], xy_m=xy_m, yaw_deg=yaw_deg, seed=0)  # bad limits: before any write
    record = world_record(world)
    recorded = {} if record is None else {WORLD_KEY: record}
    out = Path(out_dir)
    results = []
    for k in range(1, repeats + 1):
        folder = out / f"repeat-{k}"
        results.append(
            collect_trials(
                TrialRunner(world, params),
                jitter_specs(specs, xy_m=xy_m, yaw_deg=yaw_deg, seed=k),
                folder,
                world_id=world.id,
                world_seed=world.seed,
                config={
                    "trial": params.to_dict(),
                    "jitter": {"xy_m": float(xy_m), "yaw_deg": float(yaw_deg), "seed": k},
                    **recorded,
                },
                shard_size=shard_size,
                workers=workers,
                scheduler=scheduler,
                resume=folder.exists(),
                progress=progress,
            )
        )
    return results
