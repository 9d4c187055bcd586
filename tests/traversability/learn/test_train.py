"""Training: checkpoints round-trip and resume exactly; bad checkpoints are refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from locmap.errors import ConfigError, DatasetFormatError, InputError, NotAvailableError
from traversability.data.dataset import stratified_split
from traversability.learn.checkpoints import load_checkpoint, load_trained_model, save_checkpoint
from traversability.learn.scoring import evaluate, predict
from traversability.learn.train import TrainConfig, train_model

from .._data import small_strips

# a narrow compact net keeps each epoch well under a second
TINY = {"widths": (8, 16, 16)}


def _data():
    ds = small_strips().subset(np.arange(160))
    tr, te = stratified_split(ds, 0.25, seed=0)
    return ds, tr, te


def _cfg(**kw):
    base = dict(epochs=2, batch_size=32, model_kwargs=TINY, seed=4)
    base.update(kw)
    return TrainConfig(**base)


def _same_weights(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_train_checkpoint_round_trip(tmp_path):
    ds, tr, te = _data()
    before = torch.get_rng_state()
    res = train_model(ds, _cfg(), tmp_path, train_idx=tr, progress=False)
    assert torch.equal(torch.get_rng_state(), before)  # the caller's generator is untouched
    assert len(res.history) == 2 and res.class_weights is not None
    n_pos = ds.success[tr].sum()
    assert res.class_weights[1] < 1 < res.class_weights[0]  # minority class weighs more
    assert res.n_train + res.n_val == len(tr) and n_pos > 0
    loaded = load_trained_model(tmp_path / "best.pt")
    assert _same_weights(loaded, res.model)
    np.testing.assert_allclose(predict(loaded, ds, te), predict(res.model, ds, te), atol=1e-6)
    row = evaluate(loaded, ds, te)
    assert row["n"] == len(te) and 0 <= row["accuracy"] <= 1 and row["params"] > 0


def test_checkpoint_from_before_the_row_bands_loads_as_one_band(tmp_path):
    """A compact checkpoint written before ``row_bands`` existed records no such parameter;
    it pooled over all rows, so it loads as ``row_bands=1`` (not today's default of 3)."""
    ds, tr, te = _data()
    res = train_model(
        ds,
        _cfg(epochs=1, model_kwargs={**TINY, "row_bands": 1}),
        tmp_path,
        train_idx=tr,
        progress=False,
    )
    ckpt = load_checkpoint(tmp_path / "best.pt")
    assert ckpt["model"]["build_kwargs"]["row_bands"] == 1
    ckpt["model"] = {
        **ckpt["model"],
        "build_kwargs": {
            k: v for k, v in ckpt["model"]["build_kwargs"].items() if k != "row_bands"
        },
    }
    save_checkpoint(tmp_path / "old.pt", {k: v for k, v in ckpt.items() if k != "format"})
    old = load_trained_model(tmp_path / "old.pt")
    assert old.backbone.row_bands == 1 and _same_weights(old, res.model)
    np.testing.assert_allclose(predict(old, ds, te), predict(res.model, ds, te), atol=1e-6)
    # a recorded value wins over the legacy one
    three = train_model(ds, _cfg(epochs=1), tmp_path / "three", train_idx=tr, progress=False)
    assert load_trained_model(tmp_path / "three" / "best.pt").backbone.row_bands == 3
    assert three.model.backbone.row_bands == 3


def test_same_seed_same_weights_and_exact_resume(tmp_path):
    ds, tr, _ = _data()
    full = train_model(ds, _cfg(epochs=3), tmp_path / "a", train_idx=tr, progress=False)
    again = train_model(ds, _cfg(epochs=3), None, train_idx=tr, progress=False)
    assert _same_weights(full.model, again.model)
    # interrupted after one epoch, then resumed
    stopped = train_model(
        ds, _cfg(epochs=3), tmp_path / "b", train_idx=tr, progress=False, callback=lambda r: True
    )
    assert stopped.stop_reason == "callback" and len(stopped.history) == 1
    resumed = train_model(
        ds, _cfg(epochs=3), tmp_path / "b", train_idx=tr, resume=True, progress=False
    )
    assert _same_weights(full.model, resumed.model)
    assert [h["epoch"] for h in resumed.history] == [0, 1, 2]
    for a, b in zip(full.history, resumed.history):
        assert (a["train_loss"], a["val_loss"], a["lr"]) == (
            b["train_loss"],
            b["val_loss"],
            b["lr"],
        )
    assert full.history[0]["train_loss"] != full.history[2]["train_loss"]  # it did train
    a_last = load_checkpoint(tmp_path / "a" / "last.pt")["model_state"]
    b_last = load_checkpoint(tmp_path / "b" / "last.pt")["model_state"]
    assert all(torch.equal(a_last[k], b_last[k]) for k in a_last)
    # resuming with another configuration is refused
    with pytest.raises(ConfigError, match="lr"):
        train_model(ds, _cfg(epochs=4, lr=0.1), tmp_path / "b", train_idx=tr, resume=True)


def test_weight_average_is_the_moving_average_of_the_trained_weights(tmp_path):
    """``ema_decay``: the kept net is A_e = d A_(e-1) + (1 - d) W_e over the trained W_e.

    One batch per epoch, so one optimiser step (and one average update) per epoch; the W_e
    come from a plain training stopped and resumed after every epoch (exact, tested above).
    """
    ds, tr, _ = _data()
    epochs, decay = 4, 0.6
    # no shifts: at this rate the validation loss then falls at every epoch (asserted below)
    cfg = _cfg(epochs=epochs, batch_size=512, lr=1e-2, patience=epochs, shift_cells=0)
    trained = []
    for _ in range(epochs):
        train_model(
            ds,
            cfg,
            tmp_path / "raw",
            train_idx=tr,
            resume=True,
            progress=False,
            callback=lambda r: True,
        )
        trained.append(load_checkpoint(tmp_path / "raw" / "last.pt")["model_state"])
    assert not torch.equal(trained[0]["head.0.weight"], trained[-1]["head.0.weight"])
    average = [dict(trained[0])]
    for w in trained[1:]:
        average.append({k: decay * average[-1][k] + (1 - decay) * w[k] for k in w})
    res = train_model(
        ds, _cfg(**{**cfg.__dict__, "ema_decay": decay}), train_idx=tr, progress=False
    )
    kept = dict(res.model.named_parameters())  # BatchNorm's statistics are recomputed
    assert res.best_epoch == epochs - 1  # the validation loss falls at this rate
    expected = average[res.best_epoch]
    for k, v in kept.items():
        torch.testing.assert_close(v.detach(), expected[k], rtol=1e-5, atol=1e-6)
    assert not torch.equal(kept["head.0.weight"], trained[res.best_epoch]["head.0.weight"])
    # interrupted and resumed: the same average
    ema_cfg = _cfg(epochs=3, ema_decay=0.9)
    stopped = train_model(
        ds, ema_cfg, tmp_path / "e", train_idx=tr, progress=False, callback=lambda r: True
    )
    assert len(stopped.history) == 1
    resumed = train_model(ds, ema_cfg, tmp_path / "e", train_idx=tr, resume=True, progress=False)
    full = train_model(ds, ema_cfg, None, train_idx=tr, progress=False)
    assert _same_weights(full.model, resumed.model)
    for bad in (0.0, 1.0, -0.5, float("nan"), True):
        with pytest.raises(ConfigError, match="ema_decay"):
            _cfg(ema_decay=bad).validate()


def test_shifted_strips_are_the_strips_moved_with_their_edges_repeated():
    from traversability.learn.train import _shift_batch

    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.normal(size=(6, 2, 9, 7)).astype(np.float32))
    shifts = rng.integers(-2, 3, size=(6, 2))
    out = _shift_batch(x, shifts, 2)
    for i, (dy, dx) in enumerate(shifts):
        rows = np.clip(np.arange(9) + dy, 0, 8)
        cols = np.clip(np.arange(7) + dx, 0, 6)
        assert torch.equal(out[i], x[i][:, rows][:, :, cols])
    assert torch.equal(_shift_batch(x, np.zeros((6, 2), int), 2), x)
    # training with shifts runs, differs from training without, and repeats itself
    ds, tr, _ = _data()
    a = train_model(ds, _cfg(shift_cells=1), train_idx=tr, progress=False)
    b = train_model(ds, _cfg(shift_cells=1), train_idx=tr, progress=False)
    plain = train_model(ds, _cfg(shift_cells=0), train_idx=tr, progress=False)
    assert _same_weights(a.model, b.model) and not _same_weights(a.model, plain.model)
    assert TrainConfig().shift_cells == 1  # the default since stop 36
    for bad in (-1, 11, 1.5, True):
        with pytest.raises(ConfigError, match="shift_cells"):
            _cfg(shift_cells=bad).validate()


def test_regression_learns_something(tmp_path):
    ds = small_strips()
    tr, te = stratified_split(ds, 0.25, seed=0)
    res = train_model(ds, _cfg(task="regression", epochs=4, lr=3e-3), train_idx=tr, progress=False)
    assert res.model.task == "regression"
    ok = ds.success[te]
    assert abs(float(res.model.target_mean) - ds.time_s[tr][ds.success[tr]].mean()) < 0.2
    row = evaluate(res.model, ds, te)
    assert row["n"] == int(ok.sum()) and np.isfinite(row["rmse_s"])
    assert row["rmse_s"] < 3 * row["rmse_mean_s"]  # outputs are seconds, not a unit scale


def test_bad_checkpoints_are_refused(tmp_path, capsys):
    ds, tr, _ = _data()
    train_model(ds, _cfg(epochs=1), tmp_path, train_idx=tr, progress=False)
    good = (tmp_path / "best.pt").read_bytes()

    cut = tmp_path / "cut.pt"
    cut.write_bytes(good[: len(good) // 2])
    with pytest.raises(DatasetFormatError, match="cut.pt"):
        load_trained_model(cut)

    class Evil:
        def __reduce__(self):
            return (print, ("this must never run",))

    evil = tmp_path / "evil.pt"
    torch.save({"format": "locmap.traversability.checkpoint", "x": Evil()}, evil)
    capsys.readouterr()
    with pytest.raises(DatasetFormatError, match="unsafe unpickling"):
        load_trained_model(evil)
    assert "must never run" not in capsys.readouterr().out

    foreign = tmp_path / "foreign.pt"
    torch.save({"conv.weight": torch.zeros(3)}, foreign)
    with pytest.raises(DatasetFormatError, match="not a locmap traversability checkpoint"):
        load_trained_model(foreign)

    ckpt = load_checkpoint(tmp_path / "best.pt")
    ckpt["model"] = {**ckpt["model"], "name": "resnetv2_50", "build_kwargs": {}}  # another model
    save_checkpoint(tmp_path / "swapped.pt", {k: v for k, v in ckpt.items() if k != "format"})
    with pytest.raises(DatasetFormatError, match="do not fit"):
        load_trained_model(tmp_path / "swapped.pt")

    ckpt = load_checkpoint(tmp_path / "best.pt")
    ckpt["format_version"] = 7
    torch.save(ckpt, tmp_path / "future.pt")
    with pytest.raises(DatasetFormatError, match="version"):
        load_checkpoint(tmp_path / "future.pt")


def test_variance_channel():
    from traversability.data.synthetic import make_synthetic_strips

    ds = make_synthetic_strips(60, seed=1, variance=True)
    res = train_model(ds, _cfg(epochs=1, use_variance=True), progress=False)
    assert res.model.in_chans == 2
    p = predict(res.model, ds)
    assert p.shape == (60,) and np.all((p >= 0) & (p <= 1))
    with pytest.raises(Exception, match="variance"):
        train_model(small_strips(), _cfg(epochs=1, use_variance=True), progress=False)


def test_time_budget_and_config_errors(tmp_path):
    ds, tr, _ = _data()
    res = train_model(ds, _cfg(epochs=50, max_time_s=0.01), train_idx=tr, progress=False)
    assert res.stop_reason == "time budget" and len(res.history) == 1
    with pytest.raises(ConfigError):
        train_model(ds, _cfg(epochs=0))
    with pytest.raises(ConfigError, match="resume"):
        train_model(ds, _cfg(), None, resume=True)
    if not torch.cuda.is_available():
        with pytest.raises(NotAvailableError, match="CUDA"):
            train_model(ds, _cfg(device="cuda"), train_idx=tr)


def test_mirror_average_is_the_mean_over_a_strip_and_its_mirror():
    from dataclasses import replace

    ds, tr, te = _data()
    for task in ("classification", "regression"):
        cfg = _cfg(task=task, epochs=2, lr=3e-3)
        net = train_model(ds, cfg, train_idx=tr, progress=False).model
        mirrored = replace(ds, strips=np.ascontiguousarray(ds.strips[:, :, ::-1]))
        plain = predict(net, ds, te, mirror_average=False)
        flipped = predict(net, mirrored, te, mirror_average=False)
        both = predict(net, ds, te)  # the default averages
        assert np.abs(plain - flipped).max() > 1e-4  # the net itself is not symmetric
        np.testing.assert_allclose(both, 0.5 * (plain + flipped), rtol=1e-5, atol=1e-6)
        # a strip and its mirror image get the same averaged prediction
        np.testing.assert_allclose(predict(net, mirrored, te), both, rtol=1e-5, atol=1e-6)
        row = evaluate(net, ds, te, mirror_average=False)
        assert row["mirror_average"] is False and evaluate(net, ds, te)["mirror_average"]
        # the outputs made already give the same row as the net's own pass
        again = evaluate(net, ds, te, mirror_average=False, outputs=plain)
        keys = ("accuracy", "auc") if task == "classification" else ("rmse_s", "mae_s", "n")
        for k in keys:
            assert again[k] == pytest.approx(row[k], rel=1e-6, abs=1e-9)
        with pytest.raises(InputError, match="outputs"):
            evaluate(net, ds, te, outputs=plain[:-1])
