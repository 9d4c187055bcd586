"""World specifications and the registry of versioned world ids.

A :class:`WorldSpec` is everything that defines a world: its terrain generator and parameters,
its size, seed and resolutions, physics constants, the landmarks and radio anchors it places.
Specs are frozen dataclasses that :mod:`locmap.config` reads from TOML, so a world can also be
given as a file (``data/worlds/*.toml``). Ids are versioned (Gymnasium style): a registered
id never changes meaning; a changed world gets a new version.

Registered worlds
-----------------
=================  ==================  ===================================================
id                 size                terrain
=================  ==================  ===================================================
``lunar-v0``       145.5 m x 126 m     thesis lunar world: fractal base -3.2..6.0 m,
                                       craters, rocks; seed 1
``mars-v0``        208.2 m x 188.6 m   thesis Jezero-like delta: 5.6..26 m relief, terraces,
                                       ridges, no rocks (beacons as landmarks); seed 1
``lunar-small-v0`` 40 m x 40 m         the demo world: lunar features, gentler relief
``tiny-v0``        12 m x 12 m         for tests: lunar features, small craters and rocks
``flat-v0``        12 m x 12 m         flat ground with beacons, for tests
=================  ==================  ===================================================

Each of lunar, mars, lunar-small and tiny also has a **v1**: the same terrain with the
effort-limited rover drive, its brake and the thesis's 5 s wait after a drop (see
:mod:`locmap.sim.worlds`, where the built-in worlds are registered).
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from locmap.errors import ConfigError, UnknownNameError
from locmap.registry import Registry
from locmap.sim.rover import RoverParams

__all__ = [
    "WORLDS",
    "CraterSpec",
    "DemSpec",
    "FractalSpec",
    "LandmarkSpec",
    "MarsSpec",
    "RadioSpec",
    "RockSpec",
    "WorldSpec",
    "available_worlds",
    "load_world_spec",
    "register_world",
    "spec_replace",
    "world_spec",
    "world_summary",
]


def _positive(owner: str, **values) -> None:
    for name, v in values.items():
        if not (
            isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 and v < float("inf")
        ):
            raise ConfigError(f"{owner}.{name}: must be a finite number > 0, got {v!r}")


def _non_negative(owner: str, **values) -> None:
    for name, v in values.items():
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < float("inf")):
            raise ConfigError(f"{owner}.{name}: must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class FractalSpec:
    """Multi-octave fractal base: cubic B-spline noise on random lattices.

    Octave ``k`` has lattice spacing ``base_wavelength_m / lacunarity**k`` and amplitude
    ``persistence**k``; the sum is scaled to the world's ``z_range_m``.
    """

    octaves: int = 8
    base_wavelength_m: float = 60.0
    persistence: float = 0.5
    lacunarity: float = 2.0
    weight: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.octaves, int) or self.octaves < 0:
            raise ConfigError(f"fractal.octaves: must be an int >= 0, got {self.octaves!r}")
        _positive("fractal", base_wavelength_m=self.base_wavelength_m, persistence=self.persistence)
        _non_negative("fractal", weight=self.weight)
        if not self.lacunarity > 1:
            raise ConfigError(f"fractal.lacunarity: must be > 1, got {self.lacunarity!r}")


@dataclass(frozen=True)
class CraterSpec:
    """Craters with a power-law size distribution and size-dependent depth.

    The cumulative density is ``N(>D) = density_per_km2 * D**-exponent`` craters per km^2
    (D in m; NASA synthterrain uses 29174 D^-1.92 for D <= 80 m), truncated to
    ``[min_diameter_m, max_diameter_m]``. The depth (rim crest to floor) over the diameter
    grows from ``depth_ratio_min`` for the smallest to ``depth_ratio_max`` for the largest
    crater (log-linear in D), with a uniform jitter of ``+-depth_ratio_jitter``, clipped to the
    range. The rim stands ``rim_fraction`` of the depth above the surrounding surface.
    """

    enabled: bool = True
    density_per_km2: float = 29174.0
    exponent: float = 1.92
    min_diameter_m: float = 1.0
    max_diameter_m: float = 30.0
    depth_ratio_min: float = 0.10
    depth_ratio_max: float = 0.21
    depth_ratio_jitter: float = 0.01
    rim_fraction: float = 0.25

    def __post_init__(self) -> None:
        _positive(
            "craters",
            density_per_km2=self.density_per_km2,
            exponent=self.exponent,
            min_diameter_m=self.min_diameter_m,
            max_diameter_m=self.max_diameter_m,
            depth_ratio_min=self.depth_ratio_min,
            depth_ratio_max=self.depth_ratio_max,
        )
        _non_negative(
            "craters", depth_ratio_jitter=self.depth_ratio_jitter, rim_fraction=self.rim_fraction
        )
        if self.max_diameter_m < self.min_diameter_m:
            raise ConfigError("craters.max_diameter_m: must be >= craters.min_diameter_m")
        if self.depth_ratio_max < self.depth_ratio_min:
            raise ConfigError("craters.depth_ratio_max: must be >= craters.depth_ratio_min")
        if self.rim_fraction >= 1:
            raise ConfigError(f"craters.rim_fraction: must be < 1, got {self.rim_fraction!r}")


@dataclass(frozen=True)
class RockSpec:
    """Rocks with a power-law size distribution: partly buried spheres or boulders.

    Cumulative density ``N(>d) = density_coefficient * d**-exponent`` per m^2 (d in m), truncated
    to ``[min_diameter_m, max_diameter_m]``; each rock stands ``height_ratio * d`` above the
    ground (log-normal jitter ``height_jitter``). Rocks from ``body_min_diameter_m`` up are
    rigid bodies in a physics world with a ground-only collision grid; smaller ones exist only
    in the truth map (and in baked collision grids).

    ``shape = "boulder"`` (the v1 worlds) makes superellipsoids standing on the ground instead
    (:class:`locmap.sim.relief.Rocks`): flat tops and steep faces (``boulder_exponent``; 2
    would be an ellipsoid), elongated footprints (minor / major axis uniform in
    ``[aspect_min, 1]``) at random angles. The same sizes and places as the spheres of the
    same seed. In a whole-world physics world a boulder's body is the sphere of its
    footprint diameter (pybullet spheres are cheap); local worlds bake the true shape.
    """

    enabled: bool = True
    density_coefficient: float = 0.0003
    exponent: float = 2.482
    min_diameter_m: float = 0.05
    max_diameter_m: float = 1.5
    height_ratio: float = 0.6
    height_jitter: float = 0.15
    body_min_diameter_m: float = 0.1
    shape: Literal["sphere", "boulder"] = "sphere"
    boulder_exponent: float = 4.0
    aspect_min: float = 0.6

    def __post_init__(self) -> None:
        if self.shape not in ("sphere", "boulder"):
            raise ConfigError(f"rocks.shape: expected 'sphere' or 'boulder', got {self.shape!r}")
        if not (2.0 <= self.boulder_exponent <= 20.0):
            raise ConfigError(
                f"rocks.boulder_exponent: must be in [2, 20], got {self.boulder_exponent!r}"
            )
        if not (0.0 < self.aspect_min <= 1.0):
            raise ConfigError(f"rocks.aspect_min: must be in (0, 1], got {self.aspect_min!r}")
        _positive(
            "rocks",
            density_coefficient=self.density_coefficient,
            exponent=self.exponent,
            min_diameter_m=self.min_diameter_m,
            max_diameter_m=self.max_diameter_m,
            height_ratio=self.height_ratio,
            body_min_diameter_m=self.body_min_diameter_m,
        )
        _non_negative("rocks", height_jitter=self.height_jitter)
        if self.max_diameter_m < self.min_diameter_m:
            raise ConfigError("rocks.max_diameter_m: must be >= rocks.min_diameter_m")


@dataclass(frozen=True)
class MarsSpec:
    """The delta of the martian world: a lobate, terraced fan with sinuous ridges.

    The fan descends from its apex (given as fractions of the world's extent) to
    ``radius_fraction`` of the world's diagonal; its height (1 at the apex, before scaling to
    ``z_range_m``) is quantised into ``terraces`` treads with smooth risers taking
    ``riser_fraction`` of each step. ``ridges`` inverted channels radiate from the apex:
    Gaussian ridges of height ``ridge_height`` (fan units) and width ``ridge_width_m`` along
    meandering lines.
    """

    apex: tuple[float, float] = (0.12, 0.88)
    radius_fraction: float = 0.85
    fan_weight: float = 1.0
    terraces: int = 6
    riser_fraction: float = 0.3
    lobes: int = 3
    lobe_amplitude: float = 0.12
    ridges: int = 7
    ridge_height: float = 0.05
    ridge_width_m: float = 3.0
    ridge_meander_m: float = 5.0
    ridge_wavelength_m: float = 35.0
    lattice_m: float = 0.5

    def __post_init__(self) -> None:
        _positive(
            "mars",
            radius_fraction=self.radius_fraction,
            riser_fraction=self.riser_fraction,
            ridge_width_m=self.ridge_width_m,
            ridge_wavelength_m=self.ridge_wavelength_m,
            lattice_m=self.lattice_m,
        )
        _non_negative(
            "mars",
            fan_weight=self.fan_weight,
            lobe_amplitude=self.lobe_amplitude,
            ridge_height=self.ridge_height,
            ridge_meander_m=self.ridge_meander_m,
        )
        for name in ("terraces", "lobes", "ridges"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise ConfigError(f"mars.{name}: must be an int >= 0, got {v!r}")
        if self.riser_fraction > 1:
            raise ConfigError("mars.riser_fraction: must be <= 1")


@dataclass(frozen=True)
class DemSpec:
    """A user terrain model: ``.npy`` grid, ``.png`` image or ``.stl`` mesh.

    ``.npy``: a 2-D float array, row 0 = south edge (HeightMap convention), cells of
    ``resolution_m``. ``.png``: 8- or 16-bit greyscale, row 0 = north edge (image
    convention), height = value * ``height_scale_m`` + ``height_offset_m``. ``.stl``: a
    triangle mesh (binary or ASCII) whose vertices are scaled by ``xy_scale`` and
    ``height_scale_m`` and interpolated onto a grid of ``resolution_m`` with scipy's
    Clough-Tocher interpolator. The world is centred on the origin.
    """

    path: str = ""
    resolution_m: float = 0.1
    height_scale_m: float = 1.0
    height_offset_m: float = 0.0
    xy_scale: float = 1.0

    def __post_init__(self) -> None:
        _positive("dem", resolution_m=self.resolution_m, xy_scale=self.xy_scale)
        if not isinstance(self.height_scale_m, (int, float)):
            raise ConfigError(f"dem.height_scale_m: expected a number, got {self.height_scale_m!r}")


@dataclass(frozen=True)
class LandmarkSpec:
    """What the landmark sensor can see.

    Rocks of at least ``min_rock_diameter_m``; a world without rocks places ``beacons``
    point beacons (0 = one per 400 m^2) on a jittered grid instead.
    """

    min_rock_diameter_m: float = 0.2
    beacons: int = 0

    def __post_init__(self) -> None:
        _positive("landmarks", min_rock_diameter_m=self.min_rock_diameter_m)
        if not isinstance(self.beacons, int) or self.beacons < 0:
            raise ConfigError(f"landmarks.beacons: must be an int >= 0, got {self.beacons!r}")


@dataclass(frozen=True)
class RadioSpec:
    """Radio anchors the world places and the shadowing field they see.

    ``anchors`` anchors on a jittered grid at ``anchor_height_m`` above the ground; each has
    its own log-normal shadowing field (``shadowing_db`` standard deviation, exponential
    correlation with ``decorrelation_m``), fixed by the world seed.
    """

    anchors: int = 12
    anchor_height_m: float = 2.0
    shadowing_db: float = 4.0
    decorrelation_m: float = 8.0

    def __post_init__(self) -> None:
        if not isinstance(self.anchors, int) or self.anchors < 0:
            raise ConfigError(f"radio.anchors: must be an int >= 0, got {self.anchors!r}")
        _non_negative("radio", anchor_height_m=self.anchor_height_m, shadowing_db=self.shadowing_db)
        _positive("radio", decorrelation_m=self.decorrelation_m)


@dataclass(frozen=True)
class WorldSpec:
    """Everything that defines a world.

    Parameters
    ----------
    id : str
        Versioned id, e.g. ``lunar-v0``.
    kind : {"lunar", "mars", "dem", "flat"}
        Terrain generator.
    size_m : (float, float) or None
        Width (x, east) and height (y, north) in metres; the world spans
        ``[-w/2, w/2] x [-h/2, h/2]``. None for ``dem`` (taken from the file).
    seed : int
        Fixes the terrain, landmarks, anchors and shadowing.
    description : str
    truth_resolution_m : float
        Cell size of the ground-truth HeightMap (0.03 m as the thesis's octomap).
    collision_resolution_m : float
        Cell size of the whole-world physics heightfield (a local world may use a finer one).
    z_range_m : (float, float)
        Range the base relief (fractal, delta) is scaled to; craters and rocks come on top.
    gravity_m_s2, friction : float
        Thesis Table 5.1: lunar gravity 1.62 m/s^2, friction 1.0.
    walls : bool
        Static walls along the boundary.
    wall_height_m : float
        Height of the walls above the highest terrain.
    physics_hz : float
        Physics rate of pybullet.
    solver_iterations : int
    fractal, craters, rocks, mars, dem, landmarks, radio
        Generator parameters (see their classes); the tables a kind does not use are ignored.
    rover : RoverParams
        The rover that drives in this world (its drive model is part of the physics, so a
        world version fixes it: the v0 worlds have velocity motors, the v1 worlds the
        effort-limited drive with a brake).
    settle_wait_s : float
        The trial procedure's wait after a drop before the settle checks begin (thesis:
        5 s; 0 in the v0 worlds, whose labels were collected without it).
    blocked_after_s : float or None
        The trial procedure's early verdict: a drive that has advanced less than 5 cm in this
        many seconds ends as ``timeout`` (blocked) at once instead of at the time limit.
        None (the v0 worlds): only the time limit.
    settle_hz : float or None
        Physics rate while a trial settles (the drop, the wait and the checks); the drive runs
        at ``physics_hz``. None (v0, v1): ``physics_hz`` throughout.
    settle_from_drop : bool
        The settle checks run from the drop on, so the still run may begin during the wait;
        the verdict still comes no earlier than ``settle_wait_s`` after the drop. False (v0,
        v1): the checks begin when the wait ends.
    settle_abandon : {"rest", "misplaced"}
        When a settle rung is given up early (``TrialParams.abandon_at_rest_s``): after that
        long at rest with the pose out of bounds (``"rest"``, v0 and v1), or after that long
        with the pose out of bounds at all (``"misplaced"``).
    settle_lowered_m : float or None
        A first settle rung before the drop ladder: the rover is placed on the plane of the
        terrain under its wheels with this clearance (``World.terrain_pose``) and let settle,
        so that it is lowered onto the ground where the plan put it rather than dropped
        (the ladder's 6.5 m fall turns a 2.5 cm move of the start into a 5 cm, 0.9 deg one,
        median, up to 24 cm and 9 deg). None (v0-v2): the ladder alone.
    plan_cell_m : float
        Edge of the trial plan's start cells (thesis: 4 m, one start per cell and
        heading). Smaller cells put more starts on the same terrain (overlapping strips).
    """

    id: str
    kind: Literal["lunar", "mars", "dem", "flat"] = "lunar"
    size_m: tuple[float, float] | None = None
    seed: int = 1
    description: str = ""
    truth_resolution_m: float = 0.03
    collision_resolution_m: float = 0.1
    z_range_m: tuple[float, float] = (0.0, 0.0)
    gravity_m_s2: float = 1.62
    friction: float = 1.0
    walls: bool = True
    wall_height_m: float = 2.0
    physics_hz: float = 60.0
    solver_iterations: int = 10
    fractal: FractalSpec = field(default_factory=FractalSpec)
    craters: CraterSpec = field(default_factory=CraterSpec)
    rocks: RockSpec = field(default_factory=RockSpec)
    mars: MarsSpec = field(default_factory=MarsSpec)
    dem: DemSpec = field(default_factory=DemSpec)
    landmarks: LandmarkSpec = field(default_factory=LandmarkSpec)
    radio: RadioSpec = field(default_factory=RadioSpec)
    rover: RoverParams = field(default_factory=RoverParams)
    settle_wait_s: float = 0.0
    blocked_after_s: float | None = None
    settle_hz: float | None = None
    settle_from_drop: bool = False
    settle_abandon: Literal["rest", "misplaced"] = "rest"
    settle_lowered_m: float | None = None
    plan_cell_m: float = 4.0

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ConfigError(f"world.id: expected a non-empty string, got {self.id!r}")
        if self.kind not in ("lunar", "mars", "dem", "flat"):
            raise ConfigError(
                f"world.kind: expected 'lunar', 'mars', 'dem' or 'flat', got {self.kind!r}"
            )
        if self.kind == "dem":
            if not self.dem.path:
                raise ConfigError("world.dem.path: a 'dem' world needs a file")
        else:
            if self.size_m is None or len(self.size_m) != 2:
                raise ConfigError(f"world.size_m: expected (width, height), got {self.size_m!r}")
            _positive("world", width=self.size_m[0], height=self.size_m[1])
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"world.seed: must be an int >= 0, got {self.seed!r}")
        _positive(
            "world",
            truth_resolution_m=self.truth_resolution_m,
            collision_resolution_m=self.collision_resolution_m,
            gravity_m_s2=self.gravity_m_s2,
            friction=self.friction,
            physics_hz=self.physics_hz,
            plan_cell_m=self.plan_cell_m,
        )
        _non_negative("world", wall_height_m=self.wall_height_m, settle_wait_s=self.settle_wait_s)
        if self.blocked_after_s is not None:
            _positive("world", blocked_after_s=self.blocked_after_s)
        if self.settle_hz is not None:
            _positive("world", settle_hz=self.settle_hz)
        if self.settle_lowered_m is not None:
            _non_negative("world", settle_lowered_m=self.settle_lowered_m)
        if self.settle_abandon not in ("rest", "misplaced"):
            raise ConfigError(
                f"world.settle_abandon: expected 'rest' or 'misplaced', got {self.settle_abandon!r}"
            )
        if not isinstance(self.settle_from_drop, bool):
            raise ConfigError(
                f"world.settle_from_drop: expected true or false, got {self.settle_from_drop!r}"
            )
        lo, hi = self.z_range_m
        if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and lo <= hi):
            raise ConfigError(
                f"world.z_range_m: expected (low, high) with low <= high, got {self.z_range_m!r}"
            )
        if not isinstance(self.solver_iterations, int) or self.solver_iterations < 1:
            raise ConfigError(
                f"world.solver_iterations: must be an int >= 1, got {self.solver_iterations!r}"
            )

    @property
    def has_rocks(self) -> bool:
        """Whether the world places rocks (lunar worlds with rocks enabled)."""
        return self.kind == "lunar" and self.rocks.enabled

    @property
    def has_craters(self) -> bool:
        """Whether the world places craters (lunar worlds with craters enabled)."""
        return self.kind == "lunar" and self.craters.enabled


def _check_world(name: str, spec) -> None:
    if not isinstance(spec, WorldSpec):
        raise ConfigError(f"world {name!r}: expected a WorldSpec, got {type(spec).__name__}")
    if spec.id != name:
        raise ConfigError(f"world {name!r}: the spec's id is {spec.id!r}")


#: The registered worlds: versioned ids -> :class:`WorldSpec`. The built-in ones register
#: below; a package adds its own with :func:`register_world` or through the entry-point
#: group ``locmap.worlds`` (``id = "package.module:SPEC"``, loaded on first use).
WORLDS: Registry[WorldSpec] = Registry(
    "world",
    entry_point_group="locmap.worlds",
    versioned=True,
    check=_check_world,
    preload=("locmap.sim.worlds",),
)


def register_world(spec: WorldSpec, *, overwrite: bool = False, **metadata) -> None:
    """Add ``spec`` to the registry under ``spec.id``.

    Parameters
    ----------
    spec : WorldSpec
    overwrite : bool
        Replace a registered world of the same id quietly; otherwise replacing one warns
        (:class:`~locmap.registry.RegistryWarning`).
    **metadata
        Free-form facts about the world (``summary``, ...).

    Raises
    ------
    ConfigError
        Not a WorldSpec, or an id that is not versioned (``name-vN``).
    """
    if not isinstance(spec, WorldSpec):
        raise ConfigError(f"register_world: expected a WorldSpec, got {type(spec).__name__}")
    WORLDS.register(spec.id, spec, overwrite=overwrite, **metadata)


def available_worlds() -> list[str]:
    """Registered world ids whose plug-in loads, sorted (a broken one warns)."""
    return WORLDS.loadable()


def load_world_spec(path: str | os.PathLike) -> WorldSpec:
    """Read a world from a TOML file (the fields of :class:`WorldSpec`).

    A file may set ``base = "<registered id>"`` to start from that world and override only
    some fields; a relative ``dem.path`` is taken relative to the file.
    """
    from locmap.config import from_dict, read_toml, to_dict

    source = os.fspath(path)
    data = read_toml(source, kind="world file")
    base_id = data.pop("base", None)
    if base_id is not None:
        if not isinstance(base_id, str):
            raise ConfigError(f"{source}: base: expected a world id string")
        base = to_dict(world_spec(base_id))
        merged = _merge(base, data)
        data = merged
    dem = data.get("dem")
    if isinstance(dem, dict) and isinstance(dem.get("path"), str) and dem["path"]:
        p = Path(dem["path"])
        if not p.is_absolute():
            dem["path"] = str(Path(source).parent / p)
    return from_dict(WorldSpec, data, source=source)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def world_spec(world: str | os.PathLike | WorldSpec) -> WorldSpec:
    """The spec of a registered id, of a TOML file path, or ``world`` itself.

    Raises
    ------
    UnknownNameError
        Not a registered id (the message lists close matches and the registered ids).
    ConfigError
        A TOML file that does not describe a valid world.
    """
    if isinstance(world, WorldSpec):
        return world
    name = os.fspath(world)
    if name in WORLDS:
        return WORLDS.get(name)
    if name.endswith(".toml"):
        return load_world_spec(name)
    close = difflib.get_close_matches(name, WORLDS.names(), n=3)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    raise UnknownNameError(
        f"unknown world {name!r}{hint}; registered: {', '.join(available_worlds())}"
        " (or give a .toml world file)"
    )


def world_summary(spec: WorldSpec) -> dict:
    """A short JSON-friendly description of a world, for ``locmap worlds``."""
    feats = []
    if spec.kind in ("lunar", "mars"):
        lo, hi = spec.z_range_m
        feats.append(f"fractal base {lo:g}..{hi:g} m")
    if spec.kind == "mars":
        feats.append(f"delta with {spec.mars.terraces} terraces, {spec.mars.ridges} ridges")
    if spec.has_craters:
        c = spec.craters
        feats.append(
            f"craters D {c.min_diameter_m:g}-{c.max_diameter_m:g} m "
            f"(d/D {c.depth_ratio_min:g}-{c.depth_ratio_max:g})"
        )
    if spec.has_rocks:
        r = spec.rocks
        feats.append(f"rocks d {r.min_diameter_m:g}-{r.max_diameter_m:g} m")
        feats.append(f"landmarks: rocks d >= {spec.landmarks.min_rock_diameter_m:g} m")
    else:
        feats.append("landmarks: beacons")
    if spec.kind == "dem":
        feats.append(f"DEM {spec.dem.path}")
    if spec.kind == "flat":
        feats.append("flat ground")
    feats.append(f"{spec.radio.anchors} radio anchors")
    if spec.walls:
        feats.append("walls")
    return {
        "id": spec.id,
        "kind": spec.kind,
        "size_m": list(spec.size_m) if spec.size_m is not None else None,
        "seed": spec.seed,
        "truth_resolution_m": spec.truth_resolution_m,
        "collision_resolution_m": spec.collision_resolution_m,
        "gravity_m_s2": spec.gravity_m_s2,
        "friction": spec.friction,
        "features": feats,
        "description": spec.description,
    }


def spec_replace(spec: WorldSpec, **overrides) -> WorldSpec:
    """``spec`` with (dotted) fields overridden and validated.

    Example: ``spec_replace(spec, id="x", **{"craters.enabled": False})``.
    """
    from locmap.config import replace

    return replace(spec, **overrides)
