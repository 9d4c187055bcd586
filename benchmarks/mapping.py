"""Mapping benchmarks: one JSON object a line (the same as ``locmap bench mapping``).

- ``mapping_grid``: grid backend points/s of ``integrate_frame`` on 320 x 240 depth frames,
  back-projection and the camera-to-world transform included (target >= 5 M points/s),
  without and with the pose-uncertainty variance model.
- ``mapping_octree``: octree backend (3 cm voxels) integration and Algorithm 2 read-out
  points/s, numpy engine and the Open3D traversal.
- ``mapping_octree_tile``: one Open3D submap of 1 M voxels (time, memory), projected to
  lunar-v0 at 3 cm.
- ``mapping_fill``: Algorithm 4 (fast) on a lunar-v0-sized map at 5 cm; the reference on a
  100 x 100 crop, checked equal.
- ``mapping_drift``: map RMSE against perturbed-truth drift on the synthetic loop terrain.
- ``mapping_drift_sim``: the same on lunar-small-v0: a short kinematic exploration
  (data/worlds/explore-quick.toml, first 4 lanes) simulated with ``locmap.sim.explore``,
  perturbed truth at drift_xy_per_m 0, 0.01, 0.03, 0.1 (yaw a tenth), ATE RMSE and map
  RMSE / bias / p95 / coverage against the world's truth height map.
Every row carries ``peak_rss_mb``, the process's peak resident memory during its part.

Run: .venv/bin/python -m benchmarks.mapping [--quick] [--only grid ...] (--only drift_sim: the
lunar-small-v0 drift table alone, about a minute)
"""

from __future__ import annotations

import argparse
import json
import os
import sys

# Run as a script, this file's folder comes first on sys.path and its name would shadow the
# ``mapping`` package: take the folder off before importing it.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or os.curdir) != _HERE]

from mapping.bench import run_all  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    parser.add_argument(
        "--only",
        action="append",
        choices=("grid", "octree", "octree_tile", "fill", "drift", "drift_sim"),
        help="run only these parts (repeatable)",
    )
    args = parser.parse_args()
    for row in run_all(quick=args.quick, only=args.only):
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
