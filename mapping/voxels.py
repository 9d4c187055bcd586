"""The voxel store of the octree backend: per-voxel scan hit / miss counts, within a budget.

Stage 1 of :mod:`mapping.octree` (OctoMap's ``insertPointCloud``): each scan marks the
voxels that hold a point as hit and the voxels its rays cross as missed, each voxel once
per scan. :class:`VoxelStore` keeps the counts as a sorted array of voxel keys with two
counters, compacted in bulk, and spills submaps to disk when its memory budget would be
exceeded.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import weakref

import numpy as np

from locmap.errors import InputError

__all__ = ["VoxelStore"]

#: Bytes one buffered scan entry takes (an int64 key and a hit flag).
_BUFFER_ENTRY_BYTES = 9
#: Bytes one stored voxel takes (int64 key, int32 hits, int32 misses).
_VOXEL_BYTES = 16


class VoxelStore:
    """Scan hit / miss counts per voxel of a fixed voxel grid, within a memory budget.

    Voxel ``(ix, iy, iz)`` spans ``origin + (i, i + 1) * voxel_size`` per axis; its key is
    ``(ix * ny + iy) * nz + iz``, so sorted keys group the voxels by column.

    Parameters
    ----------
    origin : (3,) float
        Lower corner of voxel (0, 0, 0).
    shape : (int, int, int)
        (nx, ny, nz) voxels.
    voxel_size : float
    buffer_limit : int
        Buffered scan entries that trigger a compaction.
    max_bytes : int or None
        Budget of the in-memory arrays (sorted voxels plus buffered scans). When a scan
        could make them exceed it, the buffers are compacted; when the compacted voxels
        take more than half of it, they are spilled to disk as submaps (square tiles of
        ``spill_tile`` voxel columns) and the memory is freed. Counts are sums, so a
        voxel's spilled parts add up to exactly what one in-memory store would hold.
        What the budget cannot cover: one scan larger than it (see
        ``largest_scan_bytes``), and the transients of a compaction (a few times the
        buffered entries). None = no budget (everything stays in memory).
    spill_tile : int or None
        Edge of a spill submap in voxels; default from ``max_bytes`` (a submap of 16
        voxels per column then takes about a quarter of the budget).
    spill_dir : str or None
        Where spill files go (a fresh temporary folder inside it, removed with the store);
        default the system's temporary folder.

    Attributes
    ----------
    peak_bytes : int
        Largest size the in-memory arrays reached (compaction transients aside).
    largest_scan_bytes : int
        Budget the largest scan needed on its own (16 bytes per distinct voxel).
    spills, spilled_bytes : int
        Spill events and bytes written.
    """

    def __init__(
        self,
        origin,
        shape,
        voxel_size: float,
        *,
        buffer_limit: int = 8_000_000,
        max_bytes: int | None = None,
        spill_tile: int | None = None,
        spill_dir: str | None = None,
    ):
        self.origin = np.asarray(origin, dtype=np.float64)
        self.shape = tuple(int(s) for s in shape)
        self.voxel_size = float(voxel_size)
        nx, ny, nz = self.shape
        if nx * ny * nz >= 2**62:
            raise InputError(
                f"voxel grid {self.shape} at {voxel_size} m is too large for 64-bit keys; "
                "narrow z_range or the bounds, or use larger voxels"
            )
        self.keys = np.zeros(0, np.int64)
        self.hits = np.zeros(0, np.int32)
        self.misses = np.zeros(0, np.int32)
        self._buf_keys: list[np.ndarray] = []
        self._buf_hit: list[np.ndarray] = []
        self._buffered = 0
        self.buffer_limit = int(buffer_limit)
        self.scans = 0
        if max_bytes is not None and not max_bytes > 0:
            raise InputError(f"max_bytes: must be > 0 or None, got {max_bytes!r}")
        self.max_bytes = None if max_bytes is None else int(max_bytes)
        if spill_tile is None:
            cols = (self.max_bytes or 2**40) / (4 * 16 * _VOXEL_BYTES)
            spill_tile = max(8, int(math.sqrt(cols)))
        self.spill_tile = int(spill_tile)
        self._spill_parent = spill_dir
        self._spill_dir: str | None = None
        self._spill_parts: list[tuple[str, np.ndarray, np.ndarray]] = []
        self.peak_bytes = 0
        self.largest_scan_bytes = 0
        self.spills = 0
        self.spilled_bytes = 0

    def voxel_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keys of the voxels holding ``points (N, 3)`` and the inside mask."""
        with np.errstate(invalid="ignore", over="ignore"):
            f = (points - self.origin) * (1.0 / self.voxel_size)
            inside = np.all((f >= 0) & (f < np.asarray(self.shape)), axis=1)
        i = f[inside].astype(np.int64)
        _, ny, nz = self.shape
        return (i[:, 0] * ny + i[:, 1]) * nz + i[:, 2], inside

    @property
    def buffered_bytes(self) -> int:
        """Bytes of the buffered scan entries not yet compacted."""
        return _BUFFER_ENTRY_BYTES * self._buffered

    @property
    def nbytes(self) -> int:
        """Bytes of the in-memory sorted voxel arrays (buffers and spilled parts aside)."""
        return int(self.keys.nbytes + self.hits.nbytes + self.misses.nbytes)

    @property
    def spilled(self) -> bool:
        """Whether voxels were spilled to disk (read them back with :meth:`submaps`)."""
        return bool(self._spill_parts)

    def _track(self) -> None:
        self.peak_bytes = max(self.peak_bytes, self.nbytes + self.buffered_bytes)

    def add_scan(self, hit_keys: np.ndarray, miss_keys: np.ndarray | None = None) -> None:
        """Count one scan: each voxel once, a hit taking precedence over a miss."""
        hit = np.unique(hit_keys)
        parts_k, parts_h = [hit], [np.ones(len(hit), bool)]
        if miss_keys is not None and len(miss_keys):
            miss = np.setdiff1d(np.unique(miss_keys), hit, assume_unique=True)
            parts_k.append(miss)
            parts_h.append(np.zeros(len(miss), bool))
        # Budget check before the scan lands, counting buffered entries at what they can
        # take once compacted (a new voxel: 16 bytes), so that neither the buffers nor the
        # compacted store can outgrow the budget: fold the buffers in, and if the voxels
        # then take more than half of it, move them to disk.
        incoming = _VOXEL_BYTES * sum(len(k) for k in parts_k)
        if (
            self.max_bytes is not None
            and self.nbytes + _VOXEL_BYTES * self._buffered + incoming > self.max_bytes
        ):
            self.compact()
            if self.nbytes + incoming > self.max_bytes // 2:
                self.spill()
        self.largest_scan_bytes = max(self.largest_scan_bytes, incoming)
        for k, h in zip(parts_k, parts_h):
            self._buf_keys.append(k)
            self._buf_hit.append(h)
            self._buffered += len(k)
        self.scans += 1
        self._track()
        if self._buffered > self.buffer_limit:
            self.compact()

    @staticmethod
    def _merge(keys, is_hit=None, hits=None, misses=None):
        """Unique sorted keys with their summed hit / miss counts."""
        uniq, inv = np.unique(keys, return_inverse=True)
        if is_hit is not None:
            hits = np.bincount(inv, weights=is_hit, minlength=len(uniq)).astype(np.int32)
            misses = np.bincount(inv, weights=~is_hit, minlength=len(uniq)).astype(np.int32)
        else:
            hits = np.bincount(inv, weights=hits, minlength=len(uniq)).astype(np.int32)
            misses = np.bincount(inv, weights=misses, minlength=len(uniq)).astype(np.int32)
        return uniq, hits, misses

    def compact(self) -> None:
        """Fold the buffered scans into the sorted key arrays."""
        if not self._buf_keys:
            return
        keys = np.concatenate(self._buf_keys)
        is_hit = np.concatenate(self._buf_hit)
        self._buf_keys, self._buf_hit, self._buffered = [], [], 0
        uniq, hits, misses = self._merge(keys, is_hit=is_hit)
        del keys, is_hit
        if len(self.keys):
            # two sorted unique runs: a stable sort (timsort on int64) merges them in
            # linear time; a key present in both appears twice, side by side
            keys = np.concatenate([self.keys, uniq])
            order = np.argsort(keys, kind="stable")
            keys = keys[order]
            hits = np.concatenate([self.hits, hits])[order]
            misses = np.concatenate([self.misses, misses])[order]
            start = np.ones(len(keys), bool)
            start[1:] = keys[1:] != keys[:-1]
            group = np.cumsum(start) - 1
            uniq = keys[start]
            hits = np.bincount(group, weights=hits, minlength=len(uniq)).astype(np.int32)
            misses = np.bincount(group, weights=misses, minlength=len(uniq)).astype(np.int32)
        self.keys, self.hits, self.misses = uniq, hits, misses
        self._track()

    # ------------------------------------------------------------------ spilling

    def tile_of(self, keys: np.ndarray) -> np.ndarray:
        """Spill submap id of each key (square tiles of ``spill_tile`` columns)."""
        ix, iy, _ = self.decode(keys)
        nty = -(-self.shape[1] // self.spill_tile)
        return (ix // self.spill_tile) * nty + iy // self.spill_tile

    def spill(self) -> None:
        """Write the in-memory voxels (buffers folded in) to disk by submap and free them."""
        self.compact()
        if not len(self.keys):
            return
        if self._spill_dir is None:
            self._spill_dir = tempfile.mkdtemp(prefix="locmap-voxels-", dir=self._spill_parent)
            weakref.finalize(self, shutil.rmtree, self._spill_dir, True)
        tile = self.tile_of(self.keys)
        order = np.argsort(tile, kind="stable")  # keys stay sorted within a submap
        tile = tile[order]
        starts = np.flatnonzero(np.r_[True, tile[1:] != tile[:-1]])
        ids = tile[starts]
        bounds = np.r_[starts, len(tile)]
        stem = os.path.join(self._spill_dir, f"spill{self.spills:05d}")
        data = np.empty(len(order), dtype=[("k", "<i8"), ("h", "<i4"), ("m", "<i4")])
        data["k"], data["h"], data["m"] = self.keys[order], self.hits[order], self.misses[order]
        np.save(stem + ".npy", data, allow_pickle=False)
        self._spill_parts.append((stem + ".npy", ids, bounds))
        self.spills += 1
        self.spilled_bytes += int(data.nbytes)
        del data, order, tile
        self.keys = np.zeros(0, np.int64)
        self.hits = np.zeros(0, np.int32)
        self.misses = np.zeros(0, np.int32)

    def submaps(self):
        """Yield ``(keys, hits, misses)`` per spill submap, each merged over every spill.

        Spills what is still in memory first, so that every voxel comes out of exactly one
        submap; at most one submap is held in memory at a time (besides the spill index).
        """
        self.spill()
        ids = np.unique(np.concatenate([p[1] for p in self._spill_parts] or [np.zeros(0, int)]))
        files = [np.load(p[0], mmap_mode="r", allow_pickle=False) for p in self._spill_parts]
        for t in ids:
            parts = []
            for (_, pid, bounds), arr in zip(self._spill_parts, files):
                j = np.searchsorted(pid, t)
                if j < len(pid) and pid[j] == t:
                    parts.append(np.array(arr[bounds[j] : bounds[j + 1]]))
            part = np.concatenate(parts)
            if len(parts) == 1:
                yield (
                    np.ascontiguousarray(part["k"]),
                    part["h"].astype(np.int32),
                    part["m"].astype(np.int32),
                )
            else:
                yield self._merge(part["k"], hits=part["h"], misses=part["m"])

    def decode(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ix, iy, iz) of keys."""
        _, ny, nz = self.shape
        col, iz = np.divmod(keys, nz)
        ix, iy = np.divmod(col, ny)
        return ix, iy, iz

    def __len__(self) -> int:
        """Distinct voxels (in memory; with spills, over every submap)."""
        self.compact()
        if not self._spill_parts:
            return len(self.keys)
        return sum(len(k) for k, _, _ in self.submaps())
