"""Simulation benchmarks: physics rate on lunar-v0, world builds and memory, exploration, depth.

Prints one JSON object per line. Run: .venv/bin/python benchmarks/sim.py [--quick] [--only PART]
(PART: physics, build, explore, depth). The same as `locmap bench sim`.
"""

from __future__ import annotations

import argparse
import json

from locmap.sim.bench import run_benchmarks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small worlds (smoke test)")
    ap.add_argument("--only", action="append", choices=["physics", "build", "explore", "depth"])
    args = ap.parse_args()
    for row in run_benchmarks(quick=args.quick, only=args.only):
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
