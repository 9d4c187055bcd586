"""Plots a person would rather look at than read (matplotlib, Agg, no global pyplot state).

Figures: :func:`new_figure` and :func:`save_figure` (every plot in the tree goes through
them), trajectories over the truth (:func:`plot_trajectories`) and height maps
(:func:`height_map_image`, :func:`save_height_map_png`, behind
:meth:`HeightMap.to_image <locmap.heightmap.HeightMap.to_image>` and
:meth:`HeightMap.save_png <locmap.heightmap.HeightMap.save_png>`). matplotlib is imported by
the functions, so that importing this module stays cheap.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from locmap._io import atomic_open, atomic_path
from locmap.errors import InputError

if TYPE_CHECKING:
    from locmap.heightmap import HeightMap
    from locmap.trajectory import Trajectory

__all__ = [
    "height_map_image",
    "new_figure",
    "plot_trajectories",
    "save_figure",
    "save_height_map_png",
]

_IMAGE_MODES = ("gray", "color")


def new_figure(figsize=(7.0, 6.0)):
    """A figure bound to an Agg canvas, independent of pyplot's global state."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: str | os.PathLike, *, dpi: float | None = None) -> Path:
    """Write ``fig`` as PNG atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure, e.g. from :func:`new_figure`.
    path : str or os.PathLike
        Output file (PNG whatever the extension).
    dpi : float, optional
        Resolution; default matplotlib's ``savefig.dpi`` (the figure's own).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    kwargs = {} if dpi is None else {"dpi": dpi}
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight", **kwargs)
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
        Output PNG.
    truth : Trajectory or None
        Drawn thick and grey under the estimates.
    estimates : mapping of label -> Trajectory
        One line each.
    landmarks : (L, 2) array_like, optional
        True landmark positions.
    title : str, optional
        Figure title.

    Returns
    -------
    pathlib.Path
        ``path``.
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


# ----------------------------------------------------------------------------------------
# Height maps
# ----------------------------------------------------------------------------------------


def _height_range(hm: HeightMap, vmin: float | None, vmax: float | None) -> tuple[float, float]:
    """``vmin, vmax`` with the known heights' range filled in where they are None."""
    known = hm.z[hm.known_mask]
    lo = float(known.min()) if vmin is None and known.size else vmin
    hi = float(known.max()) if vmax is None and known.size else vmax
    lo = 0.0 if lo is None else float(lo)
    hi = lo if hi is None else float(hi)
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
        raise InputError(f"vmin, vmax: need finite vmin <= vmax, got {lo}, {hi}")
    return lo, hi


def height_map_image(
    hm: HeightMap,
    mode: str = "gray",
    vmin: float | None = None,
    vmax: float | None = None,
    cmap: str = "terrain",
) -> np.ndarray:
    """Render a height map as an image array, drawn top-down (image row 0 is the north edge).

    Parameters
    ----------
    hm : HeightMap
        The map.
    mode : {"gray", "color"}
        ``"gray"``: heights scaled linearly from ``vmin..vmax`` to 1..255 (clipped), unknown
        cells 0. ``"color"``: heights through the matplotlib colormap ``cmap``, unknown
        cells black.
    vmin, vmax : float, optional
        Height range of the scale; default the smallest / largest known height. When
        ``vmin == vmax`` every known cell gets the bottom of the scale.
    cmap : str
        Colormap name for ``"color"`` (e.g. ``"terrain"``, ``"viridis"``).

    Returns
    -------
    (rows, cols) uint8 for ``"gray"``, (rows, cols, 3) uint8 for ``"color"``
    """
    if mode not in _IMAGE_MODES:
        raise InputError(f"mode: expected 'gray' or 'color', got {mode!r}")
    lo, hi = _height_range(hm, vmin, vmax)
    known = hm.known_mask[::-1]
    z = hm.z[::-1].astype(np.float64)
    span = hi - lo
    with np.errstate(invalid="ignore"):
        t = np.clip((z - lo) / span, 0.0, 1.0) if span > 0 else np.zeros_like(z)
    t = np.where(known, t, 0.0)
    if mode == "gray":
        # Half-up rounding (not numpy's half-to-even) so that values can be checked by hand.
        return np.where(known, 1 + np.floor(t * 254.0 + 0.5), 0).astype(np.uint8)
    import matplotlib

    rgba = matplotlib.colormaps[cmap](t, bytes=True)
    rgb = np.ascontiguousarray(rgba[..., :3])
    rgb[~known] = 0
    return rgb


def save_height_map_png(
    hm: HeightMap,
    path: str | os.PathLike,
    mode: str = "gray",
    vmin: float | None = None,
    vmax: float | None = None,
    title: str | None = None,
    cmap: str = "terrain",
) -> Path:
    """Write a height map as a PNG, atomically.

    Parameters
    ----------
    hm : HeightMap
        The map.
    path : str or os.PathLike
        Output file (PNG whatever the extension).
    mode : {"gray", "color"}
        ``"gray"``: exactly the pixels of :func:`height_map_image` as an 8-bit greyscale
        PNG, one pixel per cell, north up, unknown = 0. ``"color"``: a figure with the map in
        world coordinates (axes "x [m]", "y [m]"), a colour bar "height [m]" and unknown
        cells in black.
    vmin, vmax : float, optional
        Height range of the scale; default the known heights' range.
    title : str, optional
        Figure title (``"color"`` only).
    cmap : str
        Colormap for ``"color"``.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    if mode == "gray":
        img = height_map_image(hm, "gray", vmin, vmax)
        # Pillow is a hard dependency of matplotlib; it writes true 8-bit greyscale, which
        # the colormap path of matplotlib.image.imsave would turn into RGBA.
        from PIL import Image

        with atomic_open(path, "wb") as f:
            Image.fromarray(img).save(f, format="PNG")
        return Path(path)
    if mode not in _IMAGE_MODES:
        raise InputError(f"mode: expected 'gray' or 'color', got {mode!r}")
    lo, hi = _height_range(hm, vmin, vmax)
    import matplotlib

    colormap = matplotlib.colormaps[cmap].with_extremes(bad="black")
    width, height = hm.size_m
    aspect = height / width
    fig = new_figure(figsize=(7.0, max(2.5, min(12.0, 6.0 * aspect + 1.0))))
    ax = fig.add_subplot()
    image = ax.imshow(
        np.ma.masked_invalid(hm.z),
        origin="lower",
        extent=hm.extent,
        cmap=colormap,
        vmin=lo,
        vmax=hi if hi > lo else lo + 1e-6,
        interpolation="nearest",
    )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title is not None:
        ax.set_title(title)
    fig.colorbar(image, ax=ax, label="height [m]")
    return save_figure(fig, path, dpi=100)
