"""Output cases of the core commands: ``localize``."""

from __future__ import annotations

from pathlib import Path

from locmap.sensorlog import write_sensorlog
from locmap.testing import make_synthetic_log
from locmap.trajectory import write_tum

from .cases import Case, Setup


def _localize(tmp: Path) -> Setup:
    log = make_synthetic_log(seed=0, n_steps=60)
    log_path = write_sensorlog(tmp / "run.h5", log)
    shifted = log.truth_trajectory()
    shifted.t[:] += 1000.0  # no timestamp within --max-dt of the log's: scoring fails
    other = write_tum(tmp / "other.tum", shifted)
    base = ["localize", "--log", str(log_path), "--localizer", "dead-reckoning"]
    return Setup(
        argv=lambda out: [*base, "--out", out],
        inputs=[log_path, other],
        late={
            "reference-mismatch": lambda out: [*base, "--out", out, "--reference", str(other)],
            "cov-out-is-input": lambda out: [
                *base,
                "--out",
                out,
                "--cov-out",
                str(tmp / "run.h5"),
            ],
        },
    )


CASES = [
    Case(
        "localize",
        "file",
        _localize,
        suffix=".tum",
        late=("reference-mismatch", "cov-out-is-input"),
    )
]
