"""Cascaded PI-D position and attitude control (paper eqs. 22-31).

"PI-D": proportional and integral terms act on the error ``e = desired - measured``, the
derivative term acts on the *measured* rate, so a step in the reference gives no derivative kick.
The controller only ever sees the navigation state it is handed (raw measurements or the UKF's
estimate), never the true state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ..frames import wrap_angle
from ..validation import check_choice, check_nonnegative, check_positive, check_range
from ..vehicle.dynamics import VehicleConsts
from .geometric import GeometricParams


class ControlConsts(NamedTuple):
    kp: np.ndarray  # (6,) x, y, z, roll, pitch, yaw
    ki: np.ndarray
    kd: np.ndarray
    integral_limit: np.ndarray  # (6,) bound on the integrated error, from the output limits
    tilt_limit_rad: float
    min_thrust_g: float
    freeze_integral_on_saturation: bool


@dataclass(frozen=True)
class ControlParams:
    """The controller: which law flies (``law``), the PI-D's gains (defaults: the paper's
    Table 1), the limits every law shares, and the rate.

    Gains are ordered per axis; position gains map errors in m to desired accelerations in
    m/s^2 (eqs. 27-29), attitude gains map errors in rad to torques in N m (eqs. 24-26).

    Parameters
    ----------
    law : str
        The controller (:data:`quadnav.control.registry.CONTROLLERS`): ``"pid"``, the paper's
        cascaded PI-D (eqs. 22-31, the gains below), or ``"geometric"``, geometric tracking
        on SE(3) (:mod:`quadnav.control.geometric`, gains in ``geometric``).
    rate_hz : float
        Controller update rate [Hz]; must divide ``physics.rate_hz``.
    kp_x, ki_x, kd_x, kp_y, ki_y, kd_y : float
        Horizontal position loops, eqs. (27)-(28): Table 1 gives Kp = 2, Ki = 0.0088, Kd = 2.8
        [1/s^2, 1/s^3, 1/s].
    kp_z, ki_z, kd_z : float
        Altitude loop, eqs. (23) and (29): Kp = 10, Ki = 2, Kd = 7.
    kp_roll, ki_roll, kd_roll, kp_pitch, ki_pitch, kd_pitch : float
        Roll and pitch loops, eqs. (24)-(25): Kp = 1.5, Ki = 0.8775, Kd = 0.5 [N m/rad, ...].
    kp_yaw, ki_yaw, kd_yaw : float
        Yaw loop, eq. (26): Kp = 0.21, Ki = 0.0123, Kd = 0.7997.
    tilt_limit_deg : float
        Bound on the desired roll and pitch from eqs. (30)-(31) [deg].
    max_integral_accel_mps2 : float
        Anti-windup: the integral term of each position loop is clamped so that it contributes at
        most this acceleration [m/s^2].
    max_integral_torque_Nm : float
        Anti-windup: bound on the integral contribution of each attitude loop [N m].
    freeze_integral_on_saturation : bool
        Anti-windup: stop integrating while any motor sits on a speed limit.
    min_thrust_g : float
        Lower bound on the vertical specific-force demand ``g + z_dd_d`` as a fraction of g, so
        that eqs. (23), (30) and (31) stay defined when the vehicle is asked to fall fast.
    geometric : GeometricParams
        The geometric controller's gains, ``[control.geometric]`` (with ``law = "geometric"``;
        it shares ``tilt_limit_deg``, ``min_thrust_g`` and
        ``freeze_integral_on_saturation``).
    """

    law: str = "pid"
    rate_hz: float = 100.0
    kp_x: float = 2.0
    ki_x: float = 0.0088
    kd_x: float = 2.8
    kp_y: float = 2.0
    ki_y: float = 0.0088
    kd_y: float = 2.8
    kp_z: float = 10.0
    ki_z: float = 2.0
    kd_z: float = 7.0
    kp_roll: float = 1.5
    ki_roll: float = 0.8775
    kd_roll: float = 0.5
    kp_pitch: float = 1.5
    ki_pitch: float = 0.8775
    kd_pitch: float = 0.5
    kp_yaw: float = 0.21
    ki_yaw: float = 0.0123
    kd_yaw: float = 0.7997
    tilt_limit_deg: float = 30.0
    max_integral_accel_mps2: float = 2.0
    max_integral_torque_Nm: float = 0.05
    freeze_integral_on_saturation: bool = True
    min_thrust_g: float = 0.2
    geometric: GeometricParams = field(default_factory=GeometricParams)

    def __post_init__(self) -> None:
        from .registry import controller_names  # the registry imports this module

        check_choice("law", self.law, controller_names())
        check_range("rate_hz", self.rate_hz, 1.0, 100000.0)
        for name in self._gain_names():
            check_nonnegative(name, getattr(self, name))
        check_range("tilt_limit_deg", self.tilt_limit_deg, 1.0, 80.0)
        check_positive("max_integral_accel_mps2", self.max_integral_accel_mps2)
        check_positive("max_integral_torque_Nm", self.max_integral_torque_Nm)
        check_range("min_thrust_g", self.min_thrust_g, 0.01, 1.0)

    @staticmethod
    def _gain_names() -> list[str]:
        return [
            f"{g}_{a}" for a in ("x", "y", "z", "roll", "pitch", "yaw") for g in ("kp", "ki", "kd")
        ]

    def consts(self) -> tuple:
        """The constants record of the controller ``law`` names, for compiled code."""
        from .registry import get_controller

        return get_controller(self.law).consts(self)

    def pid_consts(self) -> ControlConsts:
        """The PI-D's constants record."""
        axes = ("x", "y", "z", "roll", "pitch", "yaw")
        kp = np.array([getattr(self, f"kp_{a}") for a in axes], dtype=np.float64)
        ki = np.array([getattr(self, f"ki_{a}") for a in axes], dtype=np.float64)
        kd = np.array([getattr(self, f"kd_{a}") for a in axes], dtype=np.float64)
        out_limit = np.array([self.max_integral_accel_mps2] * 3 + [self.max_integral_torque_Nm] * 3)
        with np.errstate(divide="ignore"):
            integral_limit = np.where(ki > 0, out_limit / np.where(ki > 0, ki, 1.0), np.inf)
        return ControlConsts(
            kp=kp,
            ki=ki,
            kd=kd,
            integral_limit=integral_limit,
            tilt_limit_rad=math.radians(self.tilt_limit_deg),
            min_thrust_g=float(self.min_thrust_g),
            freeze_integral_on_saturation=bool(self.freeze_integral_on_saturation),
        )


@jit
def _integrate(
    integral: np.ndarray, i: int, err: float, dt: float, cc: ControlConsts, frozen: bool
) -> None:
    if not frozen:
        integral[i] += err * dt
    lim = cc.integral_limit[i]
    if integral[i] > lim:
        integral[i] = lim
    elif integral[i] < -lim:
        integral[i] = -lim


@jit
def pid_update(
    ref: np.ndarray,
    ref_vel: np.ndarray,
    nav: np.ndarray,
    integral: np.ndarray,
    dt: float,
    saturated: bool,
    cc: ControlConsts,
    vp: VehicleConsts,
    u_cmd: np.ndarray,
    att_des: np.ndarray,
) -> None:
    """One PI-D step, in the controllers' interface (:mod:`quadnav.control`).

    Parameters
    ----------
    ref : (4,) desired x, y, z [m] and yaw [rad].
    ref_vel : (3,) desired velocity [m/s]: not used (the paper's derivative acts on the
        measured velocity alone, eqs. 27-29).
    nav : (12,) navigation state the controller acts on (measured or estimated).
    integral : (6,) the controller's memory: integrated errors, updated in place (m s, rad s).
    dt : controller period [s].
    saturated : whether the mixer clipped the previous command (anti-windup).
    u_cmd : (4,) output (U1 [N], U2..U4 [N m]).
    att_des : (3,) output, desired roll, pitch, yaw [rad] (for logging).
    """
    frozen = saturated and cc.freeze_integral_on_saturation
    g = vp.gravity_mps2
    # Position loops, eqs. (27)-(29): PI on the error, D on the measured velocity.
    acc = np.empty(3)
    for i in range(3):
        err = ref[i] - nav[i]
        _integrate(integral, i, err, dt, cc, frozen)
        acc[i] = cc.kp[i] * err + cc.ki[i] * integral[i] - cc.kd[i] * nav[6 + i]
    fz = acc[2] + g
    if fz < cc.min_thrust_g * g:
        fz = cc.min_thrust_g * g
    psi_d = ref[3]
    psi = nav[5]
    sps, cps = np.sin(psi), np.cos(psi)
    # Desired roll and pitch, eqs. (30)-(31), using the current yaw.
    norm = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + fz * fz)
    s = (acc[0] * sps - acc[1] * cps) / norm
    phi_d = math.asin(min(1.0, max(-1.0, s)))
    theta_d = math.atan((acc[0] * cps + acc[1] * sps) / fz)
    lim = cc.tilt_limit_rad
    phi_d = min(lim, max(-lim, phi_d))
    theta_d = min(lim, max(-lim, theta_d))
    att_des[0] = phi_d
    att_des[1] = theta_d
    att_des[2] = psi_d
    # Thrust, eq. (23); the tilt compensation is bounded so a wild estimate cannot ask for infinity.
    tilt = np.cos(nav[3]) * np.cos(nav[4])
    if tilt < 0.5:
        tilt = 0.5
    u_cmd[0] = vp.mass_kg * fz / tilt
    # Attitude loops, eqs. (24)-(26).
    for j in range(3):
        i = 3 + j
        if j == 2:
            err = wrap_angle(att_des[j] - nav[i])
        else:
            err = att_des[j] - nav[i]
        _integrate(integral, i, err, dt, cc, frozen)
        u_cmd[1 + j] = cc.kp[i] * err + cc.ki[i] * integral[i] - cc.kd[i] * nav[9 + j]
