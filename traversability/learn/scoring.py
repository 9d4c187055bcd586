"""Predictions and scores of a trained traversability net on a StripDataset.

:func:`predict` gives the probability of "traversable" (classification) or the time in
seconds (regression) for rows of a :class:`~traversability.data.dataset.StripDataset`,
averaged with the prediction for each strip's left-right mirror image by default;
:func:`evaluate` turns them into a report row (:mod:`traversability.learn.report`).

Small data: :func:`_split_indices` is the seeded split of the commands and of training's
validation part. It stratifies as :func:`~traversability.data.dataset.stratified_split` does
whenever scikit-learn can (each class with at least 2 members, and at least 2 strips in each
part); otherwise it falls back to a plain seeded split and says so (a note for the report),
rather than failing with scikit-learn's "least populated class" error.
"""

from __future__ import annotations

import math

import numpy as np

from locmap.errors import ConfigError, InputError, NotAvailableError
from traversability.data.dataset import StripDataset
from traversability.data.normalize import StripTorchDataset

__all__ = ["evaluate", "predict"]


def _split_indices(
    labels, test_fraction: float, *, seed: int | None = 0, what: str = "split"
) -> tuple[np.ndarray, np.ndarray, str | None]:
    """A seeded split of ``labels``' rows: stratified where possible, else plain.

    Parameters
    ----------
    labels : (N,) bool
        The classes (True = traversable); N >= 2.
    test_fraction : float
        In (0, 1); the test part gets ``ceil(test_fraction * N)`` rows, at least 1 and at
        most N - 1.
    seed : int or None
    what : str
        The split's name for the note ("train/test split", "validation split").

    Returns
    -------
    train_idx, test_idx : (N_train,), (N_test,) int64
        Sorted; both non-empty.
    note : str or None
        Why the split is not stratified; None when it is (then it equals
        ``stratified_split``'s) or when one class is absent (nothing to stratify).

    Raises
    ------
    InputError
        Fewer than 2 rows (the minimum: one for each part).
    """
    from sklearn.model_selection import train_test_split

    from traversability.data.dataset import stratified_split

    y = np.asarray(labels, bool).ravel()
    n = len(y)
    if not 0 < test_fraction < 1:
        raise ConfigError(f"test_fraction: must lie in (0, 1), got {test_fraction!r}")
    if n < 2:
        raise InputError(f"{what}: needs at least 2 strips (one for each part), got {n}")
    # scikit-learn's own rounding of a float test size, kept inside [1, n - 1]
    n_test = min(max(math.ceil(test_fraction * n), 1), n - 1)
    counts = np.bincount(y.astype(int), minlength=2)
    if counts.min() >= 2 and n_test >= 2 and n - n_test >= 2:
        tr, te = stratified_split(y, test_fraction, seed=seed)
        return tr, te, None
    note = None
    if counts.min() == 1:
        lone = "failure" if counts[0] == 1 else "success"
        note = f"{what} not stratified: the {lone} class has 1 member (stratifying needs 2)"
    elif counts.min() >= 2:
        note = (
            f"{what} not stratified: {n} strips are too few for 2 or more in each part "
            "(stratifying needs them)"
        )
    tr, te = train_test_split(np.arange(n), test_size=n_test, random_state=seed)
    return np.sort(tr).astype(np.int64), np.sort(te).astype(np.int64), note


def _resolve_device(name: str):
    import torch

    if name.startswith("cuda") and not torch.cuda.is_available():
        raise NotAvailableError(f"device {name!r}: CUDA is not available on this machine")
    return torch.device(name)


def _batched_forward(net, x, batch_size: int, device):
    import torch

    outs = []
    with torch.inference_mode():
        for lo in range(0, len(x), batch_size):
            outs.append(net(x[lo : lo + batch_size].to(device)).float().cpu())
    if not outs:
        return torch.zeros((0, 2) if net.task == "classification" else (0,))
    return torch.cat(outs)


def predict(
    net,
    ds: StripDataset,
    indices=None,
    *,
    batch_size: int = 512,
    device: str = "cpu",
    mirror_average: bool = True,
) -> np.ndarray:
    """Predictions of a trained net on rows of a StripDataset.

    Parameters
    ----------
    net : TraversabilityNet
    ds : StripDataset
    indices : (M,) int, optional
        Rows to predict; default all.
    batch_size : int
    device : str
    mirror_average : bool
        Average the prediction for each strip with the one for its left-right mirror image
        (the probabilities, or the times). The rover and its physics are symmetric, so both
        have the same outcome; training mirrors strips at random for the same reason. On the
        lunar-v0 truth strips this raised the compact CNN's AUC in every one of 12 trainings
        (two 80/20 splits, two class weightings, several seeds), by 0.011 on average, and
        its accuracy by 0.3 points on average. It costs a second forward pass.

    Returns
    -------
    (M,) float64
        Classification: the probability of "traversable" for every selected row, under the
        training data's class balance (the loss' class weights undone).
        Regression: the predicted time in seconds for every selected row (failures included;
        score them only where ``success``).
    """
    idx = np.arange(len(ds)) if indices is None else np.asarray(indices, np.int64)
    if len(idx) == 0:
        return np.zeros(0)
    # normalise as the classification view does (that view keeps every row)
    view = StripTorchDataset(
        ds, idx, task="classification", use_variance=getattr(net, "in_chans", 1) == 2
    )
    dev = _resolve_device(device)
    net = net.to(dev).eval()
    views = (view.x, view.x.flip(-1)) if mirror_average else (view.x,)
    preds = []
    for x in views:
        out = _batched_forward(net, x, batch_size, dev)
        preds.append(net.posterior(out) if net.task == "classification" else out)
    net.cpu()
    return (sum(preds[1:], preds[0]) / len(preds)).double().numpy()


def evaluate(
    net,
    ds: StripDataset,
    indices=None,
    *,
    device: str = "cpu",
    mirror_average: bool = True,
    outputs: np.ndarray | None = None,
) -> dict:
    """Scores of a trained net on rows of ``ds`` (its test part), as a report row.

    Classification: :func:`~traversability.learn.report.classification_metrics` (hard decision:
    probability > 0.5). Regression: :func:`~traversability.learn.report.regression_metrics` over
    the successful rows. ``mirror_average``: as :func:`predict`; the row records it.
    ``outputs``: :func:`predict`'s outputs on ``indices`` made already (with the same
    ``mirror_average``), so that a caller who keeps them does not run the net twice.
    """
    from traversability.learn.models import count_flops, count_params
    from traversability.learn.report import classification_metrics, regression_metrics

    idx = np.arange(len(ds)) if indices is None else np.asarray(indices, np.int64)
    if outputs is not None:
        outputs = np.asarray(outputs, np.float64)
        if outputs.shape != idx.shape:
            raise InputError(f"evaluate: {outputs.shape} outputs for {idx.shape} rows")
    if net.task == "classification":
        prob = (
            predict(net, ds, idx, device=device, mirror_average=mirror_average)
            if outputs is None
            else outputs
        )
        metrics = classification_metrics(ds.success[idx], prob)
    else:
        ok_rows = ds.success[idx]  # failures have no time to score
        ok = idx[ok_rows]
        pred_s = (
            predict(net, ds, ok, device=device, mirror_average=mirror_average)
            if outputs is None
            else outputs[ok_rows]
        )
        metrics = regression_metrics(ds.time_s[ok], pred_s)
    return {
        "model": net.name,
        "kind": "cnn",
        "fit": "trained",
        "task": net.task,
        "head": net.head_kind,
        "in_chans": net.in_chans,
        "mirror_average": bool(mirror_average),
        **metrics,
        "flops": count_flops(net),
        "params": count_params(net),
    }
