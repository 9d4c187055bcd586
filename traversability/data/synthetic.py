"""Synthetic strips with a learnable, physically plausible label.

Real strips come from physics trials on a simulated world (the trial-collection issue). Until
those exist, and for fast tests, :func:`make_synthetic_strips` draws terrain patches with the
features that decide a real traversal: an overall slope, smooth undulation, fine roughness,
rocks, craters and ledges. The label is computed *from the drawn heights*, with rules that
follow the rover's geometry (NASA SRC scout: track 1.873 m, wheelbase 1.575 m, wheel radius
0.275 m), so that a model that reads the strip well can learn it:

- a wheel cannot climb a rise steeper than ``climb_max_m`` within 0.3 m of its track
  (``timeout``; ``heading`` when only one side is blocked, because the rover then yaws);
- the belly hits terrain standing ``clearance_m`` above the wheel tracks (``timeout``);
- the rover tips over on a side slope between the tracks above ``tip_deg`` or a drop deeper
  than ``drop_max_m`` (``overturn``);
- it stalls on an uphill pitch above ``pitch_max_deg`` (``timeout``).

Each strip's limits are scaled by a random "capability" factor (log-normal, ``jitter``), as
wheel slip and contact vary between real trials, so that no model reaches 100 % accuracy.
The time of a successful traversal grows with the uphill slope, the fine roughness in the
tracks and the rises climbed below the limit; times lie mostly between 3.5 and 8 s. Rocks and
craters away from the tracks do not matter, which a whole-strip statistic cannot see.

With the default parameters about 90 % of the strips are traversable, close to the thesis'
lunar world (90.9 %).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from locmap.errors import ConfigError
from locmap.geometry import wrap_angle
from traversability.data.dataset import (
    BACK_MARGIN_M,
    DRIVE_DISTANCE_M,
    FAIL_TYPES,
    RESOLUTION,
    ROVER_LENGTH_M,
    STRIP_SHAPE,
    TRACK_WIDTH_M,
    StripDataset,
)

__all__ = ["SyntheticParams", "label_strips", "make_separable_strips", "make_synthetic_strips"]

_ROWS, _COLS = STRIP_SHAPE
_Y = (np.arange(_ROWS) + 0.5) * RESOLUTION  # cell centres along the driving direction
_X = (np.arange(_COLS) + 0.5) * RESOLUTION  # across, left to right
_CENTRE_Y0 = BACK_MARGIN_M + ROVER_LENGTH_M / 2  # rover centre at the start
_WHEELBASE = 1.5748
_WHEEL_RADIUS = 0.275
# rows the wheels roll over: rear wheel at the start to front wheel at the end, plus a radius
_WHEEL_ROWS = (_Y >= _CENTRE_Y0 - _WHEELBASE / 2 - _WHEEL_RADIUS) & (
    _Y <= _CENTRE_Y0 + DRIVE_DISTANCE_M + _WHEELBASE / 2 + _WHEEL_RADIUS
)
_HALF_WHEEL_WIDTH = 0.15
_LEFT = np.abs(_X - (2.0 - TRACK_WIDTH_M / 2)) <= _HALF_WHEEL_WIDTH
_RIGHT = np.abs(_X - (2.0 + TRACK_WIDTH_M / 2)) <= _HALF_WHEEL_WIDTH
_BODY = np.abs(_X - 2.0) <= TRACK_WIDTH_M / 2 - 2 * _HALF_WHEEL_WIDTH
_RISE_ROWS = 6  # 0.3 m: the horizontal extent of a wheel's contact with a step


@dataclass(frozen=True)
class SyntheticParams:
    """Terrain and rover parameters of :func:`make_synthetic_strips` (SI units, degrees)."""

    pitch_std_deg: float = 7.0
    roll_std_deg: float = 6.0
    undulation_max_m: float = 0.15
    roughness_median_m: float = 0.008
    rocks_per_strip: float = 0.8
    rock_radius_m: tuple[float, float] = (0.08, 0.45)
    crater_probability: float = 0.25
    crater_radius_m: tuple[float, float] = (0.5, 2.2)
    ledge_probability: float = 0.04
    climb_max_m: float = 0.2
    clearance_m: float = 0.35
    tip_deg: float = 30.0
    drop_max_m: float = 0.5
    pitch_max_deg: float = 22.0
    jitter: float = 0.12
    time_noise: float = 0.04

    def validate(self) -> None:
        """Raise :class:`~locmap.errors.ConfigError` for a parameter out of range."""
        for k, v in asdict(self).items():
            vals = v if isinstance(v, tuple) else (v,)
            if not all(np.isfinite(x) and x >= 0 for x in vals):
                raise ConfigError(f"SyntheticParams.{k}: must be finite and >= 0, got {v!r}")
        for k in ("rock_radius_m", "crater_radius_m"):
            lo, hi = getattr(self, k)
            if not 0 < lo <= hi:
                raise ConfigError(f"SyntheticParams.{k}: need 0 < low <= high, got {(lo, hi)}")
        if not (self.crater_probability <= 1 and self.ledge_probability <= 1):
            raise ConfigError("SyntheticParams: probabilities must be <= 1")


def _smooth_field(rng: np.random.Generator, n: int, sigma_cells: float) -> np.ndarray:
    """(n, 170, 80) Gaussian random fields of unit standard deviation.

    White noise smoothed by a Gaussian kernel of ``sigma_cells``.

    Drawn in the Fourier domain: white noise has independent complex Gaussian coefficients, so
    drawing only the coefficients that the kernel passes (gain > 1e-3) gives the same
    distribution up to the normalisation, and costs far less for long correlation lengths.
    """
    from scipy import fft

    fy = fft.fftfreq(_ROWS)[:, None]
    fx = fft.rfftfreq(_COLS)[None, :]
    gain = np.exp(-2 * (np.pi * sigma_cells) ** 2 * (fx**2 + fy**2)).astype(np.float32)
    keep = gain > 1e-3
    g = gain[keep]
    out = np.empty((n, _ROWS, _COLS), np.float32)
    for lo in range(0, n, 512):
        m = min(n, lo + 512) - lo
        coef = np.zeros((m, *gain.shape), np.complex64)
        re = rng.standard_normal((m, g.size), dtype=np.float32)
        im = rng.standard_normal((m, g.size), dtype=np.float32)
        coef[:, keep] = (re + 1j * im) * g
        out[lo : lo + m] = fft.irfft2(coef, s=(_ROWS, _COLS))
    out /= out.std(axis=(1, 2), keepdims=True) + 1e-12
    return out


def _draw_terrain(
    rng: np.random.Generator, n: int, p: SyntheticParams
) -> tuple[np.ndarray, np.ndarray]:
    """Heights (n, 170, 80) float32 with the start near 0, and the drawn pitch (n,) in rad."""
    pitch = np.deg2rad(np.clip(rng.normal(0, p.pitch_std_deg, n), -35, 35))
    roll = np.deg2rad(np.clip(rng.normal(0, p.roll_std_deg, n), -35, 35))
    z = (
        np.tan(pitch)[:, None, None] * (_Y[None, :, None] - _CENTRE_Y0)
        + np.tan(roll)[:, None, None] * (_X[None, None, :] - 2.0)
    ).astype(np.float32)
    undulation = rng.uniform(0, p.undulation_max_m, n).astype(np.float32)
    z += undulation[:, None, None] * _smooth_field(rng, n, 30.0)
    rough = p.roughness_median_m * rng.lognormal(0.0, 0.6, n).astype(np.float32)
    z += rough[:, None, None] * _smooth_field(rng, n, 1.2)
    yy, xx = _Y[:, None], _X[None, :]
    for i in range(n):
        for _ in range(rng.poisson(p.rocks_per_strip)):
            a = rng.uniform(*p.rock_radius_m)
            h = a * rng.uniform(0.35, 1.0)
            cy, cx = rng.uniform(0, 8.5), rng.uniform(0, 4.0)
            r0, r1 = max(0, int((cy - a) / RESOLUTION)), min(_ROWS, int((cy + a) / RESOLUTION) + 2)
            c0, c1 = max(0, int((cx - a) / RESOLUTION)), min(_COLS, int((cx + a) / RESOLUTION) + 2)
            d2 = ((yy[r0:r1] - cy) ** 2 + (xx[:, c0:c1] - cx) ** 2) / a**2
            z[i, r0:r1, c0:c1] += h * np.sqrt(np.clip(1 - d2, 0, None))
        if rng.random() < p.crater_probability:
            rad = rng.uniform(*p.crater_radius_m)
            depth = rad * rng.uniform(0.08, 0.35)
            cy, cx = rng.uniform(-1, 9.5), rng.uniform(-1, 5.0)
            d = np.sqrt((yy - cy) ** 2 + (xx - cx) ** 2) / rad
            bowl = np.where(d < 1, -depth * (1 - d**2), 0.0)
            rim = 0.25 * depth * np.exp(-(((d - 1) / 0.3) ** 2))
            z[i] += (bowl + rim).astype(np.float32)
        if rng.random() < p.ledge_probability:
            at = rng.uniform(2.5, 7.5)
            h = rng.choice([-1, 1]) * rng.uniform(0.1, 0.6)
            width = rng.uniform(0.02, 0.15)
            z[i] += (h / (1 + np.exp(-(yy - at) / width))).astype(np.float32) * np.ones_like(xx)
    return z, pitch


def _rise(profile: np.ndarray) -> np.ndarray:
    """Largest uphill rise (n,) of (n, R) profiles within :data:`_RISE_ROWS` rows."""
    best = np.zeros(len(profile), np.float32)
    for d in range(1, _RISE_ROWS + 1):
        best = np.maximum(best, (profile[:, d:] - profile[:, :-d]).max(1))
    return best


def label_strips(
    z: np.ndarray, *, params: SyntheticParams | None = None, seed: int | None = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The synthetic rover's outcome on height strips (see the module docstring).

    Parameters
    ----------
    z : (N, 170, 80) float
        True heights (no NaN).
    params : SyntheticParams, optional
    seed : int or None
        Draws the per-strip capability factors and the time noise.

    Returns
    -------
    success : (N,) bool
    time_s : (N,) float32, NaN for failures
    fail_type : (N,) int8, indices into FAIL_TYPES
    """
    p = params or SyntheticParams()
    rng = np.random.default_rng(seed)
    z = np.asarray(z, np.float32)
    n = len(z)
    cap = rng.lognormal(0.0, p.jitter, n).astype(np.float32)
    rows = z[:, _WHEEL_ROWS]
    left, right = rows[:, :, _LEFT].max(2), rows[:, :, _RIGHT].max(2)
    rise_l, rise_r = _rise(left), _rise(right)
    drop = np.maximum(_rise(left[:, ::-1]), _rise(right[:, ::-1]))
    ground = 0.5 * (left + right)
    belly = (rows[:, :, _BODY].max(2) - ground).max(1)
    side = np.degrees(np.arctan(np.abs(left - right).max(1) / TRACK_WIDTH_M))
    # overall pitch: least-squares slope of the mean track height along the driving direction
    y = _Y[_WHEEL_ROWS] - _Y[_WHEEL_ROWS].mean()
    slope = (ground - ground.mean(1, keepdims=True)) @ y / (y @ y)
    pitch_deg = np.degrees(np.arctan(slope))

    climb = p.climb_max_m * cap
    block_l, block_r = rise_l > climb, rise_r > climb
    fail = np.zeros(n, np.int8)
    fail[pitch_deg > p.pitch_max_deg * cap] = FAIL_TYPES.index("timeout")
    fail[belly > p.clearance_m * cap] = FAIL_TYPES.index("timeout")
    fail[block_l ^ block_r] = FAIL_TYPES.index("heading")
    fail[block_l & block_r] = FAIL_TYPES.index("timeout")
    fail[(side > p.tip_deg * cap) | (drop > p.drop_max_m * cap)] = FAIL_TYPES.index("overturn")
    success = fail == 0

    # time: straight drive plus the acceleration to 1.5 m/s, slowed by what the wheels climb
    # the spread of the track slope about its mean: roughness, not the overall incline
    rough = 0.5 * (np.diff(left, axis=1).std(1) + np.diff(right, axis=1).std(1)) / RESOLUTION
    t = (
        DRIVE_DISTANCE_M / 1.5
        + 0.3
        + 8.0 * np.clip(slope, 0, None)
        + 6.0 * rough
        + 6.0 * (np.clip(rise_l - 0.03, 0, None) + np.clip(rise_r - 0.03, 0, None))
    )
    t = t * rng.lognormal(0.0, p.time_noise, n)
    time_s = np.where(success, t, np.nan).astype(np.float32)
    return success, time_s, fail


def make_synthetic_strips(
    n: int = 1000,
    *,
    seed: int | None = 0,
    params: SyntheticParams | None = None,
    variance: bool = False,
    unknown_fraction: float = 0.0,
) -> StripDataset:
    """A seeded StripDataset of synthetic terrain strips and their labels.

    Parameters
    ----------
    n : int
        Number of strips.
    seed : int or None
        Same seed, same dataset (bitwise).
    params : SyntheticParams, optional
    variance : bool
        Simulate a map built under localization error: each strip gets a map noise level
        (0 to 5 cm), its heights are observed with that noise and the ``variance`` layer holds
        it; the labels stay those of the true terrain.
    unknown_fraction : float
        Mark about this fraction of cells unknown (NaN), in blobs as occlusions make them.

    Returns
    -------
    StripDataset
        ``world_id = "synthetic-v0"``; starts laid out on a grid of 4 m cells with 8 headings.
    """
    p = params or SyntheticParams()
    p.validate()
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ConfigError(f"n: must be a positive integer, got {n!r}")
    if not 0 <= unknown_fraction < 1:
        raise ConfigError(f"unknown_fraction: must lie in [0, 1), got {unknown_fraction!r}")
    ss = np.random.SeedSequence(seed)
    terrain_ss, label_ss, map_ss = ss.spawn(3)
    z, _ = _draw_terrain(np.random.default_rng(terrain_ss), n, p)
    success, time_s, fail = label_strips(z, params=p, seed=int(label_ss.generate_state(1)[0]))
    rng = np.random.default_rng(map_ss)
    var = None
    if variance:
        sigma = rng.uniform(0.0, 0.05, n).astype(np.float32)
        z = z + sigma[:, None, None] * _smooth_field(rng, n, 1.0)
        var = np.broadcast_to((sigma**2)[:, None, None], z.shape).astype(np.float32)
    if unknown_fraction > 0:
        blobs = _smooth_field(rng, n, 3.0)
        from scipy.stats import norm

        z = np.where(blobs > norm.ppf(1 - unknown_fraction), np.nan, z).astype(np.float32)
        if var is not None:
            var = np.where(np.isnan(z), np.nan, var).astype(np.float32)
    n_cells = -(-n // 8)
    width = int(np.ceil(np.sqrt(n_cells)))
    cell_idx = np.arange(n) // 8
    cell = np.stack([cell_idx // width, cell_idx % width], 1)
    heading = np.arange(n) % 8
    yaw = wrap_angle(heading * np.pi / 4)
    start = np.stack([cell[:, 1] * 4.0 + 2.0, cell[:, 0] * 4.0 + 2.0, yaw], 1)
    return StripDataset(
        strips=z.astype(np.float32),
        variance=var,
        success=success,
        time_s=time_s,
        fail_type=fail,
        start_pose=start,
        trial_id=np.arange(n, dtype=np.int64),
        cell=cell,
        heading_index=heading,
        world_id="synthetic-v0",
        map_id=f"synthetic(seed={seed})",
        localizer="truth" if not variance else "synthetic-noise",
        extra={"generator": "traversability.synthetic", "params": asdict(p)},
    )


def make_separable_strips(n: int = 8, *, seed: int | None = 0) -> StripDataset:
    """A tiny, clearly separable set, for overfitting checks of models.

    Half gentle terrain (traversable), half a 0.6 m wall across the path (not traversable),
    alternating.
    """
    rng = np.random.default_rng(seed)
    z = (0.01 * rng.standard_normal((n, _ROWS, _COLS))).astype(np.float32)
    success = np.arange(n) % 2 == 0
    wall_row = rng.integers(80, 130, n)
    for i in np.flatnonzero(~success):
        z[i, wall_row[i] : wall_row[i] + 8] += 0.6
    time_s = np.where(success, 3.5 + rng.uniform(0, 2, n), np.nan).astype(np.float32)
    fail = np.where(success, 0, FAIL_TYPES.index("timeout")).astype(np.int8)
    return StripDataset(
        strips=z,
        success=success,
        time_s=time_s,
        fail_type=fail,
        start_pose=np.stack([np.arange(n) * 4.0 + 2, np.full(n, 2.0), np.zeros(n)], 1),
        trial_id=np.arange(n),
        cell=np.stack([np.zeros(n, int), np.arange(n)], 1),
        heading_index=np.zeros(n, int),
        world_id="separable",
    )
