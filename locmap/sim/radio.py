"""The radio: RSSI of the world's anchors.

Log-distance path loss with spatially correlated log-normal shadowing fixed by the world
seed, per-reading noise, NaN below the receiver's sensitivity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from locmap.sim.registry import _non_negative, _positive

__all__ = ["RadioConfig", "RadioModel"]


@dataclass(frozen=True)
class RadioConfig:
    """The RSSI receiver and the propagation model.

    ``P = p0_dbm - 10 exponent log10(d / 1 m) + shadowing + noise``; readings below
    ``sensitivity_dbm`` are NaN (not heard). Shadowing (standard deviation and decorrelation
    distance) is a property of the world (``WorldSpec.radio``); ``shadowing`` switches it off.
    """

    enabled: bool = True
    rate_hz: float = 2.0
    p0_dbm: float = -40.0
    exponent: float = 2.5
    noise: bool = True
    noise_db: float = 2.0
    shadowing: bool = True
    sensitivity_dbm: float = -100.0
    antenna_height_m: float = 1.0

    def __post_init__(self) -> None:
        _positive("radio", rate_hz=self.rate_hz, exponent=self.exponent)
        _non_negative("radio", noise_db=self.noise_db, antenna_height_m=self.antenna_height_m)


class RadioModel:
    """RSSI of a world's anchors with log-normal shadowing.

    Shadowing: each anchor has its own zero-mean Gaussian field in dB over the ground plane,
    standard deviation ``shadowing_db`` and correlation ``exp(-distance / decorrelation_m)``
    (Gudmundson's model), drawn once from the world seed as random Fourier features: the
    spectral density of the exponential kernel in 2-D is a bivariate Cauchy, so frequencies
    ``z / (L |g|)`` with ``z ~ N(0, I2)``, ``g ~ N(0, 1)``. Hand-written because the field must be
    evaluable at any point (track and survey agree), which grid-based generators are not,
    and scikit-learn's ``RBFSampler`` only samples the Gaussian kernel.

    Parameters
    ----------
    anchors : (A, 3) array_like
    config : RadioConfig
    shadowing_db, decorrelation_m : float
        From ``WorldSpec.radio``.
    seed : int
        The world seed (fixes the field).
    n_features : int
        Random Fourier features per anchor.
    """

    def __init__(
        self,
        anchors,
        config: RadioConfig | None = None,
        *,
        shadowing_db: float = 4.0,
        decorrelation_m: float = 8.0,
        seed: int = 0,
        n_features: int = 256,
    ):
        from locmap.sim.relief import _TAG_SHADOWING, world_rng

        self.anchors = np.asarray(anchors, dtype=float).reshape(-1, 3)
        self.config = config or RadioConfig()
        self.shadowing_db = float(shadowing_db) if self.config.shadowing else 0.0
        a = self.anchors.shape[0]
        rng = world_rng(seed, _TAG_SHADOWING)
        z = rng.standard_normal((a, n_features, 2))
        g = np.abs(rng.standard_normal((a, n_features, 1)))
        self._omega = z / (float(decorrelation_m) * np.maximum(g, 1e-12))
        self._phase = rng.uniform(0.0, 2.0 * math.pi, (a, n_features))
        self._scale = math.sqrt(2.0 / n_features)

    @classmethod
    def for_terrain(cls, terrain, config: RadioConfig | None = None) -> RadioModel:
        """The radio model of a :class:`~locmap.sim.terrain.Terrain`'s anchors and seed."""
        rs = terrain.spec.radio
        return cls(
            terrain.anchors,
            config,
            shadowing_db=rs.shadowing_db,
            decorrelation_m=rs.decorrelation_m,
            seed=terrain.spec.seed,
        )

    def shadowing(self, xy) -> np.ndarray:
        """Shadowing (P, A) in dB at ground points ``xy (P, 2)``."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.zeros((xy.shape[0], self.anchors.shape[0]))
        if self.shadowing_db == 0:
            return out
        for k in range(self.anchors.shape[0]):
            arg = xy @ self._omega[k].T + self._phase[k]
            out[:, k] = self._scale * np.cos(arg).sum(axis=1)
        return self.shadowing_db * out

    def mean_dbm(self, xyz) -> np.ndarray:
        """Path loss plus shadowing (P, A) at receiver positions ``xyz (P, 3)``, no noise."""
        xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
        d = np.linalg.norm(xyz[:, None, :] - self.anchors[None], axis=2)
        cfg = self.config
        loss = cfg.p0_dbm - 10.0 * cfg.exponent * np.log10(np.maximum(d, 0.1))
        return loss + self.shadowing(xyz[:, :2])

    def read(self, xyz, rng: np.random.Generator | None) -> np.ndarray:
        """Readings (P, A) in dBm with per-reading noise; NaN below the sensitivity."""
        m = self.mean_dbm(xyz)
        cfg = self.config
        if rng is not None and cfg.noise:
            m = m + cfg.noise_db * rng.standard_normal(m.shape)
        m[m < cfg.sensitivity_dbm] = np.nan
        return m
