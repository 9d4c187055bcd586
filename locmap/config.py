"""Dataclass configurations, TOML loading and the resolved config saved beside outputs.

Configurations are plain :func:`dataclasses.dataclass` classes whose fields carry type
hints. This module turns TOML tables (or any mapping) into such dataclasses with strict
checking, writes them back as TOML, and derives a stable hash used to cache study stages.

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

import dataclasses
import difflib
import functools
import hashlib
import json
import math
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
    "replace",
    "save_resolved_config",
    "to_dict",
]

T = TypeVar("T")

#: File name written by :func:`save_resolved_config` when given a directory.
RESOLVED_CONFIG_NAME = "config.resolved.toml"

_PathPart = str | int
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")  # \Z: "$" would accept a trailing newline
_DOTTED_KEY = re.compile(r"^[A-Za-z0-9_-]+(\.[A-Za-z0-9_-]+)*$")
_TOML_LINE = re.compile(r"\(at line (\d+), column (\d+)\)")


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
    """Instantiate ``cls`` from ``data``; fields absent from ``data`` come from ``base``
    (an instance of ``cls``) when given, else from the field defaults."""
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


def _field_default(field: dataclasses.Field) -> Any:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return None


# ----------------------------------------------------------------------------------------
# Error messages
# ----------------------------------------------------------------------------------------


def _dotted(path: tuple[_PathPart, ...]) -> str:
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


def _describe(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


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
    return from_dict(cls, _read_toml(source), source=source)


def _read_toml(source: str) -> dict[str, Any]:
    try:
        raw = Path(source).read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{source}: config file not found") from None
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read config file: {exc.strerror or exc}") from None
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
# Writing: plain dicts, TOML, JSON, hash
# ----------------------------------------------------------------------------------------


def to_dict(obj: Any) -> dict[str, Any]:
    """Convert a config dataclass (or mapping) to plain, JSON- and TOML-safe values.

    Like :func:`dataclasses.asdict`, but paths become ``str``, tuples become lists,
    numpy scalars become Python numbers, and ``init=False`` fields are left out (they
    are derived, so :func:`from_dict` would refuse them).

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


def _is_dataclass_instance(obj: Any) -> bool:
    return dataclasses.is_dataclass(obj) and not isinstance(obj, type)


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


def dumps_toml(obj: Any) -> str:
    """Write a config dataclass or a mapping as TOML text.

    Nested dataclasses and mappings become ``[tables]``, lists become arrays (mappings
    inside arrays become inline tables), strings are escaped, and floats are written with
    ``repr`` so they read back bit for bit (``inf`` and ``nan`` included). ``None`` values
    are omitted: TOML has no null, and an omitted key reads back as the default.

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
        as a different config), ``None`` inside an array, or an unsupported value.
    """
    if _is_dataclass_instance(obj):
        _check_none_defaults(obj, ())
    lines: list[str] = []
    _dump_table(to_dict(obj), (), lines)
    return "\n".join(lines) + ("\n" if lines else "")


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


def _dump_table(table: Mapping[str, Any], path: tuple[str, ...], lines: list[str]) -> None:
    # Key/value pairs must come before sub-tables: after a [header] every pair belongs to it.
    subtables = []
    for key, value in table.items():
        if value is None:
            continue
        if isinstance(value, Mapping):
            subtables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value, (*path, key))}")
    for key, value in subtables:
        sub_path = (*path, key)
        if lines:
            lines.append("")
        lines.append("[" + ".".join(_toml_key(k) for k in sub_path) + "]")
        _dump_table(value, sub_path, lines)


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_str(key)


def _toml_value(value: Any, path: tuple[_PathPart, ...]) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"  # TOML has no signed NaN payloads; repr would say 'nan' anyway
        return repr(value)
    if isinstance(value, str):
        return _toml_str(value)
    if isinstance(value, list):
        items = []
        for i, item in enumerate(value):
            if item is None:
                raise ConfigError(
                    f"{_dotted((*path, i))}: None inside an array cannot be written as TOML"
                )
            items.append(_toml_value(item, (*path, i)))
        return "[" + ", ".join(items) + "]"
    if isinstance(value, Mapping):
        pairs = [
            f"{_toml_key(k)} = {_toml_value(v, (*path, k))}"
            for k, v in value.items()
            if v is not None
        ]
        return "{" + ", ".join(pairs) + "}" if pairs else "{}"
    raise ConfigError(f"{_dotted(path)}: cannot write {_describe(value)} as TOML")


_TOML_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n"}
_TOML_ESCAPES.update({"\f": "\\f", "\r": "\\r"})


def _toml_str(text: str) -> str:
    out = ['"']
    for ch in text:
        code = ord(ch)
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        elif 0xD800 <= code <= 0xDFFF:
            raise ConfigError(f"string {text!r} holds a lone surrogate; TOML text must be UTF-8")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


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
    for key, value in overrides.items():
        if not _DOTTED_KEY.match(key):
            raise ConfigError(f"<overrides>: invalid key {key!r}")
        *parents, leaf = key.split(".")
        table = nested
        for i, part in enumerate(parents):
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise ConfigError(
                    f"<overrides>: {key!r} conflicts with {'.'.join(parents[: i + 1])!r}"
                )
        if leaf in table and (isinstance(table[leaf], dict) or isinstance(value, Mapping)):
            raise ConfigError(f"<overrides>: {key!r} is given twice or conflicts")
        table[leaf] = value
    return _build(type(obj), nested, (), "<overrides>", obj)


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


def _holds_datetime(value: Any) -> bool:
    import datetime

    if isinstance(value, (datetime.date, datetime.time)):
        return True
    if isinstance(value, list):
        return any(_holds_datetime(v) for v in value)
    if isinstance(value, dict):
        return any(_holds_datetime(v) for v in value.values())
    return False
