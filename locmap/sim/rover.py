"""The four-wheel-steered scout rover: parameters, URDF, the cmd_vel conversion and its driver.

The rover follows the NASA Space Robotics Challenge (SRC) scout as the thesis modelled it
(Table 5.3): overall length 2.286 m and width 2.2098 m, wheel radius 0.275 m, track 1.87325 m,
wheelbase 1.5748 m, no lateral offset between the steering axis and the wheel. It is a chassis
box with four legs, each hanging from a vertical steering joint at a wheel position, and a
wheel on a horizontal joint at the bottom of each leg.

Frames (REP-103): the base frame is the chassis centre with x forward, y left, z up. Wheels are
ordered front-left, front-right, rear-left, rear-right (FL, FR, RL, RR), as in ROS's
``four_wheel_steering_controller``.

:func:`four_wheel_steering` is that controller's ``cmd_vel`` conversion (thesis Algorithm 3)
as a pure function; :class:`Rover` applies it to a pybullet body with velocity control on the
wheels and position control on the steering joints.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np

from locmap.errors import ConfigError

__all__ = [
    "WHEEL_NAMES",
    "Rover",
    "RoverParams",
    "WheelCommand",
    "four_wheel_steering",
    "rover_urdf",
]

#: Wheel order used by every per-wheel array of this module.
WHEEL_NAMES = ("front_left", "front_right", "rear_left", "rear_right")

# Below this speed (m/s) the ROS controller neither turns the wheels nor re-steers them.
_LIN_EPS = 0.001


@dataclass(frozen=True)
class RoverParams:
    """Geometry, masses and actuator limits of the scout rover.

    The first six fields are thesis Table 5.3; the rest are modelling choices (the SRC scout's
    masses and motor limits are not published there).

    Parameters
    ----------
    length_m, width_m : float
        Overall length (the chassis box) and width (outer wheel faces).
    wheel_radius_m : float
    track_m : float
        Distance between the left and right wheel centres.
    wheelbase_m : float
        Distance between the front and rear wheel centres.
    wheel_steering_y_offset_m : float
        Lateral offset of the wheel from its steering axis (0 for the scout).
    wheel_width_m : float or None
        Tyre width; None = ``width_m - track_m`` (the wheels reach the overall width).
    chassis_height_m : float
        Height of the chassis box.
    ground_clearance_m : float
        Height of the chassis bottom above flat ground at rest.
    chassis_mass_kg, leg_mass_kg, wheel_mass_kg : float
    max_wheel_torque_nm : float
        Motor torque limit of each wheel.
    max_wheel_speed_rad_s : float
        Wheel speed limit (commands are clipped to it).
    max_steering_torque_nm : float
    max_steering_rate_rad_s : float
        Slew-rate limit of the steering position controllers.
    steering_limit_rad : float
        Steering joint limit (pi/2: the in-place limit of the conversion).
    drive_model : {"velocity", "effort"}
        ``"velocity"`` (the v0 worlds): the wheels are velocity motors that reach the
        commanded speed with up to ``max_wheel_torque_nm``, and zero speed is the only
        brake. ``"effort"`` (the v1 worlds): an effort-limited drive, the motor's torque
        falls linearly with speed (a DC motor's torque-speed line, from
        ``max_wheel_torque_nm`` at stall to 0 at ``motor_no_load_speed_rad_s``), the
        commanded speed ramps at ``speed_ramp_m_s2``, and a zero command engages a holding
        brake of ``brake_torque_nm`` on each wheel.
    motor_no_load_speed_rad_s : float
        Effort drive: wheel speed at which the motor torque reaches 0.
    speed_ramp_m_s2 : float
        Effort drive: how fast the commanded forward speed changes.
    brake_torque_nm : float
        Effort drive: holding-brake torque per wheel at a zero command.
    wheel_shape : {"sphere", "cylinder"}
        Collision shape of the wheels. A sphere of the wheel radius (default) touches the
        ground where the tyre does and is 3-6 times cheaper for pybullet on a heightfield
        than a cylinder (measured: 5 cm cells, 60 Hz, ~100x vs ~18x real time); it is
        wider than the tyre only above the contact.
    """

    length_m: float = 2.286
    width_m: float = 2.2098
    wheel_radius_m: float = 0.275
    track_m: float = 1.87325
    wheelbase_m: float = 1.5748
    wheel_steering_y_offset_m: float = 0.0
    wheel_width_m: float | None = None
    chassis_height_m: float = 0.3
    ground_clearance_m: float = 0.45
    chassis_mass_kg: float = 200.0
    leg_mass_kg: float = 5.0
    wheel_mass_kg: float = 10.0
    max_wheel_torque_nm: float = 150.0
    max_wheel_speed_rad_s: float = 15.0
    max_steering_torque_nm: float = 300.0
    max_steering_rate_rad_s: float = 3.0
    steering_limit_rad: float = math.pi / 2
    drive_model: Literal["velocity", "effort"] = "velocity"
    motor_no_load_speed_rad_s: float = 1e9
    speed_ramp_m_s2: float = 1e9
    brake_torque_nm: float = 150.0
    wheel_shape: Literal["cylinder", "sphere"] = "sphere"

    def __post_init__(self) -> None:
        for name in (
            "length_m",
            "width_m",
            "wheel_radius_m",
            "track_m",
            "wheelbase_m",
            "chassis_height_m",
            "ground_clearance_m",
            "chassis_mass_kg",
            "leg_mass_kg",
            "wheel_mass_kg",
            "max_wheel_torque_nm",
            "max_wheel_speed_rad_s",
            "max_steering_torque_nm",
            "max_steering_rate_rad_s",
            "steering_limit_rad",
            "motor_no_load_speed_rad_s",
            "speed_ramp_m_s2",
            "brake_torque_nm",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"rover.{name}: must be a finite number > 0, got {v!r}")
        if self.wheel_width_m is not None and not (self.wheel_width_m > 0):
            raise ConfigError(f"rover.wheel_width_m: must be > 0, got {self.wheel_width_m!r}")
        if self.tyre_width_m <= 0:
            raise ConfigError(
                f"rover.width_m ({self.width_m}) must exceed rover.track_m ({self.track_m}) "
                "when wheel_width_m is not given"
            )
        if self.ground_clearance_m + 0.5 * self.chassis_height_m <= self.wheel_radius_m:
            raise ConfigError(
                "rover.ground_clearance_m: the chassis centre must be above the axles"
            )
        if self.drive_model not in ("velocity", "effort"):
            raise ConfigError(
                f"rover.drive_model: expected 'velocity' or 'effort', got {self.drive_model!r}"
            )
        if self.wheel_shape not in ("cylinder", "sphere"):
            raise ConfigError(
                f"rover.wheel_shape: expected 'cylinder' or 'sphere', got {self.wheel_shape!r}"
            )

    @property
    def tyre_width_m(self) -> float:
        """Tyre width in metres."""
        if self.wheel_width_m is not None:
            return float(self.wheel_width_m)
        return float(self.width_m - self.track_m)

    @property
    def steering_track_m(self) -> float:
        """Distance between the left and right steering axes (``track - 2 * y_offset``)."""
        return float(self.track_m - 2.0 * self.wheel_steering_y_offset_m)

    @property
    def base_height_m(self) -> float:
        """Height of the base frame (chassis centre) above flat ground at rest."""
        return float(self.ground_clearance_m + 0.5 * self.chassis_height_m)

    @property
    def axle_z_m(self) -> float:
        """Height of the wheel centres in the base frame (negative: below the chassis centre)."""
        return float(self.wheel_radius_m - self.base_height_m)

    @property
    def mass_kg(self) -> float:
        """Total mass."""
        return float(self.chassis_mass_kg + 4 * (self.leg_mass_kg + self.wheel_mass_kg))

    @property
    def min_turn_radius_m(self) -> float:
        """Smallest turn radius the conversion steers exactly (below it: the in-place limit)."""
        return 0.5 * self.steering_track_m

    def wheel_xy(self) -> np.ndarray:
        """(4, 2) steering-axis positions in the base frame, order FL, FR, RL, RR."""
        hx = 0.5 * self.wheelbase_m
        hy = 0.5 * self.steering_track_m
        return np.array([[hx, hy], [hx, -hy], [-hx, hy], [-hx, -hy]])

    def wheel_centers_base(self) -> np.ndarray:
        """(4, 3) wheel centres in the base frame at zero steering, order FL, FR, RL, RR."""
        xy = self.wheel_xy()
        off = np.array([1.0, -1.0, 1.0, -1.0]) * self.wheel_steering_y_offset_m
        return np.column_stack([xy[:, 0], xy[:, 1] + off, np.full(4, self.axle_z_m)])

    def to_dict(self) -> dict:
        """Plain JSON-serialisable fields."""
        return asdict(self)


@dataclass(frozen=True)
class WheelCommand:
    """Per-wheel set points, order FL, FR, RL, RR.

    Attributes
    ----------
    steering_rad : (4,) float64
        Steering joint angles, counter-clockwise about the base z axis.
    wheel_speed_rad_s : (4,) float64
        Wheel angular speeds; positive rolls the rover forward.
    """

    steering_rad: np.ndarray = field(default_factory=lambda: np.zeros(4))
    wheel_speed_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(4))


def four_wheel_steering(
    linear_m_s: float,
    yaw_rate_rad_s: float,
    params: RoverParams | None = None,
    previous_steering_rad=None,
) -> WheelCommand:
    """Convert a body twist (``cmd_vel``) into wheel speeds and steering angles.

    This is the conversion of ROS's ``four_wheel_steering_controller`` (thesis Algorithm 3)
    for a twist without lateral velocity: front and rear axles steer symmetrically, so the
    instantaneous centre of rotation lies on the base's y axis at ``linear / yaw_rate``.

    Parameters
    ----------
    linear_m_s : float
        Forward speed of the base.
    yaw_rate_rad_s : float
        Turn rate, counter-clockwise positive.
    params : RoverParams, optional
        Geometry (defaults to the scout).
    previous_steering_rad : (4,) array_like, optional
        Current steering angles, kept when the command is (near) zero, as the ROS
        controller does; default zeros.

    Returns
    -------
    WheelCommand

    Notes
    -----
    With ``L`` the wheelbase, ``T`` the steering track and ``r`` the wheel radius:
    front steering ``atan(w L / (2 v -+ w T))`` (left, right), rear the negatives; wheel
    speeds ``sign(v) hypot(v -+ w T / 2, w L / 2) / r``. When ``|2 v| <= |w T|`` the centre
    would lie between the wheels and all four angles are set to ``+-pi/2`` (the in-place
    limit). Below ``|v| = 1 mm/s`` the wheels stop and keep their angles: the controller
    has no in-place rotation.
    """
    p = params or RoverParams()
    v = float(linear_m_s)
    w = float(yaw_rate_rad_s)
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ConfigError(f"drive command must be finite, got v={v!r}, yaw_rate={w!r}")
    track = p.steering_track_m
    base = p.wheelbase_m
    r = p.wheel_radius_m
    if previous_steering_rad is None:
        steering = np.zeros(4)
    else:
        steering = np.array(previous_steering_rad, dtype=float).reshape(4)
    speeds = np.zeros(4)
    if abs(v) > _LIN_EPS:
        offset = w * p.wheel_steering_y_offset_m / r
        sign = math.copysign(1.0, v)
        left = sign * math.hypot(v - w * track / 2.0, base * w / 2.0) / r
        right = sign * math.hypot(v + w * track / 2.0, base * w / 2.0) / r
        speeds = np.array([left - offset, right + offset, left - offset, right + offset])
    if abs(2.0 * v) > abs(w * track):
        fl = math.atan(w * base / (2.0 * v - w * track))
        fr = math.atan(w * base / (2.0 * v + w * track))
        steering = np.array([fl, fr, -fl, -fr])
    elif abs(v) > _LIN_EPS:
        a = math.copysign(math.pi / 2.0, w)
        steering = np.array([a, a, -a, -a])
    return WheelCommand(steering_rad=steering, wheel_speed_rad_s=speeds)


# ---------------------------------------------------------------------------------- URDF


def _box_inertia(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0)


def _inertial(m: float, ixx: float, iyy: float, izz: float) -> str:
    return (
        f'<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{m!r}"/>'
        f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{izz!r}"/></inertial>'
    )


def rover_urdf(params: RoverParams | None = None) -> str:
    """The rover as URDF text, generated from its parameters.

    Links: ``base_link`` (the chassis box; its inertial origin is the link origin, so that
    pybullet's base pose is the base frame), ``<wheel>_leg`` and ``<wheel>_wheel`` for each
    wheel. Joints: ``<wheel>_steering`` (revolute about z, limited to
    ``+-steering_limit_rad``) from the chassis to the leg, ``<wheel>_axle`` (continuous about
    y) from the leg to the wheel. Legs have no collision shape: only the chassis and the
    wheels touch the terrain.

    Parameters
    ----------
    params : RoverParams, optional

    Returns
    -------
    str
    """
    p = params or RoverParams()
    cw = p.track_m - p.tyre_width_m - 0.1  # chassis between the tyres, 5 cm clear each side
    ch = p.chassis_height_m
    cl = p.length_m
    parts = ['<?xml version="1.0"?>', '<robot name="scout">']
    ixx, iyy, izz = _box_inertia(p.chassis_mass_kg, cl, cw, ch)
    box = f'<geometry><box size="{cl!r} {cw!r} {ch!r}"/></geometry>'
    parts.append(
        f'<link name="base_link">{_inertial(p.chassis_mass_kg, ixx, iyy, izz)}'
        f"<visual>{box}</visual><collision>{box}</collision></link>"
    )
    r = p.wheel_radius_m
    wwidth = p.tyre_width_m
    leg_len = -p.axle_z_m
    lm = p.leg_mass_kg
    wm = p.wheel_mass_kg
    lix, liy, liz = _box_inertia(lm, 0.08, 0.08, leg_len)
    # a solid cylinder about its own axis (y here) and the two diameters
    w_axis = 0.5 * wm * r * r
    w_diam = wm * (3.0 * r * r + wwidth * wwidth) / 12.0
    if p.wheel_shape == "cylinder":
        wgeom = (
            '<origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>'
            f'<geometry><cylinder radius="{r!r}" length="{wwidth!r}"/></geometry>'
        )
    else:
        wgeom = f'<geometry><sphere radius="{r!r}"/></geometry>'
    lim = p.steering_limit_rad
    for name, xy, off in zip(WHEEL_NAMES, p.wheel_xy(), (1.0, -1.0, 1.0, -1.0), strict=True):
        # plain floats: numpy 2 scalars repr as 'np.float64(...)', which URDF cannot parse
        x, y = float(xy[0]), float(xy[1])
        leg_geom = (
            f'<origin xyz="0 0 {-leg_len / 2.0!r}" rpy="0 0 0"/>'
            f'<geometry><box size="0.08 0.08 {leg_len!r}"/></geometry>'
        )
        leg_inertial = _inertial(lm, lix, liy, liz)
        parts.append(f'<link name="{name}_leg">{leg_inertial}<visual>{leg_geom}</visual></link>')
        parts.append(
            f'<link name="{name}_wheel">{_inertial(wm, w_diam, w_axis, w_diam)}'
            f"<visual>{wgeom}</visual><collision>{wgeom}</collision></link>"
        )
        parts.append(
            f'<joint name="{name}_steering" type="revolute"><parent link="base_link"/>'
            f'<child link="{name}_leg"/><origin xyz="{x!r} {y!r} 0" rpy="0 0 0"/>'
            f'<axis xyz="0 0 1"/><limit lower="{-lim!r}" upper="{lim!r}" '
            f'effort="{p.max_steering_torque_nm!r}" velocity="{p.max_steering_rate_rad_s!r}"/>'
            "</joint>"
        )
        parts.append(
            f'<joint name="{name}_axle" type="continuous"><parent link="{name}_leg"/>'
            f'<child link="{name}_wheel"/>'
            f'<origin xyz="0 {off * p.wheel_steering_y_offset_m!r} {-leg_len!r}" rpy="0 0 0"/>'
            f'<axis xyz="0 1 0"/><limit effort="{p.max_wheel_torque_nm!r}" '
            f'velocity="{p.max_wheel_speed_rad_s!r}"/></joint>'
        )
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


# --------------------------------------------------------------------------------- driver


class Rover:
    """The rover body in a pybullet client, driven through :func:`four_wheel_steering`.

    Build it with :meth:`load` (the :class:`~locmap.sim.world.World` does). Commands stay
    in force until the next :meth:`drive`; the wheels use velocity control with the torque
    limit, the steering joints position control with the slew-rate limit.

    Parameters
    ----------
    pb : module
        The ``pybullet`` module.
    client : int
        Physics client id.
    body : int
        Body id of a rover loaded from :func:`rover_urdf`.
    params : RoverParams
    friction : float
        Lateral friction coefficient of the wheels and the chassis (pybullet multiplies it
        with the terrain's).
    """

    def __init__(self, pb, client: int, body: int, params: RoverParams, friction: float = 1.0):
        self._p = pb
        self.client = int(client)
        self.body = int(body)
        self.params = params
        self.friction = float(friction)
        names = {}
        for j in range(pb.getNumJoints(body, physicsClientId=client)):
            info = pb.getJointInfo(body, j, physicsClientId=client)
            names[info[1].decode()] = j
        self.steering_joints = [names[f"{n}_steering"] for n in WHEEL_NAMES]
        self.wheel_joints = [names[f"{n}_axle"] for n in WHEEL_NAMES]
        # link index of a child link equals its joint index in pybullet
        self.wheel_links = list(self.wheel_joints)
        self.command = WheelCommand()
        self.linear_m_s = 0.0
        self.yaw_rate_rad_s = 0.0
        self.effort = params.drive_model == "effort"
        self.speed_cmd_m_s = 0.0  # effort drive: the ramped forward speed now
        self._held_rad: np.ndarray | None = None  # effort drive: wheel angles the brake holds
        # What the motors were last sent (pybullet keeps motor targets between steps, so an
        # unchanged set point is not sent again: the same physics, bit for bit, for less
        # Python per step; both are forgotten by reset_drive).
        self._sent_steer: tuple[float, ...] | None = None
        self._braking = False
        # Effort drive: the (ramped speed, commanded speed, turn rate) whose command apply()
        # sent last; while the ramp holds it, update() only moves the torque line (see there).
        self._ramp_sent: tuple[float, float, float] | None = None
        self._configure()

    @classmethod
    def load(
        cls,
        pb,
        client: int,
        params: RoverParams | None = None,
        *,
        position=(0.0, 0.0, 1.0),
        quat_xyzw=(0.0, 0.0, 0.0, 1.0),
        friction: float = 1.0,
    ) -> Rover:
        """Write the URDF to a temporary file, load it into ``client`` and wrap it."""
        params = params or RoverParams()
        fd, path = tempfile.mkstemp(prefix="locmap-scout-", suffix=".urdf")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(rover_urdf(params))
            body = pb.loadURDF(
                path,
                basePosition=list(position),
                baseOrientation=list(quat_xyzw),
                flags=pb.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=client,
            )
        finally:
            os.unlink(path)
        return cls(pb, client, body, params, friction)

    def _configure(self) -> None:
        pb, c, b = self._p, self.client, self.body
        pb.changeDynamics(
            b,
            -1,
            lateralFriction=self.friction,
            activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
            linearDamping=0.0,
            angularDamping=0.0,
            physicsClientId=c,
        )
        # Damping is per multibody (set on the base above): pybullet ignores the whole call
        # when a link index comes with linearDamping, so the links get friction only.
        for link in self.wheel_links:
            pb.changeDynamics(
                b,
                link,
                lateralFriction=self.friction,
                rollingFriction=0.0,
                spinningFriction=0.0,
                physicsClientId=c,
            )
        self.apply(WheelCommand())

    def apply(self, command: WheelCommand) -> None:
        """Send per-wheel set points (clipped to the joint limits) to the motors."""
        p = self.params
        self._ramp_sent = None  # _send_ramped sets it again after a ramped command
        steer = np.clip(command.steering_rad, -p.steering_limit_rad, p.steering_limit_rad)
        speed = np.clip(
            command.wheel_speed_rad_s, -p.max_wheel_speed_rad_s, p.max_wheel_speed_rad_s
        )
        self.command = WheelCommand(steering_rad=steer, wheel_speed_rad_s=speed)
        pb, c, b = self._p, self.client, self.body
        sent = tuple(float(a) for a in steer)
        if sent != self._sent_steer:
            for j, target in zip(self.steering_joints, sent, strict=True):
                pb.setJointMotorControl2(
                    b,
                    j,
                    pb.POSITION_CONTROL,
                    targetPosition=target,
                    force=p.max_steering_torque_nm,
                    maxVelocity=p.max_steering_rate_rad_s,
                    physicsClientId=c,
                )
        self._sent_steer = sent
        if self.effort:
            self._apply_effort()
            return
        pb.setJointMotorControlArray(
            b,
            self.wheel_joints,
            pb.VELOCITY_CONTROL,
            targetVelocities=[float(s) for s in speed],
            forces=[p.max_wheel_torque_nm] * 4,
            physicsClientId=c,
        )

    def _apply_effort(self) -> None:
        """Effort drive: the brake at a zero command, else speed targets under the torque line."""
        p, pb, c, b = self.params, self._p, self.client, self.body
        states = pb.getJointStates(b, self.wheel_joints, physicsClientId=c)
        if not np.any(self.command.wheel_speed_rad_s):
            if self._held_rad is None:
                self._held_rad = np.array([s[0] for s in states])
            pb.setJointMotorControlArray(
                b,
                self.wheel_joints,
                pb.POSITION_CONTROL,
                targetPositions=[float(a) for a in self._held_rad],
                forces=[p.brake_torque_nm] * 4,
                physicsClientId=c,
            )
            self._braking = True
            return
        self._held_rad = None
        self._braking = False
        # The DC motor's torque line, max_torque * clip(1 - |omega| / omega_0, 0, 1), in
        # Python floats: the same IEEE operations as the numpy form (bit for bit), at a
        # fraction of its cost for four wheels (it runs before every physics step).
        top, no_load = p.max_wheel_torque_nm, p.motor_no_load_speed_rad_s
        torque = [top * min(max(1.0 - abs(s[1]) / no_load, 0.0), 1.0) for s in states]
        pb.setJointMotorControlArray(
            b,
            self.wheel_joints,
            pb.VELOCITY_CONTROL,
            targetVelocities=[float(s) for s in self.command.wheel_speed_rad_s],
            forces=torque,
            physicsClientId=c,
        )

    def drive(self, linear_m_s: float, yaw_rate_rad_s: float = 0.0) -> WheelCommand:
        """Command a body twist: forward speed (m/s) and turn rate (rad/s, CCW positive).

        With the effort drive the forward speed is reached through the ramp (see
        :meth:`update`). Returns the :class:`WheelCommand` that was sent.
        """
        self.linear_m_s = float(linear_m_s)
        self.yaw_rate_rad_s = float(yaw_rate_rad_s)
        if self.effort:
            four_wheel_steering(linear_m_s, yaw_rate_rad_s, self.params)  # checks the command
            return self._send_ramped()
        cmd = four_wheel_steering(
            linear_m_s, yaw_rate_rad_s, self.params, previous_steering_rad=self.command.steering_rad
        )
        self.apply(cmd)
        return cmd

    def _send_ramped(self) -> WheelCommand:
        v = self.speed_cmd_m_s
        # keep the commanded path curvature while the speed ramps
        w = self.yaw_rate_rad_s * v / self.linear_m_s if self.linear_m_s else 0.0
        cmd = four_wheel_steering(
            v, w, self.params, previous_steering_rad=self.command.steering_rad
        )
        self.apply(cmd)
        self._ramp_sent = (v, self.linear_m_s, self.yaw_rate_rad_s)
        return cmd

    def update(self, dt: float) -> None:
        """Before each physics step: ramp the speed and set the torque limits (effort drive).

        A no-op for the velocity drive, whose motors pybullet runs by itself.
        """
        if not self.effort:
            return
        if self._braking and self.linear_m_s == 0.0 and self.speed_cmd_m_s == 0.0:
            return  # held by the brake: the same targets as last step (see __init__)
        target = self.linear_m_s
        step = self.params.speed_ramp_m_s2 * dt
        v = self.speed_cmd_m_s
        self.speed_cmd_m_s = min(target, v + step) if target >= v else max(target, v - step)
        if self._ramp_sent == (self.speed_cmd_m_s, self.linear_m_s, self.yaw_rate_rad_s):
            # The ramp holds the command sent last: four_wheel_steering would give the same
            # set points (a pure function of the twist and, below 1 mm/s, of the angles it
            # gave last time), so only the torque line, which follows the wheel speeds,
            # changes. Skipping the rest saves most of the drive's Python per step; the
            # physics is the same bit for bit (tests/sim/test_drive_physics.py); lunar-v3 trials
            # run 4-8 % faster (two 10-cell samples, old and new code side by side).
            self._apply_effort()
            return
        self._send_ramped()

    def reset_drive(self) -> None:
        """Forget commands and the ramp (after a teleport or a state restore)."""
        self.command = WheelCommand()
        self.speed_cmd_m_s = 0.0
        self._held_rad = None
        self._sent_steer = None
        self._braking = False
        self.drive(0.0, 0.0)

    def stop(self) -> None:
        """Zero command: velocity drive holds zero speed, effort drive ramps to the brake."""
        self.drive(0.0, 0.0)

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured steering angles (4,) in rad and wheel speeds (4,) in rad/s."""
        pb = self._p
        steer = pb.getJointStates(self.body, self.steering_joints, physicsClientId=self.client)
        wheel = pb.getJointStates(self.body, self.wheel_joints, physicsClientId=self.client)
        return np.array([s[0] for s in steer]), np.array([s[1] for s in wheel])

    def wheel_positions(self) -> np.ndarray:
        """(4, 3) world positions of the wheel centres, order FL, FR, RL, RR."""
        states = self._p.getLinkStates(self.body, self.wheel_links, physicsClientId=self.client)
        return np.array([s[4] for s in states], dtype=float)
