"""Hypothesis strategies that damage files: bytes, text lines, HDF5 members, npz members.

Every strategy draws a *recipe* (plain tuples), and a function here applies it to a copy of
a valid file, so that a failing example prints as a short, readable recipe.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

from locmap.errors import DatasetFormatError, LocmapError

#: The fuzz tests' settings (registered in tests/fuzz/conftest.py).
FUZZ = settings.get_profile("locmap-fuzz")

#: Tokens that replace one field of a text file.
GARBAGE_TOKENS = (
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e999",
    "-1e999",
    "1e-400",
    "abc",
    "-",
    "+",
    "--",
    "0x1F",
    "1_0",
    "\u0661\u0662",  # Arabic-Indic digits: float() and int() accept them
    "9" * 5000,  # int() refuses more than 4300 digits
    "\x00",
    "-0",
    "0",
    "-1",
    "1",
    "1e308",
    "true",
    "[]",
    "{}",
    "\U0001f4a5",
    "'",
    '"',
    ",",
    "#",
)

# ------------------------------------------------------------------------------- canary

FIRED: list[str] = []


def _fire() -> Canary:
    FIRED.append("unpickled")
    return Canary()


class Canary:
    """An object whose unpickling is recorded in :data:`FIRED` (it must never happen)."""

    def __reduce__(self):
        return (_fire, ())


# ------------------------------------------------------------------------------- checks


def assert_clean_failure(exc: BaseException, path: Path) -> None:
    """A reader's error: a LocmapError on one line; a DatasetFormatError names the file."""
    assert isinstance(exc, LocmapError), f"{type(exc).__name__}: {exc}"
    text = str(exc)
    assert "\n" not in text and "\r" not in text, f"message on several lines: {text!r}"
    assert text.strip(), "empty message"
    if isinstance(exc, DatasetFormatError):
        assert str(path) in text or path.name in text, f"file not named: {text!r}"


def read_or_fail(reader, path: Path):
    """``reader(path)``; None when it raised a clean error (checked), else the object."""
    assert not FIRED, "a pickle was executed"
    try:
        return reader(path)
    except Exception as exc:  # any other type is a finding: assert_clean_failure says so
        assert_clean_failure(exc, path)
        return None
    finally:
        assert not FIRED, "a pickle was executed"


# --------------------------------------------------------------------------- raw bytes

arbitrary_bytes = st.binary(min_size=0, max_size=4096)


@st.composite
def byte_damage(draw, size: int):
    """A recipe that truncates and/or flips bytes of a ``size``-byte file."""
    cut = draw(st.one_of(st.none(), st.integers(0, max(size - 1, 0))))
    flips = draw(
        st.lists(st.tuples(st.integers(0, max(size - 1, 0)), st.integers(1, 255)), max_size=6)
    )
    return ("bytes", cut, tuple(flips))


def apply_byte_damage(data: bytes, recipe) -> bytes:
    """Apply a :func:`byte_damage` recipe."""
    _, cut, flips = recipe
    buf = bytearray(data)
    for pos, xor in flips:
        if pos < len(buf):
            buf[pos] ^= xor
    if cut is not None:
        del buf[cut:]
    return bytes(buf)


# -------------------------------------------------------------------------------- text

_LINE_OPS = ("delete", "duplicate", "swap", "field", "insert", "char", "reverse")


@st.composite
def text_damage(draw, n_lines: int):
    """A recipe of 1-4 line edits of a text file with ``n_lines`` lines."""
    ops = []
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(_LINE_OPS))
        i = draw(st.integers(0, max(n_lines - 1, 0)))
        if op == "swap":
            arg = draw(st.integers(0, max(n_lines - 1, 0)))
        elif op == "field":
            arg = (draw(st.integers(0, 9)), draw(st.sampled_from(GARBAGE_TOKENS)))
        elif op == "insert":
            arg = draw(st.text(max_size=40))
        elif op == "char":
            arg = (draw(st.integers(0, 80)), draw(st.characters()))
        else:
            arg = None
        ops.append((op, i, arg))
    return ("text", tuple(ops))


def apply_text_damage(text: str, recipe) -> str:
    """Apply a :func:`text_damage` recipe."""
    lines = text.split("\n")
    for op, i, arg in recipe[1]:
        if not lines:
            lines = [""]
        i %= len(lines)
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = arg % len(lines)
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "field":
            k, token = arg
            parts = lines[i].split()
            if parts:
                parts[k % len(parts)] = token
                lines[i] = " ".join(parts)
        elif op == "insert":
            lines.insert(i, arg)
        elif op == "char":
            k, ch = arg
            line = lines[i]
            k = k % (len(line) + 1)
            lines[i] = line[:k] + ch + line[k + 1 :]
        elif op == "reverse":
            lines.reverse()
    return "\n".join(lines)


# ------------------------------------------------------------------------ array values

_DTYPES = ("int8", "uint8", "int32", "int64", "float32", "float64", "bool", "complex128", "S4")
_SHAPES = ("drop_row", "add_row", "flatten", "scalar", "empty", "transpose", "add_axis")
_FLOAT_VALUES = (np.nan, np.inf, -np.inf, -1.0, -1e30, 1e30, 0.0, 1e-300)
_INT_VALUES = (-1, 0, 2**31 - 1, -(2**31), 127, -128, 10**6)


def _change_dtype(a: np.ndarray, dtype: str) -> np.ndarray:
    if dtype == "S4":
        return np.asarray(a).astype("S4")
    with np.errstate(all="ignore"):
        if np.dtype(dtype).kind in "iub" and a.dtype.kind in "fc":
            a = np.nan_to_num(a.real, nan=0.0, posinf=0.0, neginf=0.0)
        try:
            return np.asarray(a).astype(dtype)
        except (TypeError, ValueError):  # text that is no number: zeros of that dtype
            return np.zeros(a.shape, dtype)


def _change_shape(a: np.ndarray, how: str) -> np.ndarray:
    if how == "drop_row":
        return a[:-1] if a.ndim else a.reshape(1)[:0]
    if how == "add_row":
        return np.concatenate([a, a[:1]]) if a.ndim and len(a) else a.reshape(-1)[:1].repeat(2)
    if how == "flatten":
        return a.reshape(-1)
    if how == "scalar":
        return a.reshape(-1)[:1].reshape(()) if a.size else np.zeros((), a.dtype)
    if how == "empty":
        return a.reshape(-1)[:0].reshape((0, *a.shape[1:])) if a.ndim else a.reshape(1)[:0]
    if how == "transpose":
        return a.T.copy()
    return a[..., None]


def _change_value(a: np.ndarray, index: int, pick: int) -> np.ndarray:
    a = np.array(a)  # a copy, writeable
    if a.size == 0:
        return a
    flat = a.reshape(-1)
    i = index % flat.size
    if a.dtype.kind == "f":
        flat[i] = _FLOAT_VALUES[pick % len(_FLOAT_VALUES)]
    elif a.dtype.kind in "iu":
        info = np.iinfo(a.dtype)
        v = _INT_VALUES[pick % len(_INT_VALUES)]
        flat[i] = min(max(v, info.min), info.max)
    elif a.dtype.kind == "b":
        flat[i] = not flat[i]
    return a


@st.composite
def array_change(draw):
    """A recipe that changes one array: its dtype, shape, one value, or its row order."""
    kind = draw(st.sampled_from(("dtype", "shape", "value", "value", "reverse", "swap_rows")))
    if kind == "dtype":
        return (kind, draw(st.sampled_from(_DTYPES)))
    if kind == "shape":
        return (kind, draw(st.sampled_from(_SHAPES)))
    if kind == "value":
        return (kind, (draw(st.integers(0, 10**6)), draw(st.integers(0, 50))))
    return (kind, None)


def change_array(a: np.ndarray, change) -> np.ndarray:
    """Apply an :func:`array_change` recipe to a copy of ``a``."""
    kind, arg = change
    a = np.asarray(a)
    if kind == "dtype":
        return _change_dtype(a, arg)
    if kind == "shape":
        return _change_shape(a, arg)
    if kind == "value":
        return _change_value(a, *arg)
    if a.ndim == 0 or len(a) < 2:
        return a
    if kind == "reverse":
        return a[::-1].copy()
    b = a.copy()
    b[[0, 1]] = b[[1, 0]]
    return b


# -------------------------------------------------------------------------------- HDF5

ATTR_GARBAGE = (
    "abc",
    "",
    "{",
    "[1, 2]",
    '{"bogus": 1}',
    "null",
    '{"odom_xy_per_m": -1}',
    '{"a": "\\udcff"}',
    7,
    -1,
    99,
    3.5,
    float("nan"),
    True,
    2**62,
    b"\xff\xfe",
    (1, 2),
)


def h5_members(path: Path) -> tuple[list[str], list[tuple[str, str]]]:
    """The datasets and the ``(object, attribute)`` pairs of an HDF5 file, sorted."""
    import h5py

    datasets, attrs = [], []
    with h5py.File(path, "r") as h5:
        attrs += [("/", k) for k in h5.attrs]

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                datasets.append(name)
            attrs.extend((name, k) for k in obj.attrs)

        h5.visititems(visit)
    return sorted(datasets), sorted(attrs)


@st.composite
def h5_damage(draw, datasets: list[str], attrs: list[tuple[str, str]]):
    """A recipe of 1-3 structural edits: drop, replace or change a dataset or an attribute."""
    ops = []
    for _ in range(draw(st.integers(1, 3))):
        if attrs and draw(st.integers(0, 3)) == 0:
            target = draw(st.sampled_from(attrs))
            if draw(st.booleans()):
                ops.append(("del_attr", target, None))
            else:
                ops.append(("set_attr", target, draw(st.sampled_from(ATTR_GARBAGE))))
            continue
        name = draw(st.sampled_from(datasets))
        kind = draw(st.sampled_from(("delete", "group", "array", "array", "array", "vlen_str")))
        ops.append((kind, name, draw(array_change()) if kind == "array" else None))
    return ("h5", tuple(ops))


def apply_h5_damage(path: Path, recipe) -> None:
    """Apply an :func:`h5_damage` recipe to the file at ``path``, in place."""
    import h5py

    with h5py.File(path, "r+") as h5:
        for kind, target, arg in recipe[1]:
            if kind in ("del_attr", "set_attr"):
                obj_name, key = target
                if obj_name not in h5 and obj_name != "/":
                    continue
                obj = h5[obj_name]
                if kind == "del_attr":
                    if key in obj.attrs:
                        del obj.attrs[key]
                else:
                    obj.attrs[key] = arg
                continue
            if target not in h5 or not isinstance(h5[target], h5py.Dataset):
                continue
            data = h5[target][()]
            del h5[target]
            if kind == "group":
                h5.create_group(target)
            elif kind == "vlen_str":
                values = np.asarray(data).reshape(-1)[:3].astype(str).tolist() or ["x"]
                h5.create_dataset(target, data=values, dtype=h5py.string_dtype())
            elif kind == "array":
                h5.create_dataset(target, data=change_array(np.asarray(data), arg))


# --------------------------------------------------------------------------------- npz


def npz_members(data: bytes) -> dict[str, bytes]:
    """Member name -> bytes of a zip archive."""
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return {name: z.read(name) for name in z.namelist()}


def _npy_bytes(a, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=allow_pickle)
    return buf.getvalue()


@st.composite
def npz_damage(draw, names: list[str]):
    """A recipe of 1-3 member edits of an ``.npz`` archive."""
    ops = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(("drop", "array", "array", "pickle", "raw", "rename", "extra")))
        name = draw(st.sampled_from(names))
        if kind == "array":
            arg = draw(array_change())
        elif kind == "raw":
            arg = draw(st.binary(max_size=64))
        elif kind == "extra":
            arg = draw(st.sampled_from(("layer__bogus.npy", "layer__.npy", "junk.txt", "a/b.npy")))
        else:
            arg = None
        ops.append((kind, name, arg))
    return ("npz", tuple(ops), draw(st.booleans()))


def apply_npz_damage(data: bytes, recipe) -> bytes:
    """Apply an :func:`npz_damage` recipe; returns the bytes of the new archive."""
    members = npz_members(data)
    _, ops, deflate = recipe
    for kind, name, arg in ops:
        if name not in members:
            continue
        if kind == "drop":
            del members[name]
        elif kind == "array":
            try:  # an earlier edit may have left no plain array there
                a = np.load(io.BytesIO(members[name]), allow_pickle=False)
            except (ValueError, EOFError, OSError):
                continue
            members[name] = _npy_bytes(change_array(a, arg))
        elif kind == "pickle":
            members[name] = _npy_bytes(np.array([Canary(), 1.0], dtype=object), allow_pickle=True)
        elif kind == "raw":
            members[name] = arg
        elif kind == "rename":
            members[name.removesuffix(".npy") or "x"] = members.pop(name)
        elif kind == "extra":
            members[arg] = members[name]
    buf = io.BytesIO()
    mode = zipfile.ZIP_DEFLATED if deflate else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", mode) as z:
        for name, blob in members.items():
            z.writestr(name, blob)
    return buf.getvalue()
