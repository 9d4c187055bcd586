"""The one Registry type: names, metadata, lazy references, entry points, versions, overwrites."""

import importlib.metadata
import warnings

import pytest

from locmap.errors import ConfigError, UnknownNameError
from locmap.registry import Registry, RegistryWarning, resolve_reference


def test_register_get_metadata_and_listing():
    reg = Registry("widget")
    reg.register("b", len, summary="counts")
    reg.register("a", max)
    assert reg.names() == ["a", "b"] and list(reg) == ["a", "b"] and len(reg) == 2
    assert reg.get("b") is len and "a" in reg and "c" not in reg
    assert reg.metadata("b") == {"summary": "counts"}
    reg.metadata("b")["summary"] = "changed"  # a copy
    assert reg.metadata("b") == {"summary": "counts"}
    reg.unregister("a")
    reg.unregister("never-there")
    assert reg.names() == ["b"]


def test_unknown_names_suggest_close_matches():
    reg = Registry("widget")
    reg.register("dead-reckoning", len)
    with pytest.raises(UnknownNameError, match=r"unknown widget 'dead-reckonin'; did you mean"):
        reg.get("dead-reckonin")
    with pytest.raises(UnknownNameError, match=r"available: dead-reckoning"):
        reg.metadata("zzz")
    with pytest.raises(UnknownNameError, match="available: none"):
        Registry("empty").get("x")


def test_lazy_references_resolve_on_first_use():
    reg = Registry("function")
    reg.register("join", "os.path:join", lazy=True)
    reg.register("deep", "locmap.registry:Registry.names", lazy=True)
    assert reg.get("join") is importlib.import_module("os.path").join
    assert reg.get("deep") is Registry.names
    reg.register("broken", "no_such_module_xyz:thing", lazy=True)
    with pytest.raises(ConfigError, match="cannot load function plug-in 'broken'"):
        reg.get("broken")
    with pytest.raises(ConfigError, match="module:attr"):
        reg.register("bad", "no colon", lazy=True)
    assert resolve_reference("os.path:join") is reg.get("join")


def test_replacing_an_entry_warns_unless_on_purpose():
    reg = Registry("widget")
    reg.register("x", len)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reg.register("x", len)  # the same object: no warning
        reg.register("x", max, overwrite=True)  # on purpose: no warning
    with pytest.warns(RegistryWarning, match="widget 'x' was registered already"):
        reg.register("x", min)
    assert reg.get("x") is min


def test_versioned_ids_and_versions():
    reg = Registry("world", versioned=True)
    for name in ("lunar-v0", "lunar-v1", "lunar-small-v0", "lunar-v10"):
        reg.register(name, name)
    assert reg.versions("lunar") == ["lunar-v0", "lunar-v1", "lunar-v10"]
    for bad in ("lunar", "Lunar-v0", "lunar-v01", "lunar-vx", ""):
        with pytest.raises(ConfigError):
            reg.register(bad, bad)


def test_check_rejects_objects_also_when_resolved_lazily():
    def must_be_callable(name, obj):
        if not callable(obj):
            raise ConfigError(f"{name}: not callable")

    reg = Registry("factory", check=must_be_callable)
    with pytest.raises(ConfigError, match="x: not callable"):
        reg.register("x", 3)
    reg.register("pi", "math:pi", lazy=True)
    with pytest.raises(ConfigError, match="pi: not callable"):
        reg.get("pi")


class _EP:
    def __init__(self, name, value, target):
        self.name, self.value, self._target = name, value, target

    def load(self):
        if isinstance(self._target, Exception):
            raise self._target
        return self._target


def test_entry_points_and_preloads_load_once_on_first_use(monkeypatch):
    calls = []

    def entry_points(group):
        calls.append(group)
        return [_EP("plug", "pkg:Plug", len), _EP("broken", "pkg:X", ImportError("no pkg"))]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    reg = Registry("gadget", entry_point_group="test.gadgets", preload=("json",))
    assert calls == []  # creating a registry imports and reads nothing
    assert reg.names() == ["broken", "plug"]
    assert reg.get("plug") is len
    with pytest.raises(ConfigError, match=r"cannot load gadget plug-in 'broken' \(pkg:X\)"):
        reg.get("broken")
    assert reg.names() == ["broken", "plug"] and calls == ["test.gadgets"]


def test_loadable_skips_and_reports_broken_plugins(monkeypatch, capsys):
    monkeypatch.setattr(
        importlib.metadata,
        "entry_points",
        lambda group: [_EP("ok", "pkg:Ok", len), _EP("bad", "pkg:Bad", RuntimeError("boom"))],
    )
    reg = Registry("gadget", entry_point_group="g")
    assert reg.loadable() == ["ok"]
    assert "cannot load gadget plug-in 'bad' (pkg:Bad): boom" in capsys.readouterr().err


def test_a_module_registering_itself_when_its_entry_point_resolves(monkeypatch, tmp_path):
    """The plug-in's own import-time registration (with metadata) wins, without a warning."""
    pkg = tmp_path / "selfreg_pkg.py"
    pkg.write_text(
        "from tests.locmap.test_registry import REG\n"
        "class Thing:\n    pass\n"
        "REG.register('thing', Thing, family='things')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(
        importlib.metadata, "entry_points", lambda group: [_EP("thing", "selfreg_pkg:Thing", None)]
    )

    def load(self):
        return importlib.import_module("selfreg_pkg").Thing

    monkeypatch.setattr(_EP, "load", load)
    global REG
    REG = Registry("thing", entry_point_group="g")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        thing = REG.get("thing")
    assert thing.__name__ == "Thing" and REG.metadata("thing") == {"family": "things"}


REG = None
