"""SensorLog: what the rover sensed during one exploration run, and its HDF5 file.

One file per run, laid out as DESIGN.md says::

    /meta             attrs: format_version, world_id, seed, config (JSON), noise (JSON)
    /truth            t (N,), xyz (N, 3), quat_xyzw (N, 4)
    /odom             t (N,), delta (N, 3)          dx, dy, dyaw in the previous base frame
    /imu              rpy (N, 3), gyro (N, 3)
    /landmarks        step, range, bearing, id (M,)  ragged over steps; id -1 = unknown;
                      elevation (M,) from format 2 on (absent: a planar log)
    /world/landmarks  (L, 2) or (L, 3) true positions, for evaluation only
    /rssi             values (N, A) dBm, NaN = not heard; anchors (A, 3)
    /frames           step (F,), depth (F, H, W) uint16 mm (0 = no return), K (3, 3),
                      T_base_cam (4, 4)                                   [optional group]
    /survey           xy (S, 2), rssi (S, A) dBm: the world's RSSI fingerprint survey, true
                      positions with readings, for training RSSI networks [optional group]

All streams share the step index: row i of truth, odom, imu and rssi belongs to time t[i].
Datasets are chunked and gzip-compressed and carry no timestamps (``track_times=False``), so
the same log gives the same bytes; files are written atomically (:mod:`locmap._hdf5`).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from locmap._hdf5 import (
    create_dataset,
    get_member,
    has_member,
    open_h5,
    read_bool_attr,
    read_dataset,
    read_int_attr,
    read_json_attr,
    read_str_attr,
    write_h5,
)
from locmap._io import single_line
from locmap.errors import DatasetFormatError, InputError

__all__ = [
    "FORMAT_VERSION",
    "READABLE_VERSIONS",
    "DepthFrames",
    "LandmarkObservations",
    "SensorLog",
    "SensorNoise",
    "as_noise",
    "read_sensorlog",
    "write_sensorlog",
]

#: Version of the HDF5 layout; readers refuse other versions.
FORMAT_VERSION = 2

#: Versions :func:`read_sensorlog` reads: 1 has no landmark elevation (planar mode).
READABLE_VERSIONS = (1, 2)


@dataclass(frozen=True)
class SensorNoise:
    """Noise model of the logged sensors (standard deviations), stored with the log.

    Odometry noise per step is proportional to the motion of that step, as in the
    odometry motion models of Thrun et al. (2005): ``std_xy = odom_xy_per_m * d + odom_floor_m``
    and ``std_yaw = odom_yaw_per_rad * |dyaw| + odom_yaw_per_m * d + odom_floor_rad``, with
    ``d`` the step's distance. Localizers use it to grow their covariances.

    ``odom_lateral_per_m`` is the sideways (base y) term when it differs from the forward
    one (``None``: the same as ``odom_xy_per_m``; ``0``: no lateral noise, as the
    PythonRobotics scenarios). ``landmark_elevation_rad`` is the elevation noise of the
    range-bearing-elevation landmark sensor (format-2 logs).
    """

    odom_xy_per_m: float = 0.02
    odom_yaw_per_rad: float = 0.02
    odom_yaw_per_m: float = 0.005
    odom_floor_m: float = 1e-4
    odom_floor_rad: float = 1e-4
    imu_rp_rad: float = 0.002
    gyro_rad_s: float = 0.002
    landmark_range_m: float = 0.05
    landmark_bearing_rad: float = 0.01
    rssi_db: float = 2.0
    landmark_elevation_rad: float = 0.01
    odom_lateral_per_m: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == "odom_lateral_per_m":
                continue
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise InputError(f"SensorNoise.{f.name}: must be a finite number >= 0, got {v!r}")

    def odom_std(self, delta) -> np.ndarray:
        """Standard deviations ``(..., 3)`` of odometry increments ``delta (..., 3)``."""
        delta = np.asarray(delta, dtype=float)
        if delta.shape == (3,):  # one increment (a filter's step): Python floats, same values
            dx, dy, dyaw = delta.tolist()
            d = float(np.hypot(dx, dy))
            s_xy = self.odom_xy_per_m * d + self.odom_floor_m
            s_lat = s_xy if self.odom_lateral_per_m is None else self.odom_lateral_per_m * d
            s_yaw = (
                self.odom_yaw_per_rad * abs(dyaw) + self.odom_yaw_per_m * d + self.odom_floor_rad
            )
            return np.array([s_xy, s_lat, s_yaw])
        d = np.hypot(delta[..., 0], delta[..., 1])
        s_xy = self.odom_xy_per_m * d + self.odom_floor_m
        s_lat = s_xy if self.odom_lateral_per_m is None else self.odom_lateral_per_m * d
        s_yaw = (
            self.odom_yaw_per_rad * np.abs(delta[..., 2])
            + self.odom_yaw_per_m * d
            + self.odom_floor_rad
        )
        return np.stack([s_xy, s_lat, s_yaw], axis=-1)

    def odom_cov(self, delta) -> np.ndarray:
        """Covariance (3, 3) of one odometry increment ``delta (3,)``."""
        return np.diag(self.odom_std(delta) ** 2)


def as_noise(noise) -> SensorNoise:
    """A :class:`SensorNoise` from None (the defaults), a SensorNoise or a TOML table.

    Raises
    ------
    ConfigError
        A table with unknown fields or bad values, or another type.
    """
    from locmap.errors import ConfigError

    if noise is None:
        return SensorNoise()
    if isinstance(noise, SensorNoise):
        return noise
    if isinstance(noise, dict):
        try:
            return SensorNoise(**noise)
        except TypeError as exc:
            raise ConfigError(f"noise: {exc}") from None
    raise ConfigError(f"noise: expected a SensorNoise or a table of its fields, got {noise!r}")


@dataclass(eq=False)
class LandmarkObservations:
    """Range-bearing landmark observations, ragged over steps (sorted by step).

    Parameters
    ----------
    step : (M,) int64
        Index of the step each observation belongs to, non-decreasing.
    range_m : (M,) float64
    bearing_rad : (M,) float64
        In the base frame, counter-clockwise from its x axis.
    id : (M,) int64
        Landmark identity, -1 when the association is unknown.
    elevation_rad : (M,) float64 or None
        Angle of the landmark above the horizontal plane through the base origin; None in a
        planar log (format 1).

    Notes
    -----
    The sensor reports in the *levelled* base frame (the base frame turned by the IMU's
    roll and pitch back to the horizontal): ``range_m`` is the horizontal distance,
    ``bearing_rad`` the heading-relative angle in the horizontal plane and
    ``elevation_rad = atan2(dz, range_m)``, so a planar filter reads the first two as
    before and a 3-D one adds the third.
    """

    step: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    range_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bearing_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    id: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    elevation_rad: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.step = np.asarray(self.step, dtype=np.int64).reshape(-1)
        self.range_m = np.asarray(self.range_m, dtype=np.float64).reshape(-1)
        self.bearing_rad = np.asarray(self.bearing_rad, dtype=np.float64).reshape(-1)
        self.id = np.asarray(self.id, dtype=np.int64).reshape(-1)
        if self.elevation_rad is not None:
            self.elevation_rad = np.asarray(self.elevation_rad, dtype=np.float64).reshape(-1)

    @property
    def has_elevation(self) -> bool:
        """Whether the observations carry elevation (a format-2, 3-D log)."""
        return self.elevation_rad is not None

    def __len__(self) -> int:
        return int(self.step.shape[0])


@dataclass(eq=False)
class DepthFrames:
    """Depth images of the rover's camera.

    Parameters
    ----------
    step : (F,) int64
        Step index of each frame.
    depth_mm : (F, H, W) uint16
        Depth along the optical axis in millimetres, 0 = no return.
    K : (3, 3) float64
        Pinhole intrinsics.
    T_base_cam : (4, 4) float64
        Camera optical frame in the base frame.
    """

    step: np.ndarray
    depth_mm: np.ndarray
    K: np.ndarray
    T_base_cam: np.ndarray

    def __post_init__(self) -> None:
        self.step = np.asarray(self.step, dtype=np.int64).reshape(-1)
        self.depth_mm = np.asarray(self.depth_mm)
        self.K = np.asarray(self.K, dtype=np.float64)
        self.T_base_cam = np.asarray(self.T_base_cam, dtype=np.float64)

    def __len__(self) -> int:
        return int(self.step.shape[0])


@dataclass(eq=False)
class SensorLog:
    """Everything sensed during one run, step-aligned.

    Parameters
    ----------
    t : (N,) float64
        Step times in seconds, strictly increasing.
    truth_xyz : (N, 3) float64
        True base positions (world frame).
    truth_quat_xyzw : (N, 4) float64
        True base orientations.
    odom_delta : (N, 3) float64
        Wheel-odometry increment ``dx, dy, dyaw`` from step i-1 to i in the base frame of
        step i-1; row 0 is zero.
    imu_rpy : (N, 3) float64
        Roll, pitch (measured) and yaw (integrated gyro, drifts) in radians.
    imu_gyro : (N, 3) float64
        Angular rate in the base frame, rad/s.
    landmarks : LandmarkObservations
    world_landmarks : (L, 2) float64
        True landmark positions, for evaluation only.
    rssi_dbm : (N, A) float64
        Received signal strength of each anchor, NaN = not heard.
    rssi_anchors : (A, 3) float64
        Anchor positions.
    frames : DepthFrames or None
    survey_xy : (S, 2) float64 or None
        Positions of the RSSI fingerprint survey (a separate route through the world).
    survey_rssi_dbm : (S, A) float64 or None
        Readings of the ``A`` anchors at those positions, NaN = not heard.
    world_id : str
    seed : int or None
    config : dict
        Resolved configuration that produced the run (JSON-serialisable).
    noise : SensorNoise
    """

    t: np.ndarray
    truth_xyz: np.ndarray
    truth_quat_xyzw: np.ndarray
    odom_delta: np.ndarray
    imu_rpy: np.ndarray
    imu_gyro: np.ndarray
    landmarks: LandmarkObservations = field(default_factory=LandmarkObservations)
    world_landmarks: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    rssi_dbm: np.ndarray | None = None
    rssi_anchors: np.ndarray | None = None
    frames: DepthFrames | None = None
    survey_xy: np.ndarray | None = None
    survey_rssi_dbm: np.ndarray | None = None
    world_id: str = ""
    seed: int | None = None
    config: dict = field(default_factory=dict)
    noise: SensorNoise = field(default_factory=SensorNoise)

    def __post_init__(self) -> None:
        self.validate()

    @property
    def n_steps(self) -> int:
        """Number of steps N (rows of every per-step stream)."""
        return int(self.t.shape[0])

    def __len__(self) -> int:
        return self.n_steps

    def truth_trajectory(self):
        """The true base trajectory as a :class:`~locmap.trajectory.Trajectory`."""
        from locmap.trajectory import Trajectory

        return Trajectory(self.t, self.truth_xyz, self.truth_quat_xyzw)

    def landmark_slices(self) -> np.ndarray:
        """(N + 1,) offsets: observations of step i are ``[off[i], off[i+1])``."""
        return np.searchsorted(self.landmarks.step, np.arange(self.n_steps + 1), side="left")

    def validate(self, path: str | os.PathLike | None = None) -> None:
        """Check shapes, dtypes and values; raise InputError (or DatasetFormatError with path)."""

        def fail(fld: str, msg: str):
            if path is not None:
                raise DatasetFormatError(msg, path=path, field=_H5_NAMES.get(fld, fld))
            raise InputError(f"SensorLog.{fld}: {msg}")

        def arr(name, value, dtype=np.float64):
            try:
                return np.ascontiguousarray(value, dtype=dtype)
            except (TypeError, ValueError):
                fail(name, f"cannot be read as {np.dtype(dtype).name}")

        self.t = arr("t", self.t)
        if self.t.ndim != 1 or self.t.size == 0:
            fail("t", f"expected a non-empty (N,) array, got shape {self.t.shape}")
        n = self.t.size
        if not np.all(np.isfinite(self.t)) or np.any(np.diff(self.t) <= 0):
            fail("t", "timestamps must be finite and strictly increasing")
        for name, width in (
            ("truth_xyz", 3),
            ("truth_quat_xyzw", 4),
            ("odom_delta", 3),
            ("imu_rpy", 3),
            ("imu_gyro", 3),
        ):
            a = arr(name, getattr(self, name))
            if a.shape != (n, width):
                fail(name, f"expected shape ({n}, {width}), got {a.shape}")
            if not np.all(np.isfinite(a)):
                fail(name, f"non-finite value in row {int(np.argwhere(~np.isfinite(a))[0][0])}")
            setattr(self, name, a)
        norms = np.linalg.norm(self.truth_quat_xyzw, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            fail(
                "truth_quat_xyzw", f"quaternion {int(np.argmax(np.abs(norms - 1)))} not unit length"
            )

        lm = self.landmarks
        m = len(lm)
        for name in ("range_m", "bearing_rad", "id"):
            if getattr(lm, name).shape != (m,):
                fail(f"landmarks.{name}", f"expected shape ({m},), got {getattr(lm, name).shape}")
        if m:
            if np.any(np.diff(lm.step) < 0) or lm.step[0] < 0 or lm.step[-1] >= n:
                fail("landmarks.step", f"steps must be sorted and within [0, {n})")
            if not np.all(np.isfinite(lm.range_m)) or np.any(lm.range_m < 0):
                fail("landmarks.range_m", "ranges must be finite and >= 0")
            if not np.all(np.isfinite(lm.bearing_rad)):
                fail("landmarks.bearing_rad", "bearings must be finite")
            if np.any(lm.id < -1):
                fail("landmarks.id", "ids must be >= 0, or -1 for unknown association")
        if lm.elevation_rad is not None:
            if lm.elevation_rad.shape != (m,):
                fail(
                    "landmarks.elevation_rad",
                    f"expected shape ({m},), got {lm.elevation_rad.shape}",
                )
            if not np.all(np.isfinite(lm.elevation_rad)):
                fail("landmarks.elevation_rad", "elevations must be finite")
        self.world_landmarks = arr("world_landmarks", self.world_landmarks)
        if self.world_landmarks.ndim != 2 or self.world_landmarks.shape[1] not in (2, 3):
            fail(
                "world_landmarks",
                f"expected shape (L, 2) or (L, 3), got {self.world_landmarks.shape}",
            )

        if (self.rssi_dbm is None) != (self.rssi_anchors is None):
            fail("rssi_dbm", "rssi_dbm and rssi_anchors must be given together")
        if self.rssi_dbm is not None:
            self.rssi_anchors = arr("rssi_anchors", self.rssi_anchors)
            if self.rssi_anchors.ndim != 2 or self.rssi_anchors.shape[1] != 3:
                fail("rssi_anchors", f"expected shape (A, 3), got {self.rssi_anchors.shape}")
            a = self.rssi_anchors.shape[0]
            self.rssi_dbm = arr("rssi_dbm", self.rssi_dbm)
            if self.rssi_dbm.shape != (n, a):
                fail("rssi_dbm", f"expected shape ({n}, {a}), got {self.rssi_dbm.shape}")
            if np.any(np.isinf(self.rssi_dbm)):
                fail("rssi_dbm", "infinite value (use NaN for 'not heard')")

        if (self.survey_xy is None) != (self.survey_rssi_dbm is None):
            fail("survey_xy", "survey_xy and survey_rssi_dbm must be given together")
        if self.survey_xy is not None:
            if self.rssi_anchors is None:
                fail("survey_xy", "a survey needs rssi_anchors")
            self.survey_xy = arr("survey_xy", self.survey_xy)
            s_n = self.survey_xy.shape[0] if self.survey_xy.ndim == 2 else -1
            if self.survey_xy.shape != (s_n, 2) or not np.all(np.isfinite(self.survey_xy)):
                fail("survey_xy", f"expected finite (S, 2), got {self.survey_xy.shape}")
            self.survey_rssi_dbm = arr("survey_rssi_dbm", self.survey_rssi_dbm)
            a = self.rssi_anchors.shape[0]
            if self.survey_rssi_dbm.shape != (s_n, a):
                fail(
                    "survey_rssi_dbm",
                    f"expected shape ({s_n}, {a}), got {self.survey_rssi_dbm.shape}",
                )
            if np.any(np.isinf(self.survey_rssi_dbm)):
                fail("survey_rssi_dbm", "infinite value (use NaN for 'not heard')")

        fr = self.frames
        if fr is not None:
            f_n = len(fr)
            if fr.depth_mm.dtype != np.uint16:
                fail("frames.depth", f"expected uint16 millimetres, got {fr.depth_mm.dtype}")
            if fr.depth_mm.ndim != 3 or fr.depth_mm.shape[0] != f_n:
                fail("frames.depth", f"expected shape ({f_n}, H, W), got {fr.depth_mm.shape}")
            if f_n and (np.any(fr.step < 0) or np.any(fr.step >= n)):
                fail("frames.step", f"frame steps must lie within [0, {n})")
            if fr.K.shape != (3, 3) or not np.all(np.isfinite(fr.K)):
                fail("frames.K", f"expected finite (3, 3), got {fr.K.shape}")
            if fr.T_base_cam.shape != (4, 4) or not np.all(np.isfinite(fr.T_base_cam)):
                fail("frames.T_base_cam", f"expected finite (4, 4), got {fr.T_base_cam.shape}")
        if not isinstance(self.noise, SensorNoise):
            fail("noise", "expected a SensorNoise")


# ---------------------------------------------------------------------------------------
# HDF5 I/O: the only place that knows the file layout.

# SensorLog attribute -> HDF5 dataset, so that errors found on reading name the dataset.
_H5_NAMES = {
    "t": "/truth/t",
    "truth_xyz": "/truth/xyz",
    "truth_quat_xyzw": "/truth/quat_xyzw",
    "odom_delta": "/odom/delta",
    "imu_rpy": "/imu/rpy",
    "imu_gyro": "/imu/gyro",
    "landmarks.step": "/landmarks/step",
    "landmarks.range_m": "/landmarks/range",
    "landmarks.bearing_rad": "/landmarks/bearing",
    "landmarks.id": "/landmarks/id",
    "world_landmarks": "/world/landmarks",
    "rssi_dbm": "/rssi/values",
    "rssi_anchors": "/rssi/anchors",
    "survey_xy": "/survey/xy",
    "survey_rssi_dbm": "/survey/rssi",
    "frames.depth": "/frames/depth",
    "frames.step": "/frames/step",
    "frames.K": "/frames/K",
    "frames.T_base_cam": "/frames/T_base_cam",
}

_COMPRESS = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


def _put(group, name: str, data: np.ndarray) -> None:
    data = np.asarray(data)
    if data.size == 0 or data.ndim == 0:
        create_dataset(group, name, data)
        return
    chunks = None
    if data.ndim == 3:  # depth frames: one frame a chunk, so a reader can take a few
        chunks = (1, *data.shape[1:])
    create_dataset(group, name, data, chunks=chunks or True, **_COMPRESS)


def write_sensorlog(path: str | os.PathLike, log: SensorLog) -> Path:
    """Write ``log`` to an HDF5 file, atomically (an existing file is replaced only on success).

    Returns
    -------
    pathlib.Path
    """
    log.validate()
    with write_h5(path) as h5:
        meta = h5.create_group("meta")
        meta.attrs["format_version"] = FORMAT_VERSION
        meta.attrs["world_id"] = log.world_id
        meta.attrs["seed"] = -1 if log.seed is None else int(log.seed)
        meta.attrs["has_seed"] = log.seed is not None
        meta.attrs["config"] = json.dumps(log.config, sort_keys=True)
        meta.attrs["noise"] = json.dumps(asdict(log.noise), sort_keys=True)
        g = h5.create_group("truth")
        _put(g, "t", log.t)
        _put(g, "xyz", log.truth_xyz)
        _put(g, "quat_xyzw", log.truth_quat_xyzw)
        g = h5.create_group("odom")
        _put(g, "t", log.t)
        _put(g, "delta", log.odom_delta)
        g = h5.create_group("imu")
        _put(g, "rpy", log.imu_rpy)
        _put(g, "gyro", log.imu_gyro)
        g = h5.create_group("landmarks")
        _put(g, "step", log.landmarks.step)
        _put(g, "range", log.landmarks.range_m)
        _put(g, "bearing", log.landmarks.bearing_rad)
        _put(g, "id", log.landmarks.id)
        if log.landmarks.elevation_rad is not None:
            _put(g, "elevation", log.landmarks.elevation_rad)
        _put(h5.create_group("world"), "landmarks", log.world_landmarks)
        if log.rssi_dbm is not None:
            g = h5.create_group("rssi")
            _put(g, "values", log.rssi_dbm)
            _put(g, "anchors", log.rssi_anchors)
        if log.survey_xy is not None:
            g = h5.create_group("survey")
            _put(g, "xy", log.survey_xy)
            _put(g, "rssi", log.survey_rssi_dbm)
        if log.frames is not None:
            g = h5.create_group("frames")
            _put(g, "step", log.frames.step)
            _put(g, "depth", log.frames.depth_mm)
            _put(g, "K", log.frames.K)
            _put(g, "T_base_cam", log.frames.T_base_cam)
    return Path(path)


def _json_attr(meta, key: str, path: Path) -> dict:
    value = read_json_attr(meta, key, path, {}, field=f"/meta@{key}")
    if not isinstance(value, dict):
        raise DatasetFormatError("expected a JSON object", path=path, field=f"/meta@{key}")
    return value


_INT = "iu"  # the dtype kinds of indices on reading (numbers of any kind elsewhere)


def _read_noise(meta, path: Path) -> SensorNoise:
    noise_dict = _json_attr(meta, "noise", path)
    try:
        return SensorNoise(**noise_dict)
    except (TypeError, ValueError, OverflowError, InputError) as exc:
        raise DatasetFormatError(
            f"bad noise model: {single_line(exc)}", path=path, field="/meta@noise"
        ) from None


def _read_frames(h5, path: Path, frames: bool) -> DepthFrames:
    step = read_dataset(h5, "frames/step", path, _INT)
    if frames:
        data = read_dataset(h5, "frames/depth", path)
    else:  # only the frame size: no pixels are read
        shape = tuple(get_member(h5, "frames/depth", path).shape or ())
        if len(shape) != 3:
            raise DatasetFormatError(
                f"expected shape (F, H, W), got {shape}", path=path, field="/frames/depth"
            )
        step = np.zeros(0, np.int64)
        data = np.zeros((0, *shape[1:]), np.uint16)
    return DepthFrames(
        step=step,
        depth_mm=data,
        K=read_dataset(h5, "frames/K", path),
        T_base_cam=read_dataset(h5, "frames/T_base_cam", path),
    )


def read_sensorlog(path: str | os.PathLike, *, frames: bool = True) -> SensorLog:
    """Read a SensorLog written by :func:`write_sensorlog`.

    Parameters
    ----------
    path : str or os.PathLike
    frames : bool
        Load the depth frames (the bulk of a file); skip them when only poses are needed.

    Raises
    ------
    DatasetFormatError
        A missing or truncated file, a file that is not HDF5, a wrong format version,
        a missing group or dataset, a damaged member, a wrong dtype (text where numbers
        belong, floats where indices belong), inconsistent shapes or bad values (NaN, inf,
        timestamps that do not increase); the message names the file and the dataset and
        is one line.
    """
    path = Path(path)
    with open_h5(path) as h5:
        if not has_member(h5, "meta", path):
            raise DatasetFormatError(
                "missing group (not a locmap SensorLog?)", path=path, field="/meta"
            )
        meta = get_member(h5, "meta", path, group=True)
        version = read_int_attr(meta, "format_version", path, field="/meta@format_version")
        if version is None:
            raise DatasetFormatError("missing attribute", path=path, field="/meta@format_version")
        if version not in READABLE_VERSIONS:
            raise DatasetFormatError(
                f"format version {version} is not supported (this locmap reads "
                f"versions {', '.join(map(str, READABLE_VERSIONS))})",
                path=path,
                field="/meta@format_version",
            )
        noise = _read_noise(meta, path)
        t = read_dataset(h5, "truth/t", path)
        if not np.array_equal(t, read_dataset(h5, "odom/t", path)):
            raise DatasetFormatError("differs from /truth/t", path=path, field="/odom/t")
        rssi = anchors = None
        if has_member(h5, "rssi", path):
            rssi = read_dataset(h5, "rssi/values", path)
            anchors = read_dataset(h5, "rssi/anchors", path)
        survey_xy = survey_rssi = None
        if has_member(h5, "survey", path):
            survey_xy = read_dataset(h5, "survey/xy", path)
            survey_rssi = read_dataset(h5, "survey/rssi", path)
        depth = _read_frames(h5, path, frames) if has_member(h5, "frames", path) else None
        has_seed = read_bool_attr(meta, "has_seed", path, False, field="/meta@has_seed")
        seed = read_int_attr(meta, "seed", path, field="/meta@seed") if has_seed else None
        if has_seed and seed is None:
            raise DatasetFormatError("missing attribute", path=path, field="/meta@seed")
        log = SensorLog.__new__(SensorLog)
        log.t = t
        log.truth_xyz = read_dataset(h5, "truth/xyz", path)
        log.truth_quat_xyzw = read_dataset(h5, "truth/quat_xyzw", path)
        log.odom_delta = read_dataset(h5, "odom/delta", path)
        log.imu_rpy = read_dataset(h5, "imu/rpy", path)
        log.imu_gyro = read_dataset(h5, "imu/gyro", path)
        elevation = None
        if version >= 2 and has_member(h5, "landmarks/elevation", path):
            elevation = read_dataset(h5, "landmarks/elevation", path)
        log.landmarks = LandmarkObservations(
            step=read_dataset(h5, "landmarks/step", path, _INT),
            range_m=read_dataset(h5, "landmarks/range", path),
            bearing_rad=read_dataset(h5, "landmarks/bearing", path),
            id=read_dataset(h5, "landmarks/id", path, _INT),
            elevation_rad=elevation,
        )
        log.world_landmarks = read_dataset(h5, "world/landmarks", path)
        log.rssi_dbm = rssi
        log.rssi_anchors = anchors
        log.frames = depth
        log.survey_xy = survey_xy
        log.survey_rssi_dbm = survey_rssi
        log.world_id = read_str_attr(meta, "world_id", path, "", field="/meta@world_id")
        log.seed = seed
        log.config = _json_attr(meta, "config", path)
        log.noise = noise
    with np.errstate(all="ignore"):  # huge values: the checks say so, not a RuntimeWarning
        log.validate(path=path)
    return log
