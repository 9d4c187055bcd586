"""The grid backend: scatter sums, bounds accounting, and the height-variance model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from locmap.camera import intrinsics
from locmap.errors import InputError
from locmap.geometry import se3_from_xyz_rpy
from mapping.builder import HeightMapBuilder
from mapping.cloud import frame_points, surface_slopes
from mapping.grid import GridAccumulator, grid_shape, pose_cov_to_world, pose_height_sigma
from mapping.synthetic import default_camera, render_depth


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

    K = intrinsics(40, 30, hfov_deg=56.0)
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

    K = intrinsics(60, 45, hfov_deg=56.0)
    _, T_bc = default_camera()
    T = se3_from_xyz_rpy([0.0, 0.0, 0.0], 0.0, 0.0, 0.0) @ T_bc
    fp = frame_points(render_depth(ground, K, T, (45, 60)), K, T, keep_image=True)
    g = surface_slopes(fp.image, fp.valid)
    expected = 0.15 * np.cos(fp.points[:, 0] / 2.0)
    # forward differences over one pixel: first-order accurate
    assert np.abs(g[:, 0] - expected).max() < 0.02
    assert np.abs(g[:, 1]).max() < 0.02


def _reference_grid_map(depth_m, K, T_cam, T_base, cov6, *, bounds, res, sigma, floor, max_slope):
    """The variance-weighted grid map computed plainly, point by point (the optimised frame
    path must give the same): back-projection with K^-1, forward / backward differences with
    explicit neighbour rules, a = (m, r x m), a C a^T, the R200 depth model, np.add.at sums."""
    h, w = depth_m.shape
    Kinv = np.linalg.inv(K)
    R, t = T_cam[:3, :3], T_cam[:3, 3]
    P = np.full((h, w, 3), np.nan)
    ray_w = np.full((h, w, 3), np.nan)
    for r in range(h):
        for c in range(w):
            d = depth_m[r, c]
            if np.isfinite(d):
                ray = R @ (Kinv @ np.array([c, r, 1.0]))
                ray_w[r, c] = ray
                P[r, c] = t + d * ray

    def diff(r, c, dr, dc, n):
        j = c if dc else r
        fwd = (r + dr, c + dc)
        back = (r - dr, c - dc)
        if j + 1 < n and np.all(np.isfinite(P[fwd])):
            return P[fwd] - P[r, c]
        if j >= 1:
            return P[r, c] - P[back]  # NaN when that neighbour is missing too
        return np.full(3, np.nan)

    C = pose_cov_to_world(cov6, T_base)
    pivot = T_base[:3, 3]
    cells: dict = {}
    for r in range(h):
        for c in range(w):
            if not np.isfinite(depth_m[r, c]):
                continue
            p = P[r, c]
            n = np.cross(diff(r, c, 0, 1, w), diff(r, c, 1, 0, h))
            with np.errstate(invalid="ignore", divide="ignore"):
                g = -n[:2] / n[2]
            g[~np.isfinite(g)] = 0.0
            mag = np.hypot(*g)
            if mag > max_slope:
                g *= max_slope / mag
            m = np.array([-g[0], -g[1], 1.0])
            a = np.concatenate([m, np.cross(p - pivot, m)])
            var_p = a @ C @ a
            sd = sigma[0] + sigma[1] * (depth_m[r, c] - sigma[2]) ** 2
            s2 = (m @ ray_w[r, c] * sd) ** 2 + floor
            wgt = 1.0 / (s2 + var_p)
            key = (int((p[1] - bounds[2]) // res), int((p[0] - bounds[0]) // res))
            acc = cells.setdefault(key, np.zeros(4))
            acc += (wgt, wgt * p[2], wgt**2 * s2, wgt * np.sqrt(var_p))
    return cells


@pytest.mark.parametrize("dtype, rtol", [("float64", 1e-9), ("float32", 2e-5)])
def test_optimised_frame_path_equals_a_plain_reference_computation(dtype, rtol):
    def ground(x, y):
        return 0.3 * np.sin(x / 1.5) + 0.2 * np.cos(y / 1.1) + 0.1 * x

    K = intrinsics(32, 24, hfov_deg=56.0)
    _, T_bc = default_camera()
    T_base = se3_from_xyz_rpy([0.3, -0.2, 0.1], 0.05, -0.08, 0.7)
    T_cam = T_base @ T_bc
    depth = render_depth(ground, K, T_cam, (24, 32))
    rng = np.random.default_rng(7)
    depth[rng.random(depth.shape) < 0.1] = np.nan  # missing returns: the fallback rules
    depth[:, 5] = np.nan
    L = rng.normal(size=(6, 6))
    cov6 = L @ L.T * 1e-4
    bounds, res, floor, sigma = (-2.0, 6.0, -4.0, 5.0), 0.25, 1e-6, (0.00242, 0.00663, 0.772)
    b = HeightMapBuilder(
        bounds, res, "grid", depth_sigma=sigma, min_variance=floor, variance_dtype=dtype
    )
    b.integrate_frame(depth, K, T_cam, cov6, T_world_base=T_base)
    hm = b.height_map()
    cells = _reference_grid_map(
        depth,
        K,
        T_cam,
        T_base,
        cov6,
        bounds=bounds,
        res=res,
        sigma=sigma,
        floor=floor,
        max_slope=1.0,
    )
    assert len(cells) > 30 and int(hm.known_mask.sum()) == len(cells)
    for (r, c), (sw, swz, sws, swp) in cells.items():
        assert hm.z[r, c] == pytest.approx(swz / sw, rel=1e-6, abs=1e-6)  # float32 layer
        expected_var = sws / sw**2 + (swp / sw) ** 2
        np.testing.assert_allclose(
            float(hm.layers["variance"][r, c]), expected_var, rtol=max(rtol, 1e-6), atol=1e-12
        )
    # and the heights before the float32 cast, against the same sums
    acc = b.accumulator
    for (r, c), (sw, swz, _, _) in cells.items():
        np.testing.assert_allclose(acc._wz[r, c] / acc._w[r, c], swz / sw, rtol=rtol, atol=1e-12)
        np.testing.assert_allclose(acc._w[r, c], sw, rtol=rtol, atol=0)


def test_fused_point_variances_equal_the_separate_reference_functions():
    from mapping.grid import R200_DEPTH_SIGMA, point_height_variances, sensor_height_variance

    rng = np.random.default_rng(11)
    n = 500
    pts = rng.uniform(-30, 30, (n, 3)) + np.array([100.0, -50.0, 0.0])  # far from the origin
    dirs = rng.normal(size=(n, 3))
    depth = rng.uniform(0.5, 5.0, n)
    g = rng.uniform(-1, 1, (n, 2))
    pivot = pts.mean(axis=0) + np.array([0.5, 0.0, 1.0])
    L = rng.normal(size=(6, 6))
    cov = L @ L.T * 1e-3
    cov[2, :] = cov[:, 2] = 0.0  # zero rows are skipped, not mishandled
    for slopes in (g, None):
        ref_s = sensor_height_variance(depth, dirs, R200_DEPTH_SIGMA, slopes)
        ref_p = pose_height_sigma(pts, pivot, cov, slopes)
        for dtype, rtol in ((np.float64, 1e-10), (np.float32, 1e-5)):
            vs, sp = point_height_variances(
                pts, pivot, cov, slopes, depth_m=depth, dirs=dirs, dtype=dtype
            )
            assert vs.dtype == dtype and sp.dtype == dtype
            np.testing.assert_allclose(vs, ref_s, rtol=rtol, atol=rtol * ref_s.max())
            # float32 cancels where a lever arm is near 0: absolute to the largest value
            np.testing.assert_allclose(sp, ref_p, rtol=rtol, atol=rtol * ref_p.max())
    vs, sp = point_height_variances(pts, pivot, None, None, depth_m=depth, dirs=dirs)
    assert sp is None and vs is not None
    vs, sp = point_height_variances(pts, pivot, cov, None, depth_sigma=None)
    assert vs is None and sp is not None
