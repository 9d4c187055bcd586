"""StripDataset: validation, HDF5 round trip, bad files, splits, normalisation, torch view."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from locmap.errors import ConfigError, DatasetFormatError, InputError
from traversability.data.dataset import (
    FAIL_TYPES,
    StripDataset,
    plot_time_histogram,
    region_split,
    stratified_split,
)
from traversability.data.dataset_io import (
    read_strip_dataset,
    read_strip_labels,
    read_strip_rows,
    write_strip_dataset,
)
from traversability.data.normalize import (
    START_WINDOW,
    StripTorchDataset,
    normalize_strips,
    normalize_variance,
    start_heights,
)

from .._data import small_strips as _small


@pytest.fixture
def small_strips():
    return _small()


def _tiny(n=6, **kw):
    rng = np.random.default_rng(0)
    success = np.arange(n) % 3 != 0
    args = dict(
        strips=rng.normal(size=(n, 170, 80)).astype(np.float32),
        success=success,
        time_s=np.where(success, 4.0, np.nan),
        fail_type=np.where(success, "none", "overturn"),
        start_pose=np.c_[np.arange(n), np.zeros(n), np.zeros(n)],
        trial_id=np.arange(n) + 100,
        cell=np.c_[np.zeros(n, int), np.arange(n)],
        heading_index=np.arange(n) % 8,
        world_id="w",
        map_id="m",
        localizer="truth",
    )
    args.update(kw)
    return StripDataset(**args)


def test_fail_types_accept_names_and_codes():
    ds = _tiny()
    assert ds.fail_type.dtype == np.int8
    assert list(ds.fail_type_names[:3]) == ["overturn", "none", "none"]
    same = _tiny(fail_type=ds.fail_type.astype(np.int64))
    assert np.array_equal(same.fail_type, ds.fail_type)


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"strips": np.zeros((6, 170, 81), np.float32)}, "strips"),
        ({"fail_type": ["none"] * 6}, "fail_type"),  # failures marked 'none'
        ({"fail_type": ["crash"] * 6}, "unknown fail type"),
        ({"time_s": np.full(6, 4.0)}, "time_s"),  # failures with a time
        ({"trial_id": np.zeros(6, int)}, "unique"),
        ({"start_pose": np.zeros((6, 2))}, "start_pose"),
        ({"variance": -np.ones((6, 170, 80), np.float32)}, "variance"),
    ],
)
def test_bad_input_is_refused(kw, msg):
    with pytest.raises(InputError, match=msg):
        _tiny(**kw)


@pytest.mark.parametrize("with_variance", [False, True])
def test_hdf5_round_trip(tmp_path, with_variance):
    ds = _tiny(variance=np.full((6, 170, 80), 0.01, np.float32) if with_variance else None)
    ds.strips[0, 3, 4] = np.nan
    path = write_strip_dataset(tmp_path / "s.h5", ds)
    back = read_strip_dataset(path)
    for name in ("strips", "success", "time_s", "fail_type", "start_pose", "trial_id", "cell"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name), err_msg=name)
    np.testing.assert_array_equal(back.heading_index, ds.heading_index)
    assert (back.variance is None) == (not with_variance)
    assert (back.world_id, back.map_id, back.localizer, back.resolution) == (
        "w",
        "m",
        "truth",
        0.05,
    )
    assert np.isnan(back.strips[0, 3, 4])
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_read_strip_rows_is_those_rows_of_the_dataset(tmp_path):
    ds = _tiny()
    ds.strips[4, 7, 9] = np.nan
    path = write_strip_dataset(tmp_path / "s.h5", ds)
    rows = [4, 0, 4]
    np.testing.assert_array_equal(read_strip_rows(path, rows), ds.strips[rows])
    assert read_strip_rows(path, []).shape == (0, 170, 80)
    with pytest.raises(DatasetFormatError, match="row 6 out of range for 6 strips") as info:
        read_strip_rows(path, [1, 6])
    assert info.value.field == "/strips"
    with h5py.File(path, "a") as h5:
        h5.attrs["format_version"] = 99
    with pytest.raises(DatasetFormatError, match="format version 99"):
        read_strip_rows(path, [0])


def test_read_strip_labels_are_the_datasets_labels(tmp_path):
    ds = _tiny()
    path = write_strip_dataset(tmp_path / "s.h5", ds)
    labels = read_strip_labels(path)
    assert labels.dtype == bool
    np.testing.assert_array_equal(labels, read_strip_dataset(path).success)
    np.testing.assert_array_equal(labels, ds.success)
    with h5py.File(path, "a") as h5:  # a count that is not the strips'
        del h5["success"]
        h5["success"] = np.ones(len(ds.success) + 1, bool)
    with pytest.raises(DatasetFormatError, match="expected shape") as info:
        read_strip_labels(path)
    assert info.value.field == "/success" and "s.h5" in str(info.value)
    with h5py.File(path, "a") as h5:
        del h5["success"]
        h5["success"] = np.ones(len(ds.success), np.float32)  # not booleans
    with pytest.raises(DatasetFormatError, match="kind"):
        read_strip_labels(path)
    with h5py.File(path, "a") as h5:
        h5.attrs["kind"] = "something else"
    with pytest.raises(DatasetFormatError, match="not a StripDataset"):
        read_strip_labels(path)


def test_truncated_and_foreign_files(tmp_path):
    path = write_strip_dataset(tmp_path / "s.h5", _tiny())
    data = path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 3])
    with pytest.raises(DatasetFormatError, match="cut.h5"):
        read_strip_dataset(cut)
    with pytest.raises(DatasetFormatError, match="no such file"):
        read_strip_dataset(tmp_path / "missing.h5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5["x"] = 1
    with pytest.raises(DatasetFormatError, match="not a StripDataset"):
        read_strip_dataset(other)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda h5: h5.__delitem__("time_s"), "/time_s"),
        (lambda h5: h5.attrs.__setitem__("format_version", 99), "@format_version"),
        (lambda h5: (h5.__delitem__("cell"), h5.create_dataset("cell", data=np.zeros(6))), "/cell"),
        (
            lambda h5: (
                h5.__delitem__("success"),
                h5.create_dataset("success", data=np.ones(6, bool)),
            ),
            "/fail_type",  # labels that contradict each other name the field at fault
        ),
    ],
)
def test_bad_field_names_file_and_field(tmp_path, edit, field):
    path = write_strip_dataset(tmp_path / "s.h5", _tiny())
    with h5py.File(path, "a") as h5:
        edit(h5)
    with pytest.raises(DatasetFormatError) as info:
        read_strip_dataset(path)
    assert str(path) in str(info.value) and info.value.field == field


def test_stratified_split_keeps_balance(small_strips):
    tr, te = stratified_split(small_strips, 0.2, seed=1)
    assert len(te) == 80 and len(tr) == 320
    assert np.intersect1d(tr, te).size == 0
    assert np.array_equal(np.union1d(tr, te), np.arange(400))
    y = small_strips.success
    assert abs(y[te].mean() - y.mean()) <= 1 / len(te)
    _, te2 = stratified_split(small_strips, 0.2, seed=1)
    assert np.array_equal(te, te2)
    assert not np.array_equal(te, stratified_split(small_strips, 0.2, seed=2)[1])
    with pytest.raises(ConfigError):
        stratified_split(small_strips, 1.5)


def test_region_split_blocks_and_gap(small_strips):
    tr, te = region_split(small_strips, 0.25, block_m=12.0, gap_m=6.0, seed=0)
    xy = small_strips.start_pose[:, :2]
    block = [tuple(b) for b in np.floor(xy / 12.0).astype(int)]
    test_blocks = {block[i] for i in te}
    # whole blocks go to the test part
    assert all((block[i] in test_blocks) == (i in set(te)) for i in range(len(xy)))
    # no training start within the gap of a test start
    d = np.linalg.norm(xy[tr][:, None] - xy[te][None], axis=2)
    assert d.min() >= 6.0
    assert 0.1 < len(te) / len(xy) < 0.5
    assert np.array_equal(te, region_split(small_strips, 0.25, block_m=12.0, gap_m=6.0, seed=0)[1])
    with pytest.raises(InputError, match="block"):
        region_split(small_strips, 0.2, block_m=1e6)


def test_normalisation_is_relative_to_the_start_cell():
    y = (np.arange(170) + 0.5) * 0.05
    ramp = np.broadcast_to((0.1 * y)[:, None], (170, 80))
    strips = np.stack([ramp + 7.0, ramp - 3.0]).astype(np.float32)
    strips[1, 100:110, 10:20] = np.nan
    expected_ref = 0.1 * y[START_WINDOW[0]].mean()
    np.testing.assert_allclose(
        start_heights(strips), [7 + expected_ref, -3 + expected_ref], atol=1e-5
    )
    x = normalize_strips(strips)
    np.testing.assert_allclose(x[0], ramp - expected_ref, atol=1e-5)
    assert np.all(x[1, 100:110, 10:20] == 0.0)  # unknown -> level with the start
    np.testing.assert_allclose(x[1, :100], x[0, :100], atol=1e-5)  # altitude does not matter
    # an unknown start window falls back to the strip's median
    strips[1, START_WINDOW[0], START_WINDOW[1]] = np.nan
    assert np.isclose(start_heights(strips)[1], np.nanmedian(strips[1]))


def test_variance_channel():
    var = np.full((1, 170, 80), 0.04, np.float32)
    var[0, 0, 0] = np.nan
    s = normalize_variance(var)
    assert np.isclose(s[0, 1, 1], 0.2) and s[0, 0, 0] == 1.0


def test_torch_view(small_strips):
    view = StripTorchDataset(small_strips, np.arange(50))
    x, y = view[3]
    assert tuple(x.shape) == (1, 170, 80) and y.item() == int(small_strips.success[3])
    reg = StripTorchDataset(small_strips, np.arange(50), task="regression")
    assert len(reg) == int(small_strips.success[:50].sum())
    np.testing.assert_allclose(reg.y.numpy(), small_strips.time_s[:50][small_strips.success[:50]])
    with pytest.raises(InputError, match="variance"):
        StripTorchDataset(small_strips, use_variance=True)
    from torch.utils.data import DataLoader

    xb, yb = next(iter(DataLoader(view, batch_size=8)))
    assert tuple(xb.shape) == (8, 1, 170, 80) and yb.tolist() == view.y[:8].tolist()


def test_subset_and_summary(small_strips):
    sub = small_strips.subset(np.arange(10))
    assert len(sub) == 10 and sub.world_id == small_strips.world_id
    s = small_strips.summary()
    assert s["n"] == 400 and abs(s["positive_rate"] - small_strips.success.mean()) < 1e-12
    assert sum(s["fail_types"].values()) == 400 and set(s["fail_types"]) <= set(FAIL_TYPES)


def test_time_histogram_png(tmp_path, small_strips):
    out = plot_time_histogram(small_strips, tmp_path / "t.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_package_reexports_every_public_name():
    import importlib

    import traversability

    data = ("dataset", "dataset_io", "normalize", "synthetic", "plan", "geometry", "strips")
    data += ("trialset", "trialset_io", "shards", "trials", "collection", "repeat")
    learn = ("models", "checkpoints", "train", "scoring", "baselines", "features", "report")
    for mod in (*(f"data.{m}" for m in data), *(f"learn.{m}" for m in learn)):
        names = importlib.import_module(f"traversability.{mod}").__all__
        missing = sorted(set(names) - set(traversability.__all__))
        assert not missing, f"{mod}: {missing}"
        stage = importlib.import_module(f"traversability.{mod.split('.')[0]}")
        assert not sorted(set(names) - set(stage.__all__)), mod
        for name in names:
            assert getattr(traversability, name) is getattr(
                importlib.import_module(f"traversability.{mod}"), name
            )
            assert getattr(stage, name) is getattr(traversability, name)


def test_a_split_too_small_to_stratify_is_a_plain_one():
    from traversability.data.dataset import stratified_split

    y = np.array([True, True, True, False, False])  # a 1-strip test part cannot hold both
    train, test = stratified_split(y, 0.2, seed=0)
    assert len(test) == 1 and len(train) == 4
    assert sorted([*train, *test]) == list(range(5))
