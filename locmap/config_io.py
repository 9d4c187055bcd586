"""Config values as text: TOML files in, plain values and TOML text out.

The layer under :mod:`locmap.config`, which turns the tables read here into checked
dataclasses and re-exports the public names of this module:

* :func:`read_toml` reads a TOML file into a dict, with errors that name the file (and the
  line, for a syntax error);
* :func:`to_dict` turns a config dataclass into plain, JSON- and TOML-safe values;
* :func:`dumps_toml` writes those values as TOML through :mod:`tomli_w`, leaving out
  ``None`` (TOML has no null: an omitted key reads back as the default).

It also holds the small helpers both modules use to name a field in a message
(:func:`_dotted`, :func:`_describe`) and to read a dataclass field's default.
"""

from __future__ import annotations

import dataclasses
import json
import numbers
import os
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any

from locmap.errors import ConfigError

__all__ = ["dumps_toml", "read_toml", "to_dict"]

_PathPart = str | int
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")  # \Z: "$" would accept a trailing newline
_TOML_LINE = re.compile(r"\(at line (\d+), column (\d+)\)")


# ----------------------------------------------------------------------------------------
# Naming fields in messages
# ----------------------------------------------------------------------------------------


def _dotted(path: tuple[_PathPart, ...]) -> str:
    """``world.seed``, ``model.layers[1]``, ``sub."x y"``: a key path as TOML writes it."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _BARE_KEY.match(part):
            out += f".{part}" if out else part
        else:
            quoted = json.dumps(part, ensure_ascii=False)
            out += f".{quoted}" if out else quoted
    return out


def _describe(value: Any) -> str:
    """The type and (shortened) repr of ``value``, for an error message."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


def _is_dataclass_instance(obj: Any) -> bool:
    return dataclasses.is_dataclass(obj) and not isinstance(obj, type)


def _field_default(field: dataclasses.Field) -> Any:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return None


# ----------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------


def read_toml(source: str | os.PathLike, *, kind: str = "config file") -> dict[str, Any]:
    """Read a TOML file (UTF-8) into a dict.

    Parameters
    ----------
    source : str or os.PathLike
        The file.
    kind : str
        What the file is, for the messages (``"config file"``, ``"world file"``).

    Returns
    -------
    dict
        The file's top-level table, as :func:`tomllib.loads` gives it.

    Raises
    ------
    ConfigError
        The file is missing or unreadable, is not UTF-8, or is not valid TOML (the message
        starts with ``file:line:`` and keeps tomllib's explanation).
    """
    source = os.fspath(source)
    try:
        raw = Path(source).read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{source}: {kind} not found") from None
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read {kind}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{source}: not UTF-8 text (byte {exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = _TOML_LINE.search(str(exc))
        where = f"{source}:{match.group(1)}" if match else source
        raise ConfigError(f"{where}: invalid TOML: {exc}") from exc


# ----------------------------------------------------------------------------------------
# Plain values
# ----------------------------------------------------------------------------------------


def to_dict(obj: Any) -> dict[str, Any]:
    """Convert a config dataclass (or mapping) to plain, JSON- and TOML-safe values.

    Like :func:`dataclasses.asdict`, but paths become ``str``, tuples become lists,
    numpy scalars become Python numbers, and ``init=False`` fields are left out (they
    are derived, so :func:`~locmap.config.from_dict` would refuse them).

    Parameters
    ----------
    obj : dataclass instance or Mapping

    Returns
    -------
    dict
        Nested dicts, lists, str, int, float, bool and None only.

    Raises
    ------
    ConfigError
        A value of a type that has no TOML/JSON form.
    """
    if not (_is_dataclass_instance(obj) or isinstance(obj, Mapping)):
        raise TypeError(f"to_dict needs a dataclass instance or a mapping, got {type(obj)!r}")
    return _plain(obj, ())


def _plain(value: Any, path: tuple[_PathPart, ...]) -> Any:
    if value is None or isinstance(value, (bool, str)):
        return value
    if _is_dataclass_instance(value):
        return {
            f.name: _plain(getattr(value, f.name), (*path, f.name))
            for f in dataclasses.fields(value)
            if f.init
        }
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ConfigError(
                    f"{_dotted(path) or '<config>'}: keys must be str, got {_describe(key)}"
                )
            out[key] = _plain(item, (*path, key))
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v, (*path, i)) for i, v in enumerate(value)]
    if isinstance(value, PurePath):
        return str(value)
    # numbers ABCs also cover numpy scalars, which would otherwise leak into JSON/TOML.
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    raise ConfigError(f"{_dotted(path) or '<config>'}: cannot serialise {_describe(value)}")


# ----------------------------------------------------------------------------------------
# TOML text
# ----------------------------------------------------------------------------------------


def dumps_toml(obj: Any) -> str:
    """Write a config dataclass or a mapping as TOML text (with :mod:`tomli_w`).

    Nested dataclasses and mappings become ``[tables]``, lists become arrays (of tables
    when they hold mappings), and floats are written so that they read back bit for bit
    (``inf`` and ``nan`` included). ``None`` values are omitted: TOML has no null, and an
    omitted key reads back as the default.

    Parameters
    ----------
    obj : dataclass instance or Mapping

    Returns
    -------
    str
        TOML text; for a dataclass ``from_dict(type(obj), tomllib.loads(text)) == obj``.

    Raises
    ------
    ConfigError
        A dataclass field is ``None`` but its default is not (the file would read back
        as a different config), ``None`` inside an array, a string with a lone surrogate
        (not UTF-8), or an unsupported value.
    """
    import tomli_w

    if _is_dataclass_instance(obj):
        _check_none_defaults(obj, ())
    return tomli_w.dumps(_tomlable(to_dict(obj), ()))


def _check_none_defaults(obj: Any, path: tuple[_PathPart, ...], base: Any = None) -> None:
    """Refuse ``None`` where reading the file back would give something else.

    ``base`` is the instance whose values fill omitted keys on reading (a parent's
    default instance); without one, the class defaults do.
    """
    if _is_dataclass_instance(obj):
        for field in dataclasses.fields(obj):
            if not field.init:
                continue
            value = getattr(obj, field.name)
            if base is not None:
                default, required = getattr(base, field.name), False
            else:
                default = _field_default(field)
                required = (
                    field.default is dataclasses.MISSING
                    and field.default_factory is dataclasses.MISSING
                )
            if value is None:
                if required or default is not None:
                    raise ConfigError(
                        f"{_dotted((*path, field.name))}: is None but its default is not; "
                        "TOML has no null, so this config cannot be written as TOML"
                    )
            else:
                nested_base = default if type(default) is type(value) else None
                _check_none_defaults(value, (*path, field.name), nested_base)
    elif isinstance(obj, Mapping):
        for key, value in obj.items():
            _check_none_defaults(value, (*path, str(key)))
    elif isinstance(obj, (list, tuple)):
        for i, value in enumerate(obj):
            _check_none_defaults(value, (*path, i))


def _tomlable(value: Any, path: tuple[_PathPart, ...]) -> Any:
    """Plain values (from :func:`to_dict`) without ``None``, checked for what TOML cannot hold."""
    if isinstance(value, Mapping):
        return {
            _utf8(key): _tomlable(item, (*path, key))
            for key, item in value.items()
            if item is not None
        }
    if isinstance(value, list):
        items = []
        for i, item in enumerate(value):
            if item is None:
                raise ConfigError(
                    f"{_dotted((*path, i))}: None inside an array cannot be written as TOML"
                )
            items.append(_tomlable(item, (*path, i)))
        return items
    if isinstance(value, str):
        return _utf8(value)
    if isinstance(value, (bool, int, float)):
        return value
    raise ConfigError(f"{_dotted(path)}: cannot write {_describe(value)} as TOML")


def _utf8(text: str) -> str:
    # tomli_w would write a lone surrogate into the text, which then cannot be encoded.
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:  # only lone surrogates fail to encode
        raise ConfigError(
            f"string {text!r} holds a lone surrogate; TOML text must be UTF-8"
        ) from None
    return text
