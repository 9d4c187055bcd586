"""Training of traversability models: seeded, early-stopped, resumable, CPU or CUDA.

Two tasks, as in thesis chapter 6:

- ``classification``: does the rover get through? Cross-entropy over the 2-way output, with
  class weights against the imbalance (about 90 % of strips are traversable): ``balanced``
  weights each class by ``n / (2 n_c)``; the weights are reported, and predictions undo them
  (logit adjustment), so that their 0.5 threshold aims at plain accuracy while training
  still sees the rare failures at full weight.
- ``regression``: how long does it take, on the traversable strips? Mean squared error in
  seconds (the net outputs seconds; its last layer works at unit scale through the
  ``target_mean``/``target_std`` buffers set from the training times).

A validation part (``val_fraction``, stratified, seeded) is split off the training indices;
training stops early when the validation loss has not improved for ``patience`` epochs, or
when the time budget ``max_time_s`` is spent (for the large timm models on a CPU), and the
best epoch's weights are kept.

Determinism: the weights are initialised and dropout drawn from torch's generator seeded
with ``seed`` inside :func:`torch.random.fork_rng` (the caller's global state is restored
afterwards); the batch order and the left-right mirroring (the rover and its physics are
symmetric, so a mirrored strip has the same outcome) come from numpy generators seeded with
``(seed, epoch)``, and the learning rate is a closed-form cosine of the epoch. Same data,
config and seed on the CPU, with the same number of torch threads, give the same weights, also
across an interruption and ``resume``. Another thread count sums in another order, and the
training comes out different (on CUDA, kernels and the GPU's generator make runs close but not
bitwise equal).

Checkpoints (``out_dir/last.pt`` every epoch, ``out_dir/best.pt`` at each improvement) are
:mod:`traversability.learn.checkpoints`. They hold no wall time, so that the same data, config
and seed give byte-identical files (also across an interruption and ``resume``); the times
(per epoch, and the total that the ``max_time_s`` budget counts across resumes) are kept
beside them in ``out_dir/timing.json``. Predictions and scores of the trained net are
:mod:`traversability.learn.scoring`.

Small data: the validation split falls back to a plain seeded split where a class has fewer
than 2 members (:func:`traversability.learn.scoring._split_indices`), balanced class weights
are switched off when the training part holds one class only, and too few strips are an
:class:`~locmap.errors.InputError` naming the minimum; :attr:`TrainResult.notes` says which
fallback was taken.
"""

from __future__ import annotations

import copy
import hashlib
import math
import numbers
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from locmap.errors import ConfigError, InputError
from traversability.data.dataset import StripDataset
from traversability.data.normalize import StripTorchDataset, _check_task
from traversability.learn.checkpoints import _load_state, load_checkpoint, save_checkpoint
from traversability.learn.scoring import _batched_forward, _resolve_device, _split_indices

__all__ = [
    "TrainConfig",
    "TrainResult",
    "dataset_fingerprint",
    "train_model",
]

#: TrainConfig options added after nets were trained and cached, with the value that trains
#: as before: at that value they stay out of the study's model stage key
#: (:func:`locmap.study.stages.model_inputs`) and out of :meth:`TrainConfig.identity` (what
#: a resumed checkpoint must share)
TRAIN_KEY_UNCHANGED_AT = {"ema_decay": None, "shift_cells": 0}


def without_unchanged_options(fields: dict) -> dict:
    """``fields`` (a TrainConfig as a dict) less the later options at their "as before" value."""
    return {k: v for k, v in fields.items() if TRAIN_KEY_UNCHANGED_AT.get(k, ...) != v}


#: Wall times of a run in its folder, beside ``last.pt`` (see :func:`_read_timing`).
_TIMING = "timing.json"


@dataclass
class TrainConfig:
    """Training parameters (TOML-friendly).

    Parameters
    ----------
    model : str
        A name of :func:`traversability.learn.models.available_models`.
    task : {"classification", "regression"}
    head : str, optional
        Head kind (default: the model's own).
    use_variance : bool
        Feed the map's height variance as a second channel.
    epochs, batch_size : int
    lr, weight_decay : float
        AdamW; the learning rate follows a cosine schedule from ``lr`` over ``epochs``.
    val_fraction : float
        Part of the training indices held out for early stopping.
    patience : int
        Epochs without a better validation loss before stopping.
    class_weight : {"balanced", "none"}
    mirror : bool
        Random left-right mirroring of training strips.
    shift_cells : int
        Random shifts of training strips by up to this many cells along and across the drive
        (edge cells repeated), each axis drawn uniformly; 0: none. Default 1 (since stop 36;
        0 before): on a dev split of the lunar-v2 training strips (never the test part) it
        raised the compact CNN's accuracy from 94.58 to 95.09 % and its AUC from 0.957 to
        0.962 (means over 3 and 6 seeds; docs/experiments.md, "Training the compact CNN
        better"); ``shift_cells = 0`` trains as before and keeps the old cache keys.
    dropout : float
    seed : int
    device : {"cpu", "cuda", "cuda:N"}
    max_time_s : float, optional
        Wall-time budget of the training loop; stops inside an epoch when spent.
    max_train_samples : int, optional
        Train on a seeded stratified subset of at most this many strips (for slow models).
    weights : str, optional
        Local weights file to start from (see
        :func:`traversability.learn.checkpoints.load_weights`).
    model_kwargs : dict
        Passed to the backbone builder.
    ema_decay : float, optional
        Keep an exponential moving average of the weights, updated after every optimiser step
        with this decay (:class:`torch.optim.swa_utils.AveragedModel`), its BatchNorm
        statistics recomputed on the training strips before each validation; validation,
        early stopping and the returned net use the average. Default: off.
    """

    model: str = "compact"
    task: str = "classification"
    head: str | None = None
    use_variance: bool = False
    epochs: int = 30
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    val_fraction: float = 0.1
    patience: int = 8
    class_weight: str = "balanced"
    mirror: bool = True
    shift_cells: int = 1
    dropout: float = 0.2
    seed: int = 0
    device: str = "cpu"
    max_time_s: float | None = None
    max_train_samples: int | None = None
    weights: str | None = None
    model_kwargs: dict = field(default_factory=dict)
    ema_decay: float | None = None

    def validate(self) -> None:
        """Raise :class:`~locmap.errors.ConfigError` for a bad parameter (before any work).

        Every number is checked (integers >= 1, finite rates, fractions in range), the seed
        is one every library takes (:func:`locmap.outputs.check_seed`) and ``model_kwargs``
        must fit the model's builder (names, kinds of value, and for the compact net its
        ranges; :func:`traversability.learn.models._check_build_kwargs`).
        """
        from locmap.outputs import check_seed
        from traversability.learn.models import _check_build_kwargs, available_models

        self.task = _check_task(self.task)
        if self.model not in available_models():
            from locmap.errors import UnknownNameError

            raise UnknownNameError(
                f"unknown model {self.model!r}; available: {', '.join(available_models())}"
            )
        if not (_is_int(self.shift_cells) and 0 <= self.shift_cells <= 10):
            raise ConfigError(f"shift_cells: must be an integer in 0..10, got {self.shift_cells!r}")
        for k in ("epochs", "batch_size", "patience"):
            v = getattr(self, k)
            if not (_is_int(v) and v >= 1):
                raise ConfigError(f"{k}: must be an integer >= 1, got {v!r}")
        for k in ("lr", "weight_decay"):
            v = getattr(self, k)
            if not (_is_number(v) and v >= 0):
                raise ConfigError(f"{k}: must be a finite number >= 0, got {v!r}")
        if not (_is_number(self.val_fraction) and 0 < self.val_fraction < 1):
            raise ConfigError(f"val_fraction: must lie in (0, 1), got {self.val_fraction!r}")
        if self.ema_decay is not None and not (
            _is_number(self.ema_decay) and 0 < self.ema_decay < 1
        ):
            raise ConfigError(f"ema_decay: must lie in (0, 1), got {self.ema_decay!r}")
        if not (_is_number(self.dropout) and 0 <= self.dropout < 1):
            raise ConfigError(f"dropout: must lie in [0, 1), got {self.dropout!r}")
        for k in ("use_variance", "mirror"):
            if not isinstance(getattr(self, k), bool):
                raise ConfigError(f"{k}: expected true or false, got {getattr(self, k)!r}")
        if self.class_weight not in ("balanced", "none"):
            raise ConfigError(
                f"class_weight: expected 'balanced' or 'none', got {self.class_weight!r}"
            )
        if self.max_time_s is not None and not (
            isinstance(self.max_time_s, (int, float))
            and not isinstance(self.max_time_s, bool)
            and self.max_time_s > 0
        ):
            raise ConfigError(f"max_time_s: must be > 0, got {self.max_time_s!r}")
        if self.max_train_samples is not None and not (
            _is_int(self.max_train_samples) and self.max_train_samples >= 2
        ):
            raise ConfigError(
                f"max_train_samples: must be an integer >= 2, got {self.max_train_samples!r}"
            )
        if not isinstance(self.device, str) or not (
            self.device == "cpu" or self.device.startswith("cuda")
        ):
            raise ConfigError(f"device: expected 'cpu' or 'cuda[:N]', got {self.device!r}")
        self.seed = check_seed(self.seed, name="seed")
        _check_build_kwargs(self.model, self.model_kwargs)

    def identity(self) -> dict:
        """The fields a resumed run must share with the checkpoint (all but the budgets).

        Options added later are left out at their "as before" value
        (:data:`TRAIN_KEY_UNCHANGED_AT`), so that older checkpoints still resume.
        """
        d = asdict(self)
        for k in ("epochs", "max_time_s", "device", "patience"):
            d.pop(k)
        return without_unchanged_options(d)


@dataclass
class TrainResult:
    """What :func:`train_model` returns.

    Attributes
    ----------
    model : TraversabilityNet
        With the best epoch's weights, in eval mode, on the CPU.
    history : list of dict
        Per epoch: ``epoch``, ``train_loss``, ``val_loss``, ``val_metric`` (balanced accuracy
        or RMSE in s), ``lr``, ``seconds``, ``samples``.
    best_epoch : int
    stop_reason : str
        "epochs", "early stopping", "time budget", "callback" or "already finished".
    class_weights : list of float or None
    train_seconds : float
        Wall time of the training loop (this call and any resumed ones).
    n_train, n_val : int
    checkpoint : Path or None
        ``best.pt`` when ``out_dir`` was given.
    notes : list of str
        Small-data fallbacks taken (an unstratified validation split, class weights off
        for a one-class training part); empty on ordinary data.
    """

    model: object
    history: list
    best_epoch: int
    stop_reason: str
    class_weights: list | None
    train_seconds: float
    n_train: int
    n_val: int
    checkpoint: Path | None = None
    notes: list = field(default_factory=list)

    def summary(self) -> dict:
        """The result without the model and history (JSON-friendly)."""
        return {
            "best_epoch": self.best_epoch,
            "epochs_run": len(self.history),
            "stop_reason": self.stop_reason,
            "class_weights": self.class_weights,
            "train_seconds": self.train_seconds,
            "n_train": self.n_train,
            "n_val": self.n_val,
            "samples_seen": int(sum(h["samples"] for h in self.history)),
            **({"notes": list(self.notes)} if self.notes else {}),
        }


def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def dataset_fingerprint(ds: StripDataset) -> str:
    """A hash of a dataset's strips, labels and trial ids (ties a checkpoint to its data)."""
    h = hashlib.blake2b(digest_size=16)
    for a in (ds.strips, ds.success, ds.time_s, ds.trial_id):
        h.update(np.ascontiguousarray(a).tobytes())
    if ds.variance is not None:
        h.update(np.ascontiguousarray(ds.variance).tobytes())
    return h.hexdigest()


# ----------------------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------------------


def _subset(idx: np.ndarray, ds: StripDataset, n: int | None, seed: int, notes: list) -> np.ndarray:
    if n is None or len(idx) <= n:
        return idx
    keep, _, note = _split_indices(
        ds.success[idx], 1 - n / len(idx), seed=seed, what="max_train_samples subset"
    )
    if note:
        notes.append(note)
    return idx[keep]


def _read_timing(out: Path | None, ckpt: dict) -> tuple[float, list]:
    """Wall times of a resumed run: ``(train_seconds, per-epoch seconds)``.

    They live in ``timing.json`` beside ``last.pt`` (a checkpoint holds no wall time, so
    that the same seed gives the same bytes); checkpoints from before that hold them
    themselves. Unknown times (a missing or stale file) are 0 s in the total and NaN per
    epoch.
    """
    import json

    n = len(ckpt["history"])
    if "train_seconds" in ckpt:
        return float(ckpt["train_seconds"]), [h.get("seconds", math.nan) for h in ckpt["history"]]
    try:
        timing = json.loads((out / _TIMING).read_text())
        seconds = [float(v) for v in timing["epoch_seconds"]]
        if int(timing["epoch"]) == int(ckpt["epoch"]) and len(seconds) == n:
            return float(timing["train_seconds"]), seconds
    except (OSError, ValueError, TypeError, KeyError):
        pass
    return 0.0, [math.nan] * n


def _write_timing(out: Path, epoch: int, train_seconds: float, history: list) -> None:
    import json

    from locmap._io import atomic_write_text

    timing = {
        "epoch": epoch,
        "train_seconds": train_seconds,
        "epoch_seconds": [h["seconds"] for h in history],
    }
    atomic_write_text(out / _TIMING, json.dumps(timing) + "\n")


def _shift_batch(x, shifts: np.ndarray, k: int):
    """Strip ``i`` moved by ``shifts[i] = (rows, columns)``: out[r, c] = x[r + dy, c + dx].

    Cells that come from beyond the edge repeat the edge cell.
    """
    import torch

    h, w = x.shape[-2:]
    padded = torch.nn.functional.pad(x, (k, k, k, k), mode="replicate")
    out = torch.empty_like(x)
    for dy, dx in np.unique(shifts, axis=0):
        sel = torch.from_numpy(np.flatnonzero((shifts == (dy, dx)).all(1)))
        out[sel] = padded[sel, :, k + dy : k + dy + h, k + dx : k + dx + w]
    return out


def _ema_model(net, decay: float | None):
    """The weights' moving average (BatchNorm statistics: :func:`_refresh_batch_norm`), or None."""
    if decay is None:
        return None
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    return AveragedModel(net, multi_avg_fn=get_ema_multi_avg_fn(float(decay)), use_buffers=False)


def _refresh_batch_norm(net, x, batch_size: int, device) -> None:
    """Recompute the BatchNorm statistics of averaged weights on the training strips.

    The running statistics belong to the weights that produced them; averaged weights need
    their own (:func:`torch.optim.swa_utils.update_bn`, one forward pass, no mirroring).
    """
    import torch
    from torch.optim.swa_utils import update_bn

    # train mode draws dropout masks: keep them out of the training's random stream
    with torch.random.fork_rng(devices=[device.index or 0] if device.type == "cuda" else []):
        update_bn((x[lo : lo + batch_size] for lo in range(0, len(x), batch_size)), net, device)


def _loss_fn(task: str, class_weights):
    import torch
    from torch import nn

    if task == "classification":
        w = None if class_weights is None else torch.tensor(class_weights, dtype=torch.float32)
        return nn.CrossEntropyLoss(weight=w)
    return nn.MSELoss()


def _val_scores(net, view: StripTorchDataset, loss_fn, batch_size, device) -> tuple[float, float]:
    from traversability.learn.report import classification_metrics, regression_metrics

    net.eval()
    out = _batched_forward(net, view.x, batch_size, device)
    loss = float(loss_fn(out, view.y))
    if net.task == "classification":
        prob = net.posterior(out).numpy()
        metric = classification_metrics(view.y.numpy().astype(bool), prob)["balanced_accuracy"]
    else:
        metric = regression_metrics(view.y.numpy(), out.numpy())["rmse_s"]
    return loss, float(metric)


def train_model(
    ds: StripDataset,
    config: TrainConfig | None = None,
    out_dir: str | os.PathLike | None = None,
    *,
    train_idx=None,
    resume: bool = False,
    progress: bool | None = None,
    callback=None,
) -> TrainResult:
    """Train one model on (a part of) a StripDataset.

    Parameters
    ----------
    ds : StripDataset
    config : TrainConfig, optional
    out_dir : path, optional
        Where ``last.pt`` and ``best.pt`` go; without it nothing is written and ``resume``
        is impossible.
    train_idx : (M,) int, optional
        Rows of ``ds`` to train (and validate) on; default all. Keep the test rows out.
    resume : bool
        Continue from ``out_dir/last.pt`` (same data and config identity, or an error);
        without such a file training starts fresh.
    progress : bool, optional
        tqdm bar over epochs; default on when stderr is a terminal.
    callback : callable, optional
        ``callback(record) -> bool`` after each epoch, before its checkpoint, with that
        epoch's history record; a true return value stops training (``stop_reason = "callback"``),
        as an interruption would: ``resume`` continues with the next epoch.

    Returns
    -------
    TrainResult
    """
    import torch
    from tqdm.auto import tqdm

    from traversability.learn.models import create_model

    cfg = copy.deepcopy(config or TrainConfig())
    cfg.validate()
    device = _resolve_device(cfg.device)
    out = Path(out_dir) if out_dir is not None else None
    if resume and out is None:
        raise ConfigError("resume: needs out_dir")
    idx = np.arange(len(ds)) if train_idx is None else np.asarray(train_idx, np.int64)
    if len(idx) and (idx.min() < 0 or idx.max() >= len(ds)):
        raise InputError(f"train_idx: indices must lie in [0, {len(ds)})")
    notes: list[str] = []
    idx = _subset(idx, ds, cfg.max_train_samples, cfg.seed, notes)
    if len(idx) < 3:
        raise InputError(
            f"too few strips to train: {len(idx)}; training needs at least 3 (2 to train "
            "on and 1 to validate)"
        )
    tr_rel, va_rel, note = _split_indices(
        ds.success[idx], cfg.val_fraction, seed=cfg.seed, what="validation split"
    )
    if note:
        notes.append(note)
    tr_rows, va_rows = idx[tr_rel], idx[va_rel]
    if cfg.task == "regression":  # the regression views keep the successful strips only
        tr_rows, va_rows = tr_rows[ds.success[tr_rows]], va_rows[ds.success[va_rows]]
    if len(tr_rows) < 2 or len(va_rows) < 1:
        what = " successful" if cfg.task == "regression" else ""
        raise InputError(
            f"too few{what} strips to train: {len(tr_rows)} for training, {len(va_rows)} for "
            f"validation; training needs at least 2 and 1"
            + (" (a time regression learns from successes only)" if what else "")
        )
    tr_view = StripTorchDataset(ds, tr_rows, task=cfg.task, use_variance=cfg.use_variance)
    va_view = StripTorchDataset(ds, va_rows, task=cfg.task, use_variance=cfg.use_variance)
    class_weights = None
    if cfg.task == "classification" and cfg.class_weight == "balanced":
        counts = np.bincount(tr_view.y.numpy(), minlength=2).astype(float)
        if counts.min() > 0:
            class_weights = [float(len(tr_view) / (2 * c)) for c in counts]
        else:  # a weight for an absent class would skew every prediction towards it
            only = "traversable" if counts[1] else "failed"
            notes.append(f"class weights off: the training part holds only {only} strips")
    loss_fn = _loss_fn(cfg.task, class_weights).to(device)
    val_loss_fn = _loss_fn(cfg.task, class_weights)  # validation outputs come back to the CPU
    fingerprint = dataset_fingerprint(ds)
    identity = {**cfg.identity(), "train_rows": hashlib.sha1(idx.tobytes()).hexdigest()}

    ckpt = None
    last_path = out / "last.pt" if out is not None else None
    if resume and last_path.exists():
        ckpt = load_checkpoint(last_path)
        if ckpt.get("dataset") != fingerprint:
            raise ConfigError(f"{last_path}: the checkpoint was trained on another dataset")
        if ckpt.get("identity") != identity:
            diff = sorted(
                k
                for k in set(identity) | set(ckpt.get("identity", {}))
                if identity.get(k) != ckpt.get("identity", {}).get(k)
            )
            raise ConfigError(f"{last_path}: the checkpoint has another configuration ({diff})")

    fork_devices = [device.index or 0] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=fork_devices):
        torch.manual_seed(cfg.seed)
        net = create_model(
            cfg.model,
            cfg.task,
            in_chans=2 if cfg.use_variance else 1,
            head=cfg.head,
            dropout=cfg.dropout,
            weights=cfg.weights,
            **cfg.model_kwargs,
        )
        if cfg.task == "regression":
            t = tr_view.y.numpy()
            net.set_target_scale(float(t.mean()), float(t.std()))
        elif class_weights is not None:
            net.set_class_weights(class_weights)
        net.to(device)
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        ema = _ema_model(net, cfg.ema_decay)
        judged = net if ema is None else ema.module  # the net that is validated and kept
        history: list[dict] = []
        best_loss, best_epoch, bad_epochs = math.inf, -1, 0
        best_state = None
        spent = 0.0
        stop_reason = "epochs"
        start_epoch = 0
        if ckpt is not None:
            _load_state(net, ckpt["model_state"], last_path)
            opt.load_state_dict(ckpt["optimizer_state"])
            if ema is not None:
                _load_state(ema, ckpt["ema_state"], last_path)
            spent, seconds = _read_timing(out, ckpt)
            history = [{**h, "seconds": t} for h, t in zip(ckpt["history"], seconds)]
            best_loss, best_epoch = float(ckpt["best_loss"]), int(ckpt["best_epoch"])
            bad_epochs = int(ckpt["bad_epochs"])
            best_state = ckpt["best_state"]
            start_epoch = int(ckpt["epoch"]) + 1
            torch.set_rng_state(ckpt["torch_rng"])
            if ckpt.get("stop_reason") in ("early stopping",):
                start_epoch = cfg.epochs  # a finished run stays finished
                stop_reason = "already finished"
        x_all, y_all = tr_view.x, tr_view.y
        n = len(tr_view)
        bar = tqdm(
            range(start_epoch, cfg.epochs),
            desc=f"train {cfg.model}/{cfg.task}",
            disable=None if progress is None else not progress,  # None: tqdm asks isatty
            initial=start_epoch,
            total=cfg.epochs,
        )
        t_start = time.perf_counter()
        for epoch in bar:
            # cosine schedule in closed form: a resumed run gets exactly the same rates
            for group in opt.param_groups:
                group["lr"] = cfg.lr * 0.5 * (1 + math.cos(math.pi * epoch / cfg.epochs))
            net.train()
            rng = np.random.default_rng([cfg.seed, epoch])
            order = rng.permutation(n)
            flips = rng.random(n) < 0.5 if cfg.mirror else np.zeros(n, bool)
            k = cfg.shift_cells
            shifts = rng.integers(-k, k + 1, size=(n, 2)) if k else None
            t0 = time.perf_counter()
            total, seen, out_of_time = 0.0, 0, False
            for lo in range(0, n, cfg.batch_size):
                b = order[lo : lo + cfg.batch_size]
                if len(b) < 2 and seen:  # BatchNorm needs 2 samples; drop a lone straggler
                    continue
                xb = x_all[b]
                fb = torch.from_numpy(flips[b])
                if fb.any():
                    xb = torch.where(fb[:, None, None, None], xb.flip(-1), xb)
                if shifts is not None:
                    xb = _shift_batch(xb, shifts[b], k)
                xb, yb = xb.to(device), y_all[b].to(device)
                loss = loss_fn(net(xb), yb)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                if ema is not None:
                    ema.update_parameters(net)
                total += float(loss.detach()) * len(b)
                seen += len(b)
                if (
                    cfg.max_time_s is not None
                    and spent + time.perf_counter() - t_start > cfg.max_time_s
                ):
                    out_of_time = True
                    break
            if ema is not None:
                _refresh_batch_norm(ema.module, x_all, 512, device)
            val_loss, val_metric = _val_scores(judged, va_view, val_loss_fn, 512, device)
            history.append(
                {
                    "epoch": epoch,
                    "train_loss": total / max(seen, 1),
                    "val_loss": val_loss,
                    "val_metric": val_metric,
                    "lr": float(opt.param_groups[0]["lr"]),  # this epoch's rate
                    "seconds": time.perf_counter() - t0,
                    "samples": seen,
                }
            )
            improved = val_loss < best_loss
            if improved:
                best_loss, best_epoch, bad_epochs = val_loss, epoch, 0
                best_state = {k: v.detach().cpu().clone() for k, v in judged.state_dict().items()}
            else:
                bad_epochs += 1
            bar.set_postfix(loss=f"{history[-1]['train_loss']:.4f}", val=f"{val_loss:.4f}")
            if bad_epochs >= cfg.patience:
                stop_reason = "early stopping"
            if out_of_time:
                stop_reason = "time budget"
            if callback is not None and callback(dict(history[-1])) and stop_reason == "epochs":
                stop_reason = "callback"
            if out is not None:
                base = {
                    "model": net.config(),
                    "train_config": asdict(cfg),
                    "identity": identity,
                    "dataset": fingerprint,
                }
                if improved:
                    save_checkpoint(
                        out / "best.pt",
                        {**base, "model_state": best_state, "epoch": epoch, "val_loss": val_loss},
                    )
                # no wall time in a checkpoint (same seed, same bytes): they go beside it
                save_checkpoint(
                    last_path,
                    {
                        **base,
                        "model_state": {k: v.detach().cpu() for k, v in net.state_dict().items()},
                        "optimizer_state": opt.state_dict(),
                        **({} if ema is None else {"ema_state": ema.state_dict()}),
                        "epoch": epoch,
                        "history": [
                            {k: v for k, v in h.items() if k != "seconds"} for h in history
                        ],
                        "best_loss": best_loss,
                        "best_epoch": best_epoch,
                        "best_state": best_state,
                        "bad_epochs": bad_epochs,
                        "torch_rng": torch.get_rng_state(),
                        "stop_reason": stop_reason,
                    },
                )
                _write_timing(out, epoch, spent + time.perf_counter() - t_start, history)
            if stop_reason in ("early stopping", "time budget", "callback"):
                break
        bar.close()
        spent += time.perf_counter() - t_start
        if best_state is not None:
            net.load_state_dict(best_state)
    net = net.cpu().eval()
    return TrainResult(
        model=net,
        history=history,
        best_epoch=best_epoch,
        stop_reason=stop_reason,
        class_weights=class_weights,
        train_seconds=spent,
        n_train=len(tr_view),
        n_val=len(va_view),
        checkpoint=(out / "best.pt") if out is not None and best_epoch >= 0 else None,
        notes=notes,
    )
