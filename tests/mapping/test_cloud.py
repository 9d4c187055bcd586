"""Back-projection, Eq. 4.20, slopes, Open3D filters and PLY files."""

from __future__ import annotations

import numpy as np
import pytest

from locmap.camera import intrinsics
from locmap.errors import InputError
from mapping.cloud import (
    camera_to_world,
    check_transform,
    depth_to_camera_points,
    depth_to_world,
    filter_points,
    frame_points,
    read_ply,
    surface_slopes,
    write_ply,
)
from mapping.synthetic import render_depth

from .conftest import random_rotation

K = np.array([[100.0, 0.0, 40.0], [0.0, 110.0, 30.0], [0.0, 0.0, 1.0]])


def test_plane_at_known_depth_back_projects_to_the_pinhole_closed_form():
    depth = np.full((60, 80), 2000, np.uint16)  # 2 m everywhere
    pts = depth_to_camera_points(depth, K)
    v, u = np.mgrid[0:60, 0:80]
    assert pts.shape == (4800, 3)
    np.testing.assert_allclose(pts[:, 2], 2.0)
    np.testing.assert_allclose(pts[:, 0], (u.ravel() - 40.0) * 2.0 / 100.0, atol=1e-12)
    np.testing.assert_allclose(pts[:, 1], (v.ravel() - 30.0) * 2.0 / 110.0, atol=1e-12)


def test_no_return_nan_and_out_of_range_pixels_are_dropped():
    depth = np.full((6, 8), 1500, np.uint16)
    depth[0, 0] = 0  # no return
    depth[1, 1] = 9000  # beyond max_depth
    depth[2, 2] = 100  # before min_depth
    pts = depth_to_camera_points(depth, K, min_depth=0.3, max_depth=5.0)
    assert len(pts) == 48 - 3
    metres = depth.astype(float) / 1000.0
    metres[0, 0] = np.nan
    metres[3, 3] = -1.0
    pts_f = depth_to_camera_points(metres, K, min_depth=0.3, max_depth=5.0)
    assert len(pts_f) == 48 - 4
    assert np.all(np.isfinite(pts_f))


def test_eq_4_20_camera_to_world_and_the_fused_path_agree():
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = (1.0, -2.0, 3.0)
    depth = rng.integers(0, 6000, size=(30, 40)).astype(np.uint16)
    p_cam = depth_to_camera_points(depth, K, min_depth=0.5, max_depth=5.0)
    expected = np.array([T[:3, :3] @ p + T[:3, 3] for p in p_cam])  # Eq. 4.20, point by point
    np.testing.assert_allclose(camera_to_world(p_cam, T), expected, atol=1e-12)
    fp = frame_points(depth, K, T, min_depth=0.5, max_depth=5.0, keep_image=True)
    np.testing.assert_allclose(fp.points, expected, atol=1e-12)
    np.testing.assert_allclose(fp.origin + fp.dirs * fp.depth_m[:, None], expected, atol=1e-12)
    np.testing.assert_allclose(fp.image.reshape(3, -1).T[fp.valid.ravel()], expected, atol=1e-12)
    np.testing.assert_allclose(
        depth_to_world(depth, K, T, min_depth=0.5, max_depth=5.0), expected, atol=1e-12
    )
    # a pixel stride takes every n-th pixel of the same image
    strided = depth_to_world(depth, K, T, stride=2, min_depth=0.5, max_depth=5.0)
    sub = depth.copy()
    keep = np.zeros_like(sub, bool)
    keep[::2, ::2] = True
    sub[~keep] = 0
    np.testing.assert_allclose(
        strided, depth_to_world(sub, K, T, min_depth=0.5, max_depth=5.0), atol=1e-12
    )


def test_bad_frames_raise_clear_errors():
    with pytest.raises(InputError, match="depth"):
        depth_to_camera_points(np.zeros((4, 5, 3), np.uint16), K)
    with pytest.raises(InputError, match="pinhole"):
        depth_to_camera_points(np.zeros((4, 5), np.uint16), np.diag([0.0, 1.0, 1.0]))
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        check_transform(T)
    with pytest.raises(InputError, match="rigid"):
        check_transform(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_slopes_of_a_tilted_plane_seen_from_above():
    def plane(x, y):
        return 0.1 * x - 0.2 * y

    Kc = intrinsics(40, 30, hfov_deg=60.0)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    T[:3, 3] = (0.5, 0.3, 3.0)
    depth = render_depth(plane, Kc, T, (30, 40))
    fp = frame_points(depth, Kc, T, keep_image=True)
    g = surface_slopes(fp.image, fp.valid, max_slope=5.0)
    np.testing.assert_allclose(g, np.tile([0.1, -0.2], (len(g), 1)), atol=1e-6)
    # the clip bounds the magnitude
    g1 = surface_slopes(fp.image, fp.valid, max_slope=0.1)
    np.testing.assert_allclose(np.hypot(g1[:, 0], g1[:, 1]), 0.1, atol=1e-9)


def test_open3d_filters_thin_a_cloud_and_drop_an_outlier():
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(0, 1, 2000), rng.uniform(0, 1, 2000), np.zeros(2000)])
    pts = np.vstack([pts, [[0.5, 0.5, 5.0]]])
    down = filter_points(pts, voxel_size=0.1)
    assert 100 <= len(down) < 200  # about one point per 10 cm voxel, plus the outlier's
    clean = filter_points(pts, nb_neighbors=20, std_ratio=2.0)
    assert clean[:, 2].max() < 1.0 and len(clean) >= 1900


def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(100, 3))
    path = write_ply(tmp_path / "cloud.ply", pts, colors=rng.uniform(size=(100, 3)))
    np.testing.assert_array_equal(read_ply(path), pts)
