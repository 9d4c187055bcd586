"""RSSI fingerprint data: the UCI Wi-Fi and BLE iBeacon file formats, and synthetic fingerprints.

Two public formats:

- **UCI Wireless Indoor Localization** (``uci-wifi``): whitespace-separated, one sample a
  line, 7 integer RSSI values in dBm (one per Wi-Fi access point) and a room label 1-4.
  The public file holds 2000 rows sorted by room, so always split it stratified.
- **BLE RSSI Dataset for Indoor Localization** (``ble``; Mohammadi & Al-Fuqaha 2018): CSV
  with the header ``location,date,b3001,...,b3013``; a location is a column letter and a
  row number (``O02``) of a grid over the floor; -200 means "not heard".

Both readers return an :class:`RSSIDataset`. The synthetic generator draws fingerprints from
the log-distance path-loss model (as :func:`locmap.testing.make_synthetic_log` does) around
given anchors and writes both formats, so tests never need the real files.

Malformed files (wrong column count, non-numeric values, unknown location codes, an empty
file) raise :class:`~locmap.errors.DatasetFormatError` naming the file and the line.
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from locmap._io import atomic_write_text, short_repr, single_line
from locmap.errors import DatasetFormatError, InputError

__all__ = [
    "BLE_NOT_HEARD_DBM",
    "FORMATS",
    "RSSIDataset",
    "fingerprints_from_log",
    "location_code",
    "log_distance_rssi",
    "parse_location",
    "read_ble_ibeacon",
    "read_dataset",
    "read_uci_wifi",
    "synthetic_ble",
    "synthetic_fingerprints",
    "synthetic_uci_wifi",
    "write_ble_ibeacon",
    "write_uci_wifi",
]

#: The value of the BLE files for "beacon not heard".
BLE_NOT_HEARD_DBM = -200

#: Format names accepted by :func:`read_dataset` (and ``locmap bench rssi --format``).
FORMATS = ("uci-wifi", "ble")

_UCI_COLUMNS = 7
#: Lowest plausible reading: no receiver reports below it (the BLE files' "not heard" is
#: -200), so anything lower is garbage, not a weak signal.
_MIN_DBM = -1000
_MAX_LABEL = np.iinfo(np.int64).max
_LOCATION = re.compile(r"^([A-Z])(\d{1,3})$")


@dataclass(eq=False)
class RSSIDataset:
    """RSSI fingerprints with their labels.

    Attributes
    ----------
    X : (N, A) float64
        Signal strength of each anchor in dBm; NaN (or the reader's ``fill``) = not heard.
    labels : (N,) int64 or str
        Room number (UCI) or location code (BLE).
    xy : (N, 2) float64 or None
        Position of each sample: grid coordinates in cells for BLE (x from the letter,
        A = 1; y from the number), metres for synthetic data; None for UCI.
    dates : (N,) str or None
        Time stamps of the BLE rows.
    anchor_names : tuple of str
        Column names of ``X``.
    format : str
        ``"uci-wifi"``, ``"ble"`` or ``"synthetic"``.
    source : str
        The file read, or a description.
    """

    X: np.ndarray
    labels: np.ndarray
    xy: np.ndarray | None = None
    dates: np.ndarray | None = None
    anchor_names: tuple[str, ...] = ()
    format: str = "synthetic"
    source: str = ""

    def __post_init__(self) -> None:
        self.X = np.asarray(self.X, dtype=np.float64)
        self.labels = np.asarray(self.labels)
        if self.X.ndim != 2 or self.labels.shape != (self.X.shape[0],):
            raise InputError(
                f"RSSIDataset: X must be (N, A) and labels (N,), got {self.X.shape}, "
                f"{self.labels.shape}"
            )
        if self.xy is not None:
            self.xy = np.asarray(self.xy, dtype=np.float64)
            if self.xy.shape != (self.X.shape[0], 2):
                raise InputError(f"RSSIDataset: xy must be ({self.X.shape[0]}, 2)")
        if not self.anchor_names:
            self.anchor_names = tuple(f"a{i}" for i in range(self.X.shape[1]))

    def __len__(self) -> int:
        return int(self.X.shape[0])

    def filled(self, fill_dbm: float) -> np.ndarray:
        """``X`` with every not-heard (NaN) value replaced by ``fill_dbm``."""
        return np.where(np.isnan(self.X), float(fill_dbm), self.X)


# ---------------------------------------------------------------------------------------
# UCI Wi-Fi


def _read_text(path: Path) -> str:
    try:  # utf-8-sig: a byte order mark (Windows editors write one) is not part of the text
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DatasetFormatError("no such file", path=path) from None
    except UnicodeDecodeError as exc:
        raise DatasetFormatError(f"not UTF-8 text ({exc.reason})", path=path) from None
    except OSError as exc:
        raise DatasetFormatError(
            f"cannot read ({exc.strerror or single_line(exc)})", path=path
        ) from None


def read_uci_wifi(path: str | os.PathLike) -> RSSIDataset:
    """Read a UCI Wireless Indoor Localization file.

    Parameters
    ----------
    path : str or os.PathLike
        Whitespace-separated text, 7 integer RSSI columns (dBm) and an integer room label
        per line; blank lines are skipped.

    Returns
    -------
    RSSIDataset
        ``X (N, 7)``, ``labels (N,)`` int64 rooms, no positions.

    Raises
    ------
    DatasetFormatError
        Empty file, a line without 8 fields, a non-integer value (with file and line).
    """
    path = Path(path)
    rows, labels = [], []
    for lineno, line in enumerate(_read_text(path).splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != _UCI_COLUMNS + 1:
            raise DatasetFormatError(
                f"expected {_UCI_COLUMNS + 1} fields ({_UCI_COLUMNS} RSSI values and a room "
                f"label), got {len(fields)}",
                path=path,
                line=lineno,
            )
        values = []
        for col, text in enumerate(fields):
            try:
                v = int(text)
            except ValueError:
                name = "room" if col == _UCI_COLUMNS else f"rssi{col + 1}"
                kind = "room label" if col == _UCI_COLUMNS else "RSSI value in dBm"
                raise DatasetFormatError(
                    f"{short_repr(text)} is not an integer {kind}",
                    path=path,
                    line=lineno,
                    field=name,
                ) from None
            values.append(v)
        if values[-1] < 1:
            raise DatasetFormatError(
                f"room label must be >= 1, got {values[-1]}", path=path, line=lineno, field="room"
            )
        if values[-1] > _MAX_LABEL:
            raise DatasetFormatError(
                f"room label must be <= {_MAX_LABEL}", path=path, line=lineno, field="room"
            )
        if any(v > 0 for v in values[:-1]):
            raise DatasetFormatError(
                "RSSI values must be <= 0 dBm", path=path, line=lineno, field="rssi"
            )
        if any(v < _MIN_DBM for v in values[:-1]):
            raise DatasetFormatError(
                f"RSSI values must be >= {_MIN_DBM} dBm", path=path, line=lineno, field="rssi"
            )
        rows.append(values[:-1])
        labels.append(values[-1])
    if not rows:
        raise DatasetFormatError("empty file: no samples", path=path)
    return RSSIDataset(
        X=np.asarray(rows, dtype=np.float64),
        labels=np.asarray(labels, dtype=np.int64),
        anchor_names=tuple(f"wifi{i + 1}" for i in range(_UCI_COLUMNS)),
        format="uci-wifi",
        source=str(path),
    )


def write_uci_wifi(path: str | os.PathLike, X, rooms) -> Path:
    """Write ``X (N, 7)`` (dBm, rounded to integers) and ``rooms (N,)`` in the UCI format.

    NaN (not heard) cannot be written in this format: fill it first.
    """
    X = np.asarray(X, dtype=np.float64)
    rooms = np.asarray(rooms)
    if X.ndim != 2 or X.shape[1] != _UCI_COLUMNS or rooms.shape != (X.shape[0],):
        raise InputError(f"write_uci_wifi: expected X (N, 7) and rooms (N,), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError("write_uci_wifi: X holds NaN/inf; the UCI format has no 'not heard'")
    Xi = np.rint(X).astype(np.int64)
    lines = ["\t".join(map(str, row)) + f"\t{int(r)}" for row, r in zip(Xi, rooms)]
    return atomic_write_text(path, "\n".join(lines) + "\n")


# ---------------------------------------------------------------------------------------
# BLE iBeacon


def parse_location(code: str) -> tuple[float, float]:
    """Grid coordinates ``(x, y)`` of a BLE location code: ``"O02"`` -> ``(15, 2)`` (A = 1).

    Raises
    ------
    ValueError
        ``code`` is not one capital letter followed by a row number.
    """
    m = _LOCATION.match(code.strip())
    if not m:
        raise ValueError(f"location code {code!r} is not a letter and a row number (e.g. 'O02')")
    return float(ord(m.group(1)) - ord("A") + 1), float(int(m.group(2)))


def location_code(x: int, y: int) -> str:
    """Inverse of :func:`parse_location`: ``(15, 2)`` -> ``"O02"``."""
    if not (1 <= x <= 26 and 0 <= y <= 999):
        raise InputError(f"location_code: grid cell ({x}, {y}) outside A..Z x 0..999")
    return f"{chr(ord('A') + int(x) - 1)}{int(y):02d}"


def read_ble_ibeacon(path: str | os.PathLike, *, fill: float = np.nan) -> RSSIDataset:
    """Read a BLE iBeacon RSSI file (Mohammadi & Al-Fuqaha 2018).

    Parameters
    ----------
    path : str or os.PathLike
        CSV with header ``location,date,<beacon>,...``.
    fill : float
        Value for "not heard" (-200 in the file); NaN by default.

    Returns
    -------
    RSSIDataset
        ``X (N, B)``, ``labels`` the location codes, ``xy`` their grid coordinates,
        ``dates``.

    Raises
    ------
    DatasetFormatError
        Empty file, a bad header, a row with the wrong number of columns, a non-numeric
        RSSI, an unknown location code (with file, line and column).
    """
    path = Path(path)
    text = _read_text(path)
    reader = csv.reader(io.StringIO(text))
    header = None
    rows, codes, xy, dates = [], [], [], []
    for row in _csv_rows(reader, path):
        lineno = reader.line_num
        if not row or all(not c.strip() for c in row):
            continue
        if header is None:
            header = [c.strip() for c in row]
            if len(header) < 3 or header[0].lower() != "location" or header[1].lower() != "date":
                raise DatasetFormatError(
                    "expected the header 'location,date,<beacon>,...'",
                    path=path,
                    line=lineno,
                )
            continue
        if len(row) != len(header):
            raise DatasetFormatError(
                f"expected {len(header)} columns as the header, got {len(row)}",
                path=path,
                line=lineno,
            )
        try:
            cell = parse_location(row[0])
        except ValueError:
            raise DatasetFormatError(
                f"location code {short_repr(row[0].strip())} is not a letter and a row number "
                "(e.g. 'O02')",
                path=path,
                line=lineno,
                field="location",
            ) from None
        values = []
        for name, text_value in zip(header[2:], row[2:]):
            try:
                v = float(text_value)
            except ValueError:
                raise DatasetFormatError(
                    f"{short_repr(text_value)} is not a number (RSSI in dBm)",
                    path=path,
                    line=lineno,
                    field=name,
                ) from None
            if not np.isfinite(v) or v > 0 or v < _MIN_DBM:
                raise DatasetFormatError(
                    f"RSSI {short_repr(text_value)} must be a finite value <= 0 dBm "
                    f"and >= {_MIN_DBM} dBm",
                    path=path,
                    line=lineno,
                    field=name,
                )
            values.append(fill if v == BLE_NOT_HEARD_DBM else v)
        if not row[1].strip():
            raise DatasetFormatError("empty date", path=path, line=lineno, field="date")
        rows.append(values)
        codes.append(row[0].strip())
        xy.append(cell)
        dates.append(row[1].strip())
    if header is None:
        raise DatasetFormatError("empty file: no header and no samples", path=path)
    if not rows:
        raise DatasetFormatError("no samples after the header", path=path)
    return RSSIDataset(
        X=np.asarray(rows, dtype=np.float64),
        labels=np.asarray(codes, dtype=str),
        xy=np.asarray(xy, dtype=np.float64),
        dates=np.asarray(dates, dtype=str),
        anchor_names=tuple(header[2:]),
        format="ble",
        source=str(path),
    )


def _csv_rows(reader, path: Path):
    """The rows of ``reader``; a line the csv module cannot split is a DatasetFormatError."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise DatasetFormatError(
                f"not CSV ({single_line(exc)})", path=path, line=reader.line_num
            ) from None
        yield row


def write_ble_ibeacon(path: str | os.PathLike, X, locations, dates=None, anchor_names=None) -> Path:
    """Write fingerprints in the BLE iBeacon CSV format (NaN written as -200).

    Parameters
    ----------
    path : str or os.PathLike
    X : (N, B) array_like
        dBm, NaN = not heard; rounded to integers.
    locations : (N,) sequence of str
        Location codes (``"O02"``).
    dates : (N,) sequence of str, optional
        Defaults to one-second steps from ``10-18-2016 11:15:21`` (the dataset's style).
    anchor_names : sequence of str, optional
        Defaults to ``b3001, b3002, ...``.
    """
    X = np.asarray(X, dtype=np.float64)
    n, b = X.shape if X.ndim == 2 else (0, 0)
    locations = [str(c) for c in locations]
    if X.ndim != 2 or len(locations) != n:
        raise InputError(f"write_ble_ibeacon: X (N, B) and N locations expected, got {X.shape}")
    for c in locations:
        parse_location(c)
    if dates is None:
        dates = [_ble_date(i) for i in range(n)]
    names = list(anchor_names) if anchor_names is not None else [f"b{3001 + i}" for i in range(b)]
    if len(names) != b:
        raise InputError(f"write_ble_ibeacon: {len(names)} anchor names for {b} columns")
    Xi = np.where(np.isnan(X), BLE_NOT_HEARD_DBM, np.rint(X)).astype(np.int64)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["location", "date", *names])
    for code, date, row in zip(locations, dates, Xi):
        w.writerow([code, date, *row.tolist()])
    return atomic_write_text(path, buf.getvalue())


def _ble_date(i: int) -> str:
    s = 11 * 3600 + 15 * 60 + 21 + i
    return f"10-18-2016 {s // 3600 % 24:02d}:{s // 60 % 60:02d}:{s % 60:02d}"


def read_dataset(path: str | os.PathLike, format: str, *, fill: float = np.nan) -> RSSIDataset:
    """Read ``path`` in ``format`` (one of :data:`FORMATS`)."""
    if format == "uci-wifi":
        return read_uci_wifi(path)
    if format == "ble":
        return read_ble_ibeacon(path, fill=fill)
    raise InputError(f"unknown RSSI dataset format {format!r}; expected one of {FORMATS}")


# ---------------------------------------------------------------------------------------
# synthetic fingerprints


def log_distance_rssi(
    d_m, *, p0_dbm: float = -40.0, exponent: float = 2.5, min_distance_m: float = 0.1
) -> np.ndarray:
    """Log-distance path loss ``p0 - 10 n log10(d / 1 m)`` in dBm (distances clipped)."""
    return p0_dbm - 10.0 * exponent * np.log10(np.maximum(np.asarray(d_m, float), min_distance_m))


def synthetic_fingerprints(
    anchors,
    positions,
    *,
    samples_per_position: int = 1,
    p0_dbm: float = -40.0,
    exponent: float = 2.5,
    noise_db: float = 2.0,
    sensitivity_dbm: float = -95.0,
    receiver_height_m: float = 0.0,
    seed: int | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Fingerprints from the log-distance model with Gaussian shadowing.

    Parameters
    ----------
    anchors : (A, 2) or (A, 3) array_like
        Anchor positions in metres (height 0 when 2-D).
    positions : (M, 2) array_like
        Receiver positions.
    samples_per_position : int
        Independent readings at each position.
    p0_dbm, exponent : float
        Path-loss model (``p0`` at 1 m).
    noise_db : float
        Standard deviation of the shadowing noise.
    sensitivity_dbm : float
        Readings below it are "not heard" (NaN).
    receiver_height_m : float
    seed : int or None

    Returns
    -------
    X : (M * s, A) float64
        dBm, NaN = not heard; row ``i`` belongs to position ``i // s``.
    xy : (M * s, 2) float64
    """
    anchors = np.asarray(anchors, dtype=np.float64)
    if anchors.ndim != 2 or anchors.shape[1] not in (2, 3) or len(anchors) == 0:
        raise InputError(f"anchors: expected (A, 2) or (A, 3), got {anchors.shape}")
    if anchors.shape[1] == 2:
        anchors = np.column_stack([anchors, np.zeros(len(anchors))])
    xy = np.repeat(np.asarray(positions, dtype=np.float64), int(samples_per_position), axis=0)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise InputError(f"positions: expected (M, 2), got {np.shape(positions)}")
    rng = np.random.default_rng(seed)
    pos = np.column_stack([xy, np.full(len(xy), receiver_height_m)])
    d = np.linalg.norm(pos[:, None, :] - anchors[None], axis=2)
    X = log_distance_rssi(d, p0_dbm=p0_dbm, exponent=exponent)
    X = X + noise_db * rng.standard_normal(X.shape)
    X[X < sensitivity_dbm] = np.nan
    return X, xy


def synthetic_uci_wifi(
    seed: int | None = 0, *, n_per_room: int = 100, noise_db: float = 3.0
) -> RSSIDataset:
    """A UCI-Wi-Fi-like data set: 4 rooms (10 m x 8 m each, 2 x 2) and 7 access points.

    Positions are uniform within each room, readings rounded to integer dBm, and values
    below -100 dBm clipped there (the UCI format has no "not heard"). Rows are sorted by
    room as in the public file.
    """
    rng = np.random.default_rng(seed)
    anchors = np.array([[2, 2], [18, 2], [2, 14], [18, 14], [10, 8], [6, 12], [14, 4]], dtype=float)
    anchors = np.column_stack([anchors, np.full(7, 2.5)])
    origins = np.array([[0, 0], [10, 0], [0, 8], [10, 8]], dtype=float)
    xs, rooms = [], []
    for r, o in enumerate(origins, start=1):
        p = o + rng.uniform([0.5, 0.5], [9.5, 7.5], size=(n_per_room, 2))
        X, _ = synthetic_fingerprints(
            anchors,
            p,
            noise_db=noise_db,
            sensitivity_dbm=-np.inf,
            receiver_height_m=1.0,
            seed=int(rng.integers(2**31)),
        )
        xs.append(np.maximum(np.rint(X), -100.0))
        rooms.append(np.full(n_per_room, r))
    return RSSIDataset(
        X=np.vstack(xs),
        labels=np.concatenate(rooms).astype(np.int64),
        anchor_names=tuple(f"wifi{i + 1}" for i in range(7)),
        format="uci-wifi",
        source=f"synthetic_uci_wifi(seed={seed})",
    )


def synthetic_ble(
    seed: int | None = 0,
    *,
    n_columns: int = 8,
    n_rows: int = 6,
    cell_m: float = 3.0,
    n_beacons: int = 13,
    samples_per_cell: int = 12,
    p0_dbm: float = -59.0,
    exponent: float = 2.2,
    noise_db: float = 3.0,
    sensitivity_dbm: float = -90.0,
) -> RSSIDataset:
    """A BLE-iBeacon-like data set on a grid of location cells.

    Cells ``A..`` (x) by ``01..`` (y), ``cell_m`` metres wide; beacons on a jittered grid
    over the floor at 2.5 m height; ``samples_per_cell`` readings at uniform positions inside
    each cell. Readings are integer dBm, below ``sensitivity_dbm`` not heard (NaN; written
    as -200). ``xy`` holds the grid coordinates (cells) of the location codes.
    """
    if not (1 <= n_columns <= 26 and n_rows >= 1):
        raise InputError("synthetic_ble: 1..26 columns and at least one row")
    rng = np.random.default_rng(seed)
    width, height = n_columns * cell_m, n_rows * cell_m
    k = int(np.ceil(np.sqrt(n_beacons)))
    gx, gy = np.meshgrid((np.arange(k) + 0.5) / k * width, (np.arange(k) + 0.5) / k * height)
    spots = np.column_stack([gx.ravel(), gy.ravel()])[:n_beacons]
    spots = spots + rng.uniform(-0.25, 0.25, size=spots.shape) * cell_m
    anchors = np.column_stack([spots, np.full(len(spots), 2.5)])
    codes, cells, positions = [], [], []
    for cx in range(1, n_columns + 1):
        for cy in range(1, n_rows + 1):
            lo = np.array([cx - 1, cy - 1], dtype=float) * cell_m
            positions.append(lo + rng.uniform(0, cell_m, size=(samples_per_cell, 2)))
            codes += [location_code(cx, cy)] * samples_per_cell
            cells += [(cx, cy)] * samples_per_cell
    X, _ = synthetic_fingerprints(
        anchors,
        np.vstack(positions),
        p0_dbm=p0_dbm,
        exponent=exponent,
        noise_db=noise_db,
        sensitivity_dbm=sensitivity_dbm,
        receiver_height_m=1.0,
        seed=int(rng.integers(2**31)),
    )
    X = np.rint(X)
    order = rng.permutation(len(codes))  # the public file is not sorted by location
    n = len(codes)
    return RSSIDataset(
        X=X[order],
        labels=np.asarray(codes, dtype=str)[order],
        xy=np.asarray(cells, dtype=np.float64)[order],
        dates=np.asarray([_ble_date(i) for i in range(n)], dtype=str),
        anchor_names=tuple(f"b{3001 + i}" for i in range(len(anchors))),
        format="ble",
        source=f"synthetic_ble(seed={seed})",
    )


def fingerprints_from_log(log) -> tuple[np.ndarray, np.ndarray]:
    """The fingerprint survey of a SensorLog: ``(rssi (S, A), xy (S, 2))``.

    Raises
    ------
    InputError
        The log has no survey.
    """
    if getattr(log, "survey_xy", None) is None:
        raise InputError("the SensorLog has no RSSI fingerprint survey (survey_xy is None)")
    return np.asarray(log.survey_rssi_dbm, dtype=float), np.asarray(log.survey_xy, dtype=float)
