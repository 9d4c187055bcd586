"""Trajectories of timestamped SE(3) poses and their TUM files.

A TUM trajectory file has one pose per line, ``timestamp tx ty tz qx qy qz qw``, separated
by spaces, with ``#`` comment lines; evo and the TUM RGB-D tools read the files this module
writes. Floats are written with Python's shortest round-trip representation so that
``read_tum(write_tum(traj))`` gives back the very same bits.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locmap._io import atomic_path, one_line, short_repr
from locmap.errors import DatasetFormatError, InputError
from locmap.geometry import (
    quat_from_rpy,
    rpy_from_quat,
    se2_relative,
    se3_from_xyz_quat,
    se3_to_xyz_quat,
    yaw_from_quat,
)

__all__ = ["QUAT_NORM_TOL", "Trajectory", "read_tum", "write_tum"]

#: Largest accepted deviation of a quaternion's norm from 1. TUM files of other tools are
#: often written with 4-6 decimals, which leaves norms off by ~1e-5.
QUAT_NORM_TOL = 1e-3


@dataclass(eq=False)
class Trajectory:
    """Timestamped poses of the rover base in the world frame.

    Parameters
    ----------
    t : (N,) float64
        Timestamps in seconds, strictly increasing.
    xyz : (N, 3) float64
        Positions in metres.
    quat_xyzw : (N, 4) float64
        Orientations as unit quaternions, x, y, z, w.
    """

    t: np.ndarray
    xyz: np.ndarray
    quat_xyzw: np.ndarray

    def __post_init__(self) -> None:
        self.t = np.ascontiguousarray(self.t, dtype=np.float64)
        self.xyz = np.ascontiguousarray(self.xyz, dtype=np.float64)
        self.quat_xyzw = np.ascontiguousarray(self.quat_xyzw, dtype=np.float64)
        n = self.t.shape[0] if self.t.ndim == 1 else -1
        if self.t.ndim != 1:
            raise InputError(f"Trajectory.t: expected shape (N,), got {self.t.shape}")
        if self.xyz.shape != (n, 3):
            raise InputError(f"Trajectory.xyz: expected shape ({n}, 3), got {self.xyz.shape}")
        if self.quat_xyzw.shape != (n, 4):
            raise InputError(
                f"Trajectory.quat_xyzw: expected shape ({n}, 4), got {self.quat_xyzw.shape}"
            )
        for name in ("t", "xyz", "quat_xyzw"):
            arr = getattr(self, name)
            if not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(arr))[0][0])
                raise InputError(f"Trajectory.{name}: non-finite value at pose {bad}")
        if n > 1 and not np.all(np.diff(self.t) > 0):
            bad = int(np.argmax(np.diff(self.t) <= 0)) + 1
            raise InputError(f"Trajectory.t: timestamps not strictly increasing at pose {bad}")
        norm_err = np.abs(np.linalg.norm(self.quat_xyzw, axis=1) - 1.0)
        if n and norm_err.max() > QUAT_NORM_TOL:
            bad = int(np.argmax(norm_err))
            raise InputError(f"Trajectory.quat_xyzw: quaternion {bad} is not unit length")

    # construction -------------------------------------------------------------------
    @classmethod
    def from_se2(cls, t, poses, z=0.0, roll_rad=0.0, pitch_rad=0.0) -> Trajectory:
        """Build from planar poses ``(N, 3)`` of ``x, y, yaw`` (z, roll, pitch given)."""
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise InputError(f"poses: expected shape (N, 3), got {poses.shape}")
        n = poses.shape[0]
        xyz = np.column_stack([poses[:, 0], poses[:, 1], np.broadcast_to(z, (n,))])
        quat = quat_from_rpy(
            np.broadcast_to(roll_rad, (n,)), np.broadcast_to(pitch_rad, (n,)), poses[:, 2]
        )
        return cls(t, xyz, quat.reshape(n, 4))

    @classmethod
    def from_matrices(cls, t, T_world_base) -> Trajectory:
        """Build from (N, 4, 4) transforms."""
        xyz, quat = se3_to_xyz_quat(T_world_base)
        return cls(t, xyz, quat)

    # views --------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, index) -> Trajectory:
        """Sub-trajectory by slice, index array or boolean mask (always a Trajectory)."""
        if isinstance(index, (int, np.integer)):
            index = slice(index, index + 1 if index != -1 else None)
        return Trajectory(self.t[index], self.xyz[index], self.quat_xyzw[index])

    @property
    def yaw(self) -> np.ndarray:
        """(N,) heading in radians, wrapped to [-pi, pi)."""
        return np.asarray(yaw_from_quat(self.quat_xyzw), dtype=float).reshape(len(self))

    @property
    def rpy(self) -> np.ndarray:
        """(N, 3) roll, pitch, yaw in radians."""
        return rpy_from_quat(self.quat_xyzw).reshape(len(self), 3)

    @property
    def se2(self) -> np.ndarray:
        """(N, 3) planar poses ``x, y, yaw``."""
        return np.column_stack([self.xyz[:, 0], self.xyz[:, 1], self.yaw])

    def matrices(self) -> np.ndarray:
        """(N, 4, 4) transforms ``T_world_base``."""
        return se3_from_xyz_quat(self.xyz, self.quat_xyzw)

    def se2_increments(self) -> np.ndarray:
        """(N-1, 3) planar motion from pose i to i+1 in the frame of pose i."""
        p = self.se2
        return se2_relative(p[:-1], p[1:])

    def path_length(self) -> float:
        """Distance travelled along the positions, in metres."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.xyz, axis=0), axis=1).sum())

    def distances(self) -> np.ndarray:
        """(N,) cumulative distance travelled at each pose, starting at 0."""
        steps = np.linalg.norm(np.diff(self.xyz, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])

    def equals(self, other: Trajectory) -> bool:
        """Bitwise equality of the three arrays."""
        return (
            isinstance(other, Trajectory)
            and np.array_equal(self.t, other.t)
            and np.array_equal(self.xyz, other.xyz)
            and np.array_equal(self.quat_xyzw, other.quat_xyzw)
        )

    def associate(self, other: Trajectory, max_dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
        """Match poses by timestamp, as the TUM tools do.

        Each pose of ``self`` is paired with the nearest-in-time pose of ``other`` when
        the two lie within ``max_dt`` seconds; each pose of ``other`` is used at most once.

        Returns
        -------
        idx_self, idx_other : (M,) int64 ndarrays
        """
        if len(other) == 0 or len(self) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        j = np.searchsorted(other.t, self.t)
        j_lo = np.clip(j - 1, 0, len(other) - 1)
        j_hi = np.clip(j, 0, len(other) - 1)
        pick_hi = np.abs(other.t[j_hi] - self.t) < np.abs(other.t[j_lo] - self.t)
        nearest = np.where(pick_hi, j_hi, j_lo)
        ok = np.abs(other.t[nearest] - self.t) <= max_dt
        idx_self = np.flatnonzero(ok)
        idx_other = nearest[ok]
        # drop repeats of the same pose of ``other`` (keep the first match)
        _, first = np.unique(idx_other, return_index=True)
        first.sort()
        return idx_self[first].astype(np.int64), idx_other[first].astype(np.int64)


def _fmt(value: float) -> str:
    return repr(float(value))


def write_tum(path: str | os.PathLike, traj: Trajectory, *, header: str | None = None) -> Path:
    """Write a trajectory as a TUM file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
    traj : Trajectory
    header : str, optional
        Written as ``#`` comment lines before the poses.

    Returns
    -------
    pathlib.Path
    """
    lines = []
    if header:
        lines.extend("# " + h for h in header.splitlines())
    data = np.column_stack([traj.t, traj.xyz, traj.quat_xyzw])
    lines.extend(" ".join(_fmt(v) for v in row) for row in data.tolist())
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return Path(path)


def read_tum(path: str | os.PathLike) -> Trajectory:
    """Read a TUM trajectory file.

    Raises
    ------
    DatasetFormatError
        Naming the file and line, on one line: a missing file or a folder, text that is not
        UTF-8 (a byte order mark is skipped), a row without 8 columns, a value that is
        not a finite number, timestamps that do not increase, a non-unit quaternion, or a
        file with no poses.
    """
    path = Path(path)
    try:
        # utf-8-sig: a byte order mark (Windows editors write one) is not part of the text
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DatasetFormatError("no such file", path=path) from None
    except IsADirectoryError:
        raise DatasetFormatError("is a folder, expected a TUM file", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetFormatError(f"cannot read as text ({one_line(exc)})", path=path) from None
    rows: list[list[float]] = []
    line_nos: list[int] = []
    names = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise DatasetFormatError(
                f"expected 8 columns (timestamp tx ty tz qx qy qz qw), got {len(parts)}",
                path=path,
                line=line_no,
            )
        values = []
        for name, part in zip(names, parts):
            try:
                v = float(part)
            except ValueError:
                raise DatasetFormatError(
                    f"not a number: {short_repr(part)}", path=path, line=line_no, field=name
                ) from None
            if not math.isfinite(v):
                raise DatasetFormatError(
                    f"not finite: {short_repr(part)}", path=path, line=line_no, field=name
                )
            values.append(v)
        if rows and values[0] <= rows[-1][0]:
            raise DatasetFormatError(
                f"timestamp {_fmt(values[0])} does not increase (previous {_fmt(rows[-1][0])})",
                path=path,
                line=line_no,
                field="timestamp",
            )
        norm = math.sqrt(sum(v * v for v in values[4:]))
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise DatasetFormatError(
                f"quaternion is not unit length (norm {norm:.6g})",
                path=path,
                line=line_no,
                field="qx qy qz qw",
            )
        rows.append(values)
        line_nos.append(line_no)
    if not rows:
        raise DatasetFormatError("no poses in file", path=path)
    data = np.asarray(rows, dtype=np.float64)
    return Trajectory(data[:, 0], data[:, 1:4], data[:, 4:8])
