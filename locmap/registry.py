"""One registry type for every plug-in point.

Localizers, worlds, models, baselines, RSSI methods, map backends and benchmarks.

A :class:`Registry` maps names to objects (factories, specs, functions) with metadata
(``family``, ``summary``, ...). Entries can be lazy: ``"module:attr"`` strings resolved on
first use, and packages outside this tree add theirs through an entry-point group, as in
Gymnasium and pytest. Registries of versioned things (worlds) check ids of the form
``name-vN``; a changed world is a new version and the old one stays.

Re-registering a name with another object replaces it with a :class:`RegistryWarning`
(Gymnasium's rule: a plug-in may override a built-in on purpose, but never silently);
``overwrite=True`` says it is on purpose and stays quiet.

numpy-free and cheap to import: the core's registries are created at import time.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
import re
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from locmap.errors import ConfigError, UnknownNameError

__all__ = ["VERSIONED_ID", "Registry", "RegistryWarning", "resolve_reference"]

T = TypeVar("T")

#: A versioned id: lower-case words joined by '-', then ``-v<N>`` (``lunar-small-v0``).
VERSIONED_ID = re.compile(r"^[a-z0-9][a-z0-9_-]*-v(0|[1-9][0-9]*)$")


class RegistryWarning(UserWarning):
    """A registered name was replaced by another object."""


def resolve_reference(ref: str) -> Any:
    """The object that ``"package.module:attr.sub"`` names (an entry-point value)."""
    module, _, attr = ref.partition(":")
    obj: Any = importlib.import_module(module)
    for part in filter(None, attr.split(".")):
        obj = getattr(obj, part)
    return obj


@dataclass
class _Entry:
    target: Any  # the object, or a "module:attr" reference not yet resolved
    metadata: dict[str, Any] = field(default_factory=dict)
    resolved: bool = True


class Registry(Generic[T]):
    """Names -> objects, with metadata, lazy references and entry-point plug-ins.

    Parameters
    ----------
    kind : str
        What the entries are, for messages (``"localizer"``, ``"world"``).
    entry_point_group : str, optional
        Entry-point group that third-party packages register under; loaded on first use.
    preload : sequence of str
        Modules imported on first use, which register the built-in entries (kept lazy so
        that creating the registry imports nothing).
    versioned : bool
        Names must match :data:`VERSIONED_ID`.
    check : callable, optional
        ``check(name, obj)`` raises :class:`~locmap.errors.ConfigError` for an object the
        registry must not hold (run when a reference is resolved, too).
    """

    def __init__(
        self,
        kind: str,
        *,
        entry_point_group: str | None = None,
        preload: Sequence[str] = (),
        versioned: bool = False,
        check: Callable[[str, Any], None] | None = None,
    ) -> None:
        self.kind = kind
        self.entry_point_group = entry_point_group
        self.preload = tuple(preload)
        self.versioned = versioned
        self._check = check
        self._entries: dict[str, _Entry] = {}
        self._loaded = not (entry_point_group or self.preload)
        self._lock = threading.RLock()

    # ------------------------------------------------------------------ writing

    def register(
        self, name: str, obj: T | str, *, overwrite: bool = False, lazy: bool = False, **metadata
    ) -> None:
        """Add ``obj`` under ``name``.

        Parameters
        ----------
        name : str
        obj : object or str
            The entry; with ``lazy=True`` a ``"module:attr"`` reference resolved on first use.
        overwrite : bool
            Replace an existing entry quietly (otherwise replacing warns).
        lazy : bool
        **metadata
            Free-form facts about the entry (``family``, ``summary``, ...).

        Raises
        ------
        ConfigError
            An empty or (for versioned registries) malformed name, or a rejected object.
        """
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{self.kind} name must be a non-empty string, got {name!r}")
        if self.versioned and not VERSIONED_ID.match(name):
            raise ConfigError(
                f"{self.kind} id {name!r} is not versioned: use lower-case words and a "
                "version suffix, e.g. 'lunar-v1'"
            )
        if lazy:
            if not isinstance(obj, str) or ":" not in obj:
                raise ConfigError(
                    f"{self.kind} {name!r}: a lazy entry is 'module:attr', got {obj!r}"
                )
        elif self._check is not None:
            self._check(name, obj)
        with self._lock:
            old = self._entries.get(name)
            if old is not None and not overwrite and not self._same(old, obj):
                warnings.warn(
                    f"{self.kind} {name!r} was registered already ({old.target!r}); "
                    f"replaced by {obj!r}",
                    RegistryWarning,
                    stacklevel=2,
                )
            self._entries[name] = _Entry(obj, dict(metadata), resolved=not lazy)

    @staticmethod
    def _same(old: _Entry, obj: object) -> bool:
        """Whether registering ``obj`` only restates ``old`` (no warning then)."""
        if old.resolved:
            return old.target is obj
        # a module registering itself when its entry point is first resolved
        ref = old.target if isinstance(old.target, str) else getattr(old.target, "value", "")
        module, _, attr = str(ref).partition(":")
        return (
            getattr(obj, "__module__", None) == module
            and getattr(obj, "__qualname__", None) == attr
        )

    def unregister(self, name: str) -> None:
        """Remove ``name`` (for tests and plug-in development); unknown names are ignored."""
        with self._lock:
            self._entries.pop(name, None)

    # ------------------------------------------------------------------ reading

    def _load(self) -> None:
        if self._loaded:
            return
        with self._lock:
            if self._loaded:
                return
            self._loaded = True
            for module in self.preload:
                importlib.import_module(module)
            if self.entry_point_group:
                for ep in importlib.metadata.entry_points(group=self.entry_point_group):
                    if ep.name not in self._entries:
                        self._entries[ep.name] = _Entry(ep, {}, resolved=False)

    def names(self) -> list[str]:
        """Sorted names of every entry, plug-ins included."""
        self._load()
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        self._load()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        self._load()
        return len(self._entries)

    def _unknown(self, name: str) -> UnknownNameError:
        names = sorted(self._entries)
        close = difflib.get_close_matches(str(name), names, n=3)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        return UnknownNameError(
            f"unknown {self.kind} {name!r}{hint} (available: {', '.join(names) or 'none'})"
        )

    def get(self, name: str) -> T:
        """The object registered as ``name``, resolving a lazy reference.

        Raises
        ------
        UnknownNameError
            No such entry (the message lists close matches and what is available).
        ConfigError
            A plug-in reference that cannot be imported.
        """
        self._load()
        with self._lock:
            entry = self._entries.get(name) if isinstance(name, str) else None
            if entry is None:
                raise self._unknown(name)
            if not entry.resolved:
                ref = entry.target
                try:
                    obj = resolve_reference(ref) if isinstance(ref, str) else ref.load()
                except Exception as exc:  # a broken plug-in names itself, never a traceback
                    value = ref if isinstance(ref, str) else getattr(ref, "value", ref)
                    raise ConfigError(
                        f"cannot load {self.kind} plug-in {name!r} ({value}): {exc}"
                    ) from exc
                if self._check is not None:
                    self._check(name, obj)
                # importing the plug-in's module may have registered it (with metadata)
                current = self._entries.get(name)
                if current is not None and current is not entry and current.resolved:
                    return current.target
                entry.target, entry.resolved = obj, True
            return entry.target

    def metadata(self, name: str) -> dict[str, Any]:
        """The metadata registered with ``name`` (a copy)."""
        self._load()
        entry = self._entries.get(name)
        if entry is None:
            raise self._unknown(name)
        return dict(entry.metadata)

    def loadable(self) -> list[str]:
        """Names whose entries resolve; a broken plug-in is reported on stderr and skipped."""
        ok = []
        for name in self.names():
            try:
                self.get(name)
            except ConfigError as exc:
                print(f"locmap: warning: {exc}", file=sys.stderr)
                continue
            ok.append(name)
        return ok

    def versions(self, base: str) -> list[str]:
        """The registered ids ``base-vN``, oldest first (versioned registries)."""
        found = []
        for name in self.names():
            stem, _, version = name.rpartition("-v")
            if stem == base and version.isdigit():
                found.append((int(version), name))
        return [name for _, name in sorted(found)]

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {len(self._entries)} entries)"
