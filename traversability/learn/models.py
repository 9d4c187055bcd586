"""Traversability networks: the thesis CNNs (through timm) and a compact CNN for 170 x 80 strips.

Every model is a :class:`TraversabilityNet`: a backbone that maps a ``(B, C, 170, 80)`` batch
of strips (C = 1 heights, or 2 with the map's height variance) to a feature vector, and a head
that maps it to

- ``(B, 2)`` logits for ``task="classification"`` (index 1 = traversable; softmax gives the
  probabilities, as the thesis' 2-way softmax output; :meth:`TraversabilityNet.posterior`
  undoes the class weighting of the loss), or
- ``(B,)`` times in seconds for ``task="regression"``.

Registered models (:data:`MODEL_REGISTRY`, :func:`available_models`):

======================  =====================================================================
``compact`` (default)   the network below, designed for this input
``resnet50``            timm ResNet-50
``resnetv2_50``         timm ResNet-50 V2 (pre-activation), the thesis' ResNet50V2
``inception_v3``        timm Inception-v3
``inception_resnet_v2`` timm Inception-ResNet-v2
======================  =====================================================================

The timm models are built with ``pretrained=False`` and ``in_chans`` input channels: nothing
is downloaded. Weights can come from a local file
(:func:`~traversability.learn.checkpoints.load_weights`), e.g. ImageNet
weights fetched elsewhere; their RGB stem is folded into ``in_chans`` channels by timm.

Heads: ``"thesis"`` (two fully connected layers of 1000 sigmoid units, then the 2-way output
or one linear unit for the time; the default of the timm models), ``"linear"`` (alias
``"modern"``: dropout and one linear layer, timm's own classifier) and ``"mlp"`` (one hidden
layer of 128 ReLU units with dropout; the compact model's default).

The compact CNN
---------------
A failure is decided by *where* something stands: a rock in a wheel track stops the rover,
the same rock between or beside the tracks does not. The compact net therefore downsamples by
16 with plain 3 x 3 convolutions after a 4 x 4 stride-4 "patchify" stem (170 x 80 -> 42 x 20
-> 21 x 10 -> 11 x 5, widths 24, 48, 64, two convolutions per stride-2 stage), and pools only
along the driving direction, keeping the 5 lateral positions of 0.8 m each: the head sees
which lateral band holds an obstacle. Along the drive it pools (max and mean) over
``row_bands=3`` bands of the last map's 11 rows (4 + 4 + 3, about 3 m each; the first holds
the rover's footprint at the start), so that the head also sees roughly where along the drive
a feature lies. Pooled over all rows at once (``row_bands=1``, this net before), a rock under
the start pose and one 3 m ahead look the same. On the lunar-v0 truth strips three bands
raised the accuracy over seeds 0-2 of one 80/20 split from 93.92 to 94.63 % (AUC 0.877 ->
0.890, every seed higher in both) and over two seeds of a second split from 94.26 to 94.84 %.
The gain is in precision: about as many failures caught (27 against 29 of 99 on average), half
as many false alarms (16 against 29).
0.34 M parameters (most of them the head's) and 21 MFLOPs per strip, against 2.37 GFLOPs
(26.6 M parameters with the thesis head) of ResNet-50 at this input size, i.e. 1/113.
A wider variant, ``widths=(32, 64, 128), depths=(1, 2, 2)`` (64 MFLOPs, 1/37), scored higher
than the one-band net (+0.6 points of accuracy, +0.010 AUC over seeds 0-2), no more than the
bands do, at 2.2 times the cost: 1100-1500 strips/s on 2 threads with mirror averaging, under
the 2000 strips/s this model is built for.
Every convolution is followed by BatchNorm, which :func:`optimize_for_inference` folds into
it. An optional ``gradients=True`` feeds the height differences along and across the strip as
extra input channels.
"""

from __future__ import annotations

import copy
import math
import numbers
import os
from collections.abc import Callable

import torch
from torch import nn

from locmap.errors import ConfigError, UnknownNameError
from locmap.registry import Registry
from traversability.data.geometry import STRIP_SHAPE
from traversability.data.normalize import _check_task
from traversability.learn.checkpoints import load_weights

__all__ = [
    "DEFAULT_MODEL",
    "HEADS",
    "MODEL_REGISTRY",
    "CompactBackbone",
    "TraversabilityNet",
    "available_models",
    "checkpoint_build_kwargs",
    "count_flops",
    "count_params",
    "create_model",
    "model_build_kwargs",
    "optimize_for_inference",
    "register_model",
]

DEFAULT_MODEL = "compact"
HEADS = ("thesis", "linear", "mlp")
# builders cheap enough to run once while checking their parameters (milliseconds)
_CHEAP_TO_BUILD = {"compact"}
# far above any model here (ResNet-50: 24 M), far below what would exhaust a machine's memory
_MAX_BACKBONE_PARAMS = 200_000_000
_HEAD_ALIASES = {"modern": "linear"}


def _check_builder(name: str, builder) -> None:
    if not callable(builder):
        raise ConfigError(f"model {name!r}: builder {builder!r} is not callable")


#: The backbones by name, with metadata ``default_head``, ``summary`` and ``legacy_kwargs``
#: (see :func:`register_model`).
MODEL_REGISTRY: Registry[Callable[..., tuple[nn.Module, int]]] = Registry(
    "model", check=_check_builder
)


def register_model(
    name: str,
    builder: Callable[..., tuple[nn.Module, int]],
    *,
    default_head: str = "linear",
    summary: str = "",
    legacy_kwargs: dict | None = None,
    overwrite: bool = False,
) -> None:
    """Register a backbone under ``name`` in :data:`MODEL_REGISTRY`.

    Parameters
    ----------
    name : str
    builder : callable
        ``builder(in_chans=..., **kw) -> (backbone, n_features)``; the backbone maps
        ``(B, in_chans, 170, 80)`` to ``(B, n_features)``.
    default_head : str
        One of :data:`HEADS`.
    summary : str
    legacy_kwargs : dict, optional
        Builder parameters added after checkpoints were written, each with the value that
        builds the architecture from before it existed; a checkpoint that does not record one
        gets that value (:func:`checkpoint_build_kwargs`).
    overwrite : bool
        Replace an existing entry quietly; otherwise replacing one warns
        (:class:`~locmap.registry.RegistryWarning`).
    """
    MODEL_REGISTRY.register(
        name,
        builder,
        overwrite=overwrite,
        default_head=_check_head(default_head),
        summary=summary,
        legacy_kwargs=dict(legacy_kwargs or {}),
    )


def model_build_kwargs(name: str, **build_kwargs) -> dict:
    """The backbone parameters ``create_model(name, **build_kwargs)`` builds with.

    The builder's keyword defaults (all but ``in_chans``) overridden by ``build_kwargs``.
    Checkpoints and the study's cache keys record these, so that a changed default never
    passes for the architecture a checkpoint or a cached result was made with.

    Parameters
    ----------
    name : str
        A registered model.
    **build_kwargs

    Returns
    -------
    dict
    """
    import inspect

    sig = inspect.signature(_builder(name))
    defaults = {
        k: p.default
        for k, p in sig.parameters.items()
        if k != "in_chans" and p.default is not inspect.Parameter.empty
    }
    return {**defaults, **build_kwargs}


def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


#: The kinds of builder parameter (known from the default): what passes, what it expects.
_KINDS = {
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "int": (_is_int, "an integer"),
    "float": (
        lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v),
        "a finite number",
    ),
    "ints": (lambda v: isinstance(v, (list, tuple)) and all(map(_is_int, v)), "integers"),
}


def _check_build_kwargs(name: str, build_kwargs: dict) -> dict:
    """Check backbone parameters against the builder's signature before any work.

    Each key must be a keyword parameter of the builder (``in_chans`` is set by the
    variance option, not here), and each value of the kind of its default: a boolean, an
    integer, a finite number, or a list of integers. The compact backbone is also built on
    the meta device (no memory, no random numbers), so that its ranges (positive widths,
    ``row_bands``, at most 200 M parameters) are checked too; the other builders check
    their values when the model is created.

    Returns ``build_kwargs`` with lists as tuples; raises a one-line
    :class:`~locmap.errors.ConfigError` naming the key (:class:`UnknownNameError`: no such
    model).
    """
    import inspect

    if not isinstance(build_kwargs, dict):
        raise ConfigError(f"model_kwargs: expected a mapping, got {build_kwargs!r}")
    params = inspect.signature(_builder(name)).parameters
    keyword = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    allowed = [k for k, p in params.items() if k != "in_chans" and p.kind in keyword]
    out = {}
    for key, value in build_kwargs.items():
        where = f"model {name!r}: model_kwargs[{key!r}]"
        if key not in allowed:
            hint = " (set by the variance option)" if key == "in_chans" else ""
            raise ConfigError(f"{where}: not a parameter{hint}; it takes {', '.join(allowed)}")
        kind = next((k for k, (ok, _) in _KINDS.items() if ok(params[key].default)), None)
        if kind is not None and not _KINDS[kind][0](value):
            raise ConfigError(f"{where}: expected {_KINDS[kind][1]}, got {value!r}")
        out[key] = tuple(value) if kind == "ints" else value
    if name in _CHEAP_TO_BUILD:
        try:
            with torch.random.fork_rng(devices=[]), torch.device("meta"):
                backbone, _ = _builder(name)(in_chans=1, **out)
        except ConfigError as exc:
            raise ConfigError(f"model {name!r}: model_kwargs: {exc}") from None
        if count_params(backbone) > _MAX_BACKBONE_PARAMS:
            raise ConfigError(
                f"model {name!r}: model_kwargs {build_kwargs}: the backbone would have "
                f"{count_params(backbone):,} parameters, more than {_MAX_BACKBONE_PARAMS:,}"
            )
    return out


def checkpoint_build_kwargs(name: str, recorded: dict) -> dict:
    """The backbone parameters a checkpoint was made with, from those it ``recorded``.

    A parameter the builder gained later is missing from an older checkpoint; it gets its
    registered legacy value (e.g. ``row_bands=1`` for ``compact``), not today's default.
    """
    _builder(name)
    return {**MODEL_REGISTRY.metadata(name)["legacy_kwargs"], **recorded}


def _builder(name: str) -> Callable[..., tuple[nn.Module, int]]:
    if name not in MODEL_REGISTRY:
        raise UnknownNameError(
            f"unknown model {name!r}; available: {', '.join(available_models())}"
        )
    return MODEL_REGISTRY.get(name)


def available_models() -> list[str]:
    """Registered model names, the default first."""
    return sorted(MODEL_REGISTRY.names(), key=lambda n: (n != DEFAULT_MODEL, n))


def _check_head(head: str) -> str:
    head = _HEAD_ALIASES.get(head, head)
    if head not in HEADS:
        raise ConfigError(f"head: expected one of {(*HEADS, 'modern')}, got {head!r}")
    return head


# ----------------------------------------------------------------------------------------
# Backbones
# ----------------------------------------------------------------------------------------


def _conv_bn_relu(c_in: int, c_out: int, k: int, stride: int, padding: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, k, stride, padding, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class CompactBackbone(nn.Module):
    """The compact CNN's feature extractor (see the module docstring).

    A 4 x 4 stride-4 stem (170 x 80 -> 42 x 20), ``depths[0]`` further 3 x 3 convolutions at
    that size, then for each later stage a stride-2 3 x 3 convolution and ``depths[i] - 1``
    more (-> 21 x 10 -> 11 x 5); every convolution is followed by BatchNorm and ReLU. The
    output is the max and the mean over rows of the last map, per channel and column, in each
    of ``row_bands`` consecutive bands of rows.

    Parameters
    ----------
    in_chans : int
    widths : sequence of int
        Channels of the stem and of each stride-2 stage.
    depths : sequence of int
        Convolutions per stage (``depths[0]``: after the stem; the others >= 1).
    gradients : bool
        Add the height differences along and across the strip as input channels.
    row_bands : int
        Bands of rows pooled separately (1 up to the last map's rows; 3: about 3 m each).
    """

    def __init__(
        self,
        in_chans: int = 1,
        widths: tuple[int, ...] = (24, 48, 64),
        depths: tuple[int, ...] = (0, 2, 2),
        gradients: bool = False,
        row_bands: int = 3,
    ) -> None:
        super().__init__()
        self.gradients = bool(gradients)
        if self.gradients:
            in_chans *= 3
        widths, depths = tuple(int(w) for w in widths), tuple(int(d) for d in depths)
        if len(widths) != len(depths) or len(widths) < 1 or min(widths) < 1:
            raise ConfigError(f"widths {widths} and depths {depths}: need equal, positive lengths")
        if depths[0] < 0 or min(depths[1:], default=1) < 1:
            raise ConfigError(f"depths {depths}: need depths[0] >= 0 and the others >= 1")
        layers = [_conv_bn_relu(in_chans, widths[0], 4, 4, 0)]
        layers += [_conv_bn_relu(widths[0], widths[0], 3, 1, 1) for _ in range(depths[0])]
        for w_in, w_out, d in zip(widths[:-1], widths[1:], depths[1:]):
            layers.append(_conv_bn_relu(w_in, w_out, 3, 2, 1))
            layers += [_conv_bn_relu(w_out, w_out, 3, 1, 1) for _ in range(d - 1)]
        self.features = nn.Sequential(*layers)
        height, width = (STRIP_SHAPE[0] - 4) // 4 + 1, STRIP_SHAPE[1] // 4
        for _ in widths[1:]:
            height, width = (height + 1) // 2, (width + 1) // 2
        integral = isinstance(row_bands, numbers.Integral) and not isinstance(row_bands, bool)
        if not integral or not 1 <= row_bands <= height:
            raise ConfigError(f"row_bands {row_bands!r}: need an integer in 1..{height}")
        self.row_bands = int(row_bands)
        self.out_height = height
        self.out_width = width
        self.num_features = 2 * widths[-1] * width * self.row_bands

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, 170, 80) strips -> (B, num_features) features."""
        if self.gradients:
            gy = torch.nn.functional.pad(x[:, :, 1:] - x[:, :, :-1], (0, 0, 0, 1))
            gx = torch.nn.functional.pad(x[..., 1:] - x[..., :-1], (0, 1))
            x = torch.cat([x, gy / 0.05, gx / 0.05], 1)
        f = self.features(x)
        # pool along the driving direction only: keep the lateral position of what was seen
        bands = torch.tensor_split(f, self.row_bands, dim=2)
        return torch.cat([t for b in bands for t in (b.amax(dim=2), b.mean(dim=2))], 1).flatten(1)


def _compact(
    in_chans: int = 1, widths=(24, 48, 64), depths=(0, 2, 2), gradients=False, row_bands=3
) -> tuple[nn.Module, int]:
    bb = CompactBackbone(in_chans, tuple(widths), tuple(depths), gradients, row_bands)
    return bb, bb.num_features


def _timm_builder(arch: str) -> Callable[..., tuple[nn.Module, int]]:
    def build(in_chans: int = 1, drop_path_rate: float = 0.0) -> tuple[nn.Module, int]:
        import timm

        kw = {"drop_path_rate": drop_path_rate} if drop_path_rate else {}
        # num_classes=0: timm returns the globally pooled features; the head is ours
        m = timm.create_model(arch, pretrained=False, in_chans=in_chans, num_classes=0, **kw)
        return m, int(m.num_features)

    build.__name__ = f"timm_{arch}"
    return build


register_model(
    "compact",
    _compact,
    default_head="mlp",
    summary="compact CNN for 170x80 strips (pooled in 3 bands along the drive)",
    legacy_kwargs={"row_bands": 1},  # checkpoints from before the bands pooled all rows
)
for _arch, _summary in [
    ("resnet50", "timm ResNet-50 (thesis)"),
    ("resnetv2_50", "timm ResNet-50 V2, pre-activation (thesis ResNet50V2)"),
    ("inception_v3", "timm Inception-v3 (thesis)"),
    ("inception_resnet_v2", "timm Inception-ResNet-v2 (thesis)"),
]:
    register_model(_arch, _timm_builder(_arch), default_head="thesis", summary=_summary)


# ----------------------------------------------------------------------------------------
# Heads and the network
# ----------------------------------------------------------------------------------------


def _make_head(kind: str, n_features: int, n_out: int, dropout: float) -> nn.Module:
    if kind == "thesis":
        return nn.Sequential(
            nn.Linear(n_features, 1000),
            nn.Sigmoid(),
            nn.Linear(1000, 1000),
            nn.Sigmoid(),
            nn.Linear(1000, n_out),
        )
    if kind == "mlp":
        return nn.Sequential(
            nn.Linear(n_features, 128),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(128, n_out),
        )
    return nn.Sequential(nn.Dropout(dropout), nn.Linear(n_features, n_out))


class TraversabilityNet(nn.Module):
    """Backbone + head; see the module docstring for the output of each task.

    Use :func:`create_model` to build one. For regression the head's output is scaled by the
    buffers ``target_mean`` and ``target_std`` (set by the trainer from the training times),
    so that the net outputs seconds while its last layer works at unit scale.
    """

    def __init__(
        self,
        backbone: nn.Module,
        n_features: int,
        *,
        name: str,
        task: str,
        in_chans: int,
        head: str,
        dropout: float,
        build_kwargs: dict,
    ) -> None:
        super().__init__()
        self.name = name
        self.task = task
        self.in_chans = in_chans
        self.head_kind = head
        self.dropout = dropout
        self.build_kwargs = dict(build_kwargs)
        self.backbone = backbone
        self.head = _make_head(head, n_features, 2 if task == "classification" else 1, dropout)
        self.register_buffer("target_mean", torch.zeros(()))
        self.register_buffer("target_std", torch.ones(()))
        self.register_buffer("logit_adjust", torch.zeros(2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, 170, 80) strips -> (B, 2) logits or (B,) times in seconds (by task)."""
        out = self.head(self.backbone(x))
        if self.task == "regression":
            return out[:, 0] * self.target_std + self.target_mean
        return out

    def set_class_weights(self, weights) -> None:
        """Classification: record the loss' class weights for :meth:`posterior`.

        A net trained with class weights ``w_c`` estimates ``p(c | x) w_c`` (normalised);
        adding ``-log w_c`` to its logits recovers the posterior under the training data's
        class balance (logit adjustment), whose 0.5 threshold maximises plain accuracy.
        """
        w = torch.as_tensor(weights, dtype=torch.float32).reshape(2)
        self.logit_adjust.copy_(-torch.log(w.clamp_min(1e-12)))

    def posterior(self, logits: torch.Tensor) -> torch.Tensor:
        """(B,) probability of "traversable" from :meth:`forward`'s (B, 2) logits."""
        return torch.softmax(logits + self.logit_adjust.to(logits), dim=1)[:, 1]

    def set_target_scale(self, mean: float, std: float) -> None:
        """Regression only: the output is ``head * std + mean`` seconds."""
        self.target_mean.fill_(float(mean))
        self.target_std.fill_(float(std) if std > 0 else 1.0)

    def config(self) -> dict:
        """What :func:`create_model` needs to rebuild this net (stored in checkpoints)."""
        return {
            "name": self.name,
            "task": self.task,
            "in_chans": self.in_chans,
            "head": self.head_kind,
            "dropout": self.dropout,
            "build_kwargs": self.build_kwargs,
        }


def create_model(
    name: str = DEFAULT_MODEL,
    task: str = "classification",
    *,
    in_chans: int = 1,
    head: str | None = None,
    dropout: float = 0.2,
    weights: str | os.PathLike | None = None,
    **build_kwargs,
) -> TraversabilityNet:
    """Build a registered model.

    Parameters
    ----------
    name : str
        See :func:`available_models`.
    task : {"classification", "regression"} (or "classify", "regress")
    in_chans : {1, 2}
        1: heights; 2: heights and the map's height standard deviation.
    head : {"thesis", "linear" ("modern"), "mlp"}, optional
        Default: the model's own (thesis for the timm models, mlp for compact).
    dropout : float
        Dropout before the output layer (linear and mlp heads).
    weights : path, optional
        Local weights file loaded with :func:`~traversability.learn.checkpoints.load_weights`
        (nothing is downloaded).
    **build_kwargs
        Passed to the backbone builder (e.g. ``widths=(16, 32, 48)`` for compact).

    Returns
    -------
    TraversabilityNet
        In training mode, on the CPU. Initial weights come from torch's global generator;
        seed it locally (``torch.random.fork_rng``) for reproducible weights, as the trainer
        does.
    """
    builder = _builder(name)
    task = _check_task(task)
    if in_chans not in (1, 2):
        raise ConfigError(
            f"in_chans: expected 1 (heights) or 2 (heights, variance), got {in_chans!r}"
        )
    if not 0 <= dropout < 1:
        raise ConfigError(f"dropout: must lie in [0, 1), got {dropout!r}")
    head = _check_head(head or MODEL_REGISTRY.metadata(name)["default_head"])
    try:
        backbone, n_features = builder(in_chans=in_chans, **build_kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"model {name!r}: bad parameters {build_kwargs}: {exc}") from None
    net = TraversabilityNet(
        backbone,
        n_features,
        name=name,
        task=task,
        in_chans=in_chans,
        head=head,
        dropout=float(dropout),
        build_kwargs=model_build_kwargs(name, **build_kwargs),
    )
    if weights is not None:
        load_weights(net, weights)
    return net


# ----------------------------------------------------------------------------------------
# Cost
# ----------------------------------------------------------------------------------------


def count_params(net: nn.Module) -> int:
    """Number of parameters."""
    return int(sum(p.numel() for p in net.parameters()))


def count_flops(net: nn.Module, input_shape: tuple[int, ...] | None = None) -> int:
    """Floating-point operations of one forward pass for one strip (2 per multiply-add).

    Counted by :class:`torch.utils.flop_counter.FlopCounterMode` (convolutions, matrix
    products); element-wise operations are not counted, as usual for such figures.

    Parameters
    ----------
    net : nn.Module
    input_shape : (C, H, W), optional
        Default ``(net.in_chans, 170, 80)``.
    """
    from torch.utils.flop_counter import FlopCounterMode

    if input_shape is None:
        input_shape = (getattr(net, "in_chans", 1), *STRIP_SHAPE)
    was_training = net.training
    net.eval()
    try:
        with FlopCounterMode(display=False) as counter, torch.no_grad():
            net(torch.zeros((1, *input_shape)))
    finally:
        net.train(was_training)
    return int(counter.get_total_flops())


def optimize_for_inference(net: TraversabilityNet) -> TraversabilityNet:
    """A copy of ``net`` in eval mode, channels-last, with each Conv-BatchNorm pair fused.

    The outputs equal ``net.eval()``'s up to float rounding; the copy is for inference only.
    """
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    out = copy.deepcopy(net).eval()
    for mod in out.modules():
        if isinstance(mod, nn.Sequential):
            for i in range(len(mod) - 1):
                a, b = mod[i], mod[i + 1]
                if isinstance(a, nn.Conv2d) and isinstance(b, nn.BatchNorm2d):
                    mod[i] = fuse_conv_bn_eval(a, b)
                    mod[i + 1] = nn.Identity()
    return out.to(memory_format=torch.channels_last)
