"""Models: output shapes, overfitting a separable set, heads, weights files, cost counters."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from locmap.errors import ConfigError, DatasetFormatError, UnknownNameError
from traversability.data.normalize import normalize_strips
from traversability.learn.checkpoints import load_weights
from traversability.learn.models import (
    available_models,
    count_flops,
    count_params,
    create_model,
    optimize_for_inference,
)

from .._data import separable

# The timm models take seconds per training step on two CPU cores.
_PARAMS = [
    pytest.param(name, marks=() if name == "compact" else pytest.mark.slow)
    for name in available_models()
]


def _seeded(fn, seed=0):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return fn()


def _batch(n):
    ds = separable()
    x = torch.from_numpy(normalize_strips(ds.strips[:n]))[:, None]
    y = torch.from_numpy(ds.success[:n].astype(np.int64))
    return x, y


@pytest.mark.parametrize("name", _PARAMS)
def test_shapes_no_nan_and_overfit(name):
    x, y = _batch(2 if name != "compact" else 8)  # one strip of each class for the big nets
    reg = _seeded(lambda: create_model(name, "regression"))
    with torch.no_grad():
        t = reg.eval()(x[:2])
    assert t.shape == (2,) and torch.isfinite(t).all()
    del reg
    net = _seeded(lambda: create_model(name, "classification"))
    with torch.no_grad():
        out = net.eval()(x[:2])
    assert out.shape == (2, 2) and torch.isfinite(out).all()

    # overfit: train-mode loss on the tiny set falls and every sample ends up right
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss_fn = torch.nn.CrossEntropyLoss()

    def step():
        logits = net(x)
        loss = loss_fn(logits, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        return float(loss.detach()), logits.detach()

    first, _ = _seeded(step, 1)
    for i in range(30):
        loss, logits = _seeded(step, 2 + i)
        if loss < 0.05 and bool((logits.argmax(1) == y).all()):
            break
    assert loss < 0.05 and loss < first / 4, f"{name}: loss {first:.3f} -> {loss:.3f}"
    assert bool((logits.argmax(1) == y).all())


def test_two_channels_and_heads():
    x = torch.zeros(3, 2, 170, 80)
    for head in ("thesis", "linear", "modern", "mlp"):
        net = create_model("compact", "classification", in_chans=2, head=head).eval()
        assert net(x).shape == (3, 2)
    assert create_model("compact", head="modern").head_kind == "linear"
    with pytest.raises(UnknownNameError, match="available"):
        create_model("vgg")
    with pytest.raises(ConfigError):
        create_model("compact", head="deep")
    with pytest.raises(ConfigError):
        create_model("compact", in_chans=3)
    with pytest.raises(ConfigError):
        create_model("compact", task="segmentation")


def test_regression_output_is_in_seconds():
    net = create_model("compact", "regression", dropout=0.0).eval()
    x = torch.randn(4, 1, 170, 80)
    with torch.no_grad():
        raw = net(x)
        net.set_target_scale(5.0, 2.0)
        assert torch.allclose(net(x), raw * 2.0 + 5.0, atol=1e-5)


def test_fused_inference_copy_matches():
    net = _seeded(lambda: create_model("compact"))
    # give BatchNorm non-trivial statistics
    net.train()
    with torch.no_grad():
        net(torch.randn(16, 1, 170, 80) * 0.3)
    net.eval()
    fast = optimize_for_inference(net)
    x = torch.randn(5, 1, 170, 80)
    with torch.no_grad():
        assert torch.allclose(fast(x), net(x), atol=1e-4)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules())


def test_costs():
    compact, r50 = create_model("compact"), create_model("resnet50")
    assert count_params(compact) == sum(p.numel() for p in compact.parameters())
    # the compact net's FLOP budget: at most 1/20 of ResNet-50's at this input size
    assert count_flops(compact) * 20 <= count_flops(r50)
    assert count_flops(r50) > 1e9


def test_local_weights(tmp_path):
    import timm

    a = _seeded(lambda: create_model("compact"), 1)
    b = _seeded(lambda: create_model("compact"), 2)
    torch.save(a.state_dict(), tmp_path / "full.pt")
    assert load_weights(b, tmp_path / "full.pt")["part"] == "model"
    for k, v in a.state_dict().items():
        assert torch.equal(v, b.state_dict()[k])

    # an RGB backbone (as ImageNet weights come) is folded into the one-channel stem
    rgb = timm.create_model("resnetv2_50", pretrained=False, in_chans=3, num_classes=1000)
    torch.save(rgb.state_dict(), tmp_path / "rgb.pt")
    net = create_model("resnetv2_50", weights=tmp_path / "rgb.pt")
    w_rgb = rgb.state_dict()["stem.conv.weight"]
    assert torch.allclose(net.backbone.stem.conv.weight, w_rgb.sum(1, keepdim=True))
    assert torch.equal(
        net.backbone.stages[0].blocks[0].conv1.weight, rgb.stages[0].blocks[0].conv1.weight
    )

    with pytest.raises(DatasetFormatError, match="do not fit"):
        load_weights(create_model("resnetv2_50"), tmp_path / "full.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(DatasetFormatError, match="junk.pt"):
        load_weights(a, tmp_path / "junk.pt")


def _bump_at(row: int) -> torch.Tensor:
    x = torch.zeros(1, 1, 170, 80)
    x[0, 0, row : row + 12, 30:42] = 0.3  # a 60 cm rock, 30 cm high
    return x


def test_row_bands_see_where_along_the_drive():
    """One band pools over the whole drive: a rock moved by 64 cells (a multiple of the net's
    stride of 16, away from the borders) gives the same features. Bands keep where it lies."""
    one = _seeded(lambda: create_model("compact", row_bands=1)).eval()
    three = _seeded(lambda: create_model("compact", row_bands=3)).eval()
    near, far = _bump_at(40), _bump_at(104)
    with torch.no_grad():
        f1 = [one.backbone(x) for x in (near, far)]
        f3 = [three.backbone(x) for x in (near, far)]
    assert f1[0].shape == (1, 2 * 64 * 5) and f3[0].shape == (1, 3 * 2 * 64 * 5)
    torch.testing.assert_close(f1[0], f1[1], atol=1e-6, rtol=0)
    # the rock's response moves from the first band to the second (relative to its size)
    assert (f3[0] - f3[1]).abs().max() > 0.5 * f3[0].abs().max()
    # the bands split the last map's 11 rows as 4 + 4 + 3; their maxima bound the whole one's
    assert three.backbone.out_height == 11
    band_max = f3[0].view(3, 2, 64, 5)[:, 0]
    torch.testing.assert_close(band_max.amax(0), f1[0].view(2, 64, 5)[0])


def test_row_bands_are_checked():
    for bad in (0, 12, 2.5, True, "3", None):
        with pytest.raises(ConfigError, match="row_bands"):
            create_model("compact", row_bands=bad)
