"""Plots a person would rather look at than read (matplotlib, Agg, no global pyplot state)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from locmap._io import atomic_path
from locmap.trajectory import Trajectory

__all__ = ["new_figure", "plot_trajectories", "save_figure"]


def new_figure(figsize=(7.0, 6.0)):
    """A figure bound to an Agg canvas, independent of pyplot's global state."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Write ``fig`` as PNG atomically."""
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    return Path(path)


def plot_trajectories(
    path: str | os.PathLike,
    truth: Trajectory | None,
    estimates: Mapping[str, Trajectory],
    *,
    landmarks: np.ndarray | None = None,
    title: str | None = None,
) -> Path:
    """Top view of estimated trajectories over the truth (and landmarks), saved as PNG.

    Parameters
    ----------
    path : str or os.PathLike
    truth : Trajectory or None
    estimates : mapping of label -> Trajectory
    landmarks : (L, 2) array_like, optional
    title : str, optional
    """
    fig = new_figure()
    ax = fig.add_subplot(1, 1, 1)
    if landmarks is not None and len(landmarks):
        lm = np.asarray(landmarks)
        ax.scatter(lm[:, 0], lm[:, 1], marker="^", s=18, c="0.55", label="landmarks")
    if truth is not None:
        ax.plot(truth.xyz[:, 0], truth.xyz[:, 1], "k-", lw=2.5, alpha=0.5, label="truth")
    for label, traj in estimates.items():
        ax.plot(traj.xyz[:, 0], traj.xyz[:, 1], lw=1.2, label=label)
    first = truth if truth is not None else next(iter(estimates.values()), None)
    if first is not None and len(first):
        ax.plot(first.xyz[0, 0], first.xyz[0, 1], "go", ms=7, label="start")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return save_figure(fig, path)
