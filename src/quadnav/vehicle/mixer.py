"""Motors and the plus-layout mixer (paper eq. 16).

Motor 1 sits at +x (front), 2 at -y (right), 3 at -x (rear), 4 at +y (left), each ``l`` from
the centre. Motors 1 and 3 spin counter-clockwise seen from above, 2 and 4 clockwise::

    U1 =  k (w1^2 + w2^2 + w3^2 + w4^2)      total thrust        [N]
    U2 = lk (w4^2 - w2^2)                    roll torque         [N m]
    U3 = lk (w3^2 - w1^2)                    pitch torque        [N m]
    U4 =  d (-w1^2 + w2^2 - w3^2 + w4^2)     yaw torque          [N m]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ..validation import (
    ScenarioError,
    check_nonnegative,
    check_positive,
    check_range,
    exact_number,
)
from .dynamics import VehicleConsts


class MotorConsts(NamedTuple):
    min_speed_radps: float
    max_speed_radps: float


@dataclass(frozen=True)
class MotorParams:
    """Per-motor speed limits.

    Parameters
    ----------
    max_speed_radps : float
        Upper speed limit [rad/s]. The paper gives none; the default 355 rad/s gives the Table 1
        airframe a thrust-to-weight ratio of ``4 k w_max^2 / (m g) = 2.01``, typical of delivery
        multirotors (hover needs about 250 rad/s).
    min_speed_radps : float
        Lower limit [rad/s]; 0 means a motor can stop but never push negative thrust.
    time_constant_s : float
        First-order lag of each motor's speed behind its command [s]
        (:mod:`quadnav.motor_dynamics`); 0, the paper's assumption, means instant. Small quads:
        20-50 ms (PX4's SIH simulator uses 50 ms).
    """

    max_speed_radps: float = 355.0
    min_speed_radps: float = 0.0
    time_constant_s: float = 0.0

    def __post_init__(self) -> None:
        check_positive("max_speed_radps", self.max_speed_radps)
        check_nonnegative("min_speed_radps", self.min_speed_radps)
        if self.min_speed_radps >= self.max_speed_radps:
            raise ScenarioError(
                "min_speed_radps",
                f"must be below max_speed_radps = {exact_number(self.max_speed_radps)}, "
                f"got {exact_number(self.min_speed_radps)}",
            )

        check_range("time_constant_s", self.time_constant_s, 0.0, 10.0)

    def thrust_to_weight(self, mass_kg: float, gravity_mps2: float, thrust_coeff: float) -> float:
        return 4.0 * thrust_coeff * self.max_speed_radps**2 / (mass_kg * gravity_mps2)

    def consts(self) -> MotorConsts:
        return MotorConsts(float(self.min_speed_radps), float(self.max_speed_radps))


@jit
def mix(
    u_cmd: np.ndarray, vp: VehicleConsts, mc: MotorConsts, omega: np.ndarray, u_out: np.ndarray
) -> bool:
    """Invert eq. (16), clip each motor to its limits and recompute what is delivered.

    Writes motor speeds [rad/s] into ``omega`` and the delivered (U1..U4) into ``u_out``.
    Returns True when any motor hit a limit (the delivered input differs from the command).
    """
    k = vp.thrust_coeff
    d = vp.drag_coeff
    lk = vp.arm_length_m * k
    base = u_cmd[0] / (4.0 * k)
    roll = u_cmd[1] / (2.0 * lk)
    pitch = u_cmd[2] / (2.0 * lk)
    yaw = u_cmd[3] / (4.0 * d)
    w2 = np.empty(4)
    w2[0] = base - pitch - yaw
    w2[1] = base - roll + yaw
    w2[2] = base + pitch - yaw
    w2[3] = base + roll + yaw
    lo = mc.min_speed_radps * mc.min_speed_radps
    hi = mc.max_speed_radps * mc.max_speed_radps
    saturated = False
    for i in range(4):
        if w2[i] < lo:
            w2[i] = lo
            saturated = True
        elif w2[i] > hi:
            w2[i] = hi
            saturated = True
        omega[i] = math.sqrt(w2[i])
    forces_to_inputs(omega, vp, u_out)
    return saturated


@jit
def forces_to_inputs(omega: np.ndarray, vp: VehicleConsts, u_out: np.ndarray) -> None:
    """Eq. (16): the (U1..U4) delivered by motors spinning at ``omega`` [rad/s]."""
    w2_0 = omega[0] * omega[0]
    w2_1 = omega[1] * omega[1]
    w2_2 = omega[2] * omega[2]
    w2_3 = omega[3] * omega[3]
    k = vp.thrust_coeff
    lk = vp.arm_length_m * k
    u_out[0] = k * (w2_0 + w2_1 + w2_2 + w2_3)
    u_out[1] = lk * (w2_3 - w2_1)
    u_out[2] = lk * (w2_2 - w2_0)
    u_out[3] = vp.drag_coeff * (-w2_0 + w2_1 - w2_2 + w2_3)


@jit
def rotor_sum(omega: np.ndarray) -> float:
    """``Omega = -w1 + w2 - w3 + w4`` [rad/s], the net rotor speed of the gyroscopic term.

    Positive when the clockwise rotors (2, 4) dominate: the rotors' angular momentum is
    ``h = -J_r Omega e_z`` in the body frame
    (see :func:`quadnav.vehicle.dynamics.state_derivative`).
    """
    return -omega[0] + omega[1] - omega[2] + omega[3]
