"""locmap mapping stack: depth frames and estimated poses to height maps (Open3D).

Registered backends (:data:`MAP_BACKENDS`, :mod:`mapping.backends`) behind one builder
(:class:`HeightMapBuilder`, :mod:`mapping.builder`): ``grid`` (:mod:`mapping.grid`) scatters
point heights into cells and carries each frame's pose uncertainty into a variance layer;
``octree`` (:mod:`mapping.octree`, voxels in :mod:`mapping.voxels`) is the thesis's OctoMap
pipeline (Open3D octrees per submap, Algorithm 2). :func:`build_height_map`
(:mod:`mapping.build`) runs a SensorLog and a trajectory through it, with the frames' poses
from :mod:`mapping.poses` (planar ones lifted, their heights registered to the terrain mapped
so far by :mod:`mapping.terrain`); :mod:`mapping.fill` fills holes (Algorithm 4);
:mod:`mapping.metrics` scores a map against the truth.

The public names are re-exported lazily (PEP 562), so ``import mapping`` (and the CLI
provider :mod:`mapping.cli`) stays cheap: no numpy-heavy module and no Open3D is imported
until a name is used. Open3D itself is only ever imported through :mod:`mapping._open3d`.
"""

from __future__ import annotations

from locmap._lazy import lazy_exports

# public name -> submodule, loaded on first access (so that the CLI provider stays cheap)
__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "HeightMapBuilder": "builder",
        "MapBuild": "build",
        "MapConfig": "build",
        "auto_bounds": "poses",
        "build_height_map": "build",
        "build_map": "build",
        "frame_poses": "poses",
        "lift_trajectory": "poses",
        "MAP_BACKENDS": "backends",
        "FramePoints": "cloud",
        "camera_to_world": "cloud",
        "depth_to_camera_points": "cloud",
        "depth_to_world": "cloud",
        "filter_points": "cloud",
        "frame_points": "cloud",
        "read_ply": "cloud",
        "write_ply": "cloud",
        "fill_height_map": "fill",
        "fill_holes": "fill",
        "fill_holes_reference": "fill",
        "GridAccumulator": "grid",
        "R200_DEPTH_SIGMA": "grid",
        "MapError": "metrics",
        "map_error": "metrics",
        "OctreeAccumulator": "octree",
        "VoxelStore": "voxels",
        "algorithm2": "octree",
        "TerrainHeight": "terrain",
        "apply_height_corrections": "terrain",
        "AnalyticTerrain": "synthetic",
        "attach_frames": "synthetic",
        "render_depth": "synthetic",
    },
)
