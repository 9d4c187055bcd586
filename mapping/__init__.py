"""locmap mapping stack: depth frames and estimated poses to height maps (Open3D).

Two backends behind one builder (:class:`HeightMapBuilder`): ``grid`` scatters point
heights into cells and carries each frame's pose uncertainty into a variance layer;
``octree`` is the thesis's OctoMap pipeline (Open3D octrees per submap, Algorithm 2).
:func:`build_height_map` runs a SensorLog and a trajectory through it; :mod:`mapping.fill`
fills holes (Algorithm 4); :mod:`mapping.metrics` scores a map against the truth.

The public names are re-exported lazily (PEP 562), so ``import mapping`` (and the CLI
provider :mod:`mapping.cli`) stays cheap: no numpy-heavy module and no Open3D is imported
until a name is used. Open3D itself is only ever imported through :mod:`mapping._open3d`.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "HeightMapBuilder": "mapping.build",
    "MapBuild": "mapping.build",
    "MapConfig": "mapping.build",
    "auto_bounds": "mapping.build",
    "build_height_map": "mapping.build",
    "build_map": "mapping.build",
    "frame_poses": "mapping.build",
    "lift_trajectory": "mapping.build",
    "FramePoints": "mapping.cloud",
    "camera_to_world": "mapping.cloud",
    "depth_to_camera_points": "mapping.cloud",
    "depth_to_world": "mapping.cloud",
    "filter_points": "mapping.cloud",
    "frame_points": "mapping.cloud",
    "read_ply": "mapping.cloud",
    "write_ply": "mapping.cloud",
    "fill_height_map": "mapping.fill",
    "fill_holes": "mapping.fill",
    "fill_holes_reference": "mapping.fill",
    "GridAccumulator": "mapping.grid",
    "R200_DEPTH_SIGMA": "mapping.grid",
    "MapError": "mapping.metrics",
    "map_error": "mapping.metrics",
    "OctreeAccumulator": "mapping.octree",
    "VoxelStore": "mapping.octree",
    "algorithm2": "mapping.octree",
    "AnalyticTerrain": "mapping.synthetic",
    "attach_frames": "mapping.synthetic",
    "render_depth": "mapping.synthetic",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mapping' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return list(__all__)
