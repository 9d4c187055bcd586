"""locmap mapping stack: depth frames and estimated poses to height maps (Open3D).

Open3D is imported lazily through :mod:`mapping._open3d`, so ``import mapping`` stays cheap.
"""

__all__: list[str] = []
