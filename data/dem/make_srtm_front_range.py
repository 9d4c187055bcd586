"""Write ``srtm_front_range.png`` from ``srtm_front_range.asc`` (a one-off, kept to reproduce it).

The ``.asc`` is a 64 x 64 crop of a real SRTM GL3 elevation grid (see ``README.md`` in this
folder for its source and licence). This script converts it, without resampling, into the
format ``locmap``'s DEM importer reads (:func:`locmap.sim.dem.load_dem`): a 16-bit greyscale
PNG whose pixel values are the SRTM elevations in whole metres, image row 0 = the north edge
(the ESRI grid's first data line is its north edge too, so the rows are copied in order).
The rescaling to a rover-sized world (cell size, height scale and offset) is *not* baked into
the image; it is stated in ``srtm_front_range.toml``.

Run from the repository root::

    .venv/bin/python data/dem/make_srtm_front_range.py

It overwrites the PNG and checks that reading it back gives the grid exactly.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "srtm_front_range.asc"
TARGET = HERE / "srtm_front_range.png"

_HEADER_KEYS = ("ncols", "nrows", "xllcorner", "yllcorner", "cellsize", "nodata_value")


def read_esri_ascii(path: Path) -> tuple[dict[str, float], np.ndarray]:
    """Header and grid of an ESRI ASCII raster (row 0 = the north edge, as in the file)."""
    lines = path.read_text(encoding="ascii").splitlines()
    header: dict[str, float] = {}
    for lineno, line in enumerate(lines[: len(_HEADER_KEYS)], start=1):
        key, _, value = line.strip().partition(" ")
        key = key.lower()
        if key not in _HEADER_KEYS:
            raise ValueError(f"{path}:{lineno}: unexpected header line {line!r}")
        header[key] = float(value)
    missing = [k for k in _HEADER_KEYS if k not in header]
    if missing:
        raise ValueError(f"{path}: header lacks {missing}")
    values = " ".join(lines[len(_HEADER_KEYS) :]).split()
    rows, cols = int(header["nrows"]), int(header["ncols"])
    if len(values) != rows * cols:
        raise ValueError(f"{path}: expected {rows} x {cols} values, found {len(values)}")
    grid = np.array([int(v) for v in values], dtype=np.int64).reshape(rows, cols)
    return header, grid


def main() -> int:
    """Convert the ESRI grid to the PNG and check it reads back; the exit code."""
    header, z = read_esri_ascii(SOURCE)
    if np.any(z == header["nodata_value"]):
        raise ValueError(f"{SOURCE}: contains NODATA cells; the crop was chosen to have none")
    if z.min() < 0 or z.max() > 65535:
        raise ValueError(f"{SOURCE}: heights {z.min()}..{z.max()} do not fit a 16-bit PNG")
    Image.fromarray(z.astype(np.uint16)).save(TARGET, optimize=True)
    with Image.open(TARGET) as img:
        back = np.asarray(img).astype(np.int64)
    if back.shape != z.shape or not np.array_equal(back, z):
        raise RuntimeError(f"{TARGET}: reading the PNG back does not give the grid")
    print(
        f"{TARGET.name}: {z.shape[1]} x {z.shape[0]} px, {z.min()}..{z.max()} m, "
        f"{TARGET.stat().st_size} bytes"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
