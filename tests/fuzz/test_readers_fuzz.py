"""Fuzz the file readers: garbage and damaged files give a valid object or a one-line error.

The readers: TUM (:func:`~locmap.trajectory.read_tum`), SensorLog, HeightMap ``.npz``,
TrialSet, StripDataset, the RSSI files (UCI Wi-Fi and BLE) and
:func:`~locmap._io.load_numpy` (RSSI models, ``map --cov``).

Each reader gets (a) arbitrary bytes, (b) a valid file (written by its own writer) with bytes
flipped and cut, and (c) the same file damaged where it is structured: lines and fields of
the text formats; datasets and attributes of the HDF5 files (dropped, a group instead, another
dtype or shape, NaN / inf / negative values, timestamps out of order, garbage attributes);
members of the ``.npz`` archive (dropped, changed, a pickled object array, bytes that are not
an ``.npy``). The reader must return a valid object or raise a
:class:`~locmap.errors.LocmapError` whose message is one line (and names the file for a
:class:`~locmap.errors.DatasetFormatError`); no pickle may ever run, no warning be printed.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locmap._io import NpzArrays, load_numpy
from locmap.heightmap import HeightMap
from locmap.sensorlog import DepthFrames, SensorLog, read_sensorlog, write_sensorlog
from locmap.testing import make_synthetic_log
from locmap.trajectory import Trajectory, read_tum, write_tum
from rssi.datasets import (
    RSSIDataset,
    read_ble_ibeacon,
    read_uci_wifi,
    synthetic_ble,
    synthetic_uci_wifi,
    write_ble_ibeacon,
    write_uci_wifi,
)
from traversability.data.dataset import StripDataset
from traversability.data.dataset_io import read_strip_dataset, write_strip_dataset
from traversability.data.synthetic import make_synthetic_strips
from traversability.data.trialset import TrialResult, TrialSet
from traversability.data.trialset_io import read_trialset, write_trialset

from .mutations import (
    FUZZ,
    apply_byte_damage,
    apply_h5_damage,
    apply_npz_damage,
    apply_text_damage,
    arbitrary_bytes,
    byte_damage,
    h5_damage,
    h5_members,
    npz_damage,
    npz_members,
    read_or_fail,
    text_damage,
)

# a warning printed by a reader is a user error on several lines: make it fail the test
pytestmark = pytest.mark.filterwarnings("error")

# ---------------------------------------------------------------------------- valid files


def _trajectory() -> Trajectory:
    return make_synthetic_log(seed=0, n_steps=30).truth_trajectory()


def _sensorlog() -> SensorLog:
    log = make_synthetic_log(seed=0, n_steps=30)
    # the optional parts too: landmark elevation (format 2) and a few depth frames
    log.landmarks.elevation_rad = np.linspace(-0.1, 0.1, len(log.landmarks))
    rng = np.random.default_rng(0)
    log.frames = DepthFrames(
        step=np.array([0, 10, 20]),
        depth_mm=rng.integers(0, 5000, size=(3, 4, 6)).astype(np.uint16),
        K=np.array([[3.0, 0, 3], [0, 3.0, 2], [0, 0, 1]]),
        T_base_cam=np.eye(4),
    )
    log.validate()
    return log


def _heightmap() -> HeightMap:
    rng = np.random.default_rng(0)
    z = rng.normal(0, 0.2, (6, 7)).astype(np.float32)
    z[0, 0] = np.nan
    variance = rng.uniform(0, 0.01, z.shape).astype(np.float32)
    variance[0, 0] = np.nan
    layers = {
        "variance": variance,
        "count": rng.integers(0, 9, z.shape).astype(np.int32),
        "filled": np.isnan(z),
    }
    return HeightMap(z, (-1.5, 2.25), 0.1, layers)


def _trialset() -> TrialSet:
    rng = np.random.default_rng(0)
    results = []
    for i, fail in enumerate(("none", "none", "overturn", "timeout", "none")):
        k = 4 + i
        t = np.arange(k) / 20.0
        results.append(
            TrialResult(
                trial_id=10 + i,
                cell=(i, 2 * i),
                heading_index=i % 4,
                start_pose=np.array([i, -i, 0.1 * i]),
                success=fail == "none",
                fail_type=fail,
                time_s=2.0 + i,
                end_pose=np.array([i + 8.5, -i, 0.1 * i]),
                drop_height_m=1.0,
                odometry=np.column_stack([t, i + t, -i + 0 * t, rng.normal(0, 0.01, k)]),
            )
        )
    spec = results[0]
    results.append(
        TrialResult(
            trial_id=99,
            cell=(7, 7),
            heading_index=0,
            start_pose=spec.start_pose,
            success=False,
            fail_type="settle_failed",
            time_s=math.nan,
            end_pose=np.full(3, np.nan),
            drop_height_m=math.nan,
        )
    )
    return TrialSet.from_results(results, world_id="fuzz-v0", world_seed=3, config={"a": [1, 2]})


def _write_valid(kind: str, path: Path) -> None:
    if kind == "tum":
        write_tum(path, _trajectory(), header="fuzz\nsecond line")
    elif kind == "sensorlog":
        write_sensorlog(path, _sensorlog())
    elif kind == "heightmap":
        _heightmap().save(path)
    elif kind == "numpy":  # what load_numpy reads: RSSI models, map --cov (an .npy there)
        np.savez(path, header=np.asarray('{"kind": "x"}'), w=np.eye(3), n=np.arange(4))
    elif kind == "trialset":
        write_trialset(path, _trialset())
    elif kind == "strips":
        write_strip_dataset(path, make_synthetic_strips(20, seed=0, variance=True))
    elif kind == "uci":
        ds = synthetic_uci_wifi(seed=0, n_per_room=5)
        write_uci_wifi(path, ds.X, ds.labels)
    elif kind == "ble":
        ds = synthetic_ble(seed=0, n_columns=3, n_rows=2, samples_per_cell=2, n_beacons=4)
        write_ble_ibeacon(path, ds.X, ds.labels, ds.dates)
    else:  # pragma: no cover
        raise AssertionError(kind)


# ------------------------------------------------------------------ what a valid read is


def _printable(*texts: str) -> None:
    for text in texts:  # a lone surrogate would crash the print of a command
        assert isinstance(text, str)
        text.encode("utf-8")


def _check_tum(traj):
    assert isinstance(traj, Trajectory) and len(traj) >= 1


def _check_sensorlog(log):
    assert isinstance(log, SensorLog)
    log.validate()  # the object the reader returns passes its own checks
    _printable(log.world_id, json.dumps(log.config, ensure_ascii=False))


def _check_heightmap(hm):
    assert isinstance(hm, HeightMap)
    assert hm.z.dtype == np.float32 and hm.z.ndim == 2 and hm.z.size
    assert not np.isinf(hm.z).any()
    assert math.isfinite(hm.resolution) and hm.resolution > 0
    var = hm.layers.get("variance")
    if var is not None:
        assert np.all(np.isnan(var) | ((var >= 0) & np.isfinite(var))), "bad variances"
    if "count" in hm.layers:
        assert (hm.layers["count"] >= 0).all()


def _check_numpy(data):
    assert isinstance(data, (np.ndarray, NpzArrays))
    arrays = data.values() if isinstance(data, NpzArrays) else [data]
    assert all(isinstance(a, np.ndarray) and a.dtype.kind != "O" for a in arrays)


def _check_trialset(ts):
    assert isinstance(ts, TrialSet)
    assert len(ts.odom_offsets) == len(ts) + 1
    _printable(ts.world_id, json.dumps(ts.config, ensure_ascii=False))


def _check_strips(ds):
    assert isinstance(ds, StripDataset)
    _printable(ds.world_id, ds.map_id, ds.localizer, json.dumps(ds.extra, ensure_ascii=False))
    if ds.variance is not None:
        v = ds.variance
        assert np.all(np.isnan(v) | ((v >= 0) & np.isfinite(v))), "bad variances"


def _check_rssi(ds):
    assert isinstance(ds, RSSIDataset) and len(ds) >= 1
    assert not np.isinf(ds.X).any()


READERS = {
    # kind: (suffix, reader, check of a successful read, text format?)
    "tum": (".tum", read_tum, _check_tum, True),
    "sensorlog": (".h5", read_sensorlog, _check_sensorlog, False),
    "heightmap": (".npz", HeightMap.load, _check_heightmap, False),
    "numpy": (".npz", load_numpy, _check_numpy, False),
    "trialset": (".h5", read_trialset, _check_trialset, False),
    "strips": (".h5", read_strip_dataset, _check_strips, False),
    "uci": (".txt", read_uci_wifi, _check_rssi, True),
    "ble": (".csv", read_ble_ibeacon, _check_rssi, True),
}
KINDS = sorted(READERS)
H5_KINDS = ("sensorlog", "strips", "trialset")
TEXT_KINDS = ("ble", "tum", "uci")
NPZ_KINDS = ("heightmap", "numpy")


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    """kind -> (path of a valid file, its bytes); each one reads back as a valid object."""
    root = tmp_path_factory.mktemp("valid")
    files = {}
    for kind in KINDS:
        suffix, reader, check, _ = READERS[kind]
        path = root / f"{kind}{suffix}"
        _write_valid(kind, path)
        check(reader(path))
        files[kind] = (path, path.read_bytes())
    return files


class _Work:
    """Fresh file names in one folder: each example reads a file no earlier one opened."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.count = 0

    def __truediv__(self, name: str) -> Path:
        self.count += 1
        return self.root / f"{self.count:05d}-{name}"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder for the damaged files, one new name per example (HDF5 caches open files)."""
    return _Work(tmp_path_factory.mktemp("damaged"))


def _read_and_check(kind: str, path: Path) -> None:
    _, reader, check, _ = READERS[kind]
    obj = read_or_fail(reader, path)
    if obj is not None:
        check(obj)


# --------------------------------------------------------------------------- the tests


@pytest.mark.parametrize("kind", KINDS)
@settings(FUZZ)
@given(blob=arbitrary_bytes)
def test_arbitrary_bytes(kind, blob, work):
    path = work / f"garbage{READERS[kind][0]}"
    path.write_bytes(blob)
    _read_and_check(kind, path)


@pytest.mark.parametrize("kind", KINDS)
@settings(FUZZ)
@given(data=st.data())
def test_flipped_and_cut_bytes(kind, data, valid, work):
    src, blob = valid[kind]
    recipe = data.draw(byte_damage(len(blob)), label="recipe")
    path = work / f"bytes-{src.name}"
    path.write_bytes(apply_byte_damage(blob, recipe))
    _read_and_check(kind, path)


@pytest.mark.parametrize("kind", TEXT_KINDS)
@settings(FUZZ)
@given(data=st.data())
def test_damaged_text_lines(kind, data, valid, work):
    src, blob = valid[kind]
    text = blob.decode("utf-8")
    recipe = data.draw(text_damage(text.count("\n") + 1), label="recipe")
    path = work / f"text-{src.name}"
    path.write_text(apply_text_damage(text, recipe), encoding="utf-8")
    _read_and_check(kind, path)


@pytest.fixture(scope="module")
def h5_layout(valid):
    """kind -> (datasets, attributes) of each valid HDF5 file."""
    return {kind: h5_members(valid[kind][0]) for kind in H5_KINDS}


@pytest.mark.parametrize("kind", H5_KINDS)
@settings(FUZZ)
@given(data=st.data())
def test_damaged_hdf5_members(kind, data, valid, work, h5_layout):
    src, _ = valid[kind]
    datasets, attrs = h5_layout[kind]
    recipe = data.draw(h5_damage(datasets, attrs), label="recipe")
    path = work / f"h5-{src.name}"
    shutil.copyfile(src, path)
    apply_h5_damage(path, recipe)
    _read_and_check(kind, path)


@pytest.mark.parametrize("kind", NPZ_KINDS)
@settings(FUZZ)
@given(data=st.data())
def test_damaged_npz_members(kind, data, valid, work):
    _, blob = valid[kind]
    recipe = data.draw(npz_damage(sorted(npz_members(blob))), label="recipe")
    path = work / f"npz-{kind}.npz"
    path.write_bytes(apply_npz_damage(blob, recipe))
    _read_and_check(kind, path)
