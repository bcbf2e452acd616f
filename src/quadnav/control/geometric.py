"""Geometric tracking control on SE(3) (``control.law = "geometric"``).

The controller of Lee, Leok and McClamroch, "Geometric tracking control of a quadrotor UAV on
SE(3)", 49th IEEE CDC, 2010 (their eqs. 15-16 and 22-23), written for quadnav's frames (world z
up, body z along the thrust, :mod:`quadnav.frames`):

* position: ``e_x = x - x_d``, ``e_v = v - v_d``; the desired force
  ``F_d = m (-k_x e_x - k_v e_v - k_i int e_x + g e_3)`` (Lee's ``-k_x e_x - k_v e_v - m g e_3
  + m x''_d`` with z up, the path's acceleration taken as zero: quadnav's paths are piecewise
  linear, and an integral of the position error as in Goodarzi, Lee and Lee, "Geometric
  nonlinear PID control of a quadrotor UAV on SE(3)", ECC 2013, against drag and wind);
* thrust ``U1 = F_d . R e_3``, the desired force projected on the body's thrust axis;
* desired attitude ``R_d = [b_1d, b_2d, b_3d]`` with ``b_3d = F_d / |F_d|``, ``b_2d`` normal to
  ``b_3d`` and to the heading ``(cos psi_d, sin psi_d, 0)``, ``b_1d = b_2d x b_3d``;
* torque ``M = -k_R e_R - k_W e_W + W x J W`` with ``e_R = vee(R_d^T R - R^T R_d) / 2`` and
  ``e_W = W`` (the desired angular velocity taken as zero: quadnav's references turn only at
  their knots).

The gains are given as the natural frequency ``omega`` [rad/s] and damping ratio ``zeta`` of
each loop's linearisation (``k_x = omega^2``, ``k_v = 2 zeta omega`` per unit mass;
``k_R = J omega^2``, ``k_W = 2 zeta omega J`` per axis), so that one set suits any airframe:
the defaults give a position loop about ten times slower than the attitude loop, the
separation the cascade needs. The paper's vehicle model identifies the Euler-angle rates with
the body rates (:mod:`quadnav.frames`): this controller reads ``W`` from the navigation
state's rates as the plant defines them.

The desired force is limited as the PI-D's desired attitude is: its tilt from the vertical to
``control.tilt_limit_deg`` and its vertical part to at least ``control.min_thrust_g`` of the
weight, so that a wild estimate cannot ask for an inverted attitude or infinite thrust.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ..frames import rotation_body_to_world
from ..validation import ScenarioError, check_nonnegative, check_positive, check_range
from ..vehicle.dynamics import VehicleConsts


class GeometricConsts(NamedTuple):
    """Plain-float view of :class:`GeometricParams` for compiled code (gains per unit mass and
    per unit inertia: :func:`geometric_update` multiplies by the vehicle's)."""

    kx: np.ndarray  # (3,) position stiffness [1/s^2] (x, y, z)
    kv: np.ndarray  # (3,) velocity damping [1/s]
    ki: np.ndarray  # (3,) integral gain [1/s^3]
    integral_limit: np.ndarray  # (3,) bound on the integrated position error [m s]
    kr: np.ndarray  # (3,) attitude stiffness per unit inertia [1/s^2] (roll, pitch, yaw)
    kw: np.ndarray  # (3,) rate damping per unit inertia [1/s]
    tilt_limit_rad: float
    min_thrust_g: float
    freeze_integral_on_saturation: bool


@dataclass(frozen=True)
class GeometricParams:
    """Gains of the geometric controller, ``[control.geometric]`` (used with
    ``control.law = "geometric"``).

    Parameters
    ----------
    omega_xy_radps, zeta_xy : float
        Natural frequency [rad/s] and damping ratio of the horizontal position loop.
        Defaults 1.2 rad/s and 0.9: a 1 m step settles to 2 % in about ``4 / (zeta omega)``
        = 3.7 s (without the integral), and a path moving at 0.5 m/s is followed without lag
        (its velocity is fed forward).
    omega_z_radps, zeta_z : float
        The vertical loop's: 2.0 rad/s and 0.9.
    ki_xy_ps3, ki_z_ps3 : float
        Integral gain of the position error [1/s^3] (0 for Lee's controller without it).
        Defaults 0.05 and 0.3: the third-order loop ``s^3 + k_v s^2 + k_x s + k_i`` stays
        stable (``k_v k_x > k_i``: 3.1 > 0.05 and 14.4 > 0.3). Without it a steady drag
        ``a`` leaves an offset ``a / k_x`` (urban-delivery's 2.2 m/s breeze: about 1 m/s^2,
        0.7 m); with it the offset decays with a time constant of about ``k_x / k_i`` (29 s
        horizontally). The price is a step's overshoot: 1 m settles without overshoot at
        ``k_i = 0`` (4.0 s to 2 %), with 4.7 % at 0.05 (measured on the ideal plant,
        ``tests/test_geometric_control.py``); the paths' references are ramps with the
        velocity fed forward, whose errors stay small.
    max_integral_accel_mps2 : float
        Anti-windup: the integral term contributes at most this acceleration per axis [m/s^2].
    omega_att_radps, zeta_att : float
        The roll and pitch loops': 12 rad/s and 0.8, ten times the horizontal loop and below
        the motors' lag (``motors.time_constant_s`` up to about 0.05 s).
    omega_yaw_radps, zeta_yaw : float
        The yaw loop's: 5 rad/s and 0.8 (the rotors' drag torque gives little yaw authority).
    """

    omega_xy_radps: float = 1.2
    zeta_xy: float = 0.9
    omega_z_radps: float = 2.0
    zeta_z: float = 0.9
    ki_xy_ps3: float = 0.05
    ki_z_ps3: float = 0.3
    max_integral_accel_mps2: float = 2.0
    omega_att_radps: float = 12.0
    zeta_att: float = 0.8
    omega_yaw_radps: float = 5.0
    zeta_yaw: float = 0.8

    def __post_init__(self) -> None:
        for name in ("omega_xy_radps", "omega_z_radps", "omega_att_radps", "omega_yaw_radps"):
            check_range(name, getattr(self, name), 0.01, 1000.0)
        for name in ("zeta_xy", "zeta_z", "zeta_att", "zeta_yaw"):
            check_range(name, getattr(self, name), 0.05, 10.0)
        check_nonnegative("ki_xy_ps3", self.ki_xy_ps3)
        check_nonnegative("ki_z_ps3", self.ki_z_ps3)
        check_positive("max_integral_accel_mps2", self.max_integral_accel_mps2)
        for axis, w, z, ki in (
            ("xy", self.omega_xy_radps, self.zeta_xy, self.ki_xy_ps3),
            ("z", self.omega_z_radps, self.zeta_z, self.ki_z_ps3),
        ):
            # Routh-Hurwitz for s^3 + kv s^2 + kx s + ki: kv kx > ki.
            if ki >= 2.0 * z * w**3:
                raise ScenarioError(
                    f"ki_{axis}_ps3",
                    f"must be below 2 zeta omega^3 = {2.0 * z * w**3:.4g} for a stable loop "
                    f"(omega {w:g} rad/s, zeta {z:g}), got {ki!r}",
                )

    def consts(self, tilt_limit_deg: float, min_thrust_g: float, freeze: bool) -> GeometricConsts:
        """The compiled-code view, with the limits shared with the PI-D (``[control]``)."""
        w = np.array([self.omega_xy_radps, self.omega_xy_radps, self.omega_z_radps])
        z = np.array([self.zeta_xy, self.zeta_xy, self.zeta_z])
        ki = np.array([self.ki_xy_ps3, self.ki_xy_ps3, self.ki_z_ps3])
        wa = np.array([self.omega_att_radps, self.omega_att_radps, self.omega_yaw_radps])
        za = np.array([self.zeta_att, self.zeta_att, self.zeta_yaw])
        with np.errstate(divide="ignore"):
            limit = np.where(ki > 0, self.max_integral_accel_mps2 / np.where(ki > 0, ki, 1), np.inf)
        return GeometricConsts(
            kx=w * w,
            kv=2.0 * z * w,
            ki=ki,
            integral_limit=limit,
            kr=wa * wa,
            kw=2.0 * za * wa,
            tilt_limit_rad=math.radians(tilt_limit_deg),
            min_thrust_g=float(min_thrust_g),
            freeze_integral_on_saturation=bool(freeze),
        )


@jit
def _cross(a0, a1, a2, b0, b1, b2) -> tuple:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@jit
def geometric_update(
    ref: np.ndarray,
    ref_vel: np.ndarray,
    nav: np.ndarray,
    memory: np.ndarray,
    dt: float,
    saturated: bool,
    gc: GeometricConsts,
    vp: VehicleConsts,
    u_cmd: np.ndarray,
    att_des: np.ndarray,
) -> None:
    """One step of the geometric controller (module docstring), in the controllers' interface
    (:mod:`quadnav.control`).

    Parameters
    ----------
    ref : (4,) desired x, y, z [m] (world) and yaw [rad].
    ref_vel : (3,) desired velocity [m/s] (world).
    nav : (12,) navigation state the controller acts on (:mod:`quadnav.frames`).
    memory : (6,) the controller's own state: the integrated position error [m s] in 0..2.
    dt : controller period [s].
    saturated : whether the mixer clipped the previous command (anti-windup).
    u_cmd : (4,) output, U1 [N] and the body torques U2..U4 [N m].
    att_des : (3,) output, the desired attitude's roll, pitch, yaw [rad] (for logging).
    """
    m = vp.mass_kg
    g = vp.gravity_mps2
    frozen = saturated and gc.freeze_integral_on_saturation
    f = np.empty(3)  # desired force per unit mass [m/s^2], world
    for i in range(3):
        ex = nav[i] - ref[i]
        if not frozen:
            memory[i] += ex * dt
        lim = gc.integral_limit[i]
        memory[i] = min(lim, max(-lim, memory[i]))
        ev = nav[6 + i] - ref_vel[i]
        f[i] = -gc.kx[i] * ex - gc.kv[i] * ev - gc.ki[i] * memory[i]
    f[2] += g
    # Limits: at least min_thrust_g of the weight upward, and a tilt within the limit.
    if f[2] < gc.min_thrust_g * g:
        f[2] = gc.min_thrust_g * g
    fh = math.sqrt(f[0] * f[0] + f[1] * f[1])
    fh_max = f[2] * math.tan(gc.tilt_limit_rad)
    if fh > fh_max:
        s = fh_max / fh
        f[0] *= s
        f[1] *= s
    norm = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    b3 = (f[0] / norm, f[1] / norm, f[2] / norm)
    psi_d = ref[3]
    b2 = _cross(b3[0], b3[1], b3[2], math.cos(psi_d), math.sin(psi_d), 0.0)
    n2 = math.sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2])  # > 0: b3 is never level
    b2 = (b2[0] / n2, b2[1] / n2, b2[2] / n2)
    b1 = _cross(b2[0], b2[1], b2[2], b3[0], b3[1], b3[2])
    Rd = np.empty((3, 3))
    for i in range(3):
        Rd[i, 0] = b1[i]
        Rd[i, 1] = b2[i]
        Rd[i, 2] = b3[i]
    R = rotation_body_to_world(nav[3], nav[4], nav[5])
    # Thrust: the desired force on the current thrust axis R e3, never negative.
    u1 = m * (f[0] * R[0, 2] + f[1] * R[1, 2] + f[2] * R[2, 2])
    u_cmd[0] = max(0.0, u1)
    # e_R = vee(Rd^T R - R^T Rd) / 2: E = Rd^T R is all it needs (R^T Rd = E^T).
    E = Rd.T @ R
    er = (0.5 * (E[2, 1] - E[1, 2]), 0.5 * (E[0, 2] - E[2, 0]), 0.5 * (E[1, 0] - E[0, 1]))
    J = (vp.ixx, vp.iyy, vp.izz)
    w = (nav[9], nav[10], nav[11])
    jw = (J[0] * w[0], J[1] * w[1], J[2] * w[2])
    gyro = _cross(w[0], w[1], w[2], jw[0], jw[1], jw[2])  # W x J W, cancelled
    for j in range(3):
        u_cmd[1 + j] = J[j] * (-gc.kr[j] * er[j] - gc.kw[j] * w[j]) + gyro[j]
    # The desired attitude as ZYX Euler angles (for the log's att_des).
    att_des[0] = math.atan2(Rd[2, 1], Rd[2, 2])
    att_des[1] = -math.asin(min(1.0, max(-1.0, Rd[2, 0])))
    att_des[2] = math.atan2(Rd[1, 0], Rd[0, 0])
