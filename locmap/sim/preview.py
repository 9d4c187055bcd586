"""A top view of a world with a route and the driven path (PNG)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from locmap.sim.terrain import Terrain

__all__ = ["plot_preview"]


def plot_preview(
    path: str | os.PathLike,
    terrain: Terrain,
    route=None,
    trajectory=None,
    *,
    title: str | None = None,
) -> Path:
    """A top view of the terrain with the route, the driven path, landmarks and anchors (PNG).

    Parameters
    ----------
    path : str or os.PathLike
    terrain : Terrain
    route : (K, 2) array_like, optional
        Planned waypoints (dashed).
    trajectory : (N, 2+) array_like, optional
        Driven positions (solid).
    title : str, optional
    """
    from locmap.plots import new_figure, save_figure

    res = max(terrain.spec.truth_resolution_m, max(terrain.size_m) / 800.0)
    hm = terrain.grid(res)
    z = hm.z.astype(float)
    gy, gx = np.gradient(z, res)
    shade = (-gx + gy) / np.sqrt(2.0 * (1.0 + gx * gx + gy * gy))
    w, h = terrain.size_m
    fig = new_figure(figsize=(8.0, max(3.0, min(12.0, 7.0 * h / w + 1.0))))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(z, origin="lower", extent=hm.extent, cmap="gist_earth", interpolation="nearest")
    ax.imshow(
        shade, origin="lower", extent=hm.extent, cmap="gray", alpha=0.35, interpolation="nearest"
    )
    fig.colorbar(im, ax=ax, label="height [m]", shrink=0.8)
    if route is not None:
        r = np.asarray(route)
        ax.plot(r[:, 0], r[:, 1], "--", color="white", lw=0.8, label="route")
    if trajectory is not None:
        tr = np.asarray(trajectory)
        ax.plot(tr[:, 0], tr[:, 1], "-", color="red", lw=1.2, label="driven")
        ax.plot(tr[0, 0], tr[0, 1], "o", color="red", ms=5)
    lm = terrain.landmarks
    if lm.shape[0]:
        ax.scatter(
            lm[:, 0],
            lm[:, 1],
            marker="^",
            s=14,
            c="orange",
            edgecolors="k",
            linewidths=0.3,
            label=f"landmarks ({terrain.landmark_kind})",
        )
    an = terrain.anchors
    if an.shape[0]:
        ax.scatter(
            an[:, 0],
            an[:, 1],
            marker="*",
            s=80,
            c="magenta",
            edgecolors="k",
            linewidths=0.4,
            label="radio anchors",
        )
    ax.set_xlim(hm.extent[0], hm.extent[1])
    ax.set_ylim(hm.extent[2], hm.extent[3])
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    ax.set_title(title or terrain.spec.id)
    return save_figure(fig, path)
