"""The strip features of the baselines (thesis chapter 6): heights, planes and roughness.

:func:`height_feature` (the maximum or mean known height over the rover's swept area),
:func:`upd_features` (the strip's overall roll, pitch and PCA roughness) and
:func:`roughness_indicator` (after Krüsi et al. 2017, from :func:`local_terrain`), each on
strips ``(N, 170, 80)`` in metres with NaN = unknown. The estimators that use them are
:mod:`traversability.learn.baselines`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from locmap.errors import ConfigError, InputError
from traversability.data.dataset import (
    BACK_MARGIN_M,
    DRIVE_DISTANCE_M,
    RESOLUTION,
    ROVER_LENGTH_M,
    ROVER_WIDTH_M,
    STRIP_SHAPE,
)
from traversability.data.normalize import start_heights

__all__ = [
    "RoughnessParams",
    "height_feature",
    "local_terrain",
    "roughness_indicator",
    "upd_features",
]

_ROWS, _COLS = STRIP_SHAPE
# the area the rover's body sweeps: its back edge at the start to its front edge at the end
_PATH_ROWS = slice(
    round(BACK_MARGIN_M / RESOLUTION),
    round((BACK_MARGIN_M + ROVER_LENGTH_M + DRIVE_DISTANCE_M) / RESOLUTION),
)
_half_w = ROVER_WIDTH_M / 2 / RESOLUTION
_PATH_COLS = slice(int(np.floor(_COLS / 2 - _half_w)), int(np.ceil(_COLS / 2 + _half_w)))


def _check_strips(X) -> np.ndarray:
    X = np.asarray(X, np.float32)
    if X.ndim != 3 or X.shape[1:] != STRIP_SHAPE:
        raise InputError(f"X: expected strips (N, 170, 80), got shape {X.shape}")
    return X


def height_feature(strips, statistic: str = "max") -> np.ndarray:
    """Maximum or mean known height over the rover's swept area, relative to the start cell.

    Parameters
    ----------
    strips : (N, 170, 80) float, metres, NaN = unknown
    statistic : {"max", "mean"}

    Returns
    -------
    (N,) float64; 0 for a strip whose swept area is entirely unknown.
    """
    X = _check_strips(strips)
    rel = X[:, _PATH_ROWS, _PATH_COLS] - start_heights(X)[:, None, None]
    rel = rel.reshape(len(X), -1)
    known = np.isfinite(rel)
    if statistic == "max":
        out = np.where(known, rel, -np.inf).max(1)
    elif statistic == "mean":
        out = np.where(known, rel, 0).sum(1) / np.maximum(known.sum(1), 1)
    else:
        raise ConfigError(f"statistic: expected 'max' or 'mean', got {statistic!r}")
    return np.where(known.any(1), out, 0.0).astype(np.float64)


def _masked_plane(z: np.ndarray, ox: np.ndarray, oy: np.ndarray):
    """Total-least-squares (PCA) planes through point sets with fixed x, y and unknown z.

    The point sets share their horizontal offsets, so the covariance is assembled from
    moments that are matrix-vector products (BLAS) instead of a per-point outer product.

    Parameters
    ----------
    z : (..., P) float, NaN = unknown (the point is left out)
    ox, oy : (P,) float
        Horizontal coordinates of the points.

    Returns
    -------
    centroid : (..., 3)
    normal : (..., 3), unit, z >= 0
    eigvals : (..., 3) ascending (variances along the principal axes)
    count : (...,) number of known points
    """
    known = np.isfinite(z)
    w = known.astype(np.float64)
    zw = np.where(known, z, 0.0).astype(np.float64, copy=False)
    # all moments in two matrix products over the flattened point sets (one pass over z
    # each, instead of one matrix-vector product per moment): about 3x faster
    lead = z.shape[:-1]
    w2, zw2 = w.reshape(-1, z.shape[-1]), zw.reshape(-1, z.shape[-1])
    ones = np.ones_like(ox, dtype=np.float64)
    mw = w2 @ np.stack([ones, ox, oy, ox * ox, ox * oy, oy * oy], 1)
    mzw = zw2 @ np.stack([ones, ox, oy], 1)
    s0 = mw[:, 0].reshape(lead)
    inv = 1.0 / np.maximum(s0, 1)
    sx, sy, sxx, sxy, syy = (mw[:, k].reshape(lead) for k in range(1, 6))
    sz, sxz, syz = (mzw[:, k].reshape(lead) for k in range(3))
    mx, my, mz = sx * inv, sy * inv, sz * inv
    cxx = sxx * inv - mx * mx
    cxy = sxy * inv - mx * my
    cyy = syy * inv - my * my
    cxz = sxz * inv - mx * mz
    cyz = syz * inv - my * mz
    czz = np.einsum("np,np->n", zw2, zw2).reshape(lead) * inv - mz * mz
    cov = np.stack(
        [
            np.stack([cxx, cxy, cxz], -1),
            np.stack([cxy, cyy, cyz], -1),
            np.stack([cxz, cyz, czz], -1),
        ],
        -2,
    )
    vals, vecs = np.linalg.eigh(cov)
    n = vecs[..., :, 0]
    n = np.where(n[..., 2:3] < 0, -n, n)
    return np.stack([mx, my, mz], -1), n, vals, s0


def _roll_pitch(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) of planes with these normals, in the strip frame.

    For the plane ``z = a x + b y`` (x across to the right, y forward) roll = atan(a) and
    pitch = atan(b): positive pitch climbs, positive roll rises to the right.
    """
    nz = np.maximum(normal[..., 2], 1e-12)
    return np.arctan(-normal[..., 0] / nz), np.arctan(-normal[..., 1] / nz)


def upd_features(strips, *, step: int = 2) -> np.ndarray:
    """Overall roll, pitch (degrees) and PCA roughness (m) of each strip.

    One plane per strip by PCA over its known cells (every ``step``-th row and column);
    the PCA roughness is the RMS distance of those cells to the plane (the square root of
    the smallest covariance eigenvalue).

    Returns
    -------
    (N, 3) float64: roll_deg, pitch_deg, roughness_m; NaN-free (unknown strips give 0).
    """
    X = _check_strips(strips)
    X = (X - start_heights(X)[:, None, None])[:, ::step, ::step]
    r, c = np.mgrid[0 : X.shape[1], 0 : X.shape[2]]
    y = ((r * step + 0.5) * RESOLUTION).ravel()
    x = ((c * step + 0.5) * RESOLUTION).ravel()
    out = np.zeros((len(X), 3))
    for lo in range(0, len(X), 512):
        z = X[lo : lo + 512].reshape(-1, x.size).astype(np.float64)
        _, n, vals, cnt = _masked_plane(z, x, y)
        roll, pitch = _roll_pitch(n)
        feats = np.stack(
            [np.degrees(roll), np.degrees(pitch), np.sqrt(np.maximum(vals[:, 0], 0))], 1
        )
        out[lo : lo + 512] = np.where((cnt >= 3)[:, None], feats, 0.0)
    return out


@dataclass(frozen=True)
class RoughnessParams:
    """Roughness indicator after Krüsi et al. (2017), thesis Table 6.1 (metres, degrees).

    At every ``sample_step``-th row and column (0.5 m), skipping ``border_m`` at the borders,
    a plane is fitted by PCA to the known cells within ``r_plane_m`` (every
    ``plane_step``-th cell); the local roughness is the largest distance to that plane of the
    cells within ``r_res_m`` of the sample point, plus ``f_eta`` times the plane's surface
    variation eta = lambda_min / (lambda_1 + lambda_2 + lambda_3). A sample whose plane rolls or
    pitches beyond ``max_roll_pitch_deg``, or whose roughness exceeds ``roughness_max_m``,
    counts as ``roughness_max_m`` (unsafe). The strip's indicator is the worst sample.

    The residual "sphere" of radius ``r_res_m`` is taken as a vertical cylinder (a disk of
    cells): a 2.5-D map has one height per cell, and measuring in 3-D would drop the tops of
    obstacles taller than ``r_res_m``, the very points roughness must catch.
    """

    sample_step: int = 10
    border_m: float = 1.0
    r_plane_m: float = 1.0
    plane_step: int = 2
    r_res_m: float = 0.3
    f_eta: float = 0.0
    max_roll_pitch_deg: float = 90.0
    roughness_max_m: float = 1.0

    def validate(self) -> None:
        """Raise :class:`~locmap.errors.ConfigError` for a parameter out of range."""
        if not (isinstance(self.sample_step, int) and self.sample_step >= 1):
            raise ConfigError(f"sample_step: must be an integer >= 1, got {self.sample_step!r}")
        if not (isinstance(self.plane_step, int) and self.plane_step >= 1):
            raise ConfigError(f"plane_step: must be an integer >= 1, got {self.plane_step!r}")
        for k in ("border_m", "r_plane_m", "r_res_m", "roughness_max_m", "max_roll_pitch_deg"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0) and not (k == "border_m" and v == 0):
                raise ConfigError(f"{k}: must be > 0, got {v!r}")
        if not (np.isfinite(self.f_eta) and self.f_eta >= 0):
            raise ConfigError(f"f_eta: must be >= 0, got {self.f_eta!r}")


def _disk(radius_cells: float, step: int) -> np.ndarray:
    r = int(np.floor(radius_cells))
    r -= r % step
    d = np.arange(-r, r + 1, step)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    keep = dr**2 + dc**2 <= radius_cells**2 + 1e-9
    return np.stack([dr[keep], dc[keep]], 1)


def local_terrain(strips, params: RoughnessParams | None = None) -> dict[str, np.ndarray]:
    """Local planes and roughness at the sample points of the roughness indicator.

    Parameters
    ----------
    strips : (N, 170, 80) float, metres, NaN = unknown
    params : RoughnessParams, optional

    Returns
    -------
    dict with
        ``rows`` (R,), ``cols`` (C,) the sample cells;
        ``roll_deg``, ``pitch_deg``, ``roughness_m`` (N, R, C): NaN where fewer than 3 plane
        cells or no residual cell is known;
        ``cost_m`` (N, R, C): the roughness with the unsafe rule applied (NaN as above).
    """
    p = params or RoughnessParams()
    p.validate()
    X = _check_strips(strips)
    border = round(p.border_m / RESOLUTION)
    rows = np.arange(border, _ROWS - border + 1, p.sample_step)
    cols = np.arange(border, _COLS - border + 1, p.sample_step)
    rows = rows[rows < _ROWS]
    cols = cols[cols < _COLS]
    plane_off = _disk(p.r_plane_m / RESOLUTION, p.plane_step)
    res_off = _disk(p.r_res_m / RESOLUTION, 1)
    pad = int(max(np.abs(plane_off).max(), np.abs(res_off).max()))
    sr, sc = np.meshgrid(rows, cols, indexing="ij")
    sr, sc = sr.ravel(), sc.ravel()
    # heights relative to the start keep the moments' cancellation harmless at any altitude
    X = X - start_heights(X)[:, None, None]

    def gather(Z, off):
        ri = sr[:, None] + off[None, :, 0] + pad
        ci = sc[:, None] + off[None, :, 1] + pad
        return Z[:, ri, ci].astype(np.float64)  # (n, S, P)

    # offsets from the sample point: x across (columns), y forward (rows)
    px, py = plane_off[:, 1] * RESOLUTION, plane_off[:, 0] * RESOLUTION
    rx, ry = res_off[:, 1] * RESOLUTION, res_off[:, 0] * RESOLUTION
    shape = (len(X), len(rows), len(cols))
    out = {k: np.full(shape, np.nan) for k in ("roll_deg", "pitch_deg", "roughness_m", "cost_m")}
    for lo in range(0, len(X), 256):
        Z = np.pad(X[lo : lo + 256], ((0, 0), (pad, pad), (pad, pad)), constant_values=np.nan)
        m = len(Z)
        c, n, vals, cnt = _masked_plane(gather(Z, plane_off), px, py)
        roll, pitch = _roll_pitch(n)
        zr = gather(Z, res_off)
        dist = np.abs(
            (rx - c[..., 0:1]) * n[..., 0:1]
            + (ry - c[..., 1:2]) * n[..., 1:2]
            + (zr - c[..., 2:3]) * n[..., 2:3]
        )
        known_r = np.isfinite(zr)
        with np.errstate(invalid="ignore"):
            res = np.where(known_r.any(-1), np.where(known_r, dist, -np.inf).max(-1), np.nan)
            eta = vals[..., 0] / np.maximum(vals.sum(-1), 1e-300)
        rough = res + p.f_eta * eta
        valid = (cnt >= 3) & np.isfinite(rough)
        rough = np.where(valid, rough, np.nan)
        roll_d = np.where(valid, np.degrees(roll), np.nan)
        pitch_d = np.where(valid, np.degrees(pitch), np.nan)
        with np.errstate(invalid="ignore"):
            unsafe = (
                (np.abs(roll_d) > p.max_roll_pitch_deg)
                | (np.abs(pitch_d) > p.max_roll_pitch_deg)
                | (rough > p.roughness_max_m)
            )
        cost = np.where(unsafe, p.roughness_max_m, rough)
        sl = slice(lo, lo + m)
        out["roll_deg"][sl] = roll_d.reshape(m, *shape[1:])
        out["pitch_deg"][sl] = pitch_d.reshape(m, *shape[1:])
        out["roughness_m"][sl] = rough.reshape(m, *shape[1:])
        out["cost_m"][sl] = cost.reshape(m, *shape[1:])
    out["rows"], out["cols"] = rows, cols
    return out


def roughness_indicator(strips, params: RoughnessParams | None = None) -> np.ndarray:
    """The strip's roughness indicator: its worst sample's cost (:func:`local_terrain`).

    Returns
    -------
    (N,) float64; ``roughness_max_m`` for a strip with no valid sample (nothing known).
    """
    p = params or RoughnessParams()
    cost = local_terrain(strips, p)["cost_m"].reshape(len(strips), -1)
    known = np.isfinite(cost)
    worst = np.where(known, cost, -np.inf).max(1)
    return np.where(known.any(1), worst, p.roughness_max_m)
