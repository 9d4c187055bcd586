"""The octree backend: OctoMap-style scan counting, Algorithm 2, Open3D submaps."""

from __future__ import annotations

import os

import numpy as np
import pytest

from locmap.geometry import se3_from_xyz_quat
from mapping.octree import OctreeAccumulator, algorithm2
from mapping.voxels import VoxelStore

V = 0.02  # voxel size of these tests


def test_scan_counting_hit_takes_precedence_and_compaction_is_exact():
    store = VoxelStore((0, 0, 0), (10, 10, 10), 0.1, buffer_limit=5)
    rng = np.random.default_rng(0)
    scans = [(rng.integers(0, 1000, 8), rng.integers(0, 1000, 12)) for _ in range(40)]
    hits = np.zeros(1000, int)
    misses = np.zeros(1000, int)
    for h, m in scans:
        store.add_scan(h, m)  # compacts whenever more than 5 keys are buffered
        hu = np.unique(h)
        hits[hu] += 1
        misses[np.setdiff1d(np.unique(m), hu)] += 1  # a hit in the same scan wins
    store.compact()
    seen = (hits + misses) > 0
    np.testing.assert_array_equal(store.keys, np.flatnonzero(seen))
    np.testing.assert_array_equal(store.hits, hits[seen])
    np.testing.assert_array_equal(store.misses, misses[seen])


def _a2(ix, iy, iz, n, occ, res=V, shape=(4, 4)):
    return algorithm2(
        np.asarray(ix),
        np.asarray(iy),
        np.asarray(iz),
        np.asarray(n),
        np.asarray(occ, bool),
        voxel_size=V,
        origin=(0.0, 0.0, 0.0),
        map_origin_xy=(0.0, 0.0),
        resolution=res,
        shape=shape,
    )


def test_algorithm2_takes_the_lower_of_the_occupied_top_and_the_free_bottom():
    # column (0, 0): ground voxel at iz 5, free above it up to iz 20, a spurious occupied
    # voxel floating at iz 50 (above observed free space): the free bottom (iz 6) wins.
    # column (1, 0): ground at iz 5, free space only from iz 9 (unobserved gap): the
    # occupied top (iz 6) is lower and wins.
    # column (2, 0): only free space: no measurement, unknown.
    ix = [0, 0, 0, 1, 1, 2]
    iy = [0] * 6
    iz = [5, 6, 50, 5, 9, 3]
    n = [1, 1, 1, 1, 1, 1]
    occ = [True, False, True, True, False, False]
    r = _a2(ix, iy, iz, n, occ, shape=(1, 3))
    assert r["upper"][0, 0] == pytest.approx(51 * V)
    assert r["lower"][0, 0] == pytest.approx(6 * V)
    assert r["height"][0, 0] == pytest.approx(6 * V)
    assert r["height"][0, 1] == pytest.approx(6 * V)  # occupied top of iz 5
    assert r["lower"][0, 1] == pytest.approx(9 * V)
    assert np.isnan(r["height"][0, 2])


def test_a_merged_free_node_bounds_every_column_it_covers():
    # a 4 x 4 x 4 free node (merged) at the corner, above occupied ground at iz 1
    ground = [(i, j, 1, 1, True) for i in range(4) for j in range(4)]
    merged = [(0, 0, 2, 4, False)]
    spurious = [(1, 2, 4, 1, True)]  # occupied voxel inside the merged node's span
    nodes = ground + merged + spurious
    r = _a2(*zip(*nodes), shape=(4, 4))
    np.testing.assert_allclose(r["lower"], 2 * V)
    np.testing.assert_allclose(r["height"], 2 * V)  # ground top everywhere, spurious ignored
    assert r["upper"][2, 1] == pytest.approx(5 * V)
    # the same with the merged node expanded into its 64 voxels
    unit = [(i, j, k, 1, False) for i in range(4) for j in range(4) for k in range(2, 6)]
    unit = [u for u in unit if (u[0], u[1], u[2]) != (1, 2, 4)]
    r2 = _a2(*zip(*(ground + unit + spurious)), shape=(4, 4))
    for key in ("upper", "lower", "height", "occ_bottom"):
        np.testing.assert_array_equal(r[key], r2[key])


def test_voxels_larger_than_cells_bound_every_cell_they_cover():
    r = _a2([0], [0], [3], [1], [True], res=V / 2, shape=(4, 4))
    assert np.all(np.isfinite(r["height"][:2, :2]))
    assert np.isnan(r["height"][2:, :]).all() and np.isnan(r["height"][:, 2:]).all()


def _scene_accumulator(engine, *, memory_budget_mb=1024.0, prune_levels=3):
    """Flat ground at z = 0.005 under a camera at 2 m looking down, then a spurious hit."""
    acc = OctreeAccumulator(
        (0.0, 0.4, 0.0, 0.4),
        V,
        voxel_size=V,
        z_range=(-0.2, 2.2),
        free_band=None,
        free_ray_step=1,
        engine=engine,
        memory_budget_mb=memory_budget_mb,
        prune_levels=prune_levels,
    )
    g = (np.arange(20) + 0.5) * V
    X, Y = np.meshgrid(g, g)
    ground = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, 0.005)])
    for dz in (0.0, 1e-3):  # two scans from slightly different heights
        acc.add(ground, origin=(0.2, 0.2, 2.0 + dz))
    acc.add(np.array([[0.21, 0.21, 1.0]]))  # one spurious return, no ray
    return acc


def test_spurious_occupied_voxel_above_observed_free_space_does_not_raise_the_map():
    acc = _scene_accumulator("open3d")
    z, layers = acc.layers()
    st = acc.last_stats
    assert st["merged_free_nodes"] > 0  # free space above the ground was merged
    # every cell: the top of the ground voxel [0, 0.02), also at the spurious voxel's cell
    np.testing.assert_allclose(z, V, atol=1e-12)
    assert layers["max_z"][10, 10] == pytest.approx(1.0 + V, abs=1e-6)  # its voxel top
    assert layers["count"].sum() == 2 * 400 + 1


def test_open3d_traversal_equals_the_numpy_engine_and_tiling_changes_nothing():
    ref = _scene_accumulator("numpy").layers()
    for budget, prune in ((1024.0, 3), (1024.0, 0), (0.05, 3)):
        acc = _scene_accumulator("open3d", memory_budget_mb=budget, prune_levels=prune)
        z, layers = acc.layers()
        if budget < 1:
            assert acc.last_stats["tiles"] > 1
        np.testing.assert_array_equal(z, ref[0])
        for k in ref[1]:
            np.testing.assert_array_equal(layers[k], ref[1][k])


def test_rendered_scene_open3d_and_numpy_engines_agree(framed_log):
    log = framed_log
    fr = log.frames
    sel = slice(0, 6)
    T = se3_from_xyz_quat(log.truth_xyz[fr.step[sel]], log.truth_quat_xyzw[fr.step[sel]])
    maps = []
    for engine in ("numpy", "open3d"):
        acc = OctreeAccumulator(
            (-3, 5, -10, -4), 0.05, voxel_size=0.025, engine=engine, memory_budget_mb=2.0
        )
        from mapping.cloud import frame_points

        for d, Twb in zip(fr.depth_mm[sel], T):
            fp = frame_points(d, fr.K, Twb @ fr.T_base_cam, min_depth=0.5, max_depth=5.0)
            acc.add(fp.points, origin=fp.origin)
        maps.append(acc.layers())
        if engine == "open3d":
            assert acc.last_stats["tiles"] > 1
    np.testing.assert_array_equal(maps[0][0], maps[1][0])
    assert np.isfinite(maps[0][0]).sum() > 500


@pytest.mark.parametrize("engine", ["numpy", "open3d"])
def test_a_small_memory_budget_spills_submaps_stays_under_it_and_changes_nothing(
    framed_log, engine
):
    from mapping.build import MapConfig, build_map

    sel = framed_log  # 30 frames, 80 x 60, over the synthetic loop's ground
    traj = sel.truth_trajectory()

    def build(budget):
        cfg = MapConfig(
            backend="octree",
            engine=engine,
            memory_budget_mb=budget,
            fill=False,
            voxel_size=0.03,
            frame_stride=2 if engine == "open3d" else 1,  # the Open3D read-out is the slow part
        )
        return build_map(sel, traj, cfg, progress=False)

    big = build(1024.0)
    assert big.stats["octree_spills"] == 0
    total_mb = big.stats["octree_voxels"] * 16 / 2**20
    scan_mb = big.stats["octree_largest_scan_mb"]
    budget = total_mb / 2.5
    assert budget > 4 * scan_mb  # the case the budget can cover: several scans fit
    small = build(budget)
    st = small.stats
    assert st["octree_spills"] > 0 and st["octree_submaps"] > 1
    assert st["octree_store_peak_mb"] <= budget < big.stats["octree_store_peak_mb"]
    assert st["octree_voxels"] == big.stats["octree_voxels"]
    np.testing.assert_array_equal(small.raw.z, big.raw.z)
    for k in big.raw.layers:
        np.testing.assert_array_equal(small.raw.layers[k], big.raw.layers[k])
    assert np.isfinite(big.raw.z).sum() > 1000


def test_voxel_store_spills_add_up_to_the_in_memory_counts(tmp_path):
    rng = np.random.default_rng(2)
    shape = (40, 30, 20)
    ref = VoxelStore((0, 0, 0), shape, 0.1)
    small = VoxelStore((0, 0, 0), shape, 0.1, max_bytes=20_000, spill_tile=8, spill_dir=tmp_path)
    for _ in range(30):
        hits = rng.integers(0, np.prod(shape), 300)
        misses = rng.integers(0, np.prod(shape), 500)
        ref.add_scan(hits, misses)
        small.add_scan(hits, misses)
    assert small.spills > 1 and small.peak_bytes <= 20_000
    ref.compact()
    parts = list(small.submaps())
    keys = np.concatenate([p[0] for p in parts])
    order = np.argsort(keys)
    assert len(np.unique(keys)) == len(keys)  # each voxel in exactly one submap
    np.testing.assert_array_equal(keys[order], ref.keys)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts])[order], ref.hits)
    np.testing.assert_array_equal(np.concatenate([p[2] for p in parts])[order], ref.misses)
    assert len(small) == len(ref)
    spill_dir = small._spill_dir
    del small
    import gc

    gc.collect()
    assert not os.path.exists(spill_dir)  # spill files go with the store


@pytest.mark.parametrize("res", [V, V / 2, 2.5 * V])
def test_algorithm2_cropped_to_its_window_equals_the_whole_map(res):
    rng = np.random.default_rng(5)
    n_nodes = 200
    ix = rng.integers(3, 30, n_nodes)
    iy = rng.integers(5, 22, n_nodes)
    iz = rng.integers(0, 20, n_nodes)
    n = rng.choice([1, 1, 1, 2, 4], n_nodes)
    occ = rng.random(n_nodes) < 0.4
    kw = {
        "voxel_size": V,
        "origin": (0.01, -0.03, 0.0),
        "map_origin_xy": (0.0, -0.05),
        "resolution": res,
        "shape": (40, 50),
    }
    full = algorithm2(ix, iy, iz, n, occ, **kw)
    part = algorithm2(ix, iy, iz, n, occ, **kw, crop=True)
    r0, r1, c0, c1 = part["window"]
    assert 0 < r1 - r0 < 40 and 0 < c1 - c0 < 50
    for k in ("upper", "lower", "height", "occ_bottom", "n_occupied"):
        np.testing.assert_array_equal(part[k], full[k][r0:r1, c0:c1])
        outside = np.ones(full[k].shape, bool)
        outside[r0:r1, c0:c1] = False
        fill = {"upper": -np.inf, "n_occupied": 0, "height": np.nan}.get(k, np.inf)
        np.testing.assert_array_equal(full[k][outside], fill)  # nothing lies outside
