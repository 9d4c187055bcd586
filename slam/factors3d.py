"""The measurements and covariances of iSAM2's 3-D factors, in numpy and Python floats.

:mod:`slam.isam3d` builds its graph from them (see that module for the graph). Nothing here
imports gtsam; the tests check each function against GTSAM's own error functions and
finite differences:

* :func:`odometry_between3`: the ``BetweenFactorPose3`` measurement and covariance of one
  wheel-odometry step with the IMU's roll and pitch;
* :func:`landmark_measurement3`: a levelled-frame ``(range, bearing, elevation)`` observation
  as the ``BearingRangeFactor3D`` measurement ``(Unit3, range)`` in the base frame, with its
  covariance in GTSAM's Unit3 basis (:func:`unit3_basis`);
* :func:`xyz_yaw_cov` and :func:`prior_cov6`: a Pose3 tangent covariance to the world's
  ``x, y, z, yaw`` and back.

The per-step functions work on Python floats, row by row: a step has a few observations
and 3x3 matrices, where numpy's cost per call was most of iSAM2's Python time
(``locmap bench slam``'s 300-step rows).
"""

from __future__ import annotations

import math

import numpy as np

from locmap.sensorlog import SensorNoise
from slam.models3d import measurement_cov3

__all__ = [
    "TILT_STD_RAD",
    "landmark_measurement3",
    "odometry_between3",
    "prior_cov6",
    "rot_roll_pitch",
    "unit3_basis",
    "xyz_yaw_cov",
    "xyz_yaw_jacobian",
]

#: Standard deviation (rad) of the relative tilt in an odometry factor: loose, since the
#: attitude factors carry the IMU's roll and pitch (0.1 rad adds 0.04 % to their
#: information at the default 2 mrad).
TILT_STD_RAD = 0.1
#: Floors (m, rad) of the odometry and attitude standard deviations (see slam.isam._ODOM_FLOOR).
_FLOOR = 1e-4
_E_Z = np.array([0.0, 0.0, 1.0])


def rot_roll_pitch(roll, pitch) -> np.ndarray:
    """``Ry(pitch) Rx(roll)`` (3, 3): the base's attitude in its levelled frame (REP-103)."""
    # math, not numpy, on the two scalars: a few microseconds less per call, four calls per
    # iSAM2 step (the same values with this numpy build, whose float64 sin and cos are
    # libm's: checked bit for bit on 200k angles and on whole 3-D iSAM2 runs)
    roll, pitch = float(roll), float(pitch)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


def _rot_z(yaw) -> np.ndarray:
    yaw = float(yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def odometry_between3(
    u, rp_prev, rp_cur, noise: SensorNoise, z_std_per_m: float, *, R_prev=None, R_cur=None
):
    """The relative pose ``T_{k-1}^-1 T_k`` an odometry step measures, and its covariance.

    Parameters
    ----------
    u : (3,) array_like
        ``dx, dy, dyaw``: the horizontal increment in the previous heading frame.
    rp_prev, rp_cur : (2,) array_like
        The IMU's roll and pitch at steps ``k-1`` and ``k``; the height follows their mean.
    noise : SensorNoise
    z_std_per_m : float
        Height process noise per metre driven.
    R_prev, R_cur : (3, 3) ndarray, optional
        ``rot_roll_pitch`` of ``rp_prev`` and ``rp_cur``, when the caller has them already.

    Returns
    -------
    R : (3, 3) ndarray
        Relative rotation.
    t : (3,) ndarray
        Relative translation (in the frame of ``k-1``).
    cov : (6, 6) ndarray
        Covariance of GTSAM's between error, tangent ``(omega, v)`` at the measurement.
    """
    # Python floats on lists of rows: this runs once per iSAM2 step, and numpy's cost per
    # call on these 3x3 products was twice the arithmetic's
    dx, dy, dyaw = np.asarray(u, dtype=float).tolist()
    roll0, pitch0 = np.asarray(rp_prev, dtype=float).tolist()
    roll1, pitch1 = np.asarray(rp_cur, dtype=float).tolist()
    roll, pitch = 0.5 * (roll0 + roll1), 0.5 * (pitch0 + pitch1)
    kx, ky = -math.sin(pitch), math.cos(pitch) * math.sin(roll)
    Rp_T = list(zip(*(rot_roll_pitch(roll0, pitch0) if R_prev is None else R_prev).tolist()))
    Rc = (rot_roll_pitch(roll1, pitch1) if R_cur is None else R_cur).tolist()
    c, s = math.cos(dyaw), math.sin(dyaw)
    R = _mul3(Rp_T, _mul3([(c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)], Rc))
    t = [a * dx + b * dy + e * (kx * dx + ky * dy) for a, b, e in Rp_T]
    # the error xi of T_true = T_meas Exp(xi), linear in the noises
    # n = (tilt_x, tilt_y, dyaw, dx, dy, dz_process): xi = blockdiag(T, M) n with
    # T = [e_x, e_y, Rc^T e_z] (tilt about the body x and y axes of k; the yaw increment turns
    # about the world's vertical) and M = Rc^T Rz^T [[1, 0, 0], [0, 1, 0], [kx, ky, 1]]
    s_x, s_y, s_yaw = (max(v, _FLOOR) for v in noise.odom_std(u).tolist())
    # the IMU's part of the height noise (slam.ekf3d.height_process_var) is left out: here
    # the tilt of X(k-1) is a variable, and its uncertainty already moves R_{k-1} t
    var_z = (z_std_per_m * math.hypot(dx, dy)) ** 2 + _FLOOR**2
    M0, M1, M2 = _mul3(list(zip(*Rc)), [(c, s, 0.0), (-s, c, 0.0), (kx, ky, 1.0)])
    v = (s_x * s_x, s_y * s_y, var_z)
    v00, v01, v02 = _wdot(M0, M0, v), _wdot(M0, M1, v), _wdot(M0, M2, v)
    v11, v12, v22 = _wdot(M1, M1, v), _wdot(M1, M2, v), _wdot(M2, M2, v)
    r0, r1, r2 = Rc[2]
    a, b = TILT_STD_RAD**2, s_yaw * s_yaw
    w01, w02, w12 = b * r0 * r1, b * r0 * r2, b * r1 * r2
    cov = [
        [a + b * r0 * r0, w01, w02, 0.0, 0.0, 0.0],
        [w01, a + b * r1 * r1, w12, 0.0, 0.0, 0.0],
        [w02, w12, b * r2 * r2, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, v00, v01, v02],
        [0.0, 0.0, 0.0, v01, v11, v12],
        [0.0, 0.0, 0.0, v02, v12, v22],
    ]
    return np.array(R), np.array(t), np.array(cov)


def landmark_measurement3(meas, roll_pitch, noise: SensorNoise, *, R_rp=None, cov_rbe=None):
    """Levelled-frame observations as base-frame points, with their bearing-range covariance.

    Parameters
    ----------
    meas : (K, 3) array_like
        ``range_m`` (horizontal), ``bearing_rad``, ``elevation_rad``.
    roll_pitch : (2,) array_like
        The IMU's roll and pitch at the step.
    noise : SensorNoise
    R_rp : (3, 3) ndarray, optional
        ``rot_roll_pitch(*roll_pitch)``, when the caller has it already.
    cov_rbe : (3, 3) ndarray, optional
        ``measurement_cov3(noise)``, when the caller has it already; diagonal (the three
        noises are independent).

    Returns
    -------
    p_base : (K, 3) ndarray
    cov : (K, 3, 3) ndarray
        Covariance of ``(Unit3 local coordinates (2), range (1))``, in the tangent basis of
        ``gtsam.Unit3(p_base)`` (:func:`unit3_basis`, the same formula as GTSAM's).
    """
    if R_rp is None:
        R_rp = rot_roll_pitch(*np.asarray(roll_pitch, dtype=float))
    if cov_rbe is None:
        cov_rbe = measurement_cov3(noise)
    p_base, cov, _ = _landmark_rows(meas, R_rp, cov_rbe)
    return p_base, cov


def _landmark_rows(meas, R_rp, cov_rbe) -> tuple[np.ndarray, np.ndarray, list]:
    """:func:`landmark_measurement3`'s ``p_base, cov``, and the ranges ``|p_base|`` (a list).

    Row by row in Python floats, from the map's structure rather than its Jacobian: iSAM2
    calls it with the few observations of a step, where numpy's per-call cost was most of
    the time. With ``p_level = (r cos b, r sin b, r tan e)``, ``n = |p_level|``, the Unit3
    basis ``B`` of ``u = p_base / n`` turned into the levelled frame, ``W = R_rp B``, and the
    Unit3 local coordinates' derivative ``W^T / n`` in that frame:

    * ``d / d r = p_level / r`` is along ``u``: no Unit3 part, range part ``n / r``;
    * ``d / d b = r (-sin b, cos b, 0)`` is horizontal and normal to ``u``: no range part;
    * ``d / d e = (0, 0, r / cos^2 e)``: Unit3 part ``W_z r / (n cos^2 e)``, range part
      ``u_z r / cos^2 e``.
    """
    meas = np.asarray(meas, dtype=float).reshape(-1, 3)
    (var_r, o01, o02), (o10, var_b, o12), (o20, o21, var_e) = np.asarray(cov_rbe).tolist()
    if o01 or o02 or o10 or o12 or o20 or o21:
        raise ValueError(f"cov_rbe must be diagonal, got {cov_rbe}")
    (a, b, c), (d, e, f), (g, h, i) = R_rp.tolist()
    p_rows, cov_rows, ranges = [], [], []
    for r, brg, elv in meas.tolist():
        cb, sb, ce = math.cos(brg), math.sin(brg), math.cos(elv)
        lx, ly, lz = r * cb, r * sb, r * math.tan(elv)
        x, y, z = a * lx + d * ly + g * lz, b * lx + e * ly + h * lz, c * lx + f * ly + i * lz
        n = math.sqrt(x * x + y * y + z * z)
        (p1, q1, s1), (p2, q2, s2) = _unit3_basis_row(x / n, y / n, z / n)
        rn = r / n
        q = rn / (ce * ce)
        # d (Unit3 local) / d bearing and / d elevation, one per basis vector W = R_rp b
        a1 = ((d * p1 + e * q1 + f * s1) * cb - (a * p1 + b * q1 + c * s1) * sb) * rn
        a2 = ((d * p2 + e * q2 + f * s2) * cb - (a * p2 + b * q2 + c * s2) * sb) * rn
        c1, c2 = (g * p1 + h * q1 + i * s1) * q, (g * p2 + h * q2 + i * s2) * q
        g_r, g_e = n / r, lz * q  # d range / d r, d range / d elevation
        k12 = var_b * a1 * a2 + var_e * c1 * c2
        k13, k23 = var_e * g_e * c1, var_e * g_e * c2
        cov_rows.append(
            [
                [var_b * a1 * a1 + var_e * c1 * c1, k12, k13],
                [k12, var_b * a2 * a2 + var_e * c2 * c2, k23],
                [k13, k23, var_r * g_r * g_r + var_e * g_e * g_e],
            ]
        )
        p_rows.append((x, y, z))
        ranges.append(n)
    k = len(p_rows)
    return np.array(p_rows).reshape(k, 3), np.array(cov_rows).reshape(k, 3, 3), ranges


def unit3_basis(u) -> np.ndarray:
    """Tangent bases ``(K, 3, 2)`` of unit vectors ``u (K, 3)``, as ``gtsam.Unit3.basis``.

    ``b1 = normalize(u x a)`` with ``a`` the coordinate axis of the smallest ``|u_i|``
    (GTSAM's rule, ties to the first), ``b2 = u x b1``.
    """
    u = np.asarray(u, dtype=float).reshape(-1, 3)
    B = np.empty((u.shape[0], 3, 2))
    _unit3_basis_rows(u, B[:, :, 0], B[:, :, 1])
    return B


def _unit3_basis_rows(u, b1, b2) -> None:
    """Write :func:`unit3_basis`'s two basis vectors of ``u (K, 3)`` into ``b1``, ``b2``."""
    rows = [_unit3_basis_row(x, y, z) for x, y, z in u.tolist()]
    if rows:
        b1[...] = [r[0] for r in rows]
        b2[...] = [r[1] for r in rows]


def _unit3_basis_row(x: float, y: float, z: float) -> tuple[tuple, tuple]:
    """GTSAM's Unit3 basis ``(b1, b2)`` of the unit vector ``(x, y, z)``, in Python floats.

    5x faster than a vectorised form on the few observations of a step (~15 numpy calls,
    about 45 us for any K) and the same bits: ``u x e_a`` is ``+-`` two components of ``u``
    and an exact zero, so the norm is that of the two (IEEE addition commutes) and every
    other operation is one correctly rounded ``*``, ``-``, ``/`` or ``sqrt`` as numpy's.
    """
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax <= ay and ax <= az:  # u x e_x = (0, z, -y)
        n = math.sqrt(z * z + y * y)
        p, q, r = 0.0, z / n, -y / n
    elif ay <= az:  # u x e_y = (-z, 0, x)
        n = math.sqrt(x * x + z * z)
        p, q, r = -z / n, 0.0, x / n
    else:  # u x e_z = (y, -x, 0)
        n = math.sqrt(y * y + x * x)
        p, q, r = y / n, -x / n, 0.0
    return (p, q, r), (y * r - z * q, z * p - x * r, x * q - y * p)  # b2 = u x b1


def xyz_yaw_jacobian(R) -> np.ndarray:
    """``d (x, y, z, yaw) / d (omega, v)`` (4, 6) of a pose with rotation ``R`` (3, 3).

    Right perturbation ``T Exp(omega, v)``: the position moves by ``R v``, the rotation by
    the world-frame rotation vector ``R omega``; yaw is ``atan2(R[1, 0], R[0, 0])``.
    """
    R = np.asarray(R, dtype=float)
    c = R[:, 0]
    h2 = c[0] ** 2 + c[1] ** 2
    J = np.zeros((4, 6))
    J[:3, 3:] = R
    J[3, :3] = np.array([-c[2] * c[0] / h2, -c[2] * c[1] / h2, 1.0]) @ R
    return J


def xyz_yaw_cov(R, cov6) -> np.ndarray:
    """The world ``x, y, z, yaw`` covariance (4, 4) of a Pose3 tangent covariance (6, 6)."""
    # numpy here: a form in Python floats was no faster on (4, 6) x (6, 6)
    J = xyz_yaw_jacobian(R)
    P = J @ np.asarray(cov6, dtype=float) @ J.T
    return 0.5 * (P + P.T)


def prior_cov6(R, cov4, tilt_std: float = TILT_STD_RAD) -> np.ndarray:
    """A Pose3 tangent covariance (6, 6) whose ``x, y, z, yaw`` part is ``cov4`` (4, 4).

    The two remaining directions (tilt about the world's x and y axes) get ``tilt_std``,
    independent of the rest; :func:`xyz_yaw_cov` of the result gives ``cov4`` back.
    """
    R = np.asarray(R, dtype=float)
    J = np.zeros((6, 6))
    J[:2, :3] = R[:2]  # world rotation vector x, y
    J[2:] = xyz_yaw_jacobian(R)
    S = np.zeros((6, 6))
    S[0, 0] = S[1, 1] = tilt_std**2
    S[2:, 2:] = np.asarray(cov4, dtype=float)
    Ji = np.linalg.inv(J)
    P = Ji @ S @ Ji.T
    return 0.5 * (P + P.T)


def _mul3(A, B) -> list:
    """``A @ B`` of two 3x3 matrices given as rows of Python floats."""
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return [
        (
            a0 * b00 + a1 * b10 + a2 * b20,
            a0 * b01 + a1 * b11 + a2 * b21,
            a0 * b02 + a1 * b12 + a2 * b22,
        )
        for a0, a1, a2 in A
    ]


def _wdot(p, q, w) -> float:
    """``sum_i p_i w_i q_i`` of three Python floats each."""
    return p[0] * w[0] * q[0] + p[1] * w[1] * q[1] + p[2] * w[2] * q[2]
