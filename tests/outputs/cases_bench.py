"""Output cases of the bench commands (see cases.py): ``bench rssi --out``.

The data is a small synthetic UCI Wi-Fi file (2 rooms x 6 rows, as tests/rssi make theirs)
and the sizes are tiny, so a run would take about a second; the bad paths are refused
before the file is read. The late failures pass ``--force`` (the old output folder holds
files) and fail after the output check: a malformed data file, and a data set too small
for kNN's 5 neighbours.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rssi.datasets import synthetic_uci_wifi, write_uci_wifi

from .cases import Case, Setup

_FAST = ["--particles", "6", "--iterations", "3", "--epochs", "3", "--trees", "3"]
_FAST += ["--hidden", "4", "--elm-hidden", "8", "--folds", "2", "--no-table"]


def _wifi(path: Path, per_room: int) -> Path:
    ds = synthetic_uci_wifi(seed=2, n_per_room=per_room)
    keep = np.isin(ds.labels, [1, 2])
    return write_uci_wifi(path, ds.X[keep], ds.labels[keep])


def _bench_rssi(tmp: Path) -> Setup:
    data = _wifi(tmp / "wifi.txt", 6)
    four = _wifi(tmp / "four.txt", 2)
    bad = tmp / "bad.txt"
    bad.write_text("-60 -61 x -63 -64 -65 -66 1\n")

    def argv(path: Path, methods: str = "elm", force: bool = False):
        def make(out: str) -> list[str]:
            cmd = ["bench", "rssi", "--data", str(path), "--format", "uci-wifi", *_FAST]
            return [*cmd, "--methods", methods, "--out", out, *(["--force"] if force else [])]

        return make

    return Setup(
        argv=argv(data),
        inputs=[data],
        late={
            "bad-data": argv(bad, force=True),
            "too-few-rows": argv(four, methods="elm,knn", force=True),
        },
    )


CASES = [
    Case("bench-rssi", "dir", _bench_rssi, late=("bad-data", "too-few-rows")),
]
