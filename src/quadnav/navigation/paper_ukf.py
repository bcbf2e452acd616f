"""Unscented Kalman filter for the 12-state vehicle (paper section 5, eqs. 32-34).

The filter is written as small compiled pieces so that every piece can be tested alone:

* :func:`sigma_points` -- scaled sigma points ``x, x +/- sqrt((n+lambda) P)_i`` from a Cholesky
  factor; a covariance that is not positive definite is repaired and reported.
* :func:`unscented_moments` -- weighted mean and covariance of propagated points (+ noise).
* :func:`ukf_correct` -- measurement update with Cholesky solves and a symmetrised covariance.
* :func:`nav_ukf_predict` and :func:`nav_ukf_update` compose them for the vehicle: the process
  model is one or more RK4 steps of the 6-DOF dynamics driven by the inputs sent to the motors,
  the measurement is position (from the active navigation mode) and attitude (from the
  gyroscope).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_inline, jit_reduce
from ..bundles import as_record
from ..frames import N_STATE, rotation_body_to_world, wrap_angle
from ..validation import (
    check_choice,
    check_int_range,
    check_nonnegative,
    check_positive,
    check_range,
)
from ..vehicle.dynamics import AeroConsts, VehicleConsts, midpoint_step, rk4_step
from .modes import dead_reckon
from .registry import estimator_names

#: The built-in estimation strategies (``estimator.strategy``; a registered estimator's name is
#: one too: :mod:`quadnav.navigation.registry`).
STRATEGIES = ("paper-switching", "fused-ukf", "fused-ekf")

# Status bits returned by the filter steps.
OK = 0
REPAIRED = 1  # covariance was not positive definite and was repaired
UPDATE_SKIPPED = 2  # innovation covariance not positive definite: measurement dropped


#: Accelerometer-mode formulations (``estimator.accelerometer_update``).
ACCEL_UPDATES = ("inertial", "paper")
#: Where the paper UKF's attitude measurement comes from (``estimator.attitude_source``).
ATTITUDE_SOURCES = ("auto", "oracle", "ahrs")
#: States of the filter in accelerometer mode with the ``inertial`` formulation: the 12 vehicle
#: states and the accelerometer bias (body frame) [m/s^2].
N_AUG = N_STATE + 3


class UKFConsts(NamedTuple):
    """The paper UKF's constants (:meth:`EstimatorParams.consts`). Compiled code gets them as
    one record (:func:`quadnav.bundles.as_record`): a pointer per call, no reference counts."""

    n: int
    lam: float
    wm: np.ndarray  # (2n+1,)
    wc: np.ndarray  # (2n+1,)
    q_diag: np.ndarray  # (12,) process noise variance rate [unit^2 / s]
    r_pos_gps: np.ndarray  # (3, 3) covariance of a GPS fix [m^2] (simple receiver model)
    r_pos_dr: np.ndarray  # (3, 3) covariance of the dead-reckoned fix ("paper" formulation)
    r_att: np.ndarray  # (3,) variance [rad^2]
    substeps: int
    midpoint: bool
    angle_mask: np.ndarray  # (15,) True for states that are angles to wrap (yaw)
    inertial: bool  # accelerometer mode drives the process model with the accelerometer
    lam_aug: float  # sigma-point parameters of the 15-state accelerometer-mode filter
    wm_aug: np.ndarray  # (31,)
    wc_aug: np.ndarray  # (31,)
    q_aug: np.ndarray  # (15,) its process noise variance rate [unit^2 / s]
    accel_bias_var: np.ndarray  # (3,) prior variance of the accelerometer bias [m^2/s^4]
    oracle_vertical_scale: float  # the oracle's mean vertical specific force, inverted [-]
    tilt_bias_accel_var: float  # (g sigma_b)^2 T [m^2/s^3] of the AHRS tilt (vertical share below)


class SensorNoise(NamedTuple):
    """What the sensor models feeding the paper's UKF say about their errors (per axis).

    Built from a scenario by :func:`quadnav.sim.tuning.paper_ukf_sensor_noise`; the filter's
    ``None`` fields take these values.
    """

    gps_position_std_m: tuple  # (x, y, z) [m] of one fix
    attitude_std_rad: tuple  # (roll, pitch, yaw) [rad] of one attitude sample
    accel_noise_density: tuple  # (x, y, z) [m/s^2/sqrt(Hz)] of the accelerometer-mode input
    accel_bias_std_mps2: tuple  # (x, y, z) [m/s^2], constant over an outage
    accel_bias_random_walk: float  # [m/s^2/sqrt(s)], the in-run drift as a random walk
    # The horizontal acceleration error [m/s^2] the process model makes from a biased attitude
    # measurement (g times the AHRS's tilt error; 0 for the oracle), added to the velocity
    # process noise over ATTITUDE_BIAS_MEMORY_S (vertically times the tilt's sensitivity:
    # :func:`tilt_bias_vertical_share`)
    attitude_bias_accel_mps2: float = 0.0
    # The paper's oracle accelerometer (eq. 15 on the true attitude plus white noise of this
    # standard deviation per Euler angle [rad]; 0 for any other source): its vertical reading
    # is biased, see :func:`oracle_vertical_scale`
    oracle_attitude_noise_rad: float = 0.0


def oracle_vertical_scale(sigma_rad: float) -> float:
    """The factor ``exp(sigma^2)`` [-] that undoes the mean error of the oracle's vertical
    specific force, for its attitude noise ``sigma`` [rad] per Euler angle.

    The oracle evaluates eq. (15) on the true attitude plus independent noise ``n_phi, n_theta
    ~ N(0, sigma^2)``: its world-frame vertical specific force is ``f_z = a_z + g = (U1/m)
    cos(phi + n_phi) cos(theta + n_theta)``. For a normal ``n``, ``E[cos(x + n)] = cos(x)
    exp(-sigma^2 / 2)``, so ``E[f_z] = exp(-sigma^2) f_z,true``: a scale factor, not noise.
    At hover it is a constant vertical acceleration error ``-g (1 - exp(-sigma^2)) ~ -g
    sigma^2`` (0.98 mm/s^2 for the paper's 0.01 rad), which the accelerometer-mode prediction
    would integrate into a velocity error growing 1 mm/s every second (measured on
    ``fig10-ukf``: -30.1 mm/s after its 30 s outage, against a filter sigma of 7 mm/s), with
    no state or white noise to describe it. Multiplying the reading by ``exp(sigma^2)`` removes
    the mean; what is left is the white part, ``g sigma^2`` per sample, that
    :func:`quadnav.sim.tuning.paper_ukf_sensor_noise` gives as the vertical noise density.
    The horizontal components carry the same kind of factor (``exp(-sigma^2)`` to
    ``exp(-3 sigma^2 / 2)``) on the horizontal acceleration, a relative 1.5e-4 that stays
    far below their white noise ``g sigma`` per sample, so they are left as they are.
    """
    return math.exp(sigma_rad * sigma_rad)


#: The GPS-mode model flies the thrust along its attitude, so an attitude measurement with a
#: constant error ``sigma`` (the AHRS's tilt carries the accelerometer's bias) makes a constant
#: horizontal acceleration error ``g sigma``, which the position fixes correct. It enters the
#: velocity process noise as white noise of that size over this memory [s] (``q^2 += (g
#: sigma)^2 T``): an approximation chosen by the position and velocity NEES in GPS flight
#: (docs/consistency.md), not derived. Vertically the same error is scaled by the tilt
#: (:func:`tilt_bias_vertical_share`).
ATTITUDE_BIAS_MEMORY_S = 1.0

#: The GPS-mode model's velocity process noise per axis [m/s/sqrt(s)], world frame (x east,
#: y north, z up), when the scenario sets neither ``estimator.process_noise_vel`` nor
#: ``process_noise_vel_up``. Why two values:
#:
#: * The model (eq. 15 and the drag, driven by the inputs sent to the motors) flown from the
#:   true state is exact to 5e-6 m/s/sqrt(s) horizontally and 7e-8 vertically (``fig7-gps``,
#:   the one-step error of every filter period over 20-219 s): neither number is a model error
#:   the process noise could stand for. The velocity estimate's error comes from the attitude
#:   estimate's, through the thrust direction: ``d a = g d_eta`` horizontally, but only
#:   ``d a_z = -g (tan(phi) d_phi + tan(theta) d_theta)`` vertically, which vanishes at the
#:   level attitude the paper's flights hold (tilt 0.01 rad RMS).
#: * Horizontally the sigma points carry that error through the attitude covariance, and it
#:   outweighs q: per-axis NEES 0.92 / 0.96 with q = 0.002, 0.95 / 0.99 with 1e-5 (fig7-gps).
#: * Vertically nothing else feeds the velocity covariance: the channel is a double
#:   integrator observed through position fixes, whose true process noise is nil. For that
#:   channel a white velocity noise of any size q makes the steady-state variance of the
#:   velocity 4 times its actual error and of the position 4/3 times (continuous-time
#:   Riccati and Lyapunov solutions: the ratio does not depend on q or on the fix noise), the
#:   per-axis NEES 0.24 and 0.72 that the vertical read with q = 0.002; halving q moved it to
#:   0.28. A value close to what the model really gets wrong is the only way in: its own
#:   second-order error of the thrust direction (the mean of the cosine under the attitude
#:   covariance, -3e-5 m/s^2 on fig7-gps, and the attitude estimate's lag in manoeuvres),
#:   which no sensor figure gives. 1e-4 is chosen by the per-axis NEES: vertical velocity
#:   1.02 / 1.11 / 0.86 in GPS flight of fig7-gps / fig9-multimode / fig10-ukf, seeds
#:   100-119 (1e-5: 1.56 / 1.70; 2e-4: 0.61 on fig7-gps).
#:
#: The horizontal value is the one all three axes had, so the horizontal channel flies as
#: before.
PROCESS_NOISE_VEL_HORIZONTAL = 0.002
PROCESS_NOISE_VEL_UP = 1e-4

#: The default scenario's sensors: the paper GPS (0.3 m horizontal, 0.5 m vertical), gyro
#: (0.01 rad) and strapdown accelerometer (0.05 m/s^2 per 100 Hz sample, 0.02 m/s^2 bias).
DEFAULT_SENSOR_NOISE = SensorNoise(
    gps_position_std_m=(0.3, 0.3, 0.5),
    attitude_std_rad=(0.01,) * 3,
    accel_noise_density=(0.005,) * 3,
    accel_bias_std_mps2=(0.02,) * 3,
    accel_bias_random_walk=0.0,
)


def unscented_weights(n: int, alpha: float, beta: float, kappa: float):
    """Weights of the scaled unscented transform (Wan and van der Merwe, 2000).

    Returns ``(lambda, wm, wc)`` with ``lambda = alpha^2 (n + kappa) - n``.
    """
    lam = alpha * alpha * (n + kappa) - n
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = lam / (n + lam) + (1.0 - alpha * alpha + beta)
    return lam, wm, wc


@dataclass(frozen=True)
class EstimatorParams:
    """The unscented Kalman filter's tuning.

    Parameters
    ----------
    strategy : str
        ``"paper-switching"``: the paper's mode selector with this UKF. ``"fused-ukf"`` or
        ``"fused-ekf"``: a continuously fused GNSS/INS filter driven by the ``[imu]``
        (:mod:`quadnav.fusion`, tuned by ``[fusion]``); the mode selector and the fields below
        are then unused. The name of an estimator registered with
        :func:`quadnav.register_estimator` flies that one (:mod:`quadnav.navigation.registry`).
    enabled : bool
        If false the controller acts on the raw measurements (paper Fig. 10, "without UKF").
    rate_hz : float
        Filter rate [Hz]; must divide ``physics.rate_hz``.
    alpha, beta, kappa : float
        Scaled sigma-point parameters. The defaults (1, 2, 0) put every point at
        ``sqrt(n) sigma`` with non-negative weights, which keeps the covariance positive
        definite; ``alpha = 1e-3`` reproduces the common textbook choice.
    process_noise_pos, process_noise_att, process_noise_rate : float
        Standard deviation of the process noise per square-root second for each state group
        (m, rad, rad/s per sqrt(s)); ``Q = diag(q^2) dt``. They describe the process
        model's error, not a sensor: the model knows the inputs exactly, so they are small. The
        defaults make the filter consistent in GPS flight on ``fig9-multimode`` (average NEES of
        position, velocity and attitude over 20 seeds inside the 95 % chi-square bounds,
        ``docs/consistency.md``); the earlier 0.01 / 0.005 / 0.02 / 0.05 gave a velocity
        covariance about three times too large. In wind the model is wrong (it does not know
        the wind) and the filter is overconfident by design.
    process_noise_vel : float or None
        The velocity's process noise on every axis [m/s per sqrt(s)], world frame. ``None``
        (the default): per axis, :data:`PROCESS_NOISE_VEL_HORIZONTAL` (0.002) on x and y and
        :data:`PROCESS_NOISE_VEL_UP` (1e-4) on z; the vertical needs far less (the reason is
        given there). A value set here means what it meant before the split: the same on all
        three axes (``urban-delivery`` sets 0.5 for the wind the model does not know).
    process_noise_vel_up : float or None
        The vertical (z) velocity's alone [m/s per sqrt(s)]; ``None``: ``process_noise_vel``
        if that is set, else :data:`PROCESS_NOISE_VEL_UP`.
    gps_position_std_m : float or None
        Measurement noise assumed for a GPS position fix [m], the same on every axis. ``None``
        (the default): from the receiver model that feeds the filter -- ``gps.horizontal_noise_m``
        on x and y and ``gps.vertical_noise_m`` on z, or with ``gps.model = "geometry"`` the
        full covariance the receiver reports for each epoch (``(G^T W G)^-1``, each satellite
        weighted by its own variance, multipath included: :func:`quadnav.sensors.gnss.gnss_epoch`).
    accelerometer_update : str
        How accelerometer mode reaches the filter. ``"inertial"`` (the default): the process
        model's translational part is driven by the measured specific force (mean over the
        filter period, rotated by each sigma point's attitude), and the accelerometer bias joins
        the state with its datasheet prior for the outage, so the covariance grows as the
        inertial error does. ``"paper"``: the paper's literal formulation -- the dead-reckoned
        position, itself started from the filter's estimate, is fused as an independent fix
        with ``dead_reckoning_position_std_m``; it counts the same information again at every
        step, and its covariance shrinks while the error grows (``docs/consistency.md``).
    dead_reckoning_position_std_m : float
        ``"paper"`` formulation only: noise assumed for the dead-reckoned position [m].
    attitude_source : str
        What the UKF's attitude measurement is. ``"oracle"``: the paper's "gyro", the true
        Euler angles plus white noise (``[gyro]``), which no real sensor gives. ``"ahrs"``: an
        attitude and heading reference system on the ``[imu]`` part (a complementary filter,
        :mod:`quadnav.navigation.ahrs`): the gyro integrated, roll and pitch corrected by the
        accelerometer's integral against the GNSS velocity over each fix interval. ``"auto"``
        (the default): ``"ahrs"`` when accelerometer mode reads the IMU
        part (strapdown on a real IMU, where the oracle attitude would be the one part of the
        navigation that is not real), else ``"oracle"`` (the paper's figures).
    ahrs_kp, ahrs_ki : float
        The AHRS's proportional gain [1/s] (the tilt correction's time constant is ``1/Kp``)
        and its gyro-bias integral gain [1/s^2]. Defaults: PX4's ``ATT_W_ACC`` = 0.2 and
        ``ATT_W_GYRO_BIAS`` = 0.1 as ``Ki = 0.1 Kp`` = 0.02 (``s^2 + Kp s + Ki``: natural
        frequency 0.14 rad/s, damping 0.71).
    attitude_std_rad : float or None
        Measurement noise assumed for the attitude measurement [rad], the same on every
        axis. ``None``: from the source: the gyro model's ``gyro.attitude_noise_rad``
        (oracle), or the AHRS's error per axis from the IMU's datasheet figures
        (:func:`quadnav.navigation.ahrs.ahrs_attitude_std`).
    accel_noise_density : float or None
        ``"inertial"`` formulation: white-noise density of the accelerometer-mode input
        [m/s^2/sqrt(Hz)]; ``None``: from the accelerometer that feeds it (the IMU part's
        datasheet density, or the ``[accelerometer]`` model's per-sample noise over the square
        root of its rate).
    accel_bias_std_mps2 : float or None
        ``"inertial"`` formulation: prior standard deviation of the accelerometer bias per axis
        at the start of an outage [m/s^2]; ``None``: from the sensor (the part's turn-on and
        in-run bias combined, or ``accelerometer.bias_mps2``).
    initial_position_std_m, initial_attitude_std_rad, initial_velocity_std_mps,
    initial_rate_std_radps : float
        Initial covariance (the filter starts at the true initial state).
    substeps : int
        Integration steps per filter period in the process model.
    integrator : str
        ``"midpoint"`` (second order, two evaluations of the dynamics per step; the default) or
        ``"rk4"`` (classical Runge-Kutta, as the truth) for the process model's steps. Over a
        10 ms period the midpoint rule's error is orders of magnitude below the process noise:
        the paper scenarios' metrics agree to four digits either way, and the filter step is
        about 20 % cheaper.
    fuse_sources : bool
        ``"paper-switching"`` only: the UKF also fuses the scenario's measurement sources (the
        ``[barometer]``), through the registry the fused filters use
        (:mod:`quadnav.navigation.sources`). The filter has no aid states: a source's offset
        is calibrated at its first sample, on the ground, and its drift counted as noise
        (:func:`quadnav.navigation.update.paper_update_sources`). Off by default, and a
        scenario that leaves it off flies exactly as before.
    """

    strategy: str = "paper-switching"
    enabled: bool = True
    rate_hz: float = 100.0
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    process_noise_pos: float = 0.001
    process_noise_att: float = 0.001
    process_noise_vel: float | None = None
    process_noise_vel_up: float | None = None
    process_noise_rate: float = 0.02
    gps_position_std_m: float | None = None
    accelerometer_update: str = "inertial"
    dead_reckoning_position_std_m: float = 1.0
    attitude_source: str = "auto"
    ahrs_kp: float = 0.2
    ahrs_ki: float = 0.02
    attitude_std_rad: float | None = None
    accel_noise_density: float | None = None
    accel_bias_std_mps2: float | None = None
    initial_position_std_m: float = 0.5
    initial_attitude_std_rad: float = 0.02
    initial_velocity_std_mps: float = 0.1
    initial_rate_std_radps: float = 0.05
    substeps: int = 1
    integrator: str = "midpoint"
    fuse_sources: bool = False

    def __post_init__(self) -> None:
        check_choice("strategy", self.strategy, estimator_names())
        check_range("rate_hz", self.rate_hz, 1.0, 100000.0)
        check_range("alpha", self.alpha, 1e-4, 10.0)
        check_range("beta", self.beta, 0.0, 10.0)
        check_range("kappa", self.kappa, -float(N_STATE) + 1e-6, 100.0)
        for name in ("process_noise_pos", "process_noise_att", "process_noise_rate"):
            check_nonnegative(name, getattr(self, name))
        for name in ("process_noise_vel", "process_noise_vel_up"):
            if getattr(self, name) is not None:
                check_nonnegative(name, getattr(self, name))
        check_choice("accelerometer_update", self.accelerometer_update, ACCEL_UPDATES)
        check_choice("attitude_source", self.attitude_source, ATTITUDE_SOURCES)
        check_range("ahrs_kp", self.ahrs_kp, 1e-3, 100.0)
        check_range("ahrs_ki", self.ahrs_ki, 0.0, 100.0)
        for name in ("gps_position_std_m", "attitude_std_rad", "accel_noise_density"):
            if getattr(self, name) is not None:
                check_positive(name, getattr(self, name))
        if self.accel_bias_std_mps2 is not None:
            check_nonnegative("accel_bias_std_mps2", self.accel_bias_std_mps2)
        for name in (
            "dead_reckoning_position_std_m",
            "initial_position_std_m",
            "initial_attitude_std_rad",
            "initial_velocity_std_mps",
            "initial_rate_std_radps",
        ):
            check_positive(name, getattr(self, name))
        check_int_range("substeps", self.substeps, 1, 100)
        check_choice("integrator", self.integrator, ("rk4", "midpoint"))

    def velocity_process_noise(self) -> tuple[float, float, float]:
        """The velocity process noise per axis (x, y, z) [m/s per sqrt(s)], world frame:
        the scenario's ``process_noise_vel`` on every axis and ``process_noise_vel_up`` on z
        where set, else :data:`PROCESS_NOISE_VEL_HORIZONTAL` and :data:`PROCESS_NOISE_VEL_UP`
        (the AHRS's tilt term comes on top, in :meth:`consts`)."""
        every = self.process_noise_vel
        h = PROCESS_NOISE_VEL_HORIZONTAL if every is None else float(every)
        up = self.process_noise_vel_up
        if up is None:
            up = PROCESS_NOISE_VEL_UP if every is None else every
        return h, h, float(up)

    def initial_covariance(self) -> np.ndarray:
        s = np.repeat(
            [
                self.initial_position_std_m,
                self.initial_attitude_std_rad,
                self.initial_velocity_std_mps,
                self.initial_rate_std_radps,
            ],
            3,
        )
        return np.diag(s**2)

    def noise(self, sensor: SensorNoise = DEFAULT_SENSOR_NOISE) -> SensorNoise:
        """The noise figures the filter uses: each ``None`` field takes the sensor's value."""

        def pick(field: str, triple: bool):
            mine = getattr(self, field)
            if mine is None:
                return getattr(sensor, field)
            return (float(mine),) * 3 if triple else float(mine)

        return SensorNoise(
            gps_position_std_m=pick("gps_position_std_m", True),
            attitude_std_rad=pick("attitude_std_rad", True),
            accel_noise_density=pick("accel_noise_density", True),
            accel_bias_std_mps2=pick("accel_bias_std_mps2", True),
            accel_bias_random_walk=sensor.accel_bias_random_walk,
            attitude_bias_accel_mps2=sensor.attitude_bias_accel_mps2,
            oracle_attitude_noise_rad=sensor.oracle_attitude_noise_rad,
        )

    def consts(self, sensor: SensorNoise = DEFAULT_SENSOR_NOISE) -> np.record:
        """Compiled-code view: a record with :class:`UKFConsts`' fields, with the noise of
        ``sensor`` wherever a field of these parameters is ``None``."""
        use = self.noise(sensor)
        n = N_STATE
        lam, wm, wc = unscented_weights(n, self.alpha, self.beta, self.kappa)
        lam_a, wm_a, wc_a = unscented_weights(N_AUG, self.alpha, self.beta, self.kappa)
        q = np.concatenate(
            [
                np.full(3, self.process_noise_pos),
                np.full(3, self.process_noise_att),
                self.velocity_process_noise(),
                np.full(3, self.process_noise_rate),
            ]
        )
        q = q**2
        tilt_var = use.attitude_bias_accel_mps2**2 * ATTITUDE_BIAS_MEMORY_S
        q[6:8] += tilt_var  # vertically it depends on the tilt: nav_ukf_predict adds it
        mask = np.zeros(N_AUG, dtype=np.bool_)
        mask[5] = True
        # Accelerometer mode: velocity follows the accelerometer's white noise (variance rate
        # N^2), position its double integral (N^2 dt^2 / 3 per unit time gives the exact
        # N^2 dt^3 / 3 per step; the cross term is left out, as everywhere in this diagonal Q),
        # rotation the same model noise as in GPS mode, and the bias its in-run random walk.
        na2 = np.asarray(use.accel_noise_density, dtype=float) ** 2
        dt = 1.0 / self.rate_hz
        q_aug = np.concatenate(
            [na2 * dt * dt / 3.0, q[3:6], na2, q[9:12], np.full(3, use.accel_bias_random_walk**2)]
        )
        consts = UKFConsts(
            n=n,
            lam=float(lam),
            wm=wm,
            wc=wc,
            q_diag=q,
            r_pos_gps=np.diag(np.asarray(use.gps_position_std_m, dtype=float) ** 2),
            r_pos_dr=np.diag(np.full(3, self.dead_reckoning_position_std_m**2)),
            r_att=np.asarray(use.attitude_std_rad, dtype=float) ** 2,
            substeps=int(self.substeps),
            midpoint=self.integrator == "midpoint",
            angle_mask=mask,
            inertial=self.accelerometer_update == "inertial",
            lam_aug=float(lam_a),
            wm_aug=wm_a,
            wc_aug=wc_a,
            q_aug=q_aug,
            accel_bias_var=np.asarray(use.accel_bias_std_mps2, dtype=float) ** 2,
            oracle_vertical_scale=oracle_vertical_scale(use.oracle_attitude_noise_rad),
            tilt_bias_accel_var=float(tilt_var),
        )
        return as_record(consts)


@jit
def cholesky_lower(A: np.ndarray, L: np.ndarray) -> bool:
    """Cholesky factor ``A = L L^T`` of a small SPD matrix into ``L``; False if not PD.

    Hand-written because LAPACK's call overhead dominates at n = 12.
    """
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # also catches NaN
            return False
        d = math.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
        for i in range(j):
            L[i, j] = 0.0
    return True


@jit
def symmetrize(P: np.ndarray) -> None:
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@jit
def repair_covariance(P: np.ndarray) -> None:
    """Nearest-PD repair: symmetrise and lift eigenvalues to a small positive floor."""
    symmetrize(P)
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            if not np.isfinite(P[i, j]):
                P[i, j] = 0.0
    w, V = np.linalg.eigh(P)
    scale = max(np.max(np.abs(w)), 1e-12)
    floor = 1e-9 * scale
    for i in range(n):
        if w[i] < floor:
            w[i] = floor
    for i in range(n):  # P = V diag(w) V^T, as loops: no temporaries, no broadcasting checks
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += V[i, k] * w[k] * V[j, k]
            P[i, j] = acc
            P[j, i] = acc


@jit
def sigma_points(x: np.ndarray, P: np.ndarray, lam: float, L: np.ndarray, chi: np.ndarray) -> int:
    """Fill ``chi`` (2n+1, n) with scaled sigma points; returns REPAIRED if P had to be fixed."""
    n = x.shape[0]
    status = OK
    if not cholesky_lower(P, L):
        repair_covariance(P)
        status = REPAIRED
        if not cholesky_lower(P, L):
            # Eigenvalue floor still failed (NaN-contaminated): fall back to the diagonal.
            for i in range(n):
                for j in range(n):
                    L[i, j] = 0.0
                L[i, i] = math.sqrt(max(abs(P[i, i]), 1e-12))
    c = math.sqrt(n + lam)
    for j in range(n):
        chi[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            d = c * L[j, i]  # column i of L
            chi[1 + i, j] = x[j] + d
            chi[1 + n + i, j] = x[j] - d
    return status


@jit_reduce
def unscented_moments(
    chi: np.ndarray,
    wm: np.ndarray,
    wc: np.ndarray,
    angle_mask: np.ndarray,
    noise_diag: np.ndarray,
    mean: np.ndarray,
    cov: np.ndarray,
    dev: np.ndarray,
) -> None:
    """Weighted mean and covariance of the points ``chi`` (rows), plus ``diag(noise_diag)``.

    Components flagged in ``angle_mask`` are averaged as wrapped offsets from the first point.
    ``dev`` (same shape as ``chi``) receives the deviations from the mean.
    """
    npts, m = chi.shape
    for j in range(m):
        mean[j] = 0.0
    for i in range(npts):
        w = wm[i]
        for j in range(m):
            if angle_mask[j]:
                mean[j] += w * wrap_angle(chi[i, j] - chi[0, j])
            else:
                mean[j] += w * chi[i, j]
    for j in range(m):
        if angle_mask[j]:
            mean[j] = wrap_angle(chi[0, j] + mean[j])
    # Deviations, also kept transposed and weighted (wdT[j, i] = wc[i] dev[i, j]) so that the
    # covariance sums below run along contiguous memory and vectorise.
    devT = np.empty((m, npts))
    wdT = np.empty((m, npts))
    for i in range(npts):
        for j in range(m):
            d = chi[i, j] - mean[j]
            if angle_mask[j]:
                d = wrap_angle(d)
            dev[i, j] = d
            devT[j, i] = d
            wdT[j, i] = wc[i] * d
    # A local accumulator per entry: accumulating into cov directly would make every step
    # reload it (the compiler cannot prove cov and dev do not overlap).
    for a in range(m):
        wa = wdT[a]
        for b in range(a, m):
            db = devT[b]
            s = 0.0
            for i in range(npts):
                s += wa[i] * db[i]
            cov[a, b] = s
            cov[b, a] = s
        cov[a, a] += noise_diag[a]


@jit
def ukf_correct(
    x: np.ndarray,
    P: np.ndarray,
    dev_x: np.ndarray,
    z_pred: np.ndarray,
    S: np.ndarray,
    dev_z: np.ndarray,
    wc: np.ndarray,
    innovation: np.ndarray,
    Ls: np.ndarray,
) -> tuple:
    """Measurement update given the predicted measurement statistics.

    ``dev_x`` (2n+1, n) and ``dev_z`` (2n+1, m) are the deviations of the state and measurement
    sigma points from their means, ``S`` (m, m) the innovation covariance (R included) and
    ``innovation`` the (wrapped) ``z - z_pred``. Updates ``x`` and ``P`` in place.

    Returns ``(status, nis)``, the normalised innovation squared ``nu^T S^-1 nu``.
    """
    npts, n = dev_x.shape
    m = z_pred.shape[0]
    if not cholesky_lower(S, Ls):
        return UPDATE_SKIPPED, np.nan
    # Cross covariance Pxz (n, m).
    Pxz = np.empty((n, m))
    for a in range(n):
        for b in range(m):
            s = 0.0
            for i in range(npts):
                s += wc[i] * dev_x[i, a] * dev_z[i, b]
            Pxz[a, b] = s
    return OK, kalman_correct(x, P, Pxz, Ls, innovation)


@jit
def kalman_correct(
    x: np.ndarray, P: np.ndarray, Pxz: np.ndarray, Ls: np.ndarray, innovation: np.ndarray
) -> float:
    """``K = Pxz S^-1``, ``x += K nu``, ``P -= K Pxz^T``, given ``S = Ls Ls^T``; returns the NIS.

    The gain comes from two triangular solves per row of ``S K^T = Pxz^T`` (no inverse). Shared
    by the sigma-point update and the closed-form one, which differ only in how they get
    ``Pxz`` and ``S``. ``Pxz`` must not alias ``P``.
    """
    n, m = Pxz.shape
    K = np.empty((n, m))
    y = np.empty(m)
    for a in range(n):
        for b in range(m):  # forward: Ls y = Pxz[a]
            s = Pxz[a, b]
            for c in range(b):
                s -= Ls[b, c] * y[c]
            y[b] = s / Ls[b, b]
        for b in range(m - 1, -1, -1):  # backward: Ls^T k = y
            s = y[b]
            for c in range(b + 1, m):
                s -= Ls[c, b] * K[a, c]
            K[a, b] = s / Ls[b, b]
    # NIS from the forward solve of the innovation.
    nis = 0.0
    for b in range(m):
        s = innovation[b]
        for c in range(b):
            s -= Ls[b, c] * y[c]
        y[b] = s / Ls[b, b]
        nis += y[b] * y[b]
    for a in range(n):
        s = 0.0
        for b in range(m):
            s += K[a, b] * innovation[b]
        x[a] += s
    # P -= K S K^T  (= K Pxz^T), on the upper triangle, mirrored.
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for c in range(m):
                s += K[a, c] * Pxz[b, c]
            P[a, b] -= s
            if b != a:
                P[b, a] = P[a, b]
    return nis


class UKFWorkspace(NamedTuple):
    """Scratch arrays of the paper UKF (:func:`make_workspace`), handed to compiled code as one
    record (:func:`quadnav.bundles.as_record`)."""

    L: np.ndarray
    chi: np.ndarray
    dev: np.ndarray
    zchi: np.ndarray
    zdev: np.ndarray
    S: np.ndarray
    Ls: np.ndarray
    tmp: np.ndarray
    rk4: np.ndarray
    L_aug: np.ndarray  # (15, 15) the accelerometer-mode filter's
    chi_aug: np.ndarray  # (31, 15)
    dev_aug: np.ndarray  # (31, 15)
    ends: np.ndarray  # (31, 12) the accelerometer-mode sigma points' vehicle states, propagated


def make_workspace(n: int = N_STATE, m_max: int = 6) -> np.record:
    """The paper UKF's scratch arrays, a record with :class:`UKFWorkspace`' fields."""
    npts = 2 * n + 1
    na = n + 3
    ws = UKFWorkspace(
        L=np.zeros((n, n)),
        chi=np.zeros((npts, n)),
        dev=np.zeros((npts, n)),
        zchi=np.zeros((npts, m_max)),
        zdev=np.zeros((npts, m_max)),
        S=np.zeros((m_max, m_max)),
        Ls=np.zeros((m_max, m_max)),
        tmp=np.zeros(n),
        rk4=np.zeros((5, n)),
        L_aug=np.zeros((na, na)),
        chi_aug=np.zeros((2 * na + 1, na)),
        dev_aug=np.zeros((2 * na + 1, na)),
        ends=np.zeros((2 * na + 1, n)),
    )
    return as_record(ws)


@jit
def propagate_points(rows, u, rotor, vp, aero, dt, substeps, midpoint, out, scratch) -> None:
    """Advance the vehicle states (the first 12 columns) of every row of ``rows`` by ``dt``
    [s] in ``substeps`` equal steps of the process model's dynamics (eqs. 15 and 21): the
    midpoint rule or RK4 (``estimator.integrator``), inputs ``u`` held. ``out`` (12,) and
    ``scratch`` (5, 12) are work space.

    The one place the UKF's predictions (GPS and accelerometer mode) run the dynamics: both
    integrators are inlined here once, so the model is compiled once, not once per caller
    (each inlined copy of the dynamics costs about a second of first compile)."""
    h = dt / substeps
    for i in range(rows.shape[0]):
        row = rows[i]
        for _ in range(substeps):
            if midpoint:
                midpoint_step(row, u, rotor, vp, aero, h, out, scratch)
            else:
                rk4_step(row, u, rotor, vp, aero, h, out, scratch)
            for j in range(N_STATE):
                row[j] = out[j]


@jit
def tilt_bias_vertical_share(x: np.ndarray, u1: float, vp: VehicleConsts) -> float:
    """How much of a constant tilt error's acceleration reaches the vertical [-]: the
    factor on ``(g sigma_b)^2`` (:data:`ATTITUDE_BIAS_MEMORY_S`) that gives the vertical
    velocity's share of the process noise at attitude ``x[3:5]`` and thrust ``u1`` [N].

    The model's vertical acceleration is ``a_z = (U1/m) cos(phi) cos(theta) - g`` (eq. 15), so
    roll and pitch errors ``d_phi, d_theta`` (independent, standard deviation ``sigma_b``
    each) make ``d a_z = -(U1/m) (sin(phi) cos(theta) d_phi + cos(phi) sin(theta) d_theta)``
    with variance ``(U1/m)^2 sigma_b^2 (sin^2 phi cos^2 theta + cos^2 phi sin^2 theta)``.
    Divided by ``(g sigma_b)^2`` that is ``tan^2 phi + tan^2 theta`` in level flight (where
    ``(U1/m) cos(phi) cos(theta) = g``): nil at hover, 1/3 at the 30 deg tilt limit. The
    horizontal sensitivity is ``g`` to first order at any tilt, which is why the horizontal
    share is a constant in ``q_diag``.
    """
    sp, cp = math.sin(x[3]), math.cos(x[3])
    st, ct = math.sin(x[4]), math.cos(x[4])
    a = u1 / (vp.mass_kg * vp.gravity_mps2)
    return a * a * (sp * sp * ct * ct + cp * cp * st * st)


@jit_inline
def nav_ukf_predict(
    x: np.ndarray,
    P: np.ndarray,
    u: np.ndarray,
    rotor: float,
    dt: float,
    vp: VehicleConsts,
    aero: AeroConsts,
    uc: UKFConsts,
    ws: UKFWorkspace,
) -> int:
    """Propagate the estimate ``dt`` seconds through the dynamics with known inputs ``u``.

    ``aero`` is the filter's model of the air: the airframe's drag in still air (the filter
    does not know the wind).

    Both predictions are inlined into their caller (the loop's UKF step): they only call the
    compiled steps of the filter, and a level of their own would optimise and turn all of
    those into machine code once more (about 2 s of a first compile each).

    The process noise is ``uc.q_diag dt``, and with a biased attitude source (the AHRS) its
    vertical velocity share of the tilt error at the estimate's attitude
    (:func:`tilt_bias_vertical_share`).
    """
    q = uc.q_diag[:] * dt
    if uc.tilt_bias_accel_var > 0.0:  # evaluated at the prior estimate, before x is replaced
        q[8] += uc.tilt_bias_accel_var * tilt_bias_vertical_share(x, u[0], vp) * dt
    chi = ws.chi[:]
    status = sigma_points(x, P, uc.lam, ws.L[:], chi)
    propagate_points(chi, u, rotor, vp, aero, dt, uc.substeps, uc.midpoint, ws.tmp[:], ws.rk4[:])
    mask = uc.angle_mask[:].view(np.bool_)
    unscented_moments(chi, uc.wm[:], uc.wc[:], mask, q, x, P, ws.dev[:])
    return status


@jit_inline
def nav_ukf_predict_inertial(
    x: np.ndarray,
    P: np.ndarray,
    u: np.ndarray,
    rotor: float,
    accel: np.ndarray,
    accel_in_world: bool,
    dt: float,
    vp: VehicleConsts,
    aero: AeroConsts,
    uc: UKFConsts,
    ws: UKFWorkspace,
) -> int:
    """Accelerometer-mode prediction of the ``inertial`` formulation, on the 15-state filter.

    ``x`` (15,) is the 12 vehicle states followed by the accelerometer bias ``b`` (body frame)
    [m/s^2], ``P`` (15, 15) its covariance. Rotation (attitude and rates) follows the model and
    the inputs ``u`` as in GPS mode (``estimator.substeps`` steps); translation follows the
    accelerometer: for each sigma point with attitude ``eta`` (taken at mid-period, the mean
    of its start and model-propagated end),

        a = R(eta) (f - b) + g_vec,   p += v dt + a dt^2 / 2,   v += a dt

    where ``accel`` is the mean measured specific force ``f`` over the period (body frame, a
    strapdown accelerometer). With ``accel_in_world`` it is instead a world-frame acceleration
    already (the paper's accelerometer model, eq. 15 evaluated on the true thrust: an oracle
    that needs no rotation and has no bias state), its vertical specific force ``a_z + g``
    multiplied by ``uc.oracle_vertical_scale`` to remove the mean error its attitude noise
    makes (:func:`oracle_vertical_scale`). The noise ``uc.q_aug`` comes from the sensor's
    density, so the covariance grows as the inertial error does.
    """
    chi_aug = ws.chi_aug[:]
    status = sigma_points(x, P, uc.lam_aug, ws.L_aug[:], chi_aug)
    npts = chi_aug.shape[0]
    g = vp.gravity_mps2
    ends = ws.ends[:]
    for i in range(npts):
        for j in range(N_STATE):
            ends[i, j] = chi_aug[i, j]
    propagate_points(ends, u, rotor, vp, aero, dt, uc.substeps, uc.midpoint, ws.tmp[:], ws.rk4[:])
    for i in range(npts):
        chi = chi_aug[i]
        end = ends[i]
        if accel_in_world:
            ax, ay = accel[0], accel[1]
            az = (accel[2] + g) * uc.oracle_vertical_scale - g
        else:
            R = rotation_body_to_world(
                0.5 * (chi[3] + end[3]),
                0.5 * (chi[4] + end[4]),
                chi[5] + 0.5 * wrap_angle(end[5] - chi[5]),
            )
            f0 = accel[0] - chi[12]
            f1 = accel[1] - chi[13]
            f2 = accel[2] - chi[14]
            ax = R[0, 0] * f0 + R[0, 1] * f1 + R[0, 2] * f2
            ay = R[1, 0] * f0 + R[1, 1] * f1 + R[1, 2] * f2
            az = R[2, 0] * f0 + R[2, 1] * f1 + R[2, 2] * f2 - g
        dead_reckon(chi[0:3], chi[6:9], ax, ay, az, dt)
        for j in (3, 4, 5, 9, 10, 11):
            chi[j] = end[j]
    q = uc.q_aug[:] * dt
    mask = uc.angle_mask[:].view(np.bool_)
    unscented_moments(chi_aug, uc.wm_aug[:], uc.wc_aug[:], mask, q, x, P, ws.dev_aug[:])
    return status


@jit
def augment_with_accel_bias(
    x: np.ndarray, P: np.ndarray, bias_var: np.ndarray, xa: np.ndarray, Pa: np.ndarray
) -> None:
    """Start the accelerometer-mode filter from the 12-state one: bias estimate zero, its prior
    variance ``bias_var`` (3,) from the datasheet, uncorrelated with the vehicle states."""
    n = x.shape[0]
    for i in range(n + 3):
        for j in range(n + 3):
            Pa[i, j] = 0.0
    for i in range(n):
        xa[i] = x[i]
        for j in range(n):
            Pa[i, j] = P[i, j]
    for i in range(3):
        xa[n + i] = 0.0
        Pa[n + i, n + i] = bias_var[i]


@jit
def marginal_vehicle_state(xa: np.ndarray, Pa: np.ndarray, x: np.ndarray, P: np.ndarray) -> None:
    """The 12 vehicle states of the 15-state filter and their covariance (the marginal)."""
    n = x.shape[0]
    for i in range(n):
        x[i] = xa[i]
        for j in range(n):
            P[i, j] = Pa[i, j]


@jit
def _select_measurement(
    pos_meas, use_pos, pos_cov, att_meas, use_att, att_var, idx, zmeas, R
) -> int:
    """Stack the new measurements; ``idx`` gets the state component each one observes and
    ``R`` (6, 6) their covariance: the position block in full, the attitude block diagonal."""
    k = 0
    if use_pos:
        for j in range(3):
            idx[k] = j
            zmeas[k] = pos_meas[j]
            for c in range(3):
                R[k, c] = pos_cov[j, c]
            k += 1
    if use_att:
        for j in range(3):
            idx[k] = 3 + j
            zmeas[k] = att_meas[j]
            for c in range(k + 1):
                R[k, c] = 0.0
                R[c, k] = 0.0
            R[k, k] = att_var[j]
            k += 1
    return k


@jit
def nav_ukf_update(
    x: np.ndarray,
    P: np.ndarray,
    pos_meas: np.ndarray,
    use_pos: bool,
    pos_cov: np.ndarray,
    att_meas: np.ndarray,
    use_att: bool,
    att_var: np.ndarray,
    uc: UKFConsts,
    ws: UKFWorkspace,
) -> tuple:
    """Correct with position (from the active mode) and/or attitude (from the gyroscope).

    ``pos_cov`` (3, 3) is the position fix's covariance [m^2] (full: a GNSS error ellipse is
    tilted), ``att_var`` (3,) the attitude variances [rad^2]. ``x`` may be the 12-state vector
    or the 15-state accelerometer-mode one (:data:`N_AUG`); the update is the same.

    Both measurements observe state components directly (``z = x[idx] + v``). For such a linear
    measurement the unscented transform of sigma points re-drawn from ``(x, P)`` reproduces its
    mean and covariance exactly: ``z_pred = x[idx]``, ``Pxz = P[:, idx]`` and
    ``S = P[idx, idx] + R``. This function uses those closed forms, which is the same update as
    :func:`nav_ukf_update_unscented` (the tests check they agree to rounding) at a third of the
    cost. Returns ``(status, nis)``; nothing happens when neither measurement is new.
    """
    idx = np.empty(6, dtype=np.int64)
    zmeas = np.empty(6)
    R = np.empty((6, 6))
    m = _select_measurement(pos_meas, use_pos, pos_cov, att_meas, use_att, att_var, idx, zmeas, R)
    if m == 0:
        return OK, np.nan
    n = x.shape[0]
    S = ws.S[:m, :m]
    Ls = ws.Ls[:m, :m]
    for a in range(m):
        for b in range(m):
            S[a, b] = P[idx[a], idx[b]] + R[a, b]
    if not cholesky_lower(S, Ls):
        return UPDATE_SKIPPED, np.nan
    innov = np.empty(m)
    for b in range(m):
        d = zmeas[b] - x[idx[b]]
        innov[b] = wrap_angle(d) if uc.angle_mask[idx[b]] else d
    Pxz = np.empty((n, m))  # = P[:, idx], copied: P changes during the correction
    for a in range(n):
        for b in range(m):
            Pxz[a, b] = P[a, idx[b]]
    nis = kalman_correct(x, P, Pxz, Ls, innov)
    for j in range(n):
        if uc.angle_mask[j]:
            x[j] = wrap_angle(x[j])
    return OK, nis


@jit
def nav_ukf_update_unscented(
    x: np.ndarray,
    P: np.ndarray,
    pos_meas: np.ndarray,
    use_pos: bool,
    pos_cov: np.ndarray,
    att_meas: np.ndarray,
    use_att: bool,
    att_var: np.ndarray,
    uc: UKFConsts,
    ws: UKFWorkspace,
) -> tuple:
    """The same correction as :func:`nav_ukf_update`, through re-drawn sigma points.

    The general unscented update (any measurement function); kept as the reference that the
    closed-form update is tested against, and as the template for nonlinear measurements.
    """
    idx = np.empty(6, dtype=np.int64)
    zmeas = np.empty(6)
    R = np.empty((6, 6))
    m = _select_measurement(pos_meas, use_pos, pos_cov, att_meas, use_att, att_var, idx, zmeas, R)
    if m == 0:
        return OK, np.nan
    chi, dev = ws.chi[:], ws.dev[:]
    status = sigma_points(x, P, uc.lam, ws.L[:], chi)
    npts = chi.shape[0]
    n = x.shape[0]
    zchi = ws.zchi[:, :m]
    zdev = ws.zdev[:, :m]
    zmask = np.zeros(m, dtype=np.bool_)
    for b in range(m):
        zmask[b] = uc.angle_mask[idx[b]]
        for i in range(npts):
            zchi[i, b] = chi[i, idx[b]]
    z_pred = np.empty(m)
    S = np.empty((m, m))
    unscented_moments(zchi, uc.wm[:], uc.wc[:], zmask, np.zeros(m), z_pred, S, zdev)
    for a in range(m):
        for b in range(m):
            S[a, b] += R[a, b]
    # State deviations of the re-drawn points from their mean, which is x itself.
    for i in range(npts):
        for j in range(n):
            d = chi[i, j] - x[j]
            if uc.angle_mask[j]:
                d = wrap_angle(d)
            dev[i, j] = d
    innov = np.empty(m)
    for b in range(m):
        d = zmeas[b] - z_pred[b]
        innov[b] = wrap_angle(d) if zmask[b] else d
    st, nis = ukf_correct(x, P, dev, z_pred, S, zdev, uc.wc[:], innov, ws.Ls[:m, :m])
    for j in range(n):
        if uc.angle_mask[j]:
            x[j] = wrap_angle(x[j])
    symmetrize(P)
    return status | st, nis
