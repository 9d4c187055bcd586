"""The study pipeline.

Until the full study (worlds x localizers x seeds -> maps -> traversability) lands, this
module runs the core chain on the synthetic loop log: the three core localizers (perturbed
truth at several drift levels) and their ATE / RPE, with TUM files and a trajectory plot.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from locmap.localization import available_localizers, make_localizer, run_localizer
from locmap.metrics import ate, rpe
from locmap.sensorlog import SensorLog, read_sensorlog, write_sensorlog
from locmap.trajectory import write_tum

__all__ = [
    "DEMO_LOCALIZERS",
    "DemoConfig",
    "LocalizerSpec",
    "bench_localize",
    "format_table",
    "run_demo",
]


@dataclass(frozen=True)
class LocalizerSpec:
    """One localizer of a study: a label for tables, a registered name and its parameters."""

    label: str
    name: str
    params: dict[str, float | int | str | bool] = field(default_factory=dict)


#: The localizers of the interim demo.
DEMO_LOCALIZERS: tuple[LocalizerSpec, ...] = (
    LocalizerSpec("ground-truth", "ground-truth"),
    LocalizerSpec("dead-reckoning", "dead-reckoning"),
    LocalizerSpec(
        "perturbed-truth(0.01)",
        "perturbed-truth",
        {"drift_xy_per_m": 0.01, "drift_yaw_per_m": 0.001},
    ),
    LocalizerSpec(
        "perturbed-truth(0.03)",
        "perturbed-truth",
        {"drift_xy_per_m": 0.03, "drift_yaw_per_m": 0.003},
    ),
    LocalizerSpec(
        "perturbed-truth(0.10)",
        "perturbed-truth",
        {"drift_xy_per_m": 0.10, "drift_yaw_per_m": 0.01},
    ),
)


@dataclass(frozen=True)
class DemoConfig:
    """Configuration of the interim demo (TOML: ``seed``, ``n_steps``, ``[[localizers]]``)."""

    seed: int = 0
    n_steps: int = 600
    localizers: tuple[LocalizerSpec, ...] = DEMO_LOCALIZERS
    #: build a height map per localizer from rendered depth frames (the ATE -> map error link)
    mapping: bool = True
    frame_every: int = 5
    map_resolution: float = 0.05


def run_demo(
    out_dir: str | os.PathLike = "results/demo",
    config: DemoConfig | None = None,
    *,
    progress: bool | None = None,
) -> dict:
    """Localize the synthetic loop log with the configured localizers, map, and score them.

    The synthetic loop world (``locmap.testing``) gets 25 Gaussian bumps beside the path
    and depth frames rendered from the true poses (``mapping.synthetic``); each localizer's
    trajectory places those frames into a grid height map whose error against the analytic
    truth is measured over the measured cells. Writes ``log.h5``, one ``<label>.tum`` (and
    ``<label>.npz`` map) per localizer, ``table.json``, ``trajectories.png``,
    ``map_error_vs_ate.png``, ``maps.png`` and ``config.resolved.toml`` into ``out_dir``.

    Returns
    -------
    dict
        ``rows`` (one dict per localizer), ``out_dir``, ``plot``.
    """
    from locmap.config import save_resolved_config
    from locmap.plots import plot_trajectories
    from locmap.testing import make_synthetic_log

    config = config or DemoConfig()
    seed = config.seed
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # build every localizer first: a bad name or parameter fails before anything is written
    log = make_synthetic_log(seed=seed, n_steps=config.n_steps)
    built = [
        (spec, make_localizer(spec.name, log=log, **spec.params)) for spec in config.localizers
    ]
    terrain = truth_map = map_cfg = None
    if config.mapping:
        from mapping.build import MapConfig
        from mapping.synthetic import AnalyticTerrain, attach_frames, default_camera, random_bumps

        bumps = random_bumps(
            np.random.default_rng(seed), 25, (-14, 14, -14, 14), avoid=log.truth_xyz[:, :2]
        )
        terrain = AnalyticTerrain(bumps=bumps)
        K, T_bc = default_camera(160, 120)
        log = attach_frames(log, terrain, every=config.frame_every, K=K, T_base_cam=T_bc)
        bounds = (-14.0, 14.0, -16.0, 12.0)
        truth_map = terrain.height_map(bounds, config.map_resolution)
        map_cfg = MapConfig(resolution=config.map_resolution, bounds=bounds, fill=False)
    save_resolved_config(config, out)
    write_sensorlog(out / "log.h5", log)
    truth = log.truth_trajectory()
    rows, trajs, maps = [], {}, {}
    show = None if progress is None else progress
    for spec, loc in tqdm(built, desc="demo", disable=not _tty(show)):
        label, name, params = spec.label, spec.name, spec.params
        t0 = time.perf_counter()
        traj, covs = run_localizer(log, loc, seed=seed, progress=False)
        elapsed = time.perf_counter() - t0
        write_tum(out / f"{label}.tum", traj, header=f"{name} {json.dumps(params)} seed={seed}")
        a = ate(traj, truth)
        # RPE over 5 m of travel; a run shorter than that has none
        rpe_5m = (
            rpe(traj, truth, delta=5.0, delta_unit="m").translation.rmse
            if truth.path_length() > 5.0
            else float("nan")
        )
        rows.append(
            {
                "localizer": label,
                "ate_rmse_m": a.translation.rmse,
                "ate_max_m": a.translation.max,
                "yaw_rmse_rad": a.yaw.rmse,
                "rpe_5m_m": rpe_5m,
                "ms_per_step": 1e3 * elapsed / log.n_steps,
            }
        )
        if map_cfg is not None:
            from mapping.build import build_map
            from mapping.metrics import map_error

            built_map = build_map(log, traj, map_cfg, covariances=covs, progress=False)
            built_map.height_map.save(out / f"{label}.npz")
            err = map_error(built_map.height_map, truth_map, include_filled=False)
            var = built_map.height_map.layers.get("variance")
            rows[-1].update(
                map_rmse_m=err.rmse,
                map_bias_m=err.bias,
                map_p95_m=err.p95_abs,
                coverage=err.coverage,
                map_sigma_m=float(np.sqrt(np.nanmean(var))) if var is not None else float("nan"),
            )
            maps[label] = built_map.height_map
        trajs[label] = traj
    plot = plot_trajectories(
        out / "trajectories.png",
        truth,
        {k: v for k, v in trajs.items() if k != "ground-truth"},
        landmarks=log.world_landmarks,
        title=f"synthetic loop, {log.n_steps} steps, seed {seed}",
    )
    plots = {"trajectories": str(plot)}
    if maps:
        plots["map_error_vs_ate"] = str(_plot_error_vs_ate(out / "map_error_vs_ate.png", rows))
        plots["maps"] = str(_plot_maps(out / "maps.png", truth_map, maps))
    from locmap._io import atomic_write_text

    atomic_write_text(out / "table.json", json.dumps(rows, indent=2))
    return {"rows": rows, "out_dir": str(out), "plot": str(plot), "plots": plots}


def _plot_error_vs_ate(path: Path, rows: list[dict]) -> Path:
    from locmap.plots import new_figure, save_figure

    fig = new_figure((6.0, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    for r in rows:
        ax.plot(r["ate_rmse_m"], 100 * r["map_rmse_m"], "o", ms=8, label=r["localizer"])
    ax.set_xlabel("ATE RMSE [m]")
    ax.set_ylabel("height-map RMSE [cm]")
    ax.set_title("localization error -> map error")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def _plot_maps(path: Path, truth, maps: dict) -> Path:
    from locmap.plots import new_figure, save_figure

    panels = [("truth", truth), *maps.items()]
    n = len(panels)
    cols = min(3, n)
    nrows = (n + cols - 1) // cols
    fig = new_figure((4.2 * cols, 3.8 * nrows))
    vmin, vmax = float(np.nanmin(truth.z)), float(np.nanmax(truth.z))
    for i, (label, hm) in enumerate(panels):
        ax = fig.add_subplot(nrows, cols, i + 1)
        x0, x1, y0, y1 = hm.extent
        im = ax.imshow(
            hm.z, origin="lower", extent=(x0, x1, y0, y1), vmin=vmin, vmax=vmax, cmap="terrain"
        )
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=fig.axes, label="height [m]", shrink=0.8)
    return save_figure(fig, path)


def _tty(flag: bool | None) -> bool:
    import sys

    return sys.stderr.isatty() if flag is None else flag


def format_table(rows: list[dict]) -> str:
    """A Markdown table of result rows (floats with 4 significant digits)."""
    if not rows:
        return "(no results)"
    cols = list(rows[0])

    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def bench_localize(
    log: str | os.PathLike | SensorLog | None,
    names: list[str] | None = None,
    *,
    repeats: int = 3,
    seed: int = 0,
) -> list[dict]:
    """Time each localizer over a log: best-of-``repeats`` milliseconds per step and ATE.

    Parameters
    ----------
    log : path, SensorLog or None
        None uses the synthetic loop log (600 steps).
    names : list of str, optional
        Registered names; all by default.
    """
    if log is None:
        from locmap.testing import make_synthetic_log

        log = make_synthetic_log(seed=seed, n_steps=600)
    elif not isinstance(log, SensorLog):
        log = read_sensorlog(log, frames=False)
    truth = log.truth_trajectory()
    rows = []
    for name in names or available_localizers():
        loc = make_localizer(name, log=log)
        times = []
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            traj, _ = run_localizer(log, loc, seed=seed, progress=False)
            times.append(time.perf_counter() - t0)
        rows.append(
            {
                "bench": "localize",
                "localizer": name,
                "steps": log.n_steps,
                "ms_per_step": 1e3 * float(np.min(times)) / log.n_steps,
                "ate_rmse_m": ate(traj, truth).translation.rmse,
            }
        )
    return rows
