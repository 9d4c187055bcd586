"""Strip cutting: rate of both paths (strips/s) and their RMS difference. One JSON object a line.

The source is a lunar-like synthetic HeightMap: fractal (power-law spectrum) terrain with
craters, at 5 cm and 3 cm cells. Starts are random, half on the plan's eight headings
(k * pi / 4) and half with the heading a settled rover really has (a few degrees off).

Run: .venv/bin/python benchmarks/strips.py [--ct-strips 48] [--bilinear-strips 2048] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from locmap.heightmap import HeightMap
from traversability.strips import cut_strips


def lunar_like_map(resolution: float, size_m: float = 40.0, seed: int = 0) -> HeightMap:
    """Fractal terrain (Hurst 0.8, 0.15 m RMS) with 25 craters of 0.5-4 m radius."""
    rng = np.random.default_rng(seed)
    n = round(size_m / resolution)
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.rfftfreq(n), indexing="ij"))
    k[0, 0] = np.inf
    spectrum = np.fft.rfft2(rng.normal(size=(n, n))) * k ** -(0.8 + 1.0)
    z = np.fft.irfft2(spectrum, s=(n, n))
    z *= 0.15 / z.std()
    xs = (np.arange(n) + 0.5) * resolution
    X, Y = np.meshgrid(xs, xs)
    for _ in range(25):
        cx, cy = rng.uniform(0, size_m, 2)
        radius = rng.uniform(0.5, 4.0)
        depth = 0.2 * radius
        r = np.hypot(X - cx, Y - cy) / radius
        bowl = np.where(r < 1.0, depth * (r**2 - 1.0), 0.0)
        rim = 0.25 * depth * np.exp(-(((r - 1.0) / 0.25) ** 2))
        z += bowl + rim
    return HeightMap(z.astype(np.float32), (0.0, 0.0), resolution)


def random_poses(n: int, size_m: float, rng: np.random.Generator) -> np.ndarray:
    margin = 7.0  # a strip reaches 6.7 m from its start
    xy = rng.uniform(margin, size_m - margin, (n, 2))
    yaw = rng.integers(0, 8, n) * math.pi / 4
    settled = np.arange(n) % 2 == 1
    yaw[settled] += rng.uniform(-0.15, 0.15, settled.sum())
    return np.column_stack([xy, yaw])


def _timed(fn):
    """Result, wall seconds and this process' CPU seconds (robust on a busy machine)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ct-strips", type=int, default=48)
    parser.add_argument("--bilinear-strips", type=int, default=2048)
    parser.add_argument("--workers", type=int, default=2, help="processes for the parallel run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    size_m = 40.0
    for resolution in (0.05, 0.03):
        hm = lunar_like_map(resolution, size_m, seed=args.seed)
        rng = np.random.default_rng(args.seed + 1)
        poses = random_poses(args.bilinear_strips, size_m, rng)
        ct_poses = poses[: args.ct_strips]
        bl, t_bl, c_bl = _timed(lambda p=poses, h=hm: cut_strips(h, p, method="bilinear"))
        # The first pass also triangulates the window templates (once per window shape);
        # the second one is the steady state of a long run.
        _, t_cold, _ = _timed(lambda p=ct_poses, h=hm: cut_strips(h, p))
        ct, t_warm, c_warm = _timed(lambda p=ct_poses, h=hm: cut_strips(h, p))
        common = {"source_resolution_m": resolution, "source_cells": hm.z.size}
        print(
            json.dumps(
                {
                    "bench": "strips_bilinear",
                    **common,
                    "strips": len(poses),
                    "strips_per_s": len(poses) / t_bl,
                    "strips_per_cpu_s": len(poses) / c_bl,
                }
            )
        )
        print(
            json.dumps(
                {
                    "bench": "strips_clough_tocher",
                    **common,
                    "workers": 1,
                    "strips": len(ct_poses),
                    "strips_per_s": len(ct_poses) / t_warm,
                    "strips_per_cpu_s": len(ct_poses) / c_warm,
                    "strips_per_s_incl_templates": len(ct_poses) / t_cold,
                }
            )
        )
        if args.workers > 1:
            # The first run starts the worker processes and builds their window templates;
            # joblib keeps the workers (and their templates) for the second, timed one.
            par_poses = poses[: 2 * args.ct_strips]
            _, t_par_cold, _ = _timed(
                lambda p=par_poses, h=hm: cut_strips(h, p, workers=args.workers)
            )
            par, t_par, _ = _timed(lambda p=par_poses, h=hm: cut_strips(h, p, workers=args.workers))
            assert np.array_equal(par[: len(ct)], ct, equal_nan=True)
            print(
                json.dumps(
                    {
                        "bench": "strips_clough_tocher",
                        **common,
                        "workers": args.workers,
                        "strips": len(par_poses),
                        "strips_per_s": len(par_poses) / t_par,
                        "strips_per_s_incl_start_and_templates": len(par_poses) / t_par_cold,
                    }
                )
            )
        diff = ct.astype(np.float64) - bl[: len(ct_poses)]
        rms = float(np.sqrt(np.mean(diff**2)))
        print(
            json.dumps(
                {
                    "bench": "strips_difference",
                    **common,
                    "strips": len(ct_poses),
                    "rms_m": rms,
                    "p99_abs_m": float(np.percentile(np.abs(diff), 99)),
                    "max_abs_m": float(np.abs(diff).max()),
                    "terrain_std_m": float(np.nanstd(hm.z)),
                }
            )
        )


if __name__ == "__main__":
    main()
