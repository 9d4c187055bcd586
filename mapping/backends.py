"""The map backends: one registry of the accumulators that a height-map builder drives.

The builder is :class:`~mapping.builder.HeightMapBuilder`.

An entry is a factory ``make(bounds, resolution, **options) -> accumulator``; ``options``
are the builder's backend options (``z_range``, ``min_variance``, ``voxel_size``,
``free_band``, ``free_ray_step``, ``memory_budget_mb``, ``surface``, ``engine``,
``prune_levels``), of which each factory takes what its accumulator needs. Every
accumulator has ``rows``, ``cols``, ``points_in``, ``points_out`` and ``points_invalid``
(and, optionally, ``last_stats``); its metadata says how the builder talks to it:

``summary`` : str
    One line on what the backend is.
``point_variances`` : bool
    True: the accumulator takes per-point height variances, ``add(points, var_sensor,
    sigma_pose)`` and ``layers(height)`` (as the grid); False: the sensor's position,
    ``add(points, origin)`` and ``layers()`` (as the octree).

A new backend is one :meth:`~locmap.registry.Registry.register` call on
:data:`MAP_BACKENDS`; :class:`~mapping.build.MapConfig` and the builder accept every
registered name.
"""

from __future__ import annotations

from locmap.registry import Registry

__all__ = ["MAP_BACKENDS", "backend_names"]

#: Map backend name -> accumulator factory, with ``summary`` and ``point_variances``.
MAP_BACKENDS: Registry = Registry("map backend")


def backend_names() -> tuple[str, ...]:
    """The registered backend names, sorted (``('grid', 'octree')`` built in)."""
    return tuple(MAP_BACKENDS.names())


def _grid(bounds, resolution: float, **options):
    from mapping.grid import GridAccumulator

    return GridAccumulator(
        bounds, resolution, z_range=options["z_range"], min_variance=options["min_variance"]
    )


def _octree(bounds, resolution: float, **options):
    from mapping.octree import OctreeAccumulator

    return OctreeAccumulator(
        bounds,
        resolution,
        voxel_size=options["voxel_size"],
        z_range=options["z_range"],
        free_band=options["free_band"],
        free_ray_step=options["free_ray_step"],
        memory_budget_mb=options["memory_budget_mb"],
        surface=options["surface"],
        engine=options["engine"],
        prune_levels=options["prune_levels"],
    )


MAP_BACKENDS.register(
    "grid",
    _grid,
    summary="point heights scattered into cells, with a variance layer from the pose covariance",
    point_variances=True,
)
MAP_BACKENDS.register(
    "octree",
    _octree,
    summary="the thesis's OctoMap pipeline: voxel occupancy, Open3D octrees, Algorithm 2",
    point_variances=False,
)
