"""Output cases of the bench commands (see cases.py): ``bench rssi --out``, ``bench collect
--full-plan --out`` and ``bench models --out``.

bench rssi: the data is a small synthetic UCI Wi-Fi file (2 rooms x 6 rows, as tests/rssi
make theirs) and the sizes are tiny, so a run would take about a second; the bad paths are
refused before the file is read. The late failures pass ``--force`` (the old output folder
holds files) and fail after the output check: a malformed data file, and a data set too
small for kNN's 5 neighbours.

bench collect: tiny-v0 under another id in a world file (an input); its 12-trial plan would
take a few seconds. The late failure is a world file whose terrain cannot be built (its DEM
file is missing): it fails inside the staging, before the first trial.

bench models: a 24-strip synthetic StripDataset, the compact net for one epoch and no
baselines. The late failures read the data and fail: a file that is no StripDataset, and
a data set of one strip (too small to split).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rssi.datasets import synthetic_uci_wifi, write_uci_wifi

from .cases import Case, Setup
from .cases_data import missing_dem_world, world_file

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


def _bench_collect(tmp: Path) -> Setup:
    world, dem = world_file(tmp), missing_dem_world(tmp)

    def argv(path: Path, *more: str):
        cmd = ["bench", "collect", "--quick", "--full-plan", "--rate-only", "--world", str(path)]
        return lambda out: [*cmd, *more, "--out", out]

    return Setup(
        argv=argv(world),
        inputs=[world],
        late={"dem-file-missing": argv(dem, "--force")},
    )


def _bench_models(tmp: Path) -> Setup:
    from traversability.data.dataset_io import write_strip_dataset
    from traversability.data.synthetic import make_synthetic_strips

    ds = make_synthetic_strips(24, seed=0)
    good = write_strip_dataset(tmp / "strips.h5", ds)
    one = write_strip_dataset(tmp / "one.h5", ds.subset([0]))
    junk = tmp / "junk.h5"
    junk.write_bytes(b"not a StripDataset\n")

    def argv(path: Path, *more: str):
        cmd = ["bench", "models", "--quick", "--no-baselines", "--dataset", str(path)]
        return lambda out: [*cmd, *more, "--out", out]

    return Setup(
        argv=argv(good),
        inputs=[good],
        late={"not-a-dataset": argv(junk, "--force"), "one-strip": argv(one, "--force")},
    )


CASES = [
    Case("bench-rssi", "dir", _bench_rssi, late=("bad-data", "too-few-rows")),
    Case("bench-collect", "dir", _bench_collect, late=("dem-file-missing",)),
    Case("bench-models", "dir", _bench_models, late=("not-a-dataset", "one-strip")),
]
