"""The octree backend: the thesis's OctoMap pipeline, with Open3D octrees per submap.

The thesis merged point clouds into an OctoMap at 3 cm voxels and turned the octree into a
height map with its Algorithm 2. This module does the same in three stages:

1. **Integration, as OctoMap's ``insertPointCloud``.** Each scan (a frame's points and the
   camera centre) marks the voxels that hold a point as hit and the voxels its rays cross
   before the hit as missed; within one scan a voxel is counted once and a hit takes
   precedence over a miss. Per voxel the store (:class:`~mapping.voxels.VoxelStore`) keeps
   the number of scans that hit and that missed it (a sorted array of voxel keys with two
   counters, compacted in bulk), and a
   voxel is occupied when its log-odds ``hits * logit(p_hit) + misses * logit(p_miss)``
   exceed ``logit(threshold)`` (OctoMap's defaults 0.7, 0.4, 0.5; OctoMap's clamping, which
   makes the result depend on the order of the scans, is left out). To keep the cost of the
   rays bounded only the last ``free_band`` metres of every ``free_ray_step``-th ray are
   traced; the height map only needs the free space just above the surface.
2. **Submaps.** The voxels are split into square tiles so that the Open3D octree of one tile
   stays under a memory budget (Open3D spends about ``BYTES_PER_LEAF`` bytes per leaf with
   its inner nodes); the thesis split its 145.5 m x 126 m world into 20 submaps for the same
   reason. Each tile's octree is built from its voxel centres (one point per leaf, the colour
   carrying the occupancy) in a cube aligned to the voxel grid.
3. **Algorithm 2 over the leaves.** A DFS traversal collects the leaves; as OctoMap prunes,
   eight free siblings (recursively, up to ``prune_levels`` levels) count as one merged free
   node. Occupied nodes give an upper bound (their top face), free nodes a lower bound (their
   bottom face), and the cell takes the lower of the two: a spurious occupied voxel that
   floats above observed free space does not raise the cell. A voxel column belongs to the
   cell holding its centre (to every cell whose centre it covers when voxels are larger than
   cells); a merged node bounds each of its columns with its own faces, which are those of
   its lowest / highest children, so merging never changes the map.

``engine="numpy"`` runs Algorithm 2 on the voxel store directly (same result, no Open3D, much
faster); it is what the tests check the Open3D traversal against.
"""

from __future__ import annotations

import math

import numpy as np

from locmap.errors import InputError
from mapping.grid import check_bounds, grid_shape
from mapping.voxels import VoxelStore

__all__ = ["BYTES_PER_LEAF", "OctreeAccumulator", "algorithm2"]

#: Measured RSS growth of an Open3D 0.20 octree per leaf (inner nodes and the point indices
#: they keep included): 300k leaves at depth 9 took 238 MB.
BYTES_PER_LEAF = 800

_ENGINES = ("open3d", "numpy")
_SURFACES = ("top", "center")


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def algorithm2(
    ix: np.ndarray,
    iy: np.ndarray,
    iz: np.ndarray,
    n: np.ndarray | int,
    occupied: np.ndarray,
    *,
    voxel_size: float,
    origin,
    map_origin_xy,
    resolution: float,
    shape: tuple[int, int],
    crop: bool = False,
) -> dict[str, np.ndarray]:
    """The thesis's Algorithm 2: octree nodes to per-cell height bounds.

    Parameters
    ----------
    ix, iy, iz : (L,) int64
        Lower corner of each node in voxel units.
    n : (L,) int64 or int
        Edge of each node in voxels (1 for a leaf at full depth, 2^k for a merged node).
    occupied : (L,) bool
    voxel_size : float
    origin : (3,) float
        World position of voxel (0, 0, 0)'s lower corner.
    map_origin_xy : (float, float)
    resolution : float
        Cell size of the height map.
    shape : (rows, cols)
    crop : bool
        Return the layers over the smallest window of cells the nodes touch (``window``:
        ``(r0, r1, c0, c1)``) instead of the whole map: a submap's read-out then costs
        what its area does, not the map's. The cells are the same either way.

    Returns
    -------
    dict
        ``upper`` (highest occupied top face), ``lower`` (lowest free bottom face), ``height``
        (the lower of the two where a cell has an occupied node, else NaN), ``occ_bottom``
        (lowest occupied bottom face) and ``n_occupied`` (occupied columns per cell), each
        (rows, cols) float64 / int64 (the window's shape when cropped), and ``window``.
    """
    rows, cols = shape
    n = np.broadcast_to(np.asarray(n, dtype=np.int64), ix.shape)
    v = float(voxel_size)
    ox, oy, oz = (float(o) for o in origin)
    mx, my = (float(o) for o in map_origin_xy)
    bottom = oz + iz * v
    top = oz + (iz + n) * v
    if np.any(n > 1):
        # a merged node stands for its n x n columns of voxels: its bottom (top) face is the
        # bottom (top) of its lowest (highest) children, so expanding it gives every column
        # exactly the bound its children would have given (merging never changes the map)
        per = n * n
        node = np.repeat(np.arange(len(ix)), per)
        k = np.arange(int(per.sum())) - np.repeat(np.cumsum(per) - per, per)
        ix = ix[node] + k // n[node]
        iy = iy[node] + k % n[node]
        bottom, top, occupied, n = bottom[node], top[node], occupied[node], n[node]

    def cell_span(i, origin_axis, map_origin, count):
        lo = origin_axis + i * v
        hi = origin_axis + (i + 1) * v
        # the cells whose centre the voxel column covers (several when voxels are larger
        # than cells); a voxel between two centres belongs to the cell holding its own centre
        first = np.ceil((lo - map_origin) / resolution - 0.5).astype(np.int64)
        stop = np.ceil((hi - map_origin) / resolution - 0.5).astype(np.int64)
        small = stop <= first
        first = np.where(small, np.floor((0.5 * (lo + hi) - map_origin) / resolution), first)
        first = first.astype(np.int64)
        stop = np.where(small, first + 1, stop)
        return np.clip(first, 0, count), np.clip(stop, 0, count)

    c0, c1 = cell_span(ix, ox, mx, cols)
    r0, r1 = cell_span(iy, oy, my, rows)
    window = (0, rows, 0, cols)
    if crop:
        # the same integer cells, shifted into the window they span (no new rounding)
        if len(ix):
            window = (int(r0.min()), int(r1.max()), int(c0.min()), int(c1.max()))
        else:
            window = (0, 0, 0, 0)
        r0, r1, c0, c1 = r0 - window[0], r1 - window[0], c0 - window[2], c1 - window[2]
        rows, cols = max(window[1] - window[0], 0), max(window[3] - window[2], 0)
        shape = (rows, cols)
    nc, nr = c1 - c0, r1 - r0
    per = nc * nr
    if np.all(per == 1):
        flat = r0 * cols + c0
        occ, b, t = occupied, bottom, top
    else:
        node = np.repeat(np.arange(len(ix)), per)
        # offsets of each column's cells in row-major order within its footprint
        k = np.arange(int(per.sum())) - np.repeat(np.cumsum(per) - per, per)
        cr = r0[node] + k // np.maximum(nc[node], 1)
        cc = c0[node] + k % np.maximum(nc[node], 1)
        flat = cr * cols + cc
        occ, b, t = occupied[node], bottom[node], top[node]

    upper = np.full(rows * cols, -np.inf)
    lower = np.full(rows * cols, np.inf)
    occ_bottom = np.full(rows * cols, np.inf)
    np.maximum.at(upper, flat[occ], t[occ])
    np.minimum.at(occ_bottom, flat[occ], b[occ])
    np.minimum.at(lower, flat[~occ], b[~occ])
    n_occ = np.bincount(flat[occ], minlength=rows * cols)
    has = np.isfinite(upper)
    height = np.where(has, np.minimum(upper, lower), np.nan)
    return {
        "upper": upper.reshape(shape),
        "lower": lower.reshape(shape),
        "height": height.reshape(shape),
        "occ_bottom": occ_bottom.reshape(shape),
        "n_occupied": n_occ.astype(np.int64).reshape(shape),
        "window": window,
    }


class OctreeAccumulator:
    """OctoMap-style voxel occupancy over the map's area, turned into a height map by tiles.

    Parameters
    ----------
    bounds : (x_min, x_max, y_min, y_max)
    resolution : float
        Cell size of the height map.
    voxel_size : float
        Octree leaf size (the thesis: 0.03 m).
    z_range : (float, float)
        Heights the voxel grid covers; points outside are out of bounds.
    free_band : float or None
        Length (metres) of each ray's end, before the hit, that is traced as free space;
        None traces the whole ray (OctoMap; slow).
    free_ray_step : int
        Trace every ``free_ray_step``-th ray.
    prob_hit, prob_miss, threshold : float
        OctoMap's sensor model and occupancy threshold.
    memory_budget_mb : float
        Memory budget of the backend: the voxel store keeps its in-memory arrays within it
        (spilling submaps to disk when they would not fit, see :class:`VoxelStore`), and
        the read-out builds Open3D octrees over tiles whose estimated size fits it, one
        submap at a time.
    surface : {"top", "center"}
        ``"top"``: Algorithm 2 as written (an occupied voxel's top face; biased up by half a
        voxel on average). ``"center"``: the same bounds moved down by half a voxel.
    engine : {"open3d", "numpy"}
        Where Algorithm 2 runs: over Open3D octree leaves per tile, or on the voxel store.
    prune_levels : int
        How many levels of free siblings the traversal merges (0 = none).
    spill_dir : str or None
        Where spilled submaps go (a temporary folder inside it); default the system's.
    """

    def __init__(
        self,
        bounds,
        resolution: float,
        *,
        voxel_size: float = 0.03,
        z_range: tuple[float, float] = (-50.0, 50.0),
        free_band: float | None = 0.3,
        free_ray_step: int = 4,
        prob_hit: float = 0.7,
        prob_miss: float = 0.4,
        threshold: float = 0.5,
        memory_budget_mb: float = 1024.0,
        surface: str = "top",
        engine: str = "open3d",
        prune_levels: int = 3,
        spill_dir: str | None = None,
    ) -> None:
        self.bounds = check_bounds(bounds)
        self.resolution = float(resolution)
        self.rows, self.cols = grid_shape(self.bounds, self.resolution)
        v = float(voxel_size)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"voxel_size: must be finite and > 0, got {voxel_size!r}")
        if not float(z_range[0]) < float(z_range[1]):
            raise InputError(f"z_range: need min < max, got {z_range!r}")
        if engine not in _ENGINES:
            raise InputError(f"engine: expected one of {_ENGINES}, got {engine!r}")
        if surface not in _SURFACES:
            raise InputError(f"surface: expected one of {_SURFACES}, got {surface!r}")
        for name, p in (("prob_hit", prob_hit), ("prob_miss", prob_miss), ("threshold", threshold)):
            if not 0.0 < float(p) < 1.0:
                raise InputError(f"{name}: must lie in (0, 1), got {p!r}")
        if free_band is not None and not float(free_band) > 0:
            raise InputError(f"free_band: must be > 0 or None, got {free_band!r}")
        if int(free_ray_step) < 1:
            raise InputError(f"free_ray_step: must be >= 1, got {free_ray_step!r}")
        if not float(memory_budget_mb) > 0:
            raise InputError(f"memory_budget_mb: must be > 0, got {memory_budget_mb!r}")
        self.voxel_size = v
        self.z_range = (float(z_range[0]), float(z_range[1]))
        x0, _, y0, _ = self.bounds
        # "inside" means inside the map's cells (as for the grid backend); the voxel grid
        # covers them
        self._extent = (x0 + self.cols * self.resolution, y0 + self.rows * self.resolution)
        shape = (
            max(1, math.ceil((self._extent[0] - x0) / v - 1e-9)),
            max(1, math.ceil((self._extent[1] - y0) / v - 1e-9)),
            max(1, math.ceil((self.z_range[1] - self.z_range[0]) / v - 1e-9)),
        )
        self.store = VoxelStore(
            (x0, y0, self.z_range[0]),
            shape,
            v,
            max_bytes=int(float(memory_budget_mb) * 2**20),
            spill_dir=spill_dir,
        )
        self.free_band = None if free_band is None else float(free_band)
        self.free_ray_step = int(free_ray_step)
        self.l_hit, self.l_miss = _logit(prob_hit), _logit(prob_miss)
        self.l_threshold = _logit(threshold)
        self.memory_budget_mb = float(memory_budget_mb)
        self.surface = surface
        self.engine = engine
        self.prune_levels = int(prune_levels)
        self._count = np.zeros((self.rows, self.cols), np.int64)
        self.points_in = 0
        self.points_out = 0
        self.points_invalid = 0
        self.last_stats: dict = {}

    # ---------------------------------------------------------------------- integration

    def _free_samples(self, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """Sample points along the rays' ends, every half voxel, before each hit."""
        pts = points[:: self.free_ray_step]
        d = pts - origin
        length = np.linalg.norm(d, axis=1)
        ok = length > 0
        pts, d, length = pts[ok], d[ok], length[ok]
        u = d / length[:, None]
        step = 0.5 * self.voxel_size
        band = length.max(initial=0.0) if self.free_band is None else self.free_band
        k = np.arange(1, max(1, math.ceil(band / step)) + 1) * step
        s = length[:, None] - k[None, :]  # distances from the origin, (M, K)
        keep = s > 0
        samples = origin + u[:, None, :] * s[:, :, None]
        return samples[keep]

    def add(self, points, origin=None) -> tuple[int, int]:
        """Integrate one scan.

        Parameters
        ----------
        points : (N, 3) array_like
            World points of the scan.
        origin : (3,) array_like, optional
            The sensor's position; without it no free space is traced.

        Returns
        -------
        n_in, n_out : int
            Points inside and outside the bounds (non-finite points go to
            :attr:`points_invalid`).
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"points: expected shape (N, 3), got {pts.shape}")
        o = None
        if origin is not None:
            o = np.asarray(origin, dtype=np.float64)
            if o.shape != (3,) or not np.all(np.isfinite(o)):
                raise InputError(f"origin: expected a finite (3,) position, got {origin!r}")
        finite = np.isfinite(pts).all(axis=1)
        n_invalid = int(len(pts) - np.count_nonzero(finite))
        if n_invalid:
            pts = pts[finite]
        keys, inside = self.store.voxel_index(pts)
        beyond = inside & ((pts[:, 0] >= self._extent[0]) | (pts[:, 1] >= self._extent[1]))
        if np.any(beyond):  # in the last voxel column but past the last cell
            keys = keys[~beyond[inside]]
            inside &= ~beyond
        n_in = int(np.count_nonzero(inside))
        n_out = len(pts) - n_in
        self.points_in += n_in
        self.points_out += n_out
        self.points_invalid += n_invalid
        miss = None
        if o is not None and len(pts):
            miss, _ = self.store.voxel_index(self._free_samples(pts, o))
        self.store.add_scan(keys, miss)
        if n_in:
            p = pts[inside]
            c = ((p[:, 0] - self.bounds[0]) / self.resolution).astype(np.intp)
            r = ((p[:, 1] - self.bounds[2]) / self.resolution).astype(np.intp)
            np.clip(c, 0, self.cols - 1, out=c)
            np.clip(r, 0, self.rows - 1, out=r)
            np.add.at(self._count.reshape(-1), r * self.cols + c, 1)
        return n_in, n_out

    # ------------------------------------------------------------------------ read-out

    def _occupied(self) -> np.ndarray:
        s = self.store
        return s.hits * self.l_hit + s.misses * self.l_miss > self.l_threshold

    def _tiles(self, ix: np.ndarray, iy: np.ndarray) -> list[tuple[int, int, int, int]]:
        """Square tiles (ix0, ix1, iy0, iy1) whose voxel counts fit the memory budget."""
        max_leaves = max(1, int(self.memory_budget_mb * 2**20 / BYTES_PER_LEAF))
        x_lo, x_hi = int(ix.min()), int(ix.max()) + 1
        y_lo, y_hi = int(iy.min()), int(iy.max()) + 1
        side = max(x_hi - x_lo, y_hi - y_lo)
        while True:
            tx = (ix - x_lo) // side
            ty = (iy - y_lo) // side
            nty = (y_hi - y_lo + side - 1) // side
            counts = np.bincount(tx * nty + ty)
            if counts.max() <= max_leaves or side == 1:
                break
            side = max(1, side // 2)
        tiles = []
        for t in np.flatnonzero(counts):
            a, b = divmod(int(t), nty)
            tiles.append(
                (x_lo + a * side, x_lo + (a + 1) * side, y_lo + b * side, y_lo + (b + 1) * side)
            )
        return tiles

    def _leaves_open3d(self, ix, iy, iz, occ) -> tuple[np.ndarray, ...]:
        """Build one tile's Open3D octree and collect its (possibly merged) leaves.

        Returns voxel-unit lower corners, edge lengths in voxels and occupancy of the nodes.
        """
        from mapping._open3d import o3d

        v = self.voxel_size
        # one voxel of padding below: the anchor point at the cube's corner gets its own leaf
        base = np.array([ix.min(), iy.min(), iz.min()], np.int64) - 1
        span = int(max(ix.max() - base[0], iy.max() - base[1], iz.max() - base[2])) + 2
        depth = max(1, math.ceil(math.log2(span)))
        size = v * 2**depth
        corner = self.store.origin + base * v
        centres = self.store.origin + (np.column_stack([ix, iy, iz]) + 0.5) * v
        # the two cube corners fix the octree's origin and size (Open3D derives both from
        # the cloud's bounds); the far corner lies on the boundary and is not inserted
        pts = np.vstack([corner, corner + size, centres])
        colors = np.zeros_like(pts)
        colors[:2, 2] = 1.0  # anchors, for a person looking at the cloud
        colors[2:, 0] = occ
        octree = o3d.geometry.Octree(max_depth=depth)
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        pc.colors = o3d.utility.Vector3dVector(colors)
        octree.convert_from_point_cloud(pc, size_expand=0.0)
        if abs(octree.size - size) > 1e-9 * size or not np.allclose(octree.origin, corner):
            raise RuntimeError("Open3D octree did not align with the voxel grid")

        leaf_type = o3d.geometry.OctreePointColorLeafNode
        # Each leaf holds one voxel centre, and every node lists the indices of the points
        # below it: a leaf's index names its voxel (reading the index is cheaper than its
        # geometry), and a node whose subtree is complete and free is a merged free node.
        blocked = np.concatenate([[True, True], occ.astype(bool)])  # anchors, occupied
        leaf_index: list[int] = []
        merged: list = []
        prune_from = depth - self.prune_levels
        complete = {d: 8 ** (depth - d) for d in range(depth + 1)}

        def visit(node, info) -> bool:
            if type(node) is leaf_type:
                leaf_index.append(node.indices[0])
                return False
            if info.depth >= prune_from:
                idx = node.indices
                if len(idx) == complete[info.depth] and not blocked[idx].any():
                    merged.append((info.origin, info.size, len(idx)))
                    return True  # OctoMap would have pruned the children: do not descend
            return False

        octree.traverse(visit)
        del octree, pc
        leaves = np.asarray(leaf_index, dtype=np.int64)
        leaves = leaves[leaves >= 2] - 2  # drop the anchors (the far one may round inside)
        seen = len(leaves) + sum(m[2] for m in merged)
        if seen != len(ix):  # every voxel exactly once
            raise RuntimeError(f"octree traversal saw {seen} voxels, expected {len(ix)}")
        kx, ky, kz = ix[leaves], iy[leaves], iz[leaves]
        kn = np.ones(len(leaves), np.int64)
        kocc = occ[leaves].astype(bool)
        if merged:
            o = np.asarray([m[0] for m in merged])
            k = np.rint((o - corner) / v).astype(np.int64) + base
            n = np.rint(np.asarray([m[1] for m in merged]) / v).astype(np.int64)
            kx, ky, kz = (np.concatenate([a, k[:, j]]) for j, a in enumerate((kx, ky, kz)))
            kn = np.concatenate([kn, n])
            kocc = np.concatenate([kocc, np.zeros(len(merged), bool)])
        return kx, ky, kz, kn, kocc

    def _open3d_parts(self, ix, iy, iz, occ, stats):
        """Algorithm 2 inputs of one submap's voxels, through Open3D octrees per tile."""
        tiles = self._tiles(ix, iy)
        stats["tiles"] += len(tiles)
        for x0, x1, y0, y1 in tiles:
            # keys are sorted by ix first: a tile is a slice, then a mask on iy
            a, b = np.searchsorted(ix, [x0, x1])
            sel = slice(a, b)
            m = (iy[sel] >= y0) & (iy[sel] < y1)
            stats["max_voxels_per_tile"] = max(
                stats["max_voxels_per_tile"], int(np.count_nonzero(m))
            )
            yield self._leaves_open3d(ix[sel][m], iy[sel][m], iz[sel][m], occ[sel][m])

    def layers(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Run Algorithm 2; returns z (rows, cols) float32 and the layers.

        Layers: ``variance`` (the quantisation variance ``voxel^2 / 12``; pose uncertainty
        is modelled by the grid backend), ``count`` (points per cell), ``min_z`` (lowest
        occupied bottom face), ``max_z`` (highest occupied top face). Statistics of the run
        (tiles, leaves, merged nodes) are left in :attr:`last_stats`.
        """
        s = self.store
        s.compact()
        shape = (self.rows, self.cols)
        common = {
            "voxel_size": self.voxel_size,
            "origin": s.origin,
            "map_origin_xy": (self.bounds[0], self.bounds[2]),
            "resolution": self.resolution,
            "shape": shape,
        }
        upper = np.full(shape, -np.inf)
        lower = np.full(shape, np.inf)
        occ_bottom = np.full(shape, np.inf)
        stats = {
            "voxels": 0,
            "occupied_voxels": 0,
            "tiles": 0,
            "nodes": 0,
            "merged_free_nodes": 0,
            "max_voxels_per_tile": 0,
            "submaps": 0,
        }
        # Without spills the whole store is one submap; with spills each submap is read
        # back, merged over the spills and turned into bounds on its own. Algorithm 2's
        # bounds combine by max / min, so the split changes nothing in the map.
        if s.spilled:
            submaps = s.submaps()
        else:
            submaps = iter([(s.keys, s.hits, s.misses)] if len(s.keys) else [])
        for keys, hits, misses in submaps:
            stats["submaps"] += 1
            stats["voxels"] += len(keys)
            stats["max_voxels_per_submap"] = max(stats.get("max_voxels_per_submap", 0), len(keys))
            ix, iy, iz = s.decode(keys)
            occ = hits * self.l_hit + misses * self.l_miss > self.l_threshold
            stats["occupied_voxels"] += int(np.count_nonzero(occ))
            if self.engine == "numpy":
                parts = [(ix, iy, iz, np.ones_like(ix), occ)]
                stats["tiles"] += 1
            else:
                parts = self._open3d_parts(ix, iy, iz, occ, stats)
            for part in parts:
                res = algorithm2(*part, **common, crop=True)
                a, b, c, d = res["window"]
                win = (slice(a, b), slice(c, d))
                np.maximum(upper[win], res["upper"], out=upper[win])
                np.minimum(lower[win], res["lower"], out=lower[win])
                np.minimum(occ_bottom[win], res["occ_bottom"], out=occ_bottom[win])
                stats["nodes"] += len(part[0])
                stats["merged_free_nodes"] += int(np.count_nonzero(part[3] > 1))
            del parts, ix, iy, iz, occ
        known = np.isfinite(upper)
        offset = 0.5 * self.voxel_size if self.surface == "center" else 0.0
        z = np.where(known, np.minimum(upper, lower) - offset, np.nan).astype(np.float32)
        var = np.where(known, self.voxel_size**2 / 12.0, np.nan).astype(np.float32)
        count = np.minimum(self._count, np.iinfo(np.int32).max).astype(np.int32)
        stats["est_octree_mb_per_tile"] = stats["max_voxels_per_tile"] * BYTES_PER_LEAF / 2**20
        stats["store_mb"] = (s.nbytes + s.buffered_bytes) / 2**20
        stats["store_peak_mb"] = s.peak_bytes / 2**20
        stats["largest_scan_mb"] = s.largest_scan_bytes / 2**20
        stats["memory_budget_mb"] = self.memory_budget_mb
        stats["spills"] = s.spills
        stats["spilled_mb"] = s.spilled_bytes / 2**20
        self.last_stats = stats
        return z, {
            "variance": var,
            "count": count,
            "min_z": np.where(known, occ_bottom, np.nan).astype(np.float32),
            "max_z": np.where(known, upper, np.nan).astype(np.float32),
        }
