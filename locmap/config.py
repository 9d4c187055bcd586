"""Dataclass configurations, TOML loading and the resolved config saved beside outputs.

Configurations are plain :func:`dataclasses.dataclass` classes whose fields carry type
hints. This module turns TOML tables (or any mapping) into such dataclasses with strict
checking, writes them back as TOML, and derives a stable hash used to cache study stages.
Reading and writing the text itself (:func:`read_toml`, :func:`to_dict`, :func:`dumps_toml`,
through :mod:`tomllib` and :mod:`tomli_w`) lives in :mod:`locmap.config_io`; the names are
re-exported here.

Supported field types: ``int``, ``float`` (an ``int`` is accepted and converted),
``bool`` (strict: ``0``/``1`` are *not* booleans), ``str``, :class:`pathlib.Path` (from a
string), ``X | None``, other unions, ``list[T]``, ``tuple[T, ...]`` and fixed tuples,
``dict[str, T]``, ``Literal[...]``, ``typing.Any`` and nested dataclasses.

TOML has no null value. A field that is ``None`` is therefore *omitted* when written,
which reads back as the field's default: ``None`` in a config file means "the default".
:func:`dumps_toml` refuses a dataclass whose ``None`` field has a different default,
because the file it would write would load as a different configuration.

Examples
--------
>>> cfg = from_dict(RunConfig, {"seed": 3, "workers": 2})
>>> cfg
RunConfig(seed=3, workers=2, scheduler=None, output_dir='results')
>>> replace(cfg, **dict([parse_override("seed=5")])).seed
5
>>> print(dumps_toml(cfg), end="")
seed = 3
workers = 2
output_dir = "results"
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import hashlib
import json
import numbers
import os
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any, Literal, TypeVar

from locmap._io import atomic_write_text
from locmap.config_io import (
    _describe,
    _dotted,
    _field_default,
    _is_dataclass_instance,
    _PathPart,
    dumps_toml,
    read_toml,
    to_dict,
)
from locmap.errors import ConfigError

__all__ = [
    "RESOLVED_CONFIG_NAME",
    "RunConfig",
    "config_hash",
    "config_to_json",
    "dumps_toml",
    "from_dict",
    "load_config",
    "parse_override",
    "parse_params",
    "read_toml",
    "replace",
    "save_resolved_config",
    "to_dict",
]

T = TypeVar("T")

#: File name written by :func:`save_resolved_config` when given a directory.
RESOLVED_CONFIG_NAME = "config.resolved.toml"

_DOTTED_KEY = re.compile(r"^[A-Za-z0-9_-]+(\.[A-Za-z0-9_-]+)*$")


# ----------------------------------------------------------------------------------------
# Generic example configuration
# ----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """How a job runs: its seed and where it computes and writes.

    Parameters
    ----------
    seed : int
        Root seed; per-task seeds are derived from it (see
        :func:`locmap.parallel.spawn_seeds`).
    workers : int
        Number of local worker processes (1 = serial, in-process).
    scheduler : str or None
        ``None`` (local), ``"local-cluster"`` or a Dask scheduler address such as
        ``"tcp://host:8786"``; checked by :func:`locmap.parallel.map_tasks`.
    output_dir : str
        Directory where results are written.
    """

    seed: int = 0
    workers: int = 1
    scheduler: str | None = None
    output_dir: str = "results"

    def __post_init__(self) -> None:
        if isinstance(self.workers, int) and self.workers < 1:
            raise ConfigError(f"workers: must be >= 1, got {self.workers}")


# ----------------------------------------------------------------------------------------
# Building dataclasses from mappings
# ----------------------------------------------------------------------------------------


def from_dict(cls: type[T], data: Mapping[str, Any], *, source: str = "<dict>") -> T:
    """Build a (possibly nested) dataclass from a mapping, checking every value.

    Parameters
    ----------
    cls : dataclass type
        The configuration class.
    data : Mapping
        Keys are field names; nested dataclasses take nested mappings (TOML tables).
        Missing fields take their defaults; a nested table that is given only in part
        overrides the field's default instance key by key.
    source : str
        Where ``data`` came from (usually a file name), quoted in error messages.

    Returns
    -------
    cls
        The validated instance.

    Raises
    ------
    ConfigError
        An unknown key (with a suggestion and the valid keys), a missing required key,
        or a value of the wrong type; the message names ``source`` and the key path,
        e.g. ``study.toml: [world].seed: expected int, got str 'abc'``.
    """
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"from_dict needs a dataclass type, got {cls!r}")
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a table (mapping), got {_describe(data)}")
    return _build(cls, data, (), source, None)


def _build(
    cls: type[T],
    data: Mapping[str, Any],
    path: tuple[_PathPart, ...],
    source: str,
    base: Any,
) -> T:
    """Instantiate ``cls`` from ``data``.

    Fields absent from ``data`` come from ``base`` (an instance of ``cls``) when given,
    else from the field defaults.
    """
    fields = _init_fields(cls)
    hints = _hints(cls)
    for key in data:
        if not isinstance(key, str) or key not in fields:
            raise ConfigError(_unknown_key_message(key, fields, path, source))
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        field_path = (*path, name)
        if name in data:
            nested_base = getattr(base, name) if base is not None else _field_default(field)
            kwargs[name] = _convert(data[name], hints[name], field_path, source, nested_base)
        elif base is not None:
            kwargs[name] = getattr(base, name)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigError(
                f"{_prefix(source, path)}missing required key {_dotted(field_path)!r}"
            )
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # __post_init__ checks know the rule but not the file or table it came from.
        raise ConfigError(f"{_prefix(source, path)}{exc}") from exc


def _convert(
    value: Any, tp: Any, path: tuple[_PathPart, ...], source: str, base: Any = None
) -> Any:
    """Check ``value`` against the type hint ``tp`` and convert it (int -> float, ...)."""
    if tp is Any or tp is object:
        return value
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Annotated:
        return _convert(value, args[0], path, source, base)
    if origin is typing.Union or origin is types.UnionType:
        return _convert_union(value, tp, args, path, source, base)
    if origin is Literal:
        for choice in args:
            # type() equality keeps True from matching a Literal[1] and 1 from Literal[True].
            if type(choice) is type(value) and choice == value:
                return value
        raise _type_error(value, tp, path, source)
    if tp is type(None):
        if value is None:
            return None
        raise _type_error(value, tp, path, source)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise _type_error(value, tp, path, source)
        return _build(tp, value, path, source, base if isinstance(base, tp) else None)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _type_error(value, tp, path, source)
    if tp is int:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            return int(value)
        raise _type_error(value, tp, path, source)
    if tp is float:
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            return float(value)
        raise _type_error(value, tp, path, source)
    if tp is str:
        if isinstance(value, str):
            return value
        raise _type_error(value, tp, path, source)
    if isinstance(tp, type) and issubclass(tp, PurePath):
        if isinstance(value, (str, os.PathLike)):
            return tp(value)
        raise _type_error(value, tp, path, source)
    if origin in (list, tuple) or tp in (list, tuple):
        return _convert_sequence(value, tp, origin or tp, args, path, source)
    if origin in (dict, Mapping) or tp in (dict, Mapping):
        if not isinstance(value, Mapping):
            raise _type_error(value, tp, path, source)
        key_tp, val_tp = args if args else (Any, Any)
        out = {}
        for key, item in value.items():
            if key_tp is not Any:
                _convert(key, key_tp, (*path, str(key)), source)
            out[key] = _convert(item, val_tp, (*path, str(key)), source)
        return out
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise _type_error(value, tp, path, source)
    raise TypeError(f"{_dotted(path)}: unsupported type hint {tp!r} in a config class")


def _convert_union(value, tp, args, path, source, base):
    if value is None:
        if type(None) in args:
            return None
        raise _type_error(value, tp, path, source)
    options = [a for a in args if a is not type(None)]
    if len(options) == 1:
        # One real option: let its own (more precise) error through.
        return _convert(value, options[0], path, source, base)
    for option in options:
        try:
            return _convert(value, option, path, source, base)
        except ConfigError:
            continue
    raise _type_error(value, tp, path, source)


def _convert_sequence(value, tp, origin, args, path, source):
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise _type_error(value, tp, path, source)
    if origin is list:
        item_tp = args[0] if args else Any
        return [_convert(v, item_tp, (*path, i), source) for i, v in enumerate(value)]
    if not args or (len(args) == 2 and args[1] is Ellipsis):
        item_tp = args[0] if args else Any
        return tuple(_convert(v, item_tp, (*path, i), source) for i, v in enumerate(value))
    if args == ((),):  # tuple[()]
        args = ()
    if len(value) != len(args):
        raise ConfigError(
            f"{_where(source, path)}: expected {_type_name(tp)} with {len(args)} items, "
            f"got {len(value)}"
        )
    return tuple(
        _convert(v, a, (*path, i), source) for i, (v, a) in enumerate(zip(value, args, strict=True))
    )


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


def _init_fields(cls: type) -> dict[str, dataclasses.Field]:
    # Fields with init=False are derived in __post_init__, so a file may not set them.
    return {f.name: f for f in dataclasses.fields(cls) if f.init}


# ----------------------------------------------------------------------------------------
# Error messages
# ----------------------------------------------------------------------------------------


def _where(source: str, path: tuple[_PathPart, ...]) -> str:
    """``study.toml: [world].seed`` (TOML's table + key view of a field path)."""
    if not path:
        return source
    # The leaf is the last key with the array indices after it: [model].layers[1].
    k = max((i for i, part in enumerate(path) if isinstance(part, str)), default=0)
    if k == 0:
        return f"{source}: {_dotted(path)}"
    return f"{source}: [{_dotted(path[:k])}].{_dotted(path[k:])}"


def _prefix(source: str, table_path: tuple[_PathPart, ...]) -> str:
    if not table_path:
        return f"{source}: "
    return f"{source}: [{_dotted(table_path)}]: "


def _unknown_key_message(key, fields, path, source) -> str:
    valid = sorted(fields)
    table = f"[{_dotted(path)}]" if path else "the top-level table"
    message = f"{source}: unknown key {_dotted((*path, str(key)))!r} in {table}"
    close = difflib.get_close_matches(str(key), valid, n=1, cutoff=0.6)
    if close:
        message += f" (did you mean {close[0]!r}?)"
    message += "; valid keys: " + (", ".join(valid) if valid else "(none)")
    return message


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is type(None) or tp is None:
        return "None"
    if origin is typing.Annotated:
        return _type_name(args[0])
    if origin is typing.Union or origin is types.UnionType:
        return " | ".join(_type_name(a) for a in args)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return f"table ({tp.__name__})"
    if isinstance(tp, type) and issubclass(tp, PurePath):
        return "path (str)"
    if origin is not None:
        inner = ", ".join("..." if a is Ellipsis else _type_name(a) for a in args)
        name = getattr(origin, "__name__", str(origin))
        return f"{name}[{inner}]" if args else name
    return getattr(tp, "__name__", str(tp))


def _type_error(value: Any, tp: Any, path: tuple[_PathPart, ...], source: str) -> ConfigError:
    return ConfigError(f"{_where(source, path)}: expected {_type_name(tp)}, got {_describe(value)}")


# ----------------------------------------------------------------------------------------
# Loading
# ----------------------------------------------------------------------------------------


def load_config(path: str | os.PathLike, cls: type[T]) -> T:
    """Read a TOML file into the dataclass ``cls``.

    Parameters
    ----------
    path : str or os.PathLike
        The TOML file (UTF-8).
    cls : dataclass type
        The configuration class.

    Returns
    -------
    cls
        The validated instance.

    Raises
    ------
    ConfigError
        The file is missing or unreadable, is not valid TOML (the message starts with
        ``file:line:`` and keeps tomllib's explanation), or does not match ``cls``
        (see :func:`from_dict`).
    """
    source = os.fspath(path)
    return from_dict(cls, read_toml(source), source=source)


# ----------------------------------------------------------------------------------------
# Writing: plain dicts, TOML, JSON, hash
# ----------------------------------------------------------------------------------------


def config_to_json(obj: Any, *, indent: int | None = None) -> str:
    """Canonical JSON of a config: sorted keys, ``repr`` floats, ``None`` as ``null``.

    A dataclass is first re-validated through :func:`from_dict`, so values given in a
    looser form (``1`` for a float field, a tuple for a list) give the same text as
    their canonical form. This text is what :func:`config_hash` hashes and what HDF5
    files store as their ``config`` attribute.

    Parameters
    ----------
    obj : dataclass instance or Mapping
    indent : int, optional
        Pretty-print with this indent (the default, compact form is the canonical one).

    Returns
    -------
    str
        ASCII JSON; non-finite floats are written as ``NaN`` / ``Infinity``.
    """
    if _is_dataclass_instance(obj):
        obj = from_dict(type(obj), to_dict(obj), source=f"<{type(obj).__name__}>")
    separators = (",", ":") if indent is None else (",", ": ")
    return json.dumps(to_dict(obj), sort_keys=True, separators=separators, indent=indent)


def config_hash(obj: Any) -> str:
    """SHA-256 hex digest of :func:`config_to_json`; stable across runs and processes.

    Equal configs hash equally, whatever the insertion order of their mappings.
    """
    return hashlib.sha256(config_to_json(obj).encode("ascii")).hexdigest()


def save_resolved_config(obj: Any, directory_or_path: str | os.PathLike) -> Path:
    """Write the fully resolved config as TOML beside the outputs, atomically.

    Parameters
    ----------
    obj : dataclass instance or Mapping
    directory_or_path : str or os.PathLike
        A directory (created if needed; the file is ``config.resolved.toml`` inside
        it) or a file path ending in ``.toml``.

    Returns
    -------
    Path
        The file written.

    Notes
    -----
    The text goes to a temporary file in the same directory which then replaces the
    target with :func:`os.replace`, so a crash or a failure leaves any previous file
    untouched.
    """
    target = Path(directory_or_path)
    if target.suffix != ".toml":
        target = target / RESOLVED_CONFIG_NAME
    header = (
        f"# Resolved configuration ({type(obj).__name__}), written by locmap.\n"
        "# Keys left out are None / their defaults. sha256 of the canonical JSON:\n"
        f"# {config_hash(obj)}\n\n"
    )
    text = header + dumps_toml(obj)  # before touching the disk, so bad configs write nothing
    target.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(target, text)
    return target


# ----------------------------------------------------------------------------------------
# Overrides
# ----------------------------------------------------------------------------------------


def replace(obj: T, **overrides: Any) -> T:
    """Return a copy of ``obj`` with fields overridden, validated like a file would be.

    Parameters
    ----------
    obj : dataclass instance
    **overrides
        Field values; dotted keys reach into nested configs, e.g.
        ``replace(cfg, **{"world.seed": 3})``. A mapping given for a nested config
        overrides only the keys it names.

    Returns
    -------
    type(obj)
        The new instance; ``obj`` is unchanged.

    Raises
    ------
    ConfigError
        Unknown key, wrong type, or conflicting overrides (``a=1`` and ``a.b=2``).
    """
    if not _is_dataclass_instance(obj):
        raise TypeError(f"replace needs a dataclass instance, got {type(obj)!r}")
    nested: dict[str, Any] = {}
    dotted: set[int] = set()  # the tables the dotted keys made (not mappings given as values)
    for key, value in overrides.items():
        if not _DOTTED_KEY.match(key):
            raise ConfigError(f"<overrides>: invalid key {key!r}")
        *parents, leaf = key.split(".")
        table = nested
        for i, part in enumerate(parents):
            if part not in table:
                table[part] = {}
                dotted.add(id(table[part]))
            table = table[part]
            if not isinstance(table, dict):
                raise ConfigError(
                    f"<overrides>: {key!r} conflicts with {'.'.join(parents[: i + 1])!r}"
                )
        if leaf in table and (isinstance(table[leaf], dict) or isinstance(value, Mapping)):
            raise ConfigError(f"<overrides>: {key!r} is given twice or conflicts")
        table[leaf] = value
    return _build(type(obj), _merge_plain_dicts(nested, obj, dotted), (), "<overrides>", obj)


def _merge_plain_dicts(nested: dict, obj: Any, dotted: set) -> dict:
    """Dotted keys into a plain-dict field change only the keys they name.

    ``explore.lane_spacing_m=1.5`` when ``explore`` is a ``dict``: its other keys (and
    nested tables) are kept, as for a dataclass field.
    """
    out = dict(nested)
    for name, value in nested.items():
        if not isinstance(value, dict) or id(value) not in dotted:
            continue
        current = getattr(obj, name, None) if _is_dataclass_instance(obj) else obj.get(name)
        if _is_dataclass_instance(current):
            out[name] = _merge_plain_dicts(value, current, dotted)
        elif isinstance(current, Mapping):
            merged = copy.deepcopy(dict(current))
            merged.update(_merge_plain_dicts(value, merged, dotted))
            out[name] = merged
    return out


def parse_override(text: str) -> tuple[str, Any]:
    """Parse a command-line override ``key.path=value``.

    The value is read as a TOML value (``3``, ``2.5``, ``true``, ``"x"``, ``[1, 2]``,
    ``{a = 1}``); anything that is not one is taken as a plain string, so
    ``name=lunar`` gives ``("name", "lunar")``. TOML dates and times are taken as
    strings too, since no config field holds one.

    Parameters
    ----------
    text : str
        ``"a.b=3"``.

    Returns
    -------
    tuple of (str, object)
        The dotted key and the value, ready for :func:`replace`.

    Raises
    ------
    ConfigError
        No ``=``, or a key that is not a dotted name.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep:
        raise ConfigError(f"override {text!r}: expected key=value")
    if not _DOTTED_KEY.match(key):
        raise ConfigError(f"override {text!r}: key {key!r} is not a dotted name like 'world.seed'")
    raw = raw.strip()
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        return key, raw
    # "1\nother = 2" parses too; only a single value counts as TOML here.
    if list(parsed) != ["v"] or "\n" in raw:
        return key, raw
    value = parsed["v"]
    if _holds_datetime(value):
        return key, raw
    return key, value


def parse_params(items) -> dict:
    """``--param key=value`` items as a localizer's keyword arguments (TOML values).

    Raises
    ------
    ConfigError
        An item without ``=``, or a dotted key (localizer parameters are plain names).
    """
    params: dict = {}
    for item in items or ():
        key, value = parse_override(item)
        if "." in key:
            raise ConfigError(f"--param {item!r}: localizer parameters are plain names")
        params[key] = value
    return params


def _holds_datetime(value: Any) -> bool:
    import datetime

    if isinstance(value, (datetime.date, datetime.time)):
        return True
    if isinstance(value, list):
        return any(_holds_datetime(v) for v in value)
    if isinstance(value, dict):
        return any(_holds_datetime(v) for v in value.values())
    return False
