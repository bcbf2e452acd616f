"""One source of truth for the filters' noise figures: the sensor models that feed them.

Every estimator field that describes a sensor (``estimator.gps_position_std_m``,
``fusion.accel_noise_density``, ...) is ``None`` by default, which means "what the sensor model
of this scenario says". This module reads those figures off the scenario's sensors, hands them
to the filters' ``consts()``, and lists, for ``quadnav validate`` and for ``metrics.json``, the
value each filter uses next to the sensor's, so that a deliberate mismatch is never silent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..navigation.ahrs import ahrs_attitude_std
from ..navigation.fused import DEFAULT_FUSED_NOISE, FusedSensorNoise, imu_sensor_noise
from ..navigation.paper_ukf import SensorNoise

if TYPE_CHECKING:  # pragma: no cover
    from .scenarios import Scenario

#: A bias prior of exactly zero (the paper's oracle accelerometer has no bias) would make the
#: accelerometer-mode covariance singular; this floor [m/s^2] is far below any real part.
BIAS_FLOOR_MPS2 = 1e-6


#: What can feed accelerometer mode (see :func:`accelerometer_mode_source`).
ACCEL_SOURCES = ("imu", "strapdown", "oracle")


def accelerometer_mode_source(s: Scenario) -> str:
    """Which sensor feeds accelerometer mode: ``"imu"``, ``"strapdown"`` or ``"oracle"``.

    ``"oracle"`` is the paper's accelerometer model (eq. 15 evaluated on the *true* thrust and
    attitude, plus noise): it reads the truth, which no real sensor can.
    """
    if s.accelerometer.model == "paper":
        return "oracle"
    return "imu" if s.imu.enabled else "strapdown"


def attitude_source(s: Scenario) -> str:
    """What the paper UKF's attitude measurement is: ``"ahrs"`` (an AHRS on the IMU part,
    :mod:`quadnav.navigation.ahrs`) or ``"oracle"`` (the paper's "gyro": the true angles plus
    noise). ``estimator.attitude_source = "auto"`` takes the AHRS exactly when the paper's
    strategy flies accelerometer mode on the IMU part."""
    chosen = s.estimator.attitude_source
    if chosen != "auto":
        return chosen
    paper = s.estimator.strategy == "paper-switching"
    return "ahrs" if paper and accelerometer_mode_source(s) == "imu" else "oracle"


def imu_read(s: Scenario) -> bool:
    """Whether the loop reads the IMU part (``imu.preset`` set): the fused filters and a
    registered estimator always; the paper's switching only for accelerometer mode on the part
    or for the AHRS. A part nothing reads is not sampled: the run is the one without it, bit
    for bit, in the same loop variant (nothing to compile), and :mod:`quadnav.sim.inert` says
    that ``imu.*`` has no effect."""
    if not s.imu.enabled:
        return False
    if s.estimator.strategy != "paper-switching":
        return True
    return accelerometer_mode_source(s) == "imu" or attitude_source(s) == "ahrs"


#: The AHRS's gravity compensation differences GNSS velocities; the geometry receiver's velocity
#: error is its range-rate noise over a velocity DOP of about 2 (ASSUMED: open sky, 8-12
#: satellites), the simple receiver's its velocity noise.
AHRS_VDOP = 2.0


def ahrs_noise(s: Scenario) -> tuple[float, float, float]:
    """The AHRS's attitude error per axis (roll, pitch, yaw) [rad] from the scenario's IMU
    part, gains, GNSS velocity noise and duration
    (:func:`~quadnav.navigation.ahrs.ahrs_attitude_std`)."""
    e = s.estimator
    sv = (
        s.gnss.range_rate_noise_mps * AHRS_VDOP
        if s.gps.model == "geometry"
        else s.gps.velocity_noise_mps
    )
    c = s.imu.spec().consts()
    return ahrs_attitude_std(
        c, e.ahrs_kp, e.ahrs_ki, s.vehicle.gravity_mps2, sv, s.physics.duration_s
    )


def paper_ukf_sensor_noise(s: Scenario) -> SensorNoise:
    """The paper UKF's noise figures as the scenario's sensor models give them."""
    gps = s.gps
    acc = s.accelerometer
    source = accelerometer_mode_source(s)
    if source == "imu":
        c = s.imu.spec().consts()
        density = (c.accel_noise_density_mps2_rthz,) * 3
        bias = tuple(math.hypot(float(b), c.accel_bias_std_mps2) for b in c.accel_turn_on_std_mps2)
        walk = math.sqrt(2.0 * c.accel_bias_std_mps2**2 / c.accel_bias_correlation_time_s)
    elif source == "strapdown":
        density = (acc.noise_mps2 / math.sqrt(acc.rate_hz),) * 3
        bias = (acc.bias_mps2,) * 3
        walk = 0.0
    else:
        # eq. (15) with attitude noise sigma: the horizontal acceleration error is about
        # g sigma per sample, the vertical one second order: a mean -g sigma^2, which the
        # filter removes (paper_ukf.oracle_vertical_scale), and a white part g sigma^2.
        g = s.vehicle.gravity_mps2
        sig = acc.attitude_noise_rad
        h = g * sig / math.sqrt(acc.rate_hz)
        density = (h, h, max(g * sig * sig / math.sqrt(acc.rate_hz), 1e-9))
        bias = (0.0,) * 3
        walk = 0.0
    bias = tuple(max(b, BIAS_FLOOR_MPS2) for b in bias)
    oracle_sigma = acc.attitude_noise_rad if source == "oracle" else 0.0
    tilt_accel = 0.0
    if attitude_source(s) == "ahrs":
        att = ahrs_noise(s)
        tilt_accel = s.vehicle.gravity_mps2 * max(att[0], att[1])
    else:
        att = (max(s.gyro.attitude_noise_rad, 1e-9),) * 3
    return SensorNoise(
        gps_position_std_m=(gps.horizontal_noise_m, gps.horizontal_noise_m, gps.vertical_noise_m),
        attitude_std_rad=tuple(float(a) for a in att),
        accel_noise_density=tuple(float(d) for d in density),
        accel_bias_std_mps2=bias,
        accel_bias_random_walk=walk,
        attitude_bias_accel_mps2=tilt_accel,
        oracle_attitude_noise_rad=oracle_sigma,
    )


def fused_sensor_noise(s: Scenario) -> FusedSensorNoise:
    """The fused filters' noise figures from the scenario's IMU part."""
    if not s.imu.enabled:
        return DEFAULT_FUSED_NOISE
    return imu_sensor_noise(s.imu.spec().consts(), s.imu.gyro_turn_on_calibrated)


@dataclass(frozen=True)
class NoiseFigure:
    """One filter noise parameter: what the filter uses and what its sensor says."""

    field: str  # dotted scenario field, e.g. "fusion.accel_noise_density"
    unit: str
    used: Any  # float or (x, y, z)
    sensor: Any
    source: str  # where the sensor's value comes from
    overridden: bool  # the field is set in the scenario (not None)

    @property
    def differs(self) -> bool:
        return self.overridden and not _close(self.used, self.sensor)

    def describe(self) -> str:
        used = _fmt(self.used)
        if not self.overridden:
            return f"{self.field} = {used} {self.unit} (from {self.source})"
        if self.differs:
            return (
                f"{self.field} = {used} {self.unit} (set in the scenario; the sensor model, "
                f"{self.source}, says {_fmt(self.sensor)}: MISMATCH)"
            )
        return f"{self.field} = {used} {self.unit} (set in the scenario, equal to {self.source})"

    def to_json(self) -> dict[str, Any]:
        return {
            "used": _plain(self.used),
            "sensor": _plain(self.sensor),
            "unit": self.unit,
            "source": self.source,
            "overridden": self.overridden,
            "differs_from_sensor": self.differs,
        }


def noise_figures(s: Scenario) -> list[NoiseFigure]:
    """The noise figures of the scenario's estimator, each beside its sensor's value."""
    out = []
    if s.own_estimator:
        from ..navigation.registry import get_estimator

        # An interfaced estimator that takes [fusion]'s noise figures (the built-in ESKF) has
        # the fused filters' table; a user's own says nothing of its noise to the loop.
        if "fusion.accel_noise_density" not in get_estimator(s.estimator.strategy).reads:
            return out
    if s.fused or s.own_estimator:
        sensor = fused_sensor_noise(s)
        used = s.fusion.noise(sensor)
        src = f"imu.preset = {s.imu.preset!r}" if s.imu.enabled else "the built-in defaults"
        units = {
            "accel_noise_density": "m/s^2/sqrt(Hz)",
            "gyro_noise_density": "rad/s/sqrt(Hz)",
            "accel_bias_random_walk": "m/s^2/sqrt(s)",
            "gyro_bias_random_walk": "rad/s/sqrt(s)",
            "initial_accel_bias_std_mps2": "m/s^2",
            "initial_gyro_bias_std_radps": "rad/s",
        }
        for name, unit in units.items():
            out.append(
                NoiseFigure(
                    f"fusion.{name}",
                    unit,
                    getattr(used, name),
                    getattr(sensor, name),
                    src,
                    getattr(s.fusion, name) is not None,
                )
            )
        return out
    if not s.estimator.enabled:
        return out
    sensor = paper_ukf_sensor_noise(s)
    used = s.estimator.noise(sensor)
    est = s.estimator
    gps_src = (
        "the receiver's (G^T W G)^-1 per epoch (gnss.uere_m, gnss.multipath_sigma_m)"
        if s.gps.model == "geometry"
        else "gps.horizontal_noise_m, gps.vertical_noise_m"
    )
    att_src = (
        f"the AHRS's steady state on imu.preset = {s.imu.preset!r} (estimator.ahrs_kp, ahrs_ki)"
        if attitude_source(s) == "ahrs"
        else "gyro.attitude_noise_rad"
    )
    rows = [
        ("gps_position_std_m", "m", gps_src),
        ("attitude_std_rad", "rad", att_src),
    ]
    if est.accelerometer_update == "inertial":
        acc_src = {
            "imu": f"imu.preset = {s.imu.preset!r}",
            "strapdown": "accelerometer.noise_mps2, accelerometer.bias_mps2",
            "oracle": "accelerometer.attitude_noise_rad (the paper's oracle model)",
        }[accelerometer_mode_source(s)]
        rows += [
            ("accel_noise_density", "m/s^2/sqrt(Hz)", acc_src),
            ("accel_bias_std_mps2", "m/s^2", acc_src),
        ]
    for name, unit, src in rows:
        out.append(
            NoiseFigure(
                f"estimator.{name}",
                unit,
                getattr(used, name),
                getattr(sensor, name),
                src,
                getattr(est, name) is not None,
            )
        )
    return out


def _plain(v: Any) -> Any:
    if isinstance(v, (tuple, list)):
        return [float(x) for x in v]
    return float(v)


def _close(a: Any, b: Any) -> bool:
    aa = a if isinstance(a, (tuple, list)) else (a,)
    bb = b if isinstance(b, (tuple, list)) else (b,)
    if len(aa) != len(bb):
        return False
    return all(math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-15) for x, y in zip(aa, bb, strict=True))


def _fmt(v: Any) -> str:
    if isinstance(v, (tuple, list)):
        if all(math.isclose(x, v[0], rel_tol=1e-12) for x in v):
            return f"{v[0]:.4g} (x, y, z)"
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"
    return f"{v:.4g}"
