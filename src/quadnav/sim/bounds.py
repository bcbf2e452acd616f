"""Physically sensible bounds of the scenario fields that their own sections bound only by sign.

A section's ``__post_init__`` refuses what cannot be used at all (a negative mass, a rate that
does not divide the physics rate); this table narrows fields to what flies, so that ``quadnav
validate`` accepts only scenarios that load, fly and write (issue 27). Before it, a mass of
1e-300 kg passed and crashed the 3-D plot and the tlog writer, and an inertia or a gain of
1e100 passed to overflow on the first step.

Two rules hold for every number of a scenario, in :func:`quadnav.sim.scenarios._convert`:
its magnitude is at most ``MAX_MAGNITUDE`` (1e100) and, unless it is zero, at least
``MIN_MAGNITUDE`` (1e-100), so that its square and its inverse are normal floats. A Dryden
wind speed of 1e-300 m/s squared to zero and the wind's covariance was not positive definite
(``LinAlgError``); a standard deviation of 1e-300 gave a zero variance to a filter.

The bounds below, ``path: (lo, hi, why)``, are inclusive; each gives its reason. They are
checked by :class:`~quadnav.sim.scenarios.Scenario` itself (a scenario built in Python is held
to them as a loaded one is). They live here, not in the sections, so that changing one does
not touch the modules with compiled code.
"""

from __future__ import annotations

from typing import Any

from ..validation import ScenarioError

_MICRO_TO_HEAVY = "from a 10 g micro quadcopter to a 1 t cargo multirotor"
_GAIN = (
    "a PI-D gain beyond 1e4 commands more than any airframe's thrust for a millimetre of "
    "error, and 0 switches the term off"
)
_STD = (
    "a standard deviation or noise figure: 0 (none, where allowed) up to 1e6 of its unit, "
    "beyond which it only says 'unknown' and its square swamps the others in a covariance"
)
_TIME = "a time constant or correlation time [s]: beyond 1e6 s (11 days) it is a constant"

#: ``dotted path -> (lower, upper, why)``; see the module docstring.
BOUNDS: dict[str, tuple[float, float, str]] = {
    "vehicle.mass_kg": (0.01, 1000.0, _MICRO_TO_HEAVY + "; the dynamics divide by it"),
    "vehicle.gravity_mps2": (0.1, 100.0, "the Moon's 1.6 to 10 g; the hover thrust divides"),
    **{
        f"vehicle.inertia_{a}_kgm2": (1e-7, 1e3, _MICRO_TO_HEAVY + "; the attitude divides")
        for a in ("xx", "yy", "zz")
    },
    "vehicle.thrust_coeff_N_s2": (1e-10, 1.0, "k of T = k w^2 for rotors of 2 cm to 2 m"),
    "vehicle.drag_coeff_Nm_s2": (0.0, 1.0, "the rotors' reaction torque coefficient, as k"),
    "vehicle.arm_length_m": (0.01, 10.0, _MICRO_TO_HEAVY),
    "vehicle.rotor_inertia_kgm2": (0.0, 10.0, "a rotor's inertia; 0 leaves gyroscopic torque out"),
    "motors.max_speed_radps": (1.0, 1e5, "a motor's top speed: up to ~1e6 rpm"),
    "motors.time_constant_s": (0.0, 10.0, "0 is an ideal motor; no motor takes 10 s to spin up"),
    **{
        f"control.k{t}_{axis}": (0.0, 1e4, _GAIN)
        for t in "pid"
        for axis in ("x", "y", "z", "roll", "pitch", "yaw")
    },
    "control.max_integral_accel_mps2": (0.0, 1e3, "the integrators' clamp, 0 to 100 g"),
    "control.max_integral_torque_Nm": (0.0, 1e3, "the integrators' clamp on the torques"),
    "wind.wind_speed_20ft_mps": (0.0, 100.0, "W20 of the Dryden model; a hurricane is 70 m/s"),
    "gnss.sky_start_s": (0.0, 1e7, "seconds into the GPS week of the sky (a week: 604,800 s)"),
    "gnss.uere_correlation_time_s": (0.0, 1e6, _TIME),
    "gnss.multipath_correlation_time_s": (0.0, 1e6, _TIME),
    "gnss.cn0_correlation_time_s": (0.0, 1e6, _TIME),
    "barometer.noise_pa": (0.0, 1e5, "up to the atmosphere's pressure"),
    "ranging.nlos_bias_m": (0.0, 1e5, "no ranging radio reaches farther"),
    "map.map_sigma_m": (0.0, 1e5, _STD),
    "magnetometer.hard_iron_std_uT": (0.0, 1e4, "the Earth's field is ~50 uT"),
    "trajectory.hover_s": (0.0, 1e6, "no run lasts longer (physics.duration_s)"),
    **{
        f"estimator.{name}": (0.0, 1e6, _STD)
        for name in (
            "process_noise_pos",
            "process_noise_att",
            "process_noise_vel",
            "process_noise_vel_up",
            "process_noise_rate",
            "gps_position_std_m",
            "dead_reckoning_position_std_m",
            "attitude_std_rad",
            "accel_noise_density",
            "accel_bias_std_mps2",
            "initial_position_std_m",
            "initial_attitude_std_rad",
            "initial_velocity_std_mps",
            "initial_rate_std_radps",
        )
    },
    **{
        f"fusion.{name}": (0.0, 1e6, _STD)
        for name in (
            "accel_noise_density",
            "gyro_noise_density",
            "accel_bias_random_walk",
            "gyro_bias_random_walk",
            "initial_position_std_m",
            "initial_velocity_std_mps",
            "initial_attitude_std_rad",
            "initial_accel_bias_std_mps2",
            "initial_gyro_bias_std_radps",
        )
    },
}


def _values(value: Any):
    """The numbers of a field: itself, or the items of a (nested) tuple; None: none."""
    if value is None:
        return
    if isinstance(value, tuple):
        for v in value:
            yield from _values(v)
    else:
        yield value


def check_bounds(scenario: Any) -> None:
    """Refuse a field of ``scenario`` outside its :data:`BOUNDS` (one line naming it)."""
    for path, (lo, hi, why) in BOUNDS.items():
        section, name = path.split(".")
        value = getattr(getattr(scenario, section), name)
        for v in _values(value):
            if not lo <= v <= hi:
                raise ScenarioError(path, f"must be between {lo:g} and {hi:g} ({why}), got {v!r}")
