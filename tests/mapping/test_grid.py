"""The grid backend: scatter sums, bounds accounting, and the height-variance model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from locmap.errors import InputError
from locmap.geometry import se3_from_xyz_rpy
from mapping.build import HeightMapBuilder
from mapping.cloud import frame_points, surface_slopes
from mapping.grid import GridAccumulator, grid_shape, pose_cov_to_world, pose_height_sigma
from mapping.synthetic import camera_intrinsics, default_camera, render_depth


def test_grid_shape_does_not_gain_a_sliver_cell_from_rounding():
    assert grid_shape((0.0, 1.0, 0.0, 0.3), 0.1) == (3, 10)
    assert grid_shape((-12.05, 13.45, 0, 1), 0.05) == (20, 510)


def test_cells_keep_counts_extremes_and_the_variance_weighted_height():
    acc = GridAccumulator((0, 1, 0, 1), 0.5, min_variance=1e-12)
    pts = np.array([[0.1, 0.1, 1.0], [0.2, 0.3, 3.0], [0.7, 0.2, 5.0]])
    var_s = np.array([1.0, 3.0, 2.0])
    sig_p = np.array([0.0, 1.0, 0.5])
    assert acc.add(pts, var_s, sig_p) == (3, 0)
    z, layers = acc.layers()
    # cell (0, 0): w = 1/1, 1/(3+1)
    w = np.array([1.0, 0.25])
    h = (w * [1.0, 3.0]).sum() / w.sum()
    var = (w**2 * [1.0, 3.0]).sum() / w.sum() ** 2 + ((w * [0.0, 1.0]).sum() / w.sum()) ** 2
    assert z[0, 0] == pytest.approx(h, rel=1e-6)
    assert layers["variance"][0, 0] == pytest.approx(var, rel=1e-6)
    assert layers["count"][0, 0] == 2 and layers["count"][0, 1] == 1
    assert layers["min_z"][0, 0] == 1.0 and layers["max_z"][0, 0] == 3.0
    # a single point: variance = sensor + pose^2
    assert layers["variance"][0, 1] == pytest.approx(2.0 + 0.25, rel=1e-6)
    assert np.isnan(z[1, 1]) and layers["count"][1, 1] == 0
    zmax, _ = acc.layers("max")
    assert zmax[0, 0] == 3.0


def test_out_of_bounds_and_non_finite_points_are_counted_not_dropped_silently():
    acc = GridAccumulator((0, 1, 0, 1), 0.1, z_range=(-1, 1))
    pts = np.array(
        [
            [0.5, 0.5, 0.0],
            [1.0, 0.5, 0.0],  # on the east edge: outside
            [0.5, 0.5, 2.0],  # above z_range
            [1e300, -1e300, 0.0],  # far away: must not overflow an index
            [np.nan, 0.5, 0.0],
            [0.5, np.inf, 0.0],
        ]
    )
    with np.errstate(all="raise"):
        assert acc.add(pts) == (1, 3)
    assert (acc.points_in, acc.points_out, acc.points_invalid) == (1, 3, 2)


def test_window_and_scattered_paths_give_the_same_map():
    rng = np.random.default_rng(0)
    bounds = (0, 100, 0, 100)
    near = np.column_stack(
        [rng.uniform(40, 41, 5000), rng.uniform(40, 41, 5000), rng.normal(size=5000)]
    )
    far = np.column_stack([rng.uniform(0, 100, 50), rng.uniform(0, 100, 50), rng.normal(size=50)])
    pts = np.vstack([near, far])
    var = rng.uniform(0.1, 1.0, len(pts))
    a = GridAccumulator(bounds, 0.1)
    a.add(pts, var)  # scattered: the unique-cell path
    b = GridAccumulator(bounds, 0.1)
    b.add(near, var[:5000])  # compact: the window path
    for p, v in zip(far, var[5000:]):
        b.add(p[None], v[None])
    za, la = a.layers()
    zb, lb = b.layers()
    np.testing.assert_allclose(za, zb, rtol=1e-12, equal_nan=True)
    for k in la:
        np.testing.assert_allclose(la[k], lb[k], rtol=1e-6, equal_nan=True)


def _height_error(points, pivot, slope, delta):
    """Height error at a fixed place after moving the points by a pose error ``delta``.

    ``delta = (dx, dy, dz, wx, wy, wz)``: a world translation and rotation vector about
    ``pivot``. The ground is the plane ``z = g . (x, y)``.
    """
    R = Rotation.from_rotvec(delta[3:]).as_matrix()
    moved = (points - pivot) @ R.T + pivot + delta[:3]
    return moved[:, 2] - moved[:, :2] @ slope - (points[:, 2] - points[:, :2] @ slope)


def test_pose_height_sigma_is_the_first_order_height_error_by_finite_differences():
    rng = np.random.default_rng(1)
    slope = np.array([0.3, -0.15])
    xy = rng.uniform(-4, 4, (50, 2))
    points = np.column_stack([xy, xy @ slope])
    pivot = np.array([0.5, -0.2, 0.4])
    g = np.tile(slope, (len(points), 1))
    h = 1e-6
    jac = np.column_stack(
        [
            (
                _height_error(points, pivot, slope, h * e)
                - _height_error(points, pivot, slope, -h * e)
            )
            / (2 * h)
            for e in np.eye(6)
        ]
    )
    for _ in range(5):
        L = rng.normal(size=(6, 6))
        cov = L @ L.T * 1e-3
        predicted = pose_height_sigma(points, pivot, cov, g)
        expected = np.sqrt(np.einsum("ij,jk,ik->i", jac, cov, jac))
        np.testing.assert_allclose(predicted, expected, rtol=1e-6)


def test_body_roll_and_pitch_errors_become_world_rotations_by_finite_differences():
    roll, pitch, yaw = 0.2, -0.3, 1.1
    T = se3_from_xyz_rpy([0, 0, 0], roll, pitch, yaw)
    R0 = T[:3, :3]
    h = 1e-7
    for k, (dr, dp, dy) in enumerate(np.eye(3) * h):
        R1 = se3_from_xyz_rpy([0, 0, 0], roll + dr, pitch + dp, yaw + dy)[:3, :3]
        w = Rotation.from_matrix(R1 @ R0.T).as_rotvec() / h  # world-frame rotation per radian
        cov = np.zeros((6, 6))
        cov[3 + k, 3 + k] = 1.0
        J = pose_cov_to_world(cov, T)[3:, 3:]
        np.testing.assert_allclose(J, np.outer(w, w), atol=1e-6)


def test_variance_layer_is_calibrated_for_a_pose_error_drawn_from_its_covariance():
    # One frame of a sloped plane. The depth is what the camera really saw; the map places it
    # with a pose drawn from the covariance. Each cell's error against the plane (taken at
    # the weighted mean position of the cell's points, where a linear surface's cell mean
    # belongs) divided by the predicted standard deviation must be N(0, 1).
    slope = np.array([0.25, 0.1])

    def ground(x, y):
        return slope[0] * x + slope[1] * y

    K = camera_intrinsics(40, 30, 56.0)
    _, T_bc = default_camera()
    T_true = se3_from_xyz_rpy([0.0, 0.0, 0.0], 0.0, 0.0, 0.4)
    depth = render_depth(ground, K, T_true @ T_bc, (30, 40))
    cov = np.diag([0.02**2, 0.015**2, 0.01**2])  # x, y, yaw
    rng = np.random.default_rng(4)
    res, bounds, floor = 0.2, (-1.0, 6.0, -2.0, 6.0), 1e-12
    z2 = []
    for _ in range(150):
        dx, dy, dyaw = rng.multivariate_normal(np.zeros(3), cov)
        T_est = se3_from_xyz_rpy([dx, dy, 0.0], 0.0, 0.0, 0.4 + dyaw)
        b = HeightMapBuilder(bounds, res, "grid", depth_sigma=None, min_variance=floor)
        b.integrate_frame(depth, K, T_est @ T_bc, cov, T_world_base=T_est)
        hm = b.height_map()
        # where each cell's points lie (the same weights as the map's)
        fp = frame_points(depth, K, T_est @ T_bc)
        g = np.tile(slope, (len(fp), 1))
        sig = pose_height_sigma(fp.points, T_est[:3, 3], pose_cov_to_world(cov, T_est), g)
        w = 1.0 / (floor + sig**2)
        col = ((fp.points[:, 0] - bounds[0]) / res).astype(int)
        row = ((fp.points[:, 1] - bounds[2]) / res).astype(int)
        flat = row * hm.cols + col
        wsum = np.bincount(flat, w, hm.z.size)
        mx = np.bincount(flat, w * fp.points[:, 0], hm.z.size) / np.maximum(wsum, 1e-300)
        my = np.bincount(flat, w * fp.points[:, 1], hm.z.size) / np.maximum(wsum, 1e-300)
        known = hm.known_mask.ravel()
        err = hm.z.ravel()[known].astype(float) - ground(mx[known], my[known])
        z2.append(np.mean(err**2 / hm.layers["variance"].ravel()[known]))
    # cells of one draw share its pose error: count draws, not cells, as independent
    n = len(z2)
    lo, hi = stats.chi2.ppf([0.001, 0.999], n) / n
    assert lo < np.mean(z2) < hi, np.mean(z2)


def test_integrate_frame_rejects_bad_poses_before_touching_the_map():
    K, T_bc = default_camera(40, 30)
    b = HeightMapBuilder((-5, 5, -5, 5), 0.1)
    depth = np.full((30, 40), 2000, np.uint16)
    b.integrate_frame(depth, K, np.eye(4) @ T_bc)
    before = b.height_map()
    T = np.eye(4) @ T_bc
    T[1, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        b.integrate_frame(depth, K, T)
    with pytest.raises(InputError, match="pose_cov"):
        b.integrate_frame(depth, K, T_bc, np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="depth"):
        b.integrate_frame(depth[None], K, T_bc)
    assert b.height_map().equals(before)
    assert b.stats["frames"] == 1


def test_surface_slopes_match_the_terrain_gradient_of_a_rendered_frame():
    def ground(x, y):
        return 0.3 * np.sin(x / 2.0)

    K = camera_intrinsics(60, 45, 56.0)
    _, T_bc = default_camera()
    T = se3_from_xyz_rpy([0.0, 0.0, 0.0], 0.0, 0.0, 0.0) @ T_bc
    fp = frame_points(render_depth(ground, K, T, (45, 60)), K, T, keep_image=True)
    g = surface_slopes(fp.image, fp.valid)
    expected = 0.15 * np.cos(fp.points[:, 0] / 2.0)
    # forward differences over one pixel: first-order accurate
    assert np.abs(g[:, 0] - expected).max() < 0.02
    assert np.abs(g[:, 1]).max() < 0.02
