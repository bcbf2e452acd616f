"""Rigid-body quadcopter: parameters and the 6-DOF equations of motion (paper eqs. 15 and 21).

Pure, compiled functions (``state_derivative``, ``rk4_step``) operate on the 12-state vector
defined in :mod:`quadnav.frames`; :class:`VehicleParams` holds and validates the constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_inline
from ..frames import N_STATE, rotation_body_to_world
from ..validation import check_positive, check_range


class VehicleConsts(NamedTuple):
    """Plain-float view of :class:`VehicleParams` handed to compiled code."""

    mass_kg: float
    gravity_mps2: float
    ixx: float
    iyy: float
    izz: float
    thrust_coeff: float
    drag_coeff: float
    arm_length_m: float
    rotor_inertia: float


@dataclass(frozen=True)
class VehicleParams:
    """Physical constants of the airframe. Defaults are the paper's Table 1 (``paper_table1``).

    Parameters
    ----------
    mass_kg : float
        Take-off mass m [kg].
    gravity_mps2 : float
        Gravitational acceleration g [m/s^2], acting along -z of the inertial frame.
    inertia_xx_kgm2, inertia_yy_kgm2, inertia_zz_kgm2 : float
        Principal moments of inertia about the body axes [kg m^2].
    thrust_coeff_N_s2 : float
        k in ``f_i = k omega_i^2`` [N s^2].
    drag_coeff_Nm_s2 : float
        d in ``tau_i = d omega_i^2`` (rotor reaction torque) [N m s^2].
    arm_length_m : float
        l, distance from the centre of mass to each rotor axis [m].
    rotor_inertia_kgm2 : float
        J_r of one rotor [kg m^2]; the paper neglects it (0), eq. 21. Enters the rotor
        gyroscopic torque ``-w x h``, ``h = J_r (w1 - w2 + w3 - w4) e_z`` (see
        :func:`state_derivative`).
    """

    mass_kg: float = 0.8
    gravity_mps2: float = 9.81
    inertia_xx_kgm2: float = 0.015
    inertia_yy_kgm2: float = 0.015
    inertia_zz_kgm2: float = 0.02
    thrust_coeff_N_s2: float = 3.13e-5
    drag_coeff_Nm_s2: float = 7.5e-7
    arm_length_m: float = 0.25
    rotor_inertia_kgm2: float = 0.0

    def __post_init__(self) -> None:
        check_positive("mass_kg", self.mass_kg)
        check_range("gravity_mps2", self.gravity_mps2, 0.0, 100.0)
        check_positive("inertia_xx_kgm2", self.inertia_xx_kgm2)
        check_positive("inertia_yy_kgm2", self.inertia_yy_kgm2)
        check_positive("inertia_zz_kgm2", self.inertia_zz_kgm2)
        check_positive("thrust_coeff_N_s2", self.thrust_coeff_N_s2)
        check_positive("drag_coeff_Nm_s2", self.drag_coeff_Nm_s2)
        check_positive("arm_length_m", self.arm_length_m)
        check_range("rotor_inertia_kgm2", self.rotor_inertia_kgm2, 0.0, 1.0)

    @property
    def hover_speed_radps(self) -> float:
        """Rotor speed at which four motors carry the weight: ``sqrt(m g / 4k)`` [rad/s]."""
        return math.sqrt(self.mass_kg * self.gravity_mps2 / (4.0 * self.thrust_coeff_N_s2))

    def consts(self) -> VehicleConsts:
        return VehicleConsts(
            mass_kg=float(self.mass_kg),
            gravity_mps2=float(self.gravity_mps2),
            ixx=float(self.inertia_xx_kgm2),
            iyy=float(self.inertia_yy_kgm2),
            izz=float(self.inertia_zz_kgm2),
            thrust_coeff=float(self.thrust_coeff_N_s2),
            drag_coeff=float(self.drag_coeff_Nm_s2),
            arm_length_m=float(self.arm_length_m),
            rotor_inertia=float(self.rotor_inertia_kgm2),
        )


def paper_table1() -> VehicleParams:
    """The airframe of the paper's Table 1 (m = 0.8 kg, l = 0.25 m, k = 3.13e-5, d = 7.5e-7)."""
    return VehicleParams()


@jit
def linear_acceleration(state: np.ndarray, u1: float, vp: VehicleConsts) -> tuple:
    """World-frame acceleration (ax, ay, az) [m/s^2] from thrust ``u1`` [N], eq. (15)."""
    phi, theta, psi = state[3], state[4], state[5]
    cph, sph = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cps, sps = np.cos(psi), np.sin(psi)
    a = u1 / vp.mass_kg
    ax = (cph * sth * cps + sph * sps) * a
    ay = (cph * sth * sps - sph * cps) * a
    az = -vp.gravity_mps2 + cph * cth * a
    return ax, ay, az


class AeroConsts(NamedTuple):
    """Air around the vehicle, for compiled code: plain floats only.

    ``wind_*`` is the air velocity in the world frame [m/s] (the loop builds a new tuple each
    tick); ``lin_*`` and ``quad_*`` are per-body-axis drag coefficients [N/(m/s)],
    [N/(m/s)^2] (see :class:`quadnav.wind.DragParams`). ``active`` false (no drag, the
    paper's model) skips the drag computation. Scalars, not arrays: this tuple is passed to the
    dynamics 100 times per UKF step, and arrays inside it would be reference-counted each time.
    """

    wind_x: float
    wind_y: float
    wind_z: float
    lin_x: float
    lin_y: float
    lin_z: float
    quad_x: float
    quad_y: float
    quad_z: float
    active: bool


def still_air(drag=None) -> AeroConsts:
    """No wind, and the given :class:`quadnav.wind.DragParams` (or no drag)."""
    if drag is None:
        return AeroConsts(
            wind_x=0.0,
            wind_y=0.0,
            wind_z=0.0,
            lin_x=0.0,
            lin_y=0.0,
            lin_z=0.0,
            quad_x=0.0,
            quad_y=0.0,
            quad_z=0.0,
            active=False,
        )
    lin = [float(v) for v in drag.linear_N_per_mps]
    quad = [float(v) for v in drag.quadratic_N_per_mps2]
    return AeroConsts(0.0, 0.0, 0.0, *lin, *quad, any(lin) or any(quad))


@jit
def with_wind(aero: AeroConsts, wx: float, wy: float, wz: float) -> AeroConsts:
    """The same drag with another wind [m/s]."""
    return AeroConsts(
        wx,
        wy,
        wz,
        aero.lin_x,
        aero.lin_y,
        aero.lin_z,
        aero.quad_x,
        aero.quad_y,
        aero.quad_z,
        aero.active,
    )


@jit
def _body_drag(vb: float, lin: float, quad: float) -> float:
    return -(lin + quad * abs(vb)) * vb


@jit
def drag_acceleration(state: np.ndarray, vp: VehicleConsts, aero: AeroConsts) -> tuple:
    """World-frame acceleration [m/s^2] from body-axis drag on the air-relative velocity.

    The rotation is written out in scalars (no temporary matrix): this runs in every RK4 stage
    of every sigma point when the filter models drag.
    """
    cph, sph = np.cos(state[3]), np.sin(state[3])
    cth, sth = np.cos(state[4]), np.sin(state[4])
    cps, sps = np.cos(state[5]), np.sin(state[5])
    # Columns of R_body_to_world (ZYX): the body axes in world coordinates.
    r00, r10, r20 = cps * cth, sps * cth, -sth
    r01, r11, r21 = cps * sth * sph - sps * cph, sps * sth * sph + cps * cph, cth * sph
    r02, r12, r22 = cps * sth * cph + sps * sph, sps * sth * cph - cps * sph, cth * cph
    a0 = state[6] - aero.wind_x
    a1 = state[7] - aero.wind_y
    a2 = state[8] - aero.wind_z
    fb0 = _body_drag(r00 * a0 + r10 * a1 + r20 * a2, aero.lin_x, aero.quad_x)
    fb1 = _body_drag(r01 * a0 + r11 * a1 + r21 * a2, aero.lin_y, aero.quad_y)
    fb2 = _body_drag(r02 * a0 + r12 * a1 + r22 * a2, aero.lin_z, aero.quad_z)
    m = vp.mass_kg
    return (
        (r00 * fb0 + r01 * fb1 + r02 * fb2) / m,
        (r10 * fb0 + r11 * fb1 + r12 * fb2) / m,
        (r20 * fb0 + r21 * fb1 + r22 * fb2) / m,
    )


@jit_inline
def state_derivative(
    state: np.ndarray,
    u: np.ndarray,
    rotor_sum: float,
    vp: VehicleConsts,
    aero: AeroConsts,
    out: np.ndarray,
) -> None:
    """Time derivative of the 12-state vector, eqs. (15) and (21), written into ``out``.

    Parameters
    ----------
    state : (12,) array, see :mod:`quadnav.frames`.
    u : (4,) array, delivered (U1 [N], U2, U3, U4 [N m]).
    rotor_sum : float
        ``Omega = -w1 + w2 - w3 + w4`` [rad/s], used only by the rotor gyroscopic term.
    aero : AeroConsts
        Wind and drag; with ``aero.active`` false this is exactly eqs. (15) and (21).

    Notes
    -----
    Rotor gyroscopic term. Rotors 1 and 3 spin counter-clockwise seen from above, i.e. about
    +z_body (body z along the thrust, world z up), 2 and 4 clockwise: their reaction torques
    ``-d w^2`` (1, 3) and ``+d w^2`` (2, 4) about z_body are the mixer's
    ``U4 = d (-w1^2 + w2^2 - w3^2 + w4^2)``. The rotors' angular momentum in the body frame is
    therefore ``h = J_r Omega_r e_z`` with ``Omega_r = w1 - w2 + w3 - w4 = -Omega``, constant
    at constant motor speeds. Body + rotors obey ``d/dt (I w + h) + w x (I w + h) = tau``, so
    the gyroscopic torque on the body is ``-w x h = J_r Omega (q, -p, 0)``:
    ``+ (J_r/Ixx) q Omega`` in roll and ``- (J_r/Iyy) p Omega`` in pitch, and with no applied
    torque ``|I w + h|`` is conserved. The paper prints the J_r form (its eq. 20, which
    becomes eq. 21 once J_r is dropped) with the same Omega and the opposite signs
    (``- J_r q Omega`` in roll, ``+ J_r p Omega`` in pitch), which would conserve ``|I w - h|``;
    quadnav keeps Omega and flips both J_r terms. The paper and every shipped scenario take
    J_r = 0, where the two agree.
    """
    ax, ay, az = linear_acceleration(state, u[0], vp)
    if aero.active:
        dx, dy, dz = drag_acceleration(state, vp, aero)
        ax += dx
        ay += dy
        az += dz
    pd, td, sd = state[9], state[10], state[11]
    out[0] = state[6]
    out[1] = state[7]
    out[2] = state[8]
    out[3] = pd
    out[4] = td
    out[5] = sd
    out[6] = ax
    out[7] = ay
    out[8] = az
    out[9] = (
        td * sd * (vp.iyy - vp.izz) / vp.ixx
        + vp.rotor_inertia / vp.ixx * td * rotor_sum
        + u[1] / vp.ixx
    )
    out[10] = (
        pd * sd * (vp.izz - vp.ixx) / vp.iyy
        - vp.rotor_inertia / vp.iyy * pd * rotor_sum
        + u[2] / vp.iyy
    )
    out[11] = pd * td * (vp.ixx - vp.iyy) / vp.izz + u[3] / vp.izz


@jit_inline
def rk4_step(
    state: np.ndarray,
    u: np.ndarray,
    rotor_sum: float,
    vp: VehicleConsts,
    aero: AeroConsts,
    dt: float,
    out: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """Advance ``state`` by ``dt`` seconds with classical RK4, inputs held constant.

    ``scratch`` is a (5, 12) work array, passed in so the hot loop never allocates; ``out`` may
    not alias ``state``.
    """
    k1 = scratch[0]
    k2 = scratch[1]
    k3 = scratch[2]
    k4 = scratch[3]
    tmp = scratch[4]
    state_derivative(state, u, rotor_sum, vp, aero, k1)
    for i in range(N_STATE):
        tmp[i] = state[i] + 0.5 * dt * k1[i]
    state_derivative(tmp, u, rotor_sum, vp, aero, k2)
    for i in range(N_STATE):
        tmp[i] = state[i] + 0.5 * dt * k2[i]
    state_derivative(tmp, u, rotor_sum, vp, aero, k3)
    for i in range(N_STATE):
        tmp[i] = state[i] + dt * k3[i]
    state_derivative(tmp, u, rotor_sum, vp, aero, k4)
    for i in range(N_STATE):
        out[i] = state[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@jit
def specific_force_body(
    state: np.ndarray, u1: float, vp: VehicleConsts, aero: AeroConsts
) -> np.ndarray:
    """What an ideal accelerometer measures: ``R^T (a - g_vec)`` in the body frame [m/s^2].

    With only thrust acting this is ``(0, 0, U1/m)``: +g upward at hover, zero in free fall;
    drag (``aero``) adds its body-frame force over m.
    """
    ax, ay, az = linear_acceleration(state, u1, vp)
    if aero.active:
        dx, dy, dz = drag_acceleration(state, vp, aero)
        ax += dx
        ay += dy
        az += dz
    R = rotation_body_to_world(state[3], state[4], state[5])
    fw = (ax, ay, az + vp.gravity_mps2)
    out = np.empty(3)
    for i in range(3):  # R^T fw: project onto the body axes (columns of R)
        out[i] = R[0, i] * fw[0] + R[1, i] * fw[1] + R[2, i] * fw[2]
    return out


@jit_inline
def midpoint_step(
    state: np.ndarray,
    u: np.ndarray,
    rotor_sum: float,
    vp: VehicleConsts,
    aero: AeroConsts,
    dt: float,
    out: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """Advance ``state`` by ``dt`` with the explicit midpoint rule (second order, two
    evaluations of the dynamics), inputs held constant. Same arguments as :func:`rk4_step`."""
    k1 = scratch[0]
    k2 = scratch[1]
    tmp = scratch[4]
    state_derivative(state, u, rotor_sum, vp, aero, k1)
    for i in range(N_STATE):
        tmp[i] = state[i] + 0.5 * dt * k1[i]
    state_derivative(tmp, u, rotor_sum, vp, aero, k2)
    for i in range(N_STATE):
        out[i] = state[i] + dt * k2[i]
