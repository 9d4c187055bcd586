"""SLAM benchmarks: accuracy over 50 Monte Carlo runs, EKF / FastSLAM scaling, iSAM2 step cost.

One JSON object per line (the same rows as ``locmap bench slam``, which adds tables).

Run: .venv/bin/python benchmarks/slam.py [--what ekf] [--runs 50] [--workers 2] [--quick]
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, this folder comes first on sys.path, and its files are named after the
# packages (slam.py, mapping.py, ...): drop it, so that `slam` is the package, not this file.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

from locmap.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["bench", "slam", "--no-table", *sys.argv[1:]]))
