"""What a model sees of a strip: heights relative to the start cell, the variance channel.

:func:`normalize_strips` and :func:`normalize_variance` turn a
:class:`~traversability.data.dataset.StripDataset`'s strips into model input;
:class:`StripTorchDataset` is the torch view that feeds them to training.
"""

from __future__ import annotations

import numpy as np

from locmap.errors import ConfigError, InputError
from traversability.data.dataset import StripDataset

__all__ = [
    "START_WINDOW",
    "StripTorchDataset",
    "normalize_strips",
    "normalize_variance",
    "start_heights",
]

#: Cells whose mean height is the reference "start cell" height: a 0.5 m x 0.5 m window
#: (rows 38-47, columns 35-44) centred under the rover's centre at the start, which lies
#: 1.0 + 2.286 / 2 = 2.143 m from the back edge and 2.0 m from the left edge. A window rather
#: than one cell so that a single unknown or noisy cell does not move the whole strip.
START_WINDOW = (slice(38, 48), slice(35, 45))


def start_heights(strips: np.ndarray) -> np.ndarray:
    """Reference height of each strip: the mean known height in :data:`START_WINDOW`.

    Falls back to the median of all known cells when the window is unknown, and to 0 when
    the whole strip is unknown.

    Parameters
    ----------
    strips : (N, 170, 80) float

    Returns
    -------
    (N,) float32
    """
    strips = np.asarray(strips, np.float32)
    win = strips[:, START_WINDOW[0], START_WINDOW[1]].reshape(len(strips), -1)
    known = np.isfinite(win)
    cnt = known.sum(1)
    ref = np.where(known, win, 0).sum(1) / np.maximum(cnt, 1)
    missing = cnt == 0
    if missing.any():
        flat = strips[missing].reshape(int(missing.sum()), -1)
        with np.errstate(all="ignore"):
            med = np.array([np.nanmedian(r) if np.isfinite(r).any() else 0.0 for r in flat])
        ref[missing] = med
    return ref.astype(np.float32)


def normalize_strips(strips: np.ndarray, *, fill: float = 0.0) -> np.ndarray:
    """The model input: heights relative to the start cell, NaN replaced.

    Heights become ``z - z_start`` (:func:`start_heights`), so that a model sees the terrain's
    shape and not its altitude in the world. Unknown cells (NaN) become ``fill`` (default 0:
    "level with the start"); a model that must tell unknown from flat gets the map's variance
    as a second channel, where unknown cells are flagged (:func:`normalize_variance`).

    Parameters
    ----------
    strips : (N, 170, 80) float
    fill : float

    Returns
    -------
    (N, 170, 80) float32
    """
    strips = np.asarray(strips, np.float32)
    out = strips - start_heights(strips)[:, None, None]
    np.nan_to_num(out, copy=False, nan=fill)
    return out


def normalize_variance(variance: np.ndarray, *, unknown: float = 1.0) -> np.ndarray:
    """The variance channel: the height standard deviation in metres, unknown cells = ``unknown``.

    A standard deviation has the unit of the height channel, which keeps both channels on one
    scale. ``unknown`` (1 m by default) marks cells the map knows nothing about as very
    uncertain.

    Parameters
    ----------
    variance : (N, 170, 80) float, m^2

    Returns
    -------
    (N, 170, 80) float32
    """
    std = np.sqrt(np.maximum(np.asarray(variance, np.float32), 0))
    np.nan_to_num(std, copy=False, nan=unknown)
    return std


class StripTorchDataset:
    """A map-style torch dataset view of a StripDataset, normalised for the models.

    It has ``__len__`` and ``__getitem__``, which is all :class:`torch.utils.data.DataLoader`
    needs; it does not subclass :class:`torch.utils.data.Dataset` so that importing this
    module does not import torch.

    Items are ``(x, y)``: ``x`` (C, 170, 80) float32 with channel 0 the heights relative to the
    start cell (:func:`normalize_strips`) and, with ``use_variance``, channel 1 the height
    standard deviation (:func:`normalize_variance`); ``y`` is the class (int64, 1 = traversable)
    for ``task="classification"`` and the time in seconds (float32) for
    ``task="regression"``, whose view keeps only successful trials (failures have no time).

    The whole selection is normalised once into tensors ``x`` (N, C, 170, 80) and ``y`` (N,),
    which training slices directly.

    Parameters
    ----------
    ds : StripDataset
    indices : (M,) int, optional
        Rows of ``ds`` to use (default all).
    task : {"classification", "regression"}
    use_variance : bool
    """

    def __init__(
        self,
        ds: StripDataset,
        indices=None,
        *,
        task: str = "classification",
        use_variance: bool = False,
    ) -> None:
        import torch

        task = _check_task(task)
        idx = np.arange(len(ds)) if indices is None else np.asarray(indices, np.int64)
        if task == "regression":
            idx = idx[ds.success[idx]]
        if use_variance and ds.variance is None:
            raise InputError("use_variance: the dataset has no variance layer")
        chans = [normalize_strips(ds.strips[idx])]
        if use_variance:
            chans.append(normalize_variance(ds.variance[idx]))
        self.indices = idx
        self.task = task
        self.x = torch.from_numpy(np.stack(chans, axis=1))
        if task == "classification":
            self.y = torch.from_numpy(ds.success[idx].astype(np.int64))
        else:
            self.y = torch.from_numpy(ds.time_s[idx].astype(np.float32))

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i):
        return self.x[i], self.y[i]


def _check_task(task: str) -> str:
    aliases = {"classification": "classification", "classify": "classification"}
    aliases.update({"regression": "regression", "regress": "regression"})
    if task not in aliases:
        raise ConfigError(f"task: expected 'classification' or 'regression', got {task!r}")
    return aliases[task]
