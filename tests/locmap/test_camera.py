"""The one pinhole camera model (locmap.camera): intrinsics, rays, back-projection, mount."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locmap.camera import backproject, forward_mount, image_shape, intrinsics, pixel_rays
from locmap.errors import InputError


def test_intrinsics_centre_the_principal_point_on_the_middle_pixel():
    K = intrinsics(320, 240, vfov_deg=43.0)
    assert K[0, 2] == 159.5 and K[1, 2] == 119.5  # pixel centres at integers
    assert K[0, 0] == K[1, 1] == pytest.approx(120.0 / math.tan(math.radians(21.5)))
    assert np.array_equal(K[2], [0.0, 0.0, 1.0]) and K[0, 1] == 0.0
    # the horizontal field of view follows from the aspect ratio, and back
    hfov = 2.0 * math.degrees(math.atan(160.0 / K[0, 0]))
    assert intrinsics(320, 240, hfov_deg=hfov)[0, 0] == pytest.approx(K[0, 0], rel=1e-12)
    assert image_shape(K) == (240, 320)
    assert image_shape(intrinsics(41, 31, hfov_deg=60.0)) == (31, 41)


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"vfov_deg": 40.0, "hfov_deg": 50.0}, {"vfov_deg": 0.0}, {"hfov_deg": 180.0}],
)
def test_intrinsics_reject_a_missing_double_or_impossible_field_of_view(kwargs):
    with pytest.raises(InputError, match="intrinsics"):
        intrinsics(32, 24, **kwargs)


def test_rays_go_through_their_pixels_and_the_corners_span_the_field_of_view():
    K = intrinsics(64, 48, vfov_deg=50.0)
    u, v = np.meshgrid(np.arange(64.0), np.arange(48.0))
    rays = pixel_rays(K, u, v)
    assert rays.shape == (48, 64, 3) and np.all(rays[..., 2] == 1.0)
    proj = rays @ K.T
    assert np.allclose(proj[..., 0], u) and np.allclose(proj[..., 1], v)
    # the image's edges (half a pixel beyond the outer centres) span the field of view
    edge = pixel_rays(K, [31.5, 31.5], [-0.5, 47.5])
    assert np.degrees(np.arctan(np.abs(edge[:, 1]))) == pytest.approx([25.0, 25.0], rel=1e-12)
    # skew: K^-1 undoes it
    Ks = K.copy()
    Ks[0, 1] = 3.0
    assert np.allclose(pixel_rays(Ks, u, v) @ Ks.T, np.stack([u, v, np.ones_like(u)], -1))


def test_backprojection_inverts_the_projection():
    rng = np.random.default_rng(0)
    K = intrinsics(40, 30, hfov_deg=56.0)
    depth = rng.uniform(0.5, 5.0, (30, 40))
    depth[3, 4] = np.nan
    depth[5, 6] = 0.0
    pts = backproject(depth, K)
    assert pts.shape == (40 * 30 - 2, 3)
    uvw = pts @ K.T
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    assert np.allclose(uvw[:, 0] / uvw[:, 2], u) and np.allclose(uvw[:, 1] / uvw[:, 2], v)
    assert np.array_equal(pts[:, 2], depth[v, u])


def test_forward_mount_looks_ahead_and_down_in_the_optical_convention():
    T = forward_mount((1.0, 0.0, 0.5), 30.0)
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    a = math.radians(30.0)
    assert np.allclose(R[:, 2], [math.cos(a), 0.0, -math.sin(a)])  # z forward and down
    assert np.allclose(R[:, 0], [0.0, -1.0, 0.0])  # x right of the base
    assert R[2, 1] < 0  # y (image down) points down
    assert np.array_equal(T[:3, 3], [1.0, 0.0, 0.5]) and np.array_equal(T[3], [0, 0, 0, 1])
