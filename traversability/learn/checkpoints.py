"""Model files: local weights loaded into a net, and training checkpoints.

:func:`load_weights` loads a local weights file into a
:class:`~traversability.learn.models.TraversabilityNet` (nothing is downloaded), e.g. ImageNet
weights fetched elsewhere. Training (:mod:`traversability.learn.train`) writes checkpoints
(``out_dir/last.pt`` every epoch, ``out_dir/best.pt`` at each improvement): dicts of tensors
and plain values, written atomically (:func:`save_checkpoint`) and read back with
``torch.load(weights_only=True)`` (:func:`load_checkpoint`, :func:`load_trained_model`);
anything else (a corrupt file, a pickle of other objects, a checkpoint of another model or
dataset) is refused with a :class:`~locmap.errors.DatasetFormatError`.
"""

from __future__ import annotations

import io
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from locmap._io import atomic_open
from locmap.errors import DatasetFormatError

if TYPE_CHECKING:
    from traversability.learn.models import TraversabilityNet

__all__ = [
    "CHECKPOINT_FORMAT",
    "load_checkpoint",
    "load_trained_model",
    "load_weights",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "locmap.traversability.checkpoint"
CHECKPOINT_VERSION = 1


def _load_tensor_dict(path: Path) -> dict:
    if not path.exists():
        raise DatasetFormatError("no such file", path=path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle, zip and torch errors all mean "not a weights file"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatasetFormatError(
            f"not a readable torch weights file (corrupt, truncated, or it needs unsafe "
            f"unpickling, which is refused): {first}",
            path=path,
        ) from None
    if not isinstance(obj, dict):
        raise DatasetFormatError(f"expected a dict, found {type(obj).__name__}", path=path)
    return obj


def load_weights(net: TraversabilityNet, path: str | os.PathLike) -> dict:
    """Load a local weights file into ``net`` (``torch.load(weights_only=True)``).

    Accepted: a checkpoint written by :func:`save_checkpoint` (its ``model_state``), a
    full state dict of this net, or a state dict of the backbone alone (as timm or torchvision
    save ImageNet weights; a classifier in it is ignored). An RGB first convolution is
    folded into ``in_chans`` channels with timm's ``adapt_input_conv``.

    Returns
    -------
    dict
        ``{"loaded": n_tensors, "part": "model" or "backbone", "adapted": [names]}``.

    Raises
    ------
    DatasetFormatError
        Unreadable file, or weights that do not fit this architecture (fewer than half of
        the backbone's tensors match by name and shape).
    """
    path = Path(path)
    obj = _load_tensor_dict(path)
    state = obj.get("model_state", obj)
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise DatasetFormatError("expected a state dict of tensors", path=path, field="model_state")
    own = net.state_dict()
    if set(state) == set(own) and all(state[k].shape == own[k].shape for k in own):
        net.load_state_dict(state)
        return {"loaded": len(state), "part": "model", "adapted": []}
    prefix = "backbone."
    bb_state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)} or state
    target = net.backbone.state_dict()
    picked, adapted = {}, []
    for k, v in bb_state.items():
        if k not in target:
            continue
        want = target[k]
        if v.shape == want.shape:
            picked[k] = v
        elif v.ndim == 4 and v.shape[0] == want.shape[0] and v.shape[2:] == want.shape[2:]:
            from timm.models import adapt_input_conv

            picked[k] = adapt_input_conv(want.shape[1], v.float(), base_chans=v.shape[1])
            adapted.append(k)
    if len(picked) < 0.5 * len(target):
        raise DatasetFormatError(
            f"weights do not fit model {net.name!r}: {len(picked)} of {len(target)} backbone "
            "tensors match by name and shape",
            path=path,
        )
    net.backbone.load_state_dict(picked, strict=False)
    return {"loaded": len(picked), "part": "backbone", "adapted": adapted}


# ----------------------------------------------------------------------------------------
# Checkpoints
# ----------------------------------------------------------------------------------------


def _canonical(obj):
    """``obj`` rebuilt so that equal payloads pickle to equal bytes.

    Pickle writes an object met twice as a back-reference: a payload made of strings read
    back from an earlier checkpoint (a resumed run) would otherwise share them differently
    from one built fresh. Every string is interned (equal strings: one object) and every
    container rebuilt (never shared).
    """
    if type(obj) is str:
        return sys.intern(obj)
    if isinstance(obj, dict):
        return type(obj)((_canonical(k), _canonical(v)) for k, v in obj.items())
    if type(obj) in (list, tuple):
        return type(obj)(_canonical(v) for v in obj)
    return obj


def save_checkpoint(path: str | os.PathLike, payload: dict) -> Path:
    """Write a checkpoint dict (tensors and plain values only) atomically.

    The same payload gives the same bytes: ``torch.save`` names the zip archive's folder
    after the file it writes (here it would be a random temporary name), so the checkpoint
    is serialised into memory first (folder ``archive``) and the bytes written atomically;
    and the payload is made canonical first (:func:`_canonical`).
    """
    payload = {"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, **payload}
    buf = io.BytesIO()
    torch.save(_canonical(payload), buf)
    with atomic_open(path, "wb") as fh:
        fh.write(buf.getbuffer())
    return Path(path)


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read a checkpoint written by this module, with ``torch.load(weights_only=True)``.

    Raises
    ------
    DatasetFormatError
        Missing, truncated or corrupt file; a file that needs unsafe unpickling (refused);
        a file that is not a locmap traversability checkpoint or has another version.
    """
    path = Path(path)
    ckpt = _load_tensor_dict(path)
    if ckpt.get("format") != CHECKPOINT_FORMAT:
        raise DatasetFormatError(
            f"not a locmap traversability checkpoint (format {ckpt.get('format')!r})",
            path=path,
            field="format",
        )
    if ckpt.get("format_version") != CHECKPOINT_VERSION:
        raise DatasetFormatError(
            f"checkpoint version {ckpt.get('format_version')!r} is not supported "
            f"(this locmap reads {CHECKPOINT_VERSION})",
            path=path,
            field="format_version",
        )
    for key, kind in (("model", dict), ("model_state", dict)):
        if not isinstance(ckpt.get(key), kind):
            raise DatasetFormatError("missing or malformed", path=path, field=key)
    return ckpt


def _build_from_config(cfg: dict, path: Path):
    from traversability.learn.models import checkpoint_build_kwargs, create_model

    try:
        return create_model(
            cfg["name"],
            cfg["task"],
            in_chans=int(cfg["in_chans"]),
            head=cfg["head"],
            dropout=float(cfg.get("dropout", 0.0)),
            **checkpoint_build_kwargs(cfg["name"], dict(cfg.get("build_kwargs", {}))),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetFormatError(
            f"bad model description: {exc}", path=path, field="model"
        ) from None


def _load_state(net, state: dict, path: Path, fld: str = "model_state") -> None:
    own = net.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    bad = [k for k in own if k in state and state[k].shape != own[k].shape]
    if missing or unexpected or bad:
        detail = (
            f"{len(missing)} missing (e.g. {missing[:2]}), {len(unexpected)} unexpected "
            f"(e.g. {unexpected[:2]}), {len(bad)} of another shape (e.g. {bad[:2]})"
        )
        raise DatasetFormatError(
            f"weights do not fit model {net.name!r}: {detail}", path=path, field=fld
        )
    net.load_state_dict(state)


def load_trained_model(path: str | os.PathLike):
    """The model stored in a checkpoint (``best.pt`` or ``last.pt``), in eval mode.

    Raises
    ------
    DatasetFormatError
        As :func:`load_checkpoint`, or when the stored weights do not fit the stored model
        description (a foreign or tampered checkpoint).
    """
    path = Path(path)
    ckpt = load_checkpoint(path)
    net = _build_from_config(ckpt["model"], path)
    _load_state(net, ckpt["model_state"], path)
    return net.eval()
