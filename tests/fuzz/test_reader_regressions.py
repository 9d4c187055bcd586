"""The reader failures the fuzz tests found (and the issue named), one example each.

Each was a traceback, a warning, a file left open or garbage read as data before the fix;
each must now be a valid object or a one-line :class:`~locmap.errors.DatasetFormatError`
naming the file and the field.
"""

from __future__ import annotations

import gc
import io
import zipfile

import h5py
import numpy as np
import pytest

from locmap._io import NpzArrays, load_numpy
from locmap.errors import DatasetFormatError
from locmap.heightmap import HeightMap
from locmap.sensorlog import read_sensorlog, write_sensorlog
from locmap.testing import make_synthetic_log
from locmap.trajectory import read_tum, write_tum
from rssi.datasets import read_ble_ibeacon, read_uci_wifi
from traversability.data.dataset_io import read_strip_dataset, write_strip_dataset
from traversability.data.synthetic import make_synthetic_strips
from traversability.data.trialset_io import read_trialset, write_trialset

from .mutations import FIRED, Canary, apply_byte_damage
from .test_readers_fuzz import _heightmap, _sensorlog, _trialset, _write_valid

pytestmark = pytest.mark.filterwarnings("error")


def _one_line_error(reader, path, field=None, words=None) -> DatasetFormatError:
    with pytest.raises(DatasetFormatError) as info:
        reader(path)
    text = str(info.value)
    assert "\n" not in text and str(path) in text, text
    if field is not None:
        assert info.value.field == field, text
    if words is not None:
        assert words in text, text
    return info.value


def _rewrite_npz(path, change) -> None:
    with zipfile.ZipFile(path) as z:
        members = {name: z.read(name) for name in z.namelist()}
    change(members)
    with zipfile.ZipFile(path, "w") as z:
        for name, blob in members.items():
            z.writestr(name, blob)


def _npy(a, allow_pickle=False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=allow_pickle)
    return buf.getvalue()


# ------------------------------------------------------------------------------ npz, npy


def test_npz_member_that_is_not_an_npy_names_the_member(tmp_path):
    # numpy hands such a member out as bytes: HeightMap.load raised AttributeError
    path = tmp_path / "map.npz"
    _heightmap().save(path)
    _rewrite_npz(path, lambda m: m.__setitem__("z.npy", b"not an npy file at all"))
    _one_line_error(HeightMap.load, path, field="z", words="not an .npy")


def test_pickled_npz_member_is_refused_and_never_run(tmp_path):
    path = tmp_path / "map.npz"
    _heightmap().save(path)
    evil = _npy(np.array([Canary()], dtype=object), allow_pickle=True)
    _rewrite_npz(path, lambda m: m.__setitem__("origin_xy.npy", evil))
    _one_line_error(HeightMap.load, path, field="origin_xy", words="allow_pickle")
    (tmp_path / "evil.npy").write_bytes(evil)
    _one_line_error(load_numpy, tmp_path / "evil.npy", words="allow_pickle")
    assert not FIRED


def test_a_failed_npz_read_closes_its_file(tmp_path):
    # np.load left the file open when the archive was bad: a ResourceWarning at collection
    path = tmp_path / "cut.npz"
    _heightmap().save(path)
    path.write_bytes(path.read_bytes()[:100])
    _one_line_error(HeightMap.load, path)
    gc.collect()


def test_load_numpy_reads_every_member_and_closes_the_file(tmp_path):
    np.savez(tmp_path / "a.npz", x=np.arange(3), header=np.asarray('{"k": 1}'))
    data = load_numpy(tmp_path / "a.npz")
    assert isinstance(data, NpzArrays) and data.files == ["x", "header"]
    with data:
        assert data["x"].tolist() == [0, 1, 2] and str(data["header"]) == '{"k": 1}'
    with pytest.raises(KeyError):
        data["missing"]
    np.save(tmp_path / "b.npy", np.eye(2))
    assert load_numpy(tmp_path / "b.npy").shape == (2, 2)
    _one_line_error(load_numpy, tmp_path, words="is a folder")
    _one_line_error(load_numpy, tmp_path / "nope.npz", words="no such file")


@pytest.mark.parametrize(
    "layer, value, words",
    [
        ("variance", -1.0, "negative variance"),
        ("variance", np.inf, "inf"),
        ("count", -3, "negative count"),
    ],
)
def test_heightmap_layer_garbage_is_refused(tmp_path, layer, value, words):
    hm = _heightmap()
    hm.layers[layer][1, 1] = value
    path = tmp_path / "map.npz"
    hm.save(path)
    _one_line_error(HeightMap.load, path, field=f"layer__{layer}", words=words)


# ---------------------------------------------------------------------------------- HDF5


@pytest.fixture
def files(tmp_path):
    """Valid files of the three HDF5 readers."""
    return {
        "sensorlog": write_sensorlog(tmp_path / "log.h5", _sensorlog()),
        "trialset": write_trialset(tmp_path / "trials.h5", _trialset()),
        "strips": write_strip_dataset(
            tmp_path / "strips.h5", make_synthetic_strips(6, seed=0, variance=True)
        ),
    }


READ = {"sensorlog": read_sensorlog, "trialset": read_trialset, "strips": read_strip_dataset}


@pytest.mark.parametrize(
    "kind, obj, key, value, field",
    [
        ("sensorlog", "meta", "format_version", "abc", "/meta@format_version"),
        ("sensorlog", "meta", "has_seed", np.array([1, 2]), "/meta@has_seed"),
        ("sensorlog", "meta", "seed", "seven", "/meta@seed"),
        ("sensorlog", "meta", "world_id", 7, "/meta@world_id"),
        ("sensorlog", "meta", "noise", '{"odom_xy_per_m": "a\\nb"}', "/meta@noise"),
        ("trialset", "/", "format_version", (1, 2), "/@format_version"),
        ("trialset", "/", "kind", (1, 2), "/@kind"),
        ("trialset", "/", "world_seed", "abc", "/@world_seed"),
        ("trialset", "/", "config", b"\xff\xfe", "/@config"),
        ("strips", "/", "format_version", float("nan"), "@format_version"),
        ("strips", "/", "resolution", "{", "@resolution"),
        ("strips", "/", "extra", "{", "@extra"),
    ],
)
def test_garbage_attributes_name_the_field(files, kind, obj, key, value, field):
    path = files[kind]
    with h5py.File(path, "a") as h5:
        h5[obj].attrs[key] = value
    _one_line_error(READ[kind], path, field=field)


def _replace(path, name, data, **kwargs) -> None:
    with h5py.File(path, "a") as h5:
        del h5[name]
        h5.create_dataset(name, data=data, **kwargs)


def test_text_where_numbers_belong_is_refused(files):
    _replace(files["sensorlog"], "truth/t", ["a", "b"], dtype=h5py.string_dtype())
    _one_line_error(read_sensorlog, files["sensorlog"], field="/truth/t", words="numbers")


def test_empty_dataset_is_refused(files):
    with h5py.File(files["strips"], "a") as h5:
        del h5["time_s"]
        h5.create_dataset("time_s", data=h5py.Empty("f4"))
    _one_line_error(read_strip_dataset, files["strips"], field="/time_s")


def test_float_landmark_steps_are_refused_without_a_warning(files):
    # a cast of NaN to int64 printed a RuntimeWarning and read garbage steps
    with h5py.File(files["sensorlog"], "r") as h5:
        steps = h5["landmarks/step"][()].astype(float)
    steps[0] = np.nan
    _replace(files["sensorlog"], "landmarks/step", steps)
    _one_line_error(read_sensorlog, files["sensorlog"], field="/landmarks/step")


def test_huge_values_are_refused_without_a_warning(files):
    with h5py.File(files["sensorlog"], "r") as h5:
        q = h5["truth/quat_xyzw"][()]
    q[3] = 1e300  # its norm overflows
    _replace(files["sensorlog"], "truth/quat_xyzw", q)
    _one_line_error(read_sensorlog, files["sensorlog"], field="/truth/quat_xyzw")
    with h5py.File(files["strips"], "r") as h5:
        time_s = h5["time_s"][()].astype(np.float64)
    time_s[np.isfinite(time_s)] = 1e300  # inf once cast to float32
    _replace(files["strips"], "time_s", time_s)
    _one_line_error(read_strip_dataset, files["strips"], field="/time_s")


def test_infinite_strip_variance_is_refused(files):
    with h5py.File(files["strips"], "r") as h5:
        variance = h5["variance"][()]
    variance[0, 0, 0] = np.inf
    _replace(files["strips"], "variance", variance)
    _one_line_error(read_strip_dataset, files["strips"], field="/variance", words="inf")


def test_fail_type_that_would_wrap_around_is_refused(files):
    with h5py.File(files["trialset"], "r") as h5:
        codes = h5["fail_type"][()].astype(np.int64)
    codes[0] += 256  # int8(256 + c) == c
    _replace(files["trialset"], "fail_type", codes)
    _one_line_error(read_trialset, files["trialset"], field="/fail_type", words="int8")


@pytest.mark.parametrize(
    "kind, flips",
    [
        ("sensorlog", ((168, 1),)),  # RuntimeError: bad symbol table node signature
        ("sensorlog", ((5166, 17), (29503, 34), (5325, 77), (2003, 195))),  # KeyError
        ("strips", ((186, 104),)),  # RuntimeError: addr overflow
    ],
)
def test_damaged_hdf5_structure_is_one_line(tmp_path, kind, flips):
    src = tmp_path / f"valid-{kind}.h5"
    _write_valid(kind, src)
    path = tmp_path / f"damaged-{kind}.h5"
    path.write_bytes(apply_byte_damage(src.read_bytes(), ("bytes", None, flips)))
    try:
        READ[kind](path)
    except DatasetFormatError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)


# ---------------------------------------------------------------------------------- text


def test_tum_with_a_byte_order_mark_reads(tmp_path):
    path = write_tum(tmp_path / "a.tum", make_synthetic_log(seed=0, n_steps=5).truth_trajectory())
    bom = tmp_path / "bom.tum"
    bom.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert read_tum(bom).equals(read_tum(path))
    _one_line_error(read_tum, tmp_path, words="is a folder")


@pytest.mark.parametrize(
    "line, field",
    [
        ("-1 -2 -3 -4 -5 -6 -7 " + "9" * 30, "room"),  # OverflowError into int64
        ("-1 -2 -3 -4 -5 -6 -" + "9" * 400 + " 1", "rssi"),  # OverflowError into float
    ],
)
def test_uci_values_out_of_range_are_refused(tmp_path, line, field):
    path = tmp_path / "wifi.txt"
    path.write_text(line + "\n")
    err = _one_line_error(read_uci_wifi, path, field=field)
    assert len(str(err)) < 300


def test_ble_field_too_large_for_csv_is_refused(tmp_path):
    path = tmp_path / "ble.csv"
    path.write_text('location,date,b3001\nO02,"' + "x" * 200_000 + '",-70\n')
    _one_line_error(read_ble_ibeacon, path, words="not CSV")
