"""Tests of locmap.config: dataclass configs from TOML, writing them back, hashing."""

from __future__ import annotations

import doctest
import json
import math
import os
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import locmap.config as config_module
from locmap.config import (
    RESOLVED_CONFIG_NAME,
    RunConfig,
    config_hash,
    config_to_json,
    dumps_toml,
    from_dict,
    load_config,
    parse_override,
    read_toml,
    replace,
    save_resolved_config,
    to_dict,
)
from locmap.errors import ConfigError

REPO_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class WorldCfg:
    seed: int = 1
    size: float = 10.0
    name: str = "tiny-v0"
    kind: Literal["lunar", "mars"] = "lunar"


@dataclass(frozen=True)
class ModelCfg:
    layers: tuple[int, ...] = (8, 16)
    dropout: float | None = None
    use_bn: bool = True


@dataclass(frozen=True)
class StudyCfg:
    name: str
    world: WorldCfg = field(default_factory=WorldCfg)
    model: ModelCfg = field(default_factory=ModelCfg)
    localizers: list[str] = field(default_factory=lambda: ["ground-truth"])
    noise: dict[str, float] = field(default_factory=dict)
    out: Path = Path("results")
    run: RunConfig = field(default_factory=RunConfig)
    extra: WorldCfg | None = None


@dataclass(frozen=True)
class Values:
    x: float = 0.0
    i: int = 0
    s: str = ""
    flag: bool = False
    xs: list[float] = field(default_factory=list)
    tags: dict[str, str] = field(default_factory=dict)
    t: tuple[int, ...] = ()
    pair: tuple[str, float] = ("a", 1.0)
    worlds: list[WorldCfg] = field(default_factory=list)
    inner: WorldCfg = field(default_factory=WorldCfg)


@dataclass(frozen=True)
class Shifted:
    """A parent whose default instance differs from the child's class defaults."""

    world: WorldCfg = field(default_factory=lambda: WorldCfg(seed=7, size=2.5))


@dataclass
class NoneDefault:
    limit: int | None = 5


def _write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _study() -> StudyCfg:
    return StudyCfg(
        name="sweep",
        world=WorldCfg(seed=4, size=12.5, name="mars-v0", kind="mars"),
        model=ModelCfg(layers=(4, 8, 16), dropout=0.25, use_bn=False),
        localizers=["ekf", "fastslam"],
        noise={"odom": 0.05, "weird key.x": 1e-300},
        out=Path("out/dir"),
        run=RunConfig(seed=3, workers=2, scheduler="local-cluster"),
        extra=WorldCfg(seed=9),
    )


# ----------------------------------------------------------------------------------------
# from_dict
# ----------------------------------------------------------------------------------------


def test_from_dict_fills_defaults_and_converts():
    cfg = from_dict(StudyCfg, {"name": "a", "world": {"size": 3}, "out": "x/y"})
    assert cfg.world == WorldCfg(size=3.0)
    assert isinstance(cfg.world.size, float)
    assert cfg.out == Path("x/y")
    assert cfg.model == ModelCfg()
    assert cfg.extra is None


def test_from_dict_partial_table_overrides_the_default_instance():
    cfg = from_dict(Shifted, {"world": {"seed": 1}})
    assert cfg.world == WorldCfg(seed=1, size=2.5)


def test_from_dict_sequences_and_literals():
    cfg = from_dict(Values, {"t": [1, 2], "pair": ["b", 2], "worlds": [{"seed": 5}, {}]})
    assert cfg.t == (1, 2)
    assert cfg.pair == ("b", 2.0)
    assert cfg.worlds == [WorldCfg(seed=5), WorldCfg()]


def test_from_dict_requires_required_fields():
    with pytest.raises(ConfigError, match=r"missing required key 'name'"):
        from_dict(StudyCfg, {}, source="study.toml")


def test_from_dict_rejects_non_mapping():
    with pytest.raises(ConfigError, match="expected a table"):
        from_dict(StudyCfg, [1, 2])


def test_from_dict_reports_post_init_errors_with_source():
    with pytest.raises(ConfigError, match=r"^run\.toml: \[run\]: workers: must be >= 1"):
        from_dict(StudyCfg, {"name": "a", "run": {"workers": 0}}, source="run.toml")


# ----------------------------------------------------------------------------------------
# Error messages
# ----------------------------------------------------------------------------------------


def test_unknown_top_level_key_names_key_file_and_suggestion(tmp_path):
    path = _write(tmp_path, 'name = "a"\nlocalisers = ["ekf"]\n')
    with pytest.raises(ConfigError) as info:
        load_config(path, StudyCfg)
    message = str(info.value)
    assert str(path) in message
    assert "'localisers'" in message
    assert "did you mean 'localizers'?" in message
    assert "valid keys:" in message and "world" in message


def test_unknown_nested_key_reports_dotted_path(tmp_path):
    path = _write(tmp_path, 'name = "a"\n[world]\nsede = 3\n')
    with pytest.raises(ConfigError) as info:
        load_config(path, StudyCfg)
    message = str(info.value)
    assert "'world.sede'" in message
    assert "[world]" in message
    assert "did you mean 'seed'?" in message
    assert message.startswith(str(path))


def test_unknown_key_without_close_match_lists_valid_keys():
    with pytest.raises(ConfigError) as info:
        from_dict(WorldCfg, {"zzzz": 1})
    assert "did you mean" not in str(info.value)
    assert "valid keys: kind, name, seed, size" in str(info.value)


def test_type_error_names_field_path_and_expected_type(tmp_path):
    path = _write(tmp_path, 'name = "a"\n[world]\nseed = "abc"\n')
    with pytest.raises(ConfigError) as info:
        load_config(path, StudyCfg)
    assert str(info.value) == f"{path}: [world].seed: expected int, got str 'abc'"


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"model": {"use_bn": 1}}, "[model].use_bn: expected bool, got int 1"),
        ({"world": {"seed": True}}, "[world].seed: expected int, got bool True"),
        ({"world": {"seed": 3.0}}, "[world].seed: expected int, got float 3.0"),
        ({"world": {"size": False}}, "[world].size: expected float, got bool False"),
        ({"world": {"size": "1"}}, "[world].size: expected float, got str '1'"),
        ({"world": {"kind": "venus"}}, "[world].kind: expected one of 'lunar', 'mars'"),
        ({"localizers": "ekf"}, "localizers: expected list[str], got str 'ekf'"),
        ({"localizers": ["ekf", 3]}, "localizers[1]: expected str, got int 3"),
        ({"model": {"layers": [1, "2"]}}, "[model].layers[1]: expected int"),
        ({"model": {"dropout": "x"}}, "[model].dropout: expected float, got str 'x'"),
        ({"noise": {"odom": "x"}}, "[noise].odom: expected float"),
        ({"world": 3}, "world: expected table (WorldCfg), got int 3"),
        ({"out": 3}, "out: expected path (str), got int 3"),
    ],
)
def test_type_errors(data, fragment):
    with pytest.raises(ConfigError) as info:
        from_dict(StudyCfg, {"name": "a", **data}, source="s.toml")
    assert str(info.value).startswith("s.toml: ")
    assert fragment in str(info.value)


def test_int_is_accepted_for_float_but_bool_is_strict():
    cfg = from_dict(WorldCfg, {"size": 3})
    assert cfg.size == 3.0 and type(cfg.size) is float
    for bad in (0, 1):
        with pytest.raises(ConfigError):
            from_dict(ModelCfg, {"use_bn": bad})


def test_fixed_tuple_length_is_checked():
    with pytest.raises(ConfigError, match=r"pair: expected tuple\[str, float\] with 2 items"):
        from_dict(Values, {"pair": ["a"]})


def test_toml_syntax_error_names_file_and_line(tmp_path):
    path = _write(tmp_path, 'name = "a"\n[world]\nseed = = 3\n')
    with pytest.raises(ConfigError) as info:
        load_config(path, StudyCfg)
    assert str(info.value).startswith(f"{path}:3: invalid TOML")
    assert "line 3" in str(info.value)


def test_missing_file_names_the_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=r"nope\.toml: config file not found"):
        load_config(path, StudyCfg)


def test_read_toml_gives_the_table_and_names_the_kind_of_file(tmp_path):
    path = _write(tmp_path, 'name = "a"\n[world]\nseed = 3\n')
    assert read_toml(path) == {"name": "a", "world": {"seed": 3}}
    with pytest.raises(ConfigError, match=r"nope\.toml: world file not found"):
        read_toml(tmp_path / "nope.toml", kind="world file")


def test_non_utf8_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b'name = "\xff"\n')
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(path, StudyCfg)


# ----------------------------------------------------------------------------------------
# Writing and round trips
# ----------------------------------------------------------------------------------------


def test_to_dict_is_json_safe():
    data = to_dict(_study())
    assert data["out"] == "out/dir"
    assert data["model"]["layers"] == [4, 8, 16]
    assert data["extra"]["seed"] == 9
    json.dumps(data, allow_nan=False)


def test_toml_round_trip_of_nested_config():
    cfg = _study()
    text = dumps_toml(cfg)
    assert from_dict(StudyCfg, tomllib.loads(text)) == cfg


def test_dict_to_dataclass_to_toml_to_dataclass(tmp_path):
    data = {"name": "x", "world": {"seed": 2}, "model": {"dropout": 0.1}, "noise": {"a": 1}}
    cfg = from_dict(StudyCfg, data)
    path = _write(tmp_path, dumps_toml(cfg))
    assert load_config(path, StudyCfg) == cfg


def test_none_is_omitted_and_means_default():
    cfg = StudyCfg(name="a")
    text = dumps_toml(cfg)
    assert "dropout" not in text and "extra" not in text and "scheduler" not in text
    assert from_dict(StudyCfg, tomllib.loads(text)) == cfg


def test_none_with_a_non_none_default_is_refused():
    with pytest.raises(ConfigError, match="limit: is None but its default is not"):
        dumps_toml(NoneDefault(limit=None))
    # From a plain dict there is no default to compare with: None is just left out.
    assert dumps_toml({"a": None, "b": 1}) == "b = 1\n"


def test_none_inside_an_array_is_refused():
    with pytest.raises(ConfigError, match=r"xs\[1\]"):
        dumps_toml({"xs": [1, None]})


def test_special_floats_round_trip():
    cfg = Values(x=math.inf, xs=[-math.inf, 5e-324, 1e300, -0.0])
    back = from_dict(Values, tomllib.loads(dumps_toml(cfg)))
    assert back == cfg
    assert math.copysign(1.0, back.xs[3]) == -1.0
    nan_back = from_dict(Values, tomllib.loads(dumps_toml(Values(x=math.nan))))
    assert math.isnan(nan_back.x)


def test_dumps_toml_quotes_odd_keys():
    data = {"": 1, "a.b": 2, 'q"uote': 3, "tab\tkey": 4, "ünï": 5, "sub": {"x y": {"z": 1}}}
    assert tomllib.loads(dumps_toml(data)) == data


_floats = st.floats(allow_nan=False)
_ints = st.integers(min_value=-(2**63), max_value=2**63 - 1)
_text = st.text()
_worlds = st.builds(
    WorldCfg, seed=_ints, size=_floats, name=_text, kind=st.sampled_from(["lunar", "mars"])
)
_values = st.builds(
    Values,
    x=_floats,
    i=_ints,
    s=_text,
    flag=st.booleans(),
    xs=st.lists(_floats, max_size=5),
    tags=st.dictionaries(_text, _text, max_size=5),
    t=st.lists(_ints, max_size=5).map(tuple),
    pair=st.tuples(_text, _floats),
    worlds=st.lists(_worlds, max_size=3),
    inner=_worlds,
)


@settings(max_examples=200, deadline=None, database=None)
@given(_values)
def test_property_toml_round_trip(cfg):
    assert from_dict(Values, tomllib.loads(dumps_toml(cfg))) == cfg


@settings(max_examples=100, deadline=None, database=None)
@given(_values)
def test_property_json_round_trip_and_hash(cfg):
    assert from_dict(Values, json.loads(config_to_json(cfg))) == cfg
    assert config_hash(from_dict(Values, json.loads(config_to_json(cfg)))) == config_hash(cfg)


_json_like = st.recursive(
    st.none() | st.booleans() | _ints | _floats | _text,
    lambda inner: (
        st.lists(inner.filter(lambda v: v is not None), max_size=3)
        | st.dictionaries(_text, inner, max_size=3)
    ),
    max_leaves=10,
)


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


@settings(max_examples=200, deadline=None, database=None)
@given(st.dictionaries(_text, _json_like, max_size=4))
@example({"0\n": {}})  # a key ending in a newline once passed for a bare key
@example({"a\n": 1})
def test_property_dict_round_trip(data):
    assert tomllib.loads(dumps_toml(data)) == _drop_none(data)


def test_lone_surrogate_is_refused():
    with pytest.raises(ConfigError, match="surrogate"):
        dumps_toml({"s": "\ud800"})


def test_unserialisable_value_is_refused():
    with pytest.raises(ConfigError, match="cannot serialise"):
        to_dict({"x": object()})


def test_module_doctests():
    assert doctest.testmod(config_module).failed == 0


# ----------------------------------------------------------------------------------------
# Hash and JSON
# ----------------------------------------------------------------------------------------


def test_config_to_json_is_sorted_and_compact():
    text = config_to_json(RunConfig(seed=2))
    assert text == '{"output_dir":"results","scheduler":null,"seed":2,"workers":1}'


def test_hash_equal_for_equal_configs_and_changes_with_a_field():
    assert config_hash(_study()) == config_hash(_study())
    assert config_hash(_study()) != config_hash(replace(_study(), **{"world.seed": 5}))
    assert config_hash(RunConfig()) != config_hash(RunConfig(output_dir="results2"))


def test_hash_independent_of_dict_insertion_order():
    a = replace(_study(), noise={"a": 1.0, "b": 2.0})
    b = replace(_study(), noise={"b": 2.0, "a": 1.0})
    assert config_hash(a) == config_hash(b)
    assert config_hash({"x": 1, "y": [1, 2]}) == config_hash({"y": [1, 2], "x": 1})


def test_hash_of_loosely_typed_values_matches_canonical_form():
    # Built directly, bypassing from_dict: an int in a float field, a list for a tuple.
    loose = Values(x=1, t=[1, 2])
    assert config_hash(loose) == config_hash(Values(x=1.0, t=(1, 2)))


def test_hash_stable_across_processes():
    code = (
        "from locmap.config import RunConfig, config_hash; "
        "print(config_hash(RunConfig(seed=11, scheduler='tcp://h:1')))"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "PYTHONHASHSEED": "random"}
    # A fresh interpreter has a different str-hash seed (and set/dict layout) than this one.
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == config_hash(RunConfig(seed=11, scheduler="tcp://h:1"))


# ----------------------------------------------------------------------------------------
# Saving
# ----------------------------------------------------------------------------------------


def test_save_resolved_config_in_directory(tmp_path):
    cfg = _study()
    path = save_resolved_config(cfg, tmp_path / "new" / "run")
    assert path == tmp_path / "new" / "run" / RESOLVED_CONFIG_NAME
    assert load_config(path, StudyCfg) == cfg
    assert config_hash(cfg) in path.read_text(encoding="utf-8")


def test_save_resolved_config_to_explicit_file(tmp_path):
    path = save_resolved_config(RunConfig(seed=5), tmp_path / "my.toml")
    assert path == tmp_path / "my.toml"
    assert load_config(path, RunConfig) == RunConfig(seed=5)


def test_save_is_atomic(tmp_path, monkeypatch):
    path = save_resolved_config(RunConfig(seed=1), tmp_path)
    before = path.read_bytes()

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        save_resolved_config(RunConfig(seed=2), tmp_path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [RESOLVED_CONFIG_NAME]


def test_unwritable_config_writes_nothing(tmp_path):
    with pytest.raises(ConfigError):
        save_resolved_config(NoneDefault(limit=None), tmp_path)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------
# Overrides
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("a.b=3", ("a.b", 3)),
        ("seed = 3", ("seed", 3)),
        ("x=2.5", ("x", 2.5)),
        ("flag=true", ("flag", True)),
        ('name="mars-v0"', ("name", "mars-v0")),
        ("name=mars-v0", ("name", "mars-v0")),
        ("xs=[1, 2]", ("xs", [1, 2])),
        ("t={a = 1}", ("t", {"a": 1})),
        ("s=a=b", ("s", "a=b")),
        ("s=", ("s", "")),
        ("d=1979-05-27", ("d", "1979-05-27")),
        ("s=1\nother = 2", ("s", "1\nother = 2")),
    ],
)
def test_parse_override(text, expected):
    assert parse_override(text) == expected


@pytest.mark.parametrize("text", ["seed", "=3", "a..b=1", "a b=1"])
def test_parse_override_rejects_bad_keys(text):
    with pytest.raises(ConfigError):
        parse_override(text)


def test_replace_with_dotted_keys_validates():
    cfg = _study()
    new = replace(cfg, **dict(parse_override(s) for s in ["world.seed=3", "world.size=2"]))
    assert new.world == WorldCfg(seed=3, size=2.0, name="mars-v0", kind="mars")
    assert cfg.world.seed == 4  # unchanged
    assert replace(cfg, name="b", out="p").out == Path("p")
    assert replace(cfg, world={"seed": 8}).world.name == "mars-v0"
    assert replace(cfg, **{"run.scheduler": None}).run.scheduler is None
    with pytest.raises(ConfigError, match=r"\[world\]\.seed: expected int, got str 'x'"):
        replace(cfg, **{"world.seed": "x"})
    with pytest.raises(ConfigError, match="did you mean 'seed'"):
        replace(cfg, **{"world.sed": 1})
    with pytest.raises(ConfigError, match="workers: must be >= 1"):
        replace(cfg, **{"run.workers": 0})


def test_replace_of_optional_nested_config_from_none():
    cfg = StudyCfg(name="a")
    assert replace(cfg, **{"extra.seed": 2}).extra == WorldCfg(seed=2)


def test_replace_conflicting_overrides():
    with pytest.raises(ConfigError, match="conflicts"):
        replace(_study(), **{"name": "x", "name.y": 1})
    with pytest.raises(ConfigError, match="invalid key"):
        replace(_study(), **{"world..seed": 1})


def test_run_config_validation():
    with pytest.raises(ConfigError, match="workers"):
        from_dict(RunConfig, {"workers": 0}, source="r.toml")
    assert from_dict(RunConfig, {"scheduler": "tcp://h:1"}).scheduler == "tcp://h:1"


def test_dotted_override_into_a_plain_dict_field_keeps_its_other_keys():
    from locmap.study.config import StudyConfig

    cfg = StudyConfig(explore={"lane_spacing_m": 3.0, "survey": {"enabled": True, "x": 1}})
    got = replace(cfg, **{"explore.lane_spacing_m": 1.5, "explore.survey.x": 2})
    assert got.explore == {"lane_spacing_m": 1.5, "survey": {"enabled": True, "x": 2}}
    assert cfg.explore["survey"]["x"] == 1  # the original is untouched
    # a mapping given as the value replaces the field
    assert replace(cfg, explore={"mode": "kinematic"}).explore == {"mode": "kinematic"}
