"""Output cases of the sim commands (see cases.py): ``simulate`` and ``truth``.

``simulate`` runs on tiny-v0 (the smallest pybullet world) for one simulated second with
a 40 x 30 camera; every case fails before the simulation, except where said.
"""

from __future__ import annotations

from pathlib import Path

from .cases import Case, Setup

ROUTE = Path(__file__).resolve().parents[2] / "data" / "worlds" / "tiny-route.csv"
_SMALL = ["--param", "sensors.camera.width=40", "--param", "sensors.camera.height=30"]


def _route(tmp: Path) -> Path:
    route = tmp / "route.csv"
    route.write_bytes(ROUTE.read_bytes())
    return route


def _bad_route(tmp: Path) -> Path:
    bad = tmp / "bad-route.csv"
    bad.write_text("x,y\n0,0\n1,y\n")
    return bad


def _simulate(tmp: Path) -> Setup:
    route, bad = _route(tmp), _bad_route(tmp)
    base = ["simulate", "--world", "tiny-v0", "--max-time", "1", *_SMALL]
    return Setup(
        argv=lambda out: [*base, "--route", str(route), "--out", out],
        inputs=[route],
        late={
            # the route is read after the output checks: a bad line, nothing written
            "bad-route": lambda out: [*base, "--route", str(bad), "--out", out],
            "preview-is-the-log": lambda out: [
                *base,
                "--route",
                str(route),
                "--out",
                out,
                "--preview",
                out,
            ],
            "preview-is-the-route": lambda out: [
                *base,
                "--route",
                str(route),
                "--out",
                out,
                "--preview",
                str(route),
            ],
        },
    )


def _simulate_preview(tmp: Path) -> Setup:
    route, bad = _route(tmp), _bad_route(tmp)
    base = ["simulate", "--world", "tiny-v0", "--max-time", "1", *_SMALL, "--dry-run"]
    log = str(tmp / "never.h5")
    return Setup(
        argv=lambda out: [*base, "--route", str(route), "--out", log, "--preview", out],
        inputs=[route],
        late={
            "bad-route": lambda out: [*base, "--route", str(bad), "--out", log, "--preview", out]
        },
    )


def _world_file(tmp: Path) -> Path:
    world = tmp / "my-world.toml"
    world.write_text('base = "tiny-v0"\nid = "my-world-v0"\n')
    return world


def _truth(tmp: Path) -> Setup:
    world = _world_file(tmp)
    base = ["truth", "--world", str(world)]
    return Setup(
        argv=lambda out: [*base, "--out", out],
        inputs=[world],
        late={
            "too-many-cells": lambda out: [*base, "--resolution", "1e-5", "--out", out],
            "png-is-the-out": lambda out: [*base, "--out", out, "--png", out],
        },
    )


def _truth_png(tmp: Path) -> Setup:
    world = _world_file(tmp)
    base = ["truth", "--world", str(world), "--resolution", "0.5", "--out", str(tmp / "t.npz")]
    return Setup(
        argv=lambda out: [*base, "--png", out],
        inputs=[world],
        late={"too-many-cells": lambda out: [*base, "--resolution", "1e-5", "--png", out]},
    )


CASES = [
    Case(
        "simulate",
        "file",
        _simulate,
        suffix=".h5",
        late=("bad-route", "preview-is-the-log", "preview-is-the-route"),
    ),
    Case(
        "simulate-preview",
        "file",
        _simulate_preview,
        suffix=".png",
        option="--preview",
        late=("bad-route",),
    ),
    Case("truth", "file", _truth, suffix=".npz", late=("too-many-cells", "png-is-the-out")),
    Case("truth-png", "file", _truth_png, suffix=".png", option="--png", late=("too-many-cells",)),
]
