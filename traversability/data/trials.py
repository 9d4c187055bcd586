"""One physics trial on the true terrain (thesis section 5.4, steps 2-5).

A trial, for one :class:`~traversability.data.plan.TrialSpec`:

1. **Settle.** Teleport the rover to the planned pose with its wheels' lowest point a drop
   height above the highest terrain under its footprint
   (:meth:`locmap.sim.world.World.footprint_max_height`), and let it fall and come to rest.
   The ladder is *relative* to that local maximum, not absolute world heights as in the
   thesis's Gazebo worlds: the worlds here span up to 20 m of relief, so an absolute 6.5 m
   would be a 10 m fall on a low start and a start inside the ground on a high one, while a
   relative rung gives every start the same fall. The checks begin after the world's
   ``settle_wait_s`` (the thesis waits 5 s after the drop; the v0 worlds were collected
   without the wait). It is *ready* when, checked every 0.5 s for at most 10 s, all of
   these have held for 5
   consecutive seconds (10 checks): linear velocity below 0.01 m/s on each axis, angular
   velocity below 1 deg/s on each axis, roll and pitch within 45 deg, position within 1 m of
   the planned x and y, heading within 10 deg of the planned one. Otherwise the next lower
   drop height of the ladder (thesis: 6.5, 4, 3, 2, 1, 0, -1 m) is tried; after the last the
   start is recorded as ``settle_failed``. From lunar-v3 on (``settle_lowered_m``) a first
   rung comes before the ladder: the rover is placed on the plane of the terrain under its
   wheels, 2 cm clear of it (:meth:`locmap.sim.world.World.terrain_pose`), and settles from
   there, so that it starts where the plan put it. A 6.5 m fall in lunar gravity (4.6 m/s at
   the ground) bounces: on a lunar-v2 sample the settled start was 17 cm from the plan
   (median), and a 2.5 cm, 0.3 deg move of the plan moved it 5 cm and 0.9 deg (median; up to
   24 cm and 9 deg), which is what made jittered repeats disagree. The rung's "drop height"
   in the results is its clearance.
2. **Drive** straight at 1.5 m/s (a constant ``cmd_vel``, no heading correction, as the
   thesis) from the settled pose for 4.614 m along its heading, with a 15 s limit, recording
   the true pose at 20 Hz (the odometry trace; ``t`` from the start of the drive).
3. **Stop** on the first of, checked every physics step: overturn (roll or pitch beyond
   45 deg), heading deviation of 90 deg or more from the start heading, a wheel centre leaving
   the strip of the settled start pose (left or right edge at 2 m to either side: "left" /
   "right"; the back edge 2.143 m behind the start centre: "back"), arrival (the base has
   advanced 4.614 m along the start heading), or the time limit ("timeout"; in the v1 worlds
   also a drive that advanced less than 5 cm in the last 3 s: blocked, ended at once).

The time cost of a success is the driving time at arrival, interpolated linearly between
the two physics steps around it (so it does not move in 1/60 s steps).

Trials run in a *local world* (``World(region=...)``): only the terrain around the start, at
5 cm with the rocks baked in, which is what makes ~8k trials affordable. The region is a
square around the start position that holds the strip of every heading plus a margin, so
the trials of one sample cell share it (:class:`TrialRunner` keeps it and resets it between
trials). A trial depends only on (world, spec, parameters): the same result in any process,
any order, on any backend. Nothing in a trial is random, so the trial seed
(:func:`~traversability.data.plan.trial_seed`) is not needed.
"""

from __future__ import annotations

import contextlib
import math
import os
import weakref
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from locmap.errors import ConfigError, InputError
from traversability.data.geometry import BACK_EDGE_M, DRIVE_DISTANCE_M, FRONT_EDGE_M, STRIP_WIDTH_M
from traversability.data.plan import TrialSpec
from traversability.data.trialset import TrialResult

__all__ = ["BLOCKED_PROGRESS_M", "DROP_HEIGHTS_M", "TrialParams", "TrialRunner", "run_trial"]

#: Thesis drop-height ladder in metres (here above the local terrain maximum).
DROP_HEIGHTS_M = (6.5, 4.0, 3.0, 2.0, 1.0, 0.0, -1.0)

#: Progress along the start heading below which a drive counts as blocked (see
#: ``TrialParams.blocked_after_s``).
BLOCKED_PROGRESS_M = 0.05


@dataclass(frozen=True)
class TrialParams:
    """The trial procedure's numbers (defaults: the thesis).

    Parameters
    ----------
    drop_heights_m : tuple of float
        Settle ladder, tried in order.
    settle_check_s, settle_timeout_s, settle_still_s : float
        Readiness is checked every ``settle_check_s`` for at most ``settle_timeout_s`` and
        must hold for ``settle_still_s`` in a row.
    still_lin_m_s, still_ang_deg_s : float
        Rest thresholds on each axis of the linear and angular velocity.
    max_tilt_deg : float
        Roll and pitch limit, while settling and driving (overturn).
    max_start_offset_m, max_start_yaw_deg : float
        How far the settled pose may be from the plan.
    speed_m_s, distance_m, time_limit_s : float
        The drive.
    max_heading_dev_deg : float
        Heading deviation that ends a drive.
    odometry_hz : float
        Rate of the recorded pose trace.
    region_margin_m : float
        Terrain kept around the strip in the local world.
    collision_resolution_m : float
        Cell size of the local world's heightfield.
    settle_wait_s : float or None
        Wait after each drop before the settle checks begin; None = the world's
        ``settle_wait_s`` (lunar-v1 / mars-v1: the thesis's 5 s; v0 worlds: 0).
    blocked_after_s : float or None
        A drive that advanced less than :data:`BLOCKED_PROGRESS_M` along its heading in the
        last ``blocked_after_s`` seconds ends as ``timeout`` at once; None = the world's
        ``blocked_after_s`` (None in the v0 worlds: only the time limit), ``inf`` = never.
    settle_hz : float or None
        Physics rate while settling; None = the world's ``settle_hz`` (None: its
        ``physics_hz``). The drive always runs at the world's ``physics_hz``.
    settle_from_drop : bool or None
        Run the settle checks from the drop on, the verdict no earlier than the wait;
        None = the world's ``settle_from_drop`` (lunar-v2 / mars-v2: True).
    abandon_at_rest_s : float
        A drop height is given up early when the rover has been at rest (velocity criteria
        met) for this long with its pose out of bounds (tilt, offset or heading): a rover at
        rest does not move back by itself, and starts on rough ground otherwise spend up to
        10 s per rung waiting for a verdict that is already clear. ``inf`` gives the plain
        procedure.
    settle_abandon : {"rest", "misplaced"} or None
        What ``abandon_at_rest_s`` counts: checks at rest with the pose out of bounds
        (``"rest"``), or any check with the pose out of bounds (``"misplaced"``: a rover
        that landed on its back or turned away gives up the rung without waiting to come to
        rest, which on lunar-v1 takes up to the whole 15 s rung while it rocks); None = the
        world's ``settle_abandon``.
    settle_lowered_m : float or None
        Clearance of a first settle rung that places the rover on the plane of the terrain
        under its wheels (``World.terrain_pose``) before the drop ladder; None = the world's
        ``settle_lowered_m`` (None before lunar-v3: the ladder alone), ``inf`` = never.
    """

    drop_heights_m: tuple[float, ...] = DROP_HEIGHTS_M
    settle_check_s: float = 0.5
    settle_timeout_s: float = 10.0
    settle_still_s: float = 5.0
    still_lin_m_s: float = 0.01
    still_ang_deg_s: float = 1.0
    max_tilt_deg: float = 45.0
    max_start_offset_m: float = 1.0
    max_start_yaw_deg: float = 10.0
    speed_m_s: float = 1.5
    distance_m: float = DRIVE_DISTANCE_M
    time_limit_s: float = 15.0
    max_heading_dev_deg: float = 90.0
    odometry_hz: float = 20.0
    region_margin_m: float = 1.5
    collision_resolution_m: float = 0.05
    abandon_at_rest_s: float = 1.0
    settle_wait_s: float | None = None
    blocked_after_s: float | None = None
    settle_hz: float | None = None
    settle_from_drop: bool | None = None
    settle_abandon: str | None = None
    settle_lowered_m: float | None = None

    def __post_init__(self) -> None:
        hs = tuple(float(h) for h in self.drop_heights_m)
        if not hs or not all(math.isfinite(h) for h in hs):
            raise ConfigError("trial.drop_heights_m: expected a non-empty list of numbers")
        object.__setattr__(self, "drop_heights_m", hs)
        for name, value in asdict(self).items():
            if name == "drop_heights_m":
                continue
            if name == "abandon_at_rest_s" and value == math.inf:
                continue
            if name == "settle_wait_s":
                if value is not None and not (
                    isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
                ):
                    raise ConfigError(f"trial.settle_wait_s: must be a number >= 0, got {value!r}")
                continue
            if name == "settle_hz":
                if value is not None and not (
                    isinstance(value, (int, float)) and math.isfinite(value) and value > 0
                ):
                    raise ConfigError(
                        f"trial.settle_hz: must be a finite number > 0, got {value!r}"
                    )
                continue
            if name == "settle_from_drop":
                if value is not None and not isinstance(value, bool):
                    raise ConfigError(
                        f"trial.settle_from_drop: expected true or false, got {value!r}"
                    )
                continue
            if name == "settle_lowered_m":
                if value is not None and not (
                    isinstance(value, (int, float))
                    and not isinstance(value, bool)
                    and (value == math.inf or (math.isfinite(value) and value >= 0))
                ):
                    raise ConfigError(
                        f"trial.settle_lowered_m: must be a number >= 0 or inf, got {value!r}"
                    )
                continue
            if name == "settle_abandon":
                if value not in (None, "rest", "misplaced"):
                    raise ConfigError(
                        f"trial.settle_abandon: expected 'rest' or 'misplaced', got {value!r}"
                    )
                continue
            if name == "blocked_after_s":
                if value is not None and not (isinstance(value, (int, float)) and value > 0):
                    raise ConfigError(f"trial.blocked_after_s: must be a number > 0, got {value!r}")
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"trial.{name}: must be a finite number > 0, got {value!r}")
        if self.settle_still_s > self.settle_timeout_s:
            raise ConfigError("trial.settle_still_s: must not exceed trial.settle_timeout_s")

    def to_dict(self) -> dict:
        """JSON-friendly fields."""
        d = asdict(self)
        d["drop_heights_m"] = list(self.drop_heights_m)
        if d["settle_lowered_m"] is None:
            # left out at its default, so that the records of the collections made before
            # the option existed still equal it (shipped trials are checked against them)
            del d["settle_lowered_m"]
        return d


def _world_name(world: Any) -> str:
    from locmap.sim.registry import WorldSpec

    if isinstance(world, WorldSpec):
        return world.id
    return os.fspath(world)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _cell_region(spec: TrialSpec, params: TrialParams) -> tuple[float, float, float, float]:
    """The square around a start that holds its strip for every heading, plus the margin.

    It depends on the start position only, so the trials of one sample cell (all its
    headings) share one local world.
    """
    r = math.hypot(max(FRONT_EDGE_M, -BACK_EDGE_M), 0.5 * STRIP_WIDTH_M) + params.region_margin_m
    return (spec.x - r, spec.x + r, spec.y - r, spec.y + r)


def _cell_world(world: Any, spec: TrialSpec, params: TrialParams):
    """A fresh local world around a start (see :func:`_cell_region`)."""
    from locmap.sim.world import World

    return World(
        world,
        region=_cell_region(spec, params),
        collision_resolution_m=params.collision_resolution_m,
        start=(spec.x, spec.y, 0.0),
    )


def _settle(w, spec: TrialSpec, params: TrialParams) -> float | None:
    """Try the drop ladder; the drop height that settled, or None.

    Runs at the world's (or the parameters') settle rate and leaves the world at its built
    physics rate for the drive.
    """
    hz = w.spec.settle_hz if params.settle_hz is None else params.settle_hz
    w.set_physics_hz(hz)
    try:
        return _settle_ladder(w, spec, params)
    finally:
        w.set_physics_hz(None)


#: Height above the footprint's highest ground (m) at which the lowered rung's collision pass
#: runs: the thesis ladder's first rung, where the rover's and the terrain's bounding boxes no
#: longer overlap.
_CLEAR_OF_CONTACTS_M = DROP_HEIGHTS_M[0]


def _settle_ladder(w, spec: TrialSpec, params: TrialParams) -> float | None:
    pb, cl, body = w._p, w.client, w.rover.body
    steps = max(1, round(params.settle_check_s / w.dt))
    checks = round(params.settle_timeout_s / params.settle_check_s)
    need = round(params.settle_still_s / params.settle_check_s)
    lin_tol = params.still_lin_m_s
    ang_tol = math.radians(params.still_ang_deg_s)
    tilt = math.radians(params.max_tilt_deg)
    yaw_tol = math.radians(params.max_start_yaw_deg)
    abandon = params.abandon_at_rest_s / params.settle_check_s
    wait_s = w.spec.settle_wait_s if params.settle_wait_s is None else params.settle_wait_s
    from_drop = (
        w.spec.settle_from_drop if params.settle_from_drop is None else params.settle_from_drop
    )
    abandon_moving = (
        w.spec.settle_abandon if params.settle_abandon is None else params.settle_abandon
    ) == "misplaced"
    if from_drop:
        # the checks run through the wait: no verdict before check `first`, and as many
        # checks after the wait as without the overlap (the same longest rung)
        first = round(wait_s / params.settle_check_s)
        wait_steps = 0
    else:
        first = 0
        wait_steps = round(wait_s / w.dt)
    checks += first
    lowered = (
        w.spec.settle_lowered_m if params.settle_lowered_m is None else params.settle_lowered_m
    )
    rungs = [("lowered", lowered)] if lowered is not None and math.isfinite(lowered) else []
    rungs += [("drop", h) for h in params.drop_heights_m]
    for kind, h in rungs:
        if kind == "lowered":
            # Clear of the ground first, and one collision pass there: pybullet keeps the
            # contact manifolds of the last trial across World.reset (restoreState), and a
            # rover placed 2 cm above the ground meets them at once, so without this pass a
            # start settled millimetres apart depending on which trial the process ran
            # before (lunar-demo-v3's trial 998: 2.4 mm, outside the shipped sets' 1 mm).
            # With the manifolds released, a kept world gives a fresh world's result, as
            # the ladder's drops always did (tests/sim/test_settle_lowered.py).
            w.release_contacts(spec.x, spec.y, spec.yaw, clear_m=_CLEAR_OF_CONTACTS_M)
            z, roll, pitch = w.terrain_pose(spec.x, spec.y, spec.yaw, clearance_m=h)
            w.teleport(spec.x, spec.y, spec.yaw, z=z, roll=roll, pitch=pitch)
        else:
            w.teleport(spec.x, spec.y, spec.yaw, drop_height_m=h)
        if wait_steps:
            w.step(wait_steps)
        ok_run = stuck_run = 0
        for k in range(checks):
            w.step(steps)
            pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=cl)
            lin, ang = pb.getBaseVelocity(body, physicsClientId=cl)
            roll, pitch, yaw = pb.getEulerFromQuaternion(quat)
            rest = max(abs(v) for v in lin) < lin_tol and max(abs(v) for v in ang) < ang_tol
            placed = (
                abs(roll) <= tilt
                and abs(pitch) <= tilt
                and math.hypot(pos[0] - spec.x, pos[1] - spec.y) <= params.max_start_offset_m
                and abs(_wrap(yaw - spec.yaw)) <= yaw_tol
            )
            ok_run = ok_run + 1 if rest and placed else 0
            stuck_run = stuck_run + 1 if (rest or abandon_moving) and not placed else 0
            if ok_run >= need and k + 1 >= first:
                return h
            # the remaining checks cannot make up a full still run any more
            if ok_run + (checks - k - 1) < need or stuck_run >= abandon:
                break
    return None


def _tilt_of(quat) -> tuple[float, float]:
    """Roll and pitch (ZYX Euler) of an x, y, z, w quaternion."""
    x, y, z, w = quat
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    return roll, math.asin(sp)


def _drive(w, params: TrialParams):
    """Drive from the settled pose; (fail type, time, start pose, end pose, odometry)."""
    pb, cl, rover = w._p, w.client, w.rover
    body = rover.body
    pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=cl)
    yaw0 = pb.getEulerFromQuaternion(quat)[2]
    x0, y0 = pos[0], pos[1]
    start = np.array([x0, y0, yaw0])
    fx, fy = math.cos(yaw0), math.sin(yaw0)
    tilt = math.radians(params.max_tilt_deg)
    head = math.radians(params.max_heading_dev_deg)
    half_w = 0.5 * STRIP_WIDTH_M
    dt = w.dt
    n_max = round(params.time_limit_s / dt)
    odo_every = max(1, round(1.0 / (params.odometry_hz * dt)))
    links = rover.wheel_links
    odo = [(0.0, x0, y0, yaw0)]
    rover.drive(params.speed_m_s, 0.0)
    prev_s = 0.0
    fail, t_end = "timeout", n_max * dt
    blocked_s = w.spec.blocked_after_s if params.blocked_after_s is None else params.blocked_after_s
    window = round(blocked_s / dt) if blocked_s is not None and math.isfinite(blocked_s) else 0
    progress = np.zeros(window + 1) if window else None  # ring of the advance s, per step
    yaw = yaw0
    for n in range(1, n_max + 1):
        rover.update(dt)  # the effort drive's ramp and torque line (a no-op for velocity motors)
        pb.stepSimulation(physicsClientId=cl)
        pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=cl)
        roll, pitch = _tilt_of(quat)
        yaw = pb.getEulerFromQuaternion(quat)[2]
        t = n * dt
        if n % odo_every == 0:
            odo.append((t, pos[0], pos[1], yaw))
        if abs(roll) > tilt or abs(pitch) > tilt:
            fail, t_end = "overturn", t
            break
        if abs(_wrap(yaw - yaw0)) >= head:
            fail, t_end = "heading", t
            break
        states = pb.getLinkStates(body, links, physicsClientId=cl)
        side = None
        for k, st in enumerate(states):
            dx, dy = st[4][0] - x0, st[4][1] - y0
            s_w = dx * fx + dy * fy
            l_w = -dx * fy + dy * fx
            if l_w > half_w:
                side = "left" if k in (0, 2) else "right"
            elif l_w < -half_w:
                side = "right" if k in (1, 3) else "left"
            elif s_w < BACK_EDGE_M:
                side = "back"
            if side is not None:
                break
        if side is not None:
            fail, t_end = side, t
            break
        s = (pos[0] - x0) * fx + (pos[1] - y0) * fy
        if s >= params.distance_m:
            frac = (params.distance_m - prev_s) / (s - prev_s) if s > prev_s else 1.0
            fail, t_end = "none", t - dt + frac * dt
            break
        if progress is not None:
            progress[n % (window + 1)] = s
            if n >= window and s - progress[(n - window) % (window + 1)] < BLOCKED_PROGRESS_M:
                fail, t_end = "timeout", t  # blocked: no progress for blocked_after_s
                break
        prev_s = s
    rover.drive(0.0, 0.0)
    if odo[-1][0] != n * dt:
        odo.append((n * dt, pos[0], pos[1], yaw))
    end = np.array([pos[0], pos[1], yaw])
    return fail, float(t_end), start, end, np.asarray(odo, dtype=np.float64)


def run_trial(world: Any, spec: TrialSpec, params: TrialParams | None = None) -> TrialResult:
    """Run one trial in a fresh local world.

    Parameters
    ----------
    world : str, os.PathLike, WorldSpec or Terrain
        The world (registered id, TOML file, spec or terrain).
    spec : TrialSpec
    params : TrialParams, optional

    Returns
    -------
    TrialResult
    """
    if not isinstance(spec, TrialSpec):
        raise InputError(f"spec: expected a TrialSpec, got {type(spec).__name__}")
    params = params or TrialParams()
    w = _cell_world(world, spec, params)
    try:
        return _trial_in(w, spec, params)
    finally:
        w.close()


def _trial_in(w, spec: TrialSpec, params: TrialParams) -> TrialResult:
    """One trial in a local world built for the spec's start (fresh or just reset)."""
    h = _settle(w, spec, params)
    if h is None:
        return TrialResult.settle_failed(spec)
    fail, t, start, end, odo = _drive(w, params)
    return TrialResult(
        trial_id=spec.trial_id,
        cell=spec.cell,
        heading_index=spec.heading_index,
        start_pose=start,
        success=fail == "none",
        fail_type=fail,
        time_s=t,
        end_pose=end,
        drop_height_m=h,
        odometry=odo,
    )


#: The local world an unpickled :class:`TrialRunner` leaves to the next one in this process:
#: ``owner`` (the runner's world and parameters), ``key`` (start x, y), ``world`` and
#: ``runner`` (a weak reference to the runner that left it).
_PROCESS_WORLD: dict = {}


class TrialRunner:
    """A picklable ``trial_fn`` for :func:`~traversability.data.shards.collect_trials`.

    Holds only the world (id, TOML path or spec) and the parameters. In each process it
    builds the terrain once (:func:`locmap.sim.terrain.get_terrain` caches it) and keeps the
    local world of the last start position: the next trial from the same sample cell (the
    plan orders a cell's headings together) only :meth:`~locmap.sim.world.World.reset` s it,
    which gives the same trajectory bit for bit as a fresh world (tested), so a result never
    depends on which trials a process ran before. Process backends send a fresh copy of the
    runner with every task; the copies of one process pass that world on to each other
    (``__setstate__``), so a cell's world is built once per process, not once per trial.

    Parameters
    ----------
    world : str, os.PathLike or WorldSpec
    params : TrialParams, optional
    """

    def __init__(self, world: Any, params: TrialParams | None = None):
        self.world = world
        self.params = params or TrialParams()
        self._key: tuple[float, float] | None = None
        self._world = None
        self._shared = False

    def __call__(self, spec: TrialSpec) -> TrialResult:
        """Run the trial of ``spec`` (in the kept local world when the start is the same)."""
        from locmap.sim.terrain import get_terrain

        if not isinstance(spec, TrialSpec):
            raise InputError(f"spec: expected a TrialSpec, got {type(spec).__name__}")
        if self._shared:
            self._adopt_process_world()
        key = (float(spec.x), float(spec.y))
        if self._world is not None and key == self._key:
            self._world.reset()
        else:
            self.close()
            self._world = _cell_world(get_terrain(self.world), spec, self.params)
            self._key = key
        result = _trial_in(self._world, spec, self.params)
        if self._shared:
            _PROCESS_WORLD.update(
                owner=self._slot_key(),
                key=self._key,
                world=self._world,
                runner=weakref.ref(self),
            )
        return result

    def _slot_key(self) -> str:
        return repr((self.world, self.params))

    def _adopt_process_world(self) -> None:
        """Take over the local world this process kept for an equal runner (see __setstate__)."""
        if self._world is not None or not _PROCESS_WORLD:
            return
        if _PROCESS_WORLD["runner"]() is not None:
            return  # its runner is still in use (a scheduler may reuse one unpickled runner)
        slot = dict(_PROCESS_WORLD)
        _PROCESS_WORLD.clear()
        if slot["owner"] == self._slot_key():
            self._world, self._key = slot["world"], slot["key"]
        else:
            slot["world"].close()  # nobody else holds it

    def close(self) -> None:
        """Disconnect the kept pybullet client (idempotent)."""
        if self._world is not None:
            if _PROCESS_WORLD.get("world") is self._world:
                _PROCESS_WORLD.clear()
            self._world.close()
        self._world, self._key = None, None

    def __getstate__(self) -> dict:
        # what travels to other processes: never a pybullet client
        return {"world": self.world, "params": self.params}

    def __setstate__(self, state: dict) -> None:
        # joblib (loky) and Dask send the runner with every task, so a worker unpickles a new
        # one per trial; without sharing, each would build the cell's local world again for
        # every heading. An unpickled runner therefore hands its world on, through a
        # one-entry per-process slot, to the next runner of the same world and parameters.
        self.__init__(state["world"], state["params"])
        self._shared = True

    def __del__(self) -> None:
        if self._shared and _PROCESS_WORLD.get("world") is self._world:
            return  # kept for the next runner of this process
        with contextlib.suppress(Exception):
            self.close()

    def __repr__(self) -> str:
        return f"TrialRunner({_world_name(self.world)!r})"
