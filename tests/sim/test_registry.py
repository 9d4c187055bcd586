"""The world registry (a versioned locmap.registry.Registry) and the shipped exploration presets."""

from __future__ import annotations

import dataclasses

import pytest

from locmap.config import load_config
from locmap.errors import ConfigError, UnknownNameError
from locmap.registry import Registry, RegistryWarning
from locmap.sim.explore_config import (
    ExploreConfig,
    available_explore_presets,
    explore_preset,
    explore_preset_path,
)
from locmap.sim.registry import WORLDS, available_worlds, register_world, world_spec


@pytest.fixture
def scratch_world():
    spec = dataclasses.replace(world_spec("tiny-v0"), id="scratch-v0", seed=7)
    yield spec
    WORLDS.unregister("scratch-v0")


def test_worlds_live_in_a_versioned_registry():
    assert isinstance(WORLDS, Registry) and WORLDS.versioned
    assert available_worlds() == WORLDS.names()
    assert WORLDS.versions("lunar") == [f"lunar-v{v}" for v in range(6)]
    assert WORLDS.versions("lunar-demo") == ["lunar-demo-v2", "lunar-demo-v3"]
    v0, v1 = world_spec("lunar-v0"), world_spec("lunar-v1")
    assert (v0.rover.drive_model, v1.rover.drive_model) == ("velocity", "effort")
    assert v1.craters == v0.craters and v1.fractal == v0.fractal and v1.seed == v0.seed
    assert (v0.rocks.shape, v1.rocks.shape) == ("sphere", "boulder")
    assert (v1.settle_wait_s, v1.physics_hz, v1.blocked_after_s) == (5.0, 120.0, 3.0)
    assert v0.blocked_after_s is None
    assert world_spec("lunar-v0") is WORLDS.get("lunar-v0")
    unversioned = dataclasses.replace(world_spec("tiny-v0"), id="tiny")
    with pytest.raises(ConfigError, match="not versioned"):
        register_world(unversioned)
    assert "tiny" not in WORLDS
    with pytest.raises(ConfigError, match="expected a WorldSpec"):
        register_world("tiny-v0")


def test_registering_a_world_and_replacing_it(scratch_world):
    register_world(scratch_world, summary="for this test")
    assert "scratch-v0" in available_worlds()
    assert world_spec("scratch-v0") is scratch_world
    assert WORLDS.metadata("scratch-v0") == {"summary": "for this test"}
    register_world(scratch_world)  # the same object again: quiet
    other = dataclasses.replace(scratch_world, seed=8)
    with pytest.warns(RegistryWarning, match="scratch-v0"):
        register_world(other)
    assert world_spec("scratch-v0").seed == 8
    register_world(scratch_world, overwrite=True)  # on purpose: quiet, replaced
    assert world_spec("scratch-v0").seed == 7


def test_an_unknown_world_names_close_ids_and_the_registered_ones():
    with pytest.raises(UnknownNameError, match=r"unknown world 'lunar-v9'.*lunar-v0") as info:
        world_spec("lunar-v9")
    assert "tiny-v0" in str(info.value) and ".toml" in str(info.value)


def test_the_quick_preset_ships_with_the_package():
    assert "quick" in available_explore_presets()
    path = explore_preset_path("quick")
    assert path.is_file() and path.suffix == ".toml"
    cfg = explore_preset("quick")
    assert cfg == load_config(path, ExploreConfig)
    assert cfg.lane_spacing_m == 3.0 and cfg.keyframe_distance_m == 1.0 and cfg.survey.enabled
    short = explore_preset("quick", max_lanes=4, **{"survey.enabled": False})
    assert short.max_lanes == 4 and not short.survey.enabled and short.speed_m_s == cfg.speed_m_s
    with pytest.raises(UnknownNameError, match="unknown exploration preset 'slow'.*quick"):
        explore_preset("slow")


def test_the_package_face_gives_the_explore_function_not_a_module():
    import locmap.sim
    import locmap.sim.exploration  # importing the submodules must not shadow the name
    from locmap.sim import ExploreConfig as Face
    from locmap.sim import explore

    assert callable(explore) and explore is locmap.sim.exploration.explore
    assert Face is ExploreConfig
