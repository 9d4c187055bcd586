import pickle

import pytest

from locmap.errors import DatasetFormatError, LocmapError, UnknownNameError


def test_dataset_error_formats_location():
    e = DatasetFormatError("bad value", path="a/b.tum", line=3, field="tx")
    assert str(e) == "a/b.tum:3: tx: bad value"
    assert str(DatasetFormatError("x", line=2)) == "line 2: x"
    assert str(DatasetFormatError("x", path="f")) == "f: x"
    assert isinstance(e, LocmapError) and isinstance(e, ValueError)


def test_errors_survive_pickling():
    e = pickle.loads(pickle.dumps(DatasetFormatError("m", path="p", line=1, field="f")))
    assert (e.path, e.line, e.field, str(e)) == ("p", 1, "f", "p:1: f: m")


def test_unknown_name_message_is_not_quoted():
    assert str(UnknownNameError("unknown localizer 'x'")) == "unknown localizer 'x'"
    with pytest.raises(KeyError):
        raise UnknownNameError("y")
