"""Continuously fused GNSS/INS navigation: the ``fused-ukf`` and ``fused-ekf`` strategies (issue 4).

In the style of the autopilots' estimators (PX4's EKF2, ArduPilot's EKF3), and unlike the
paper's mode switching: the IMU drives the prediction at the filter rate, every GNSS fix that
passes an innovation gate corrects it, and accelerometer and gyro biases are states. When no
position fix has been accepted for ``dead_reckoning_timeout_s`` the position is declared invalid
(PX4: ``EKF2_NOAID_TOUT`` = 5 s, "maximum lapsed time from last fusion of measurements that
constrain velocity drift before the EKF will report the horizontal nav solution as invalid").

Conventions (see :mod:`quadnav.frames`): world frame x, y horizontal, z up, gravity
``g_vec = (0, 0, -g)``; body frame x forward, y left, z along the thrust; ZYX Euler angles.
The 15-element fused state is ordered::

    0..2    position p              [m]       world
    3..5    velocity v              [m/s]     world
    6..8    Euler angles eta        [rad]     (roll, pitch, yaw)
    9..11   accelerometer bias b_a  [m/s^2]   body
    12..14  gyro bias b_g           [rad/s]   body

IMU inputs over one filter period ``dt`` are the *mean* specific force ``f_body`` [m/s^2] (what
an accelerometer reads, ``R^T (a - g_vec)``: +g upward at hover) and the *mean* body angular
rate ``omega_body`` [rad/s] (PX4's delta velocity and delta angle divided by ``dt``). The gyro
measures the body rate, not Euler-angle rates (on the simulated vehicle an ideal gyro reads
``W(eta) eta'``, :func:`quadnav.sim.stages.sense_imu`), and the attitude moves on SO(3).

Process model over ``dt`` (written once in :func:`fused_process`)::

    w     = omega - b_g,    fc = f - b_a
    R_m   = R(eta) Exp(w dt / 2)          (mid-period attitude)
    a     = R_m fc + g_vec
    p    += v dt + a dt^2 / 2
    v    += a dt
    R+    = R(eta) Exp(w dt),   eta+ = the ZYX angles of R+
    b_a, b_g: random walks

The predictions (not :func:`fused_process`, which is the noise-free model of one state) add to
``a`` the mean of the tilt's second-order effect, ``1/2 (P_R - tr(P_R) I) g_vec``
(:func:`_tilt_mean_drift`; ``P_R`` the world-frame tilt covariance): the mean term of a
truncated second-order filter, no noise.

Process noise from the IMU noise densities ``N_a`` [m/s^2/sqrt(Hz)] and ``N_g``
[rad/s/sqrt(Hz)]: the mean of white noise over ``dt`` has variance ``N^2 / dt``, so per axis
``Q_vv = N_a^2 dt``, ``Q_pv = N_a^2 dt^2 / 2``, ``Q_pp = N_a^2 dt^3 / 4``; the attitude turns by
a world-frame vector of covariance ``N_g^2 dt I``, i.e. ``N_g^2 dt E^-1 E^-T`` on the angles
(``E`` below); the biases get ``N_b^2 dt`` from their random-walk densities.

**The error lives on the group.** ``x`` and ``P`` keep the external order above (Euler angles,
body-frame biases: what the loop, the logs and the NEES read), but the error the filters
correct is the right-invariant one of the invariant EKF (Barrau and Bonnabel, "The invariant
extended Kalman filter as a stable observer", IEEE TAC 2017; with biases as in Hartley et al.,
"Contact-aided invariant extended Kalman filtering for robot state estimation", IJRR 2020),
with the biases' errors taken in the world frame. With ``e = x_hat - x`` in external
coordinates and ``E(eta)`` the matrix that turns a change of the angles into a world-frame
rotation vector (``dR R^T = [E d_eta]x``)::

    xi_R   = E(eta) e_eta        (R_hat R^T = Exp(xi_R))
    xi_v   = e_v + v_hat x xi_R  (= v_hat - R_hat R^T v to first order)
    e_p                          (plain)
    zeta_a = R_hat e_ba,   zeta_g = R_hat e_bg

In these coordinates ``xi_R' = -zeta_g``, ``xi_v' = [g_vec]x xi_R - zeta_a - [v]x zeta_g`` and
``zeta' = [R_hat w]x zeta`` to first order: the estimate enters only through the measured rates.
(Exactly, ``xi_v'`` has ``(I - Exp(xi_R)) g_vec`` in place of ``[g_vec]x xi_R``; its
second-order part has the mean ``-g tr_h(P_R) / 2`` on the vertical axis, which the predictions
carry.) In particular the direction that a hover cannot observe, a tilt ``xi_R`` with the
horizontal bias ``zeta_a = [g_vec]x xi_R``, is the same at every estimate; on Euler angles and
body-frame biases it turns with the estimated tilt, and an EKF linearised there gains
information along it (Huang, Mourikis and Roumeliotis, IJRR 2010; docs/consistency.md).

Between corrections the coordinates do not matter (the EKF uses the exact Jacobian of the
discrete model, :func:`fused_process_jacobian`). At a correction they do: the Kalman step ``d``
is applied by the retraction ``x (+) d`` (:func:`_retract`: ``R+ = Exp(E d_eta) R``,
``v+ = Exp(c) (v + d_v + v x c)``, position and biases additive), which leaves the invariant
error's distribution in place, so ``P`` is carried to the new estimate by
``M = T(x+)^-1 T(x)`` (:func:`_transport`; ``T`` maps ``e`` to the invariant error). The UKF
draws its sigma points in the same error, ``x (+) sqrt(n + lam) L_i``, propagates them and
takes their errors from the propagated estimate with the inverse retraction (:func:`_lift`):
the UKF on Lie groups of Brossard, Barrau and Bonnabel ("Unscented Kalman filtering on Lie
groups", IROS 2017; "A code for unscented Kalman filtering on manifolds (UKF-M)", ICRA 2020).

Measurements: GNSS position (3) and optionally velocity (3) in the world frame, with the
variances passed per fix (a receiver's sigma scales with DOP). Each group is tested as a whole
with PX4's per-axis innovation test, ``nu_i^2 / (gate^2 S_ii) <= 1`` for every axis (PX4's
``EKF2_GPS_P_GATE`` and ``EKF2_GPS_V_GATE``, default 5 standard deviations); a group that fails
is rejected and counted. When no position fix has been accepted for longer than
``position_reset_timeout_s`` (PX4's hard-coded ``reset_timeout_max`` = 7 s in ``EKF/common.h``),
a fix that fails the gate resets position (and velocity, if given) to the measurement instead.

Every measurement, GNSS included, goes through one update path for both kinds
(:func:`predict_measurement`, :func:`gate_ratio`, :func:`fuse_rows`; "Measurement update"
below): a source of :mod:`quadnav.navigation.sources` describes its ``h`` and Jacobian once
(GNSS's are in :mod:`quadnav.navigation.sources.gnss`), the EKF linearises it, the UKF puts it
through sigma points on the group. The GNSS update (:func:`fused_update`) adds its gate groups,
resets, clock and consistency tests; the bank's sources (the barometer, and what issue 9 adds)
are fused by :func:`quadnav.navigation.update.update_sources`.
A source may add aid states (the barometer's offset) after the 15 core states: ``x`` is then
(n,) and ``P`` (n, n), the aid states constant in the model, random walks of the PSDs
``FusionConsts.aid_psd`` in ``P`` (:func:`fused_predict`) and additive in the retraction and
the transport. Every function here takes its size from ``x`` and ``P``; the workspace and the
unscented weights are made for ``n`` (:func:`make_fusion_workspace`, :meth:`FusionParams.consts`).

Two layers, as elsewhere in the package: compiled functions (:func:`fused_ukf_predict`,
:func:`fused_ukf_update`, :func:`fused_ekf_predict`, :func:`fused_ekf_update`,
:func:`fused_nav_state`, :func:`fused_nav_variance`, and the dispatchers :func:`fused_predict`
and :func:`fused_update` taking a ``kind``) working in place on ``x`` (15,), ``P`` (15, 15) and
a monitor array ``mon`` (:data:`MON_SIZE`,), with their work arrays in a
:class:`FusionWorkspace` (allocation-free, except that the UKF update reuses
:func:`quadnav.estimation.ukf_correct`, which allocates three small arrays); and
:class:`FusedNavigator`, a thin object that holds them for Python use. Functions return status
bits and never raise.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ..frames import N_STATE, wrap_angle
from ..validation import (
    ScenarioError,
    check_choice,
    check_int_range,
    check_nonnegative,
    check_positive,
    check_range,
)
from .paper_ukf import (
    REPAIRED,
    UPDATE_SKIPPED,
    cholesky_lower,
    repair_covariance,
    sigma_points,
    symmetrize,
    ukf_correct,
    unscented_moments,
    unscented_weights,
)
from .registry import G_NEW, G_POS, G_POS_COV, G_VEL, G_VEL_COV, I_FORCE, I_RATE, I_SAMPLES
from .rotations import (
    _app,
    _app_t,
    _euler_jac,
    _euler_jac_inv,
    _mul,
    _mul_nt,
    _mul_tn,
    _rot_angles,
    _rot_euler,
    _rot_exp,
    _rot_log,
    _row,
    _skew_mul,
    _so3_jac,
)
from .sources import SRC_GNSS, source_h, source_jacobian
from .sources.gnss import PAR_SIZE as GNSS_PAR_SIZE
from .sources.gnss import rows as gnss_rows
from .sources.gnss import valid_fix as gnss_valid_fix

N_FUSED = 15
#: Index of the first element of each state group.
I_POS, I_VEL, I_ATT, I_BA, I_BG = 0, 3, 6, 9, 12
I_YAW = 8
FUSED_STATE_NAMES = (
    "x_m",
    "y_m",
    "z_m",
    "vx_mps",
    "vy_mps",
    "vz_mps",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "accel_bias_x_mps2",
    "accel_bias_y_mps2",
    "accel_bias_z_mps2",
    "gyro_bias_x_radps",
    "gyro_bias_y_radps",
    "gyro_bias_z_radps",
)

#: Filter kinds, as the strategy names of issue 4; the index is the ``kind`` code.
FILTER_KINDS = ("fused-ukf", "fused-ekf")
#: Where a fused filter starts (:attr:`FusionParams.initial_error`).
INITIAL_ERRORS = ("drawn", "none")
FUSED_UKF = 0
FUSED_EKF = 1


def kind_code(kind: str) -> int:
    """The compiled functions' ``kind`` code of a filter kind: ``FUSED_UKF`` or ``FUSED_EKF``.

    Raises :class:`~quadnav.validation.ScenarioError` (a ``ValueError``) for anything but a
    name in :data:`FILTER_KINDS`.
    """
    check_choice("kind", kind, FILTER_KINDS)
    return FILTER_KINDS.index(kind)


#: What the fused filters take as a fix's covariance (:attr:`FusionParams.gnss_covariance`).
GNSS_COVARIANCES = ("receiver", "accuracy")


def correlated_inflation(interval_s: float, correlation_s: float) -> float:
    """Factor on the variance of a first-order Gauss-Markov error sampled every
    ``interval_s`` [s] with correlation time ``correlation_s`` [s] that makes a filter fusing
    each sample as independent gain what the correlated samples hold, no more.

    With ``phi = exp(-T / tau)`` the samples are an AR(1) sequence of variance ``s^2``; the
    mean of ``N`` of them has variance ``(s^2 / N) (1 + phi) / (1 - phi)`` for ``N >> 1 / (1 -
    phi)`` (the sum of the autocorrelations ``phi^|k|``; e.g. Bar-Shalom, Li and Kirubarajan,
    *Estimation with Applications to Tracking and Navigation*, 2001, sec. 8.2, and the
    effective sample size of a correlated sequence), so fusing each sample with its variance
    times ``(1 + phi) / (1 - phi)`` leaves the steady-state information right. Returns 1 for
    ``tau = 0`` (white)."""
    if correlation_s <= 0.0:
        return 1.0
    phi = math.exp(-interval_s / correlation_s)
    return (1.0 + phi) / (1.0 - phi)


def _resolve_kind(kind: str | int) -> tuple[str, int]:
    """``(name, code)`` of a kind given by name (:data:`FILTER_KINDS`) or by its int code."""
    if isinstance(kind, (int, np.integer)) and not isinstance(kind, (bool, np.bool_)):
        if 0 <= kind < len(FILTER_KINDS):
            return FILTER_KINDS[int(kind)], int(kind)
        allowed = ", ".join(repr(c) for c in FILTER_KINDS)
        codes = ", ".join(str(i) for i in range(len(FILTER_KINDS)))
        raise ScenarioError("kind", f"must be one of {allowed} (or code {codes}), got {kind!r}")
    code = kind_code(kind)
    return FILTER_KINDS[code], code


# Status bits returned by every step. REPAIRED and UPDATE_SKIPPED have the values of
# quadnav.estimation's bits of the same name, so the simulation loop can treat both alike.
OK = 0
# REPAIRED = 1: the covariance handed in was not positive definite and was repaired.
# UPDATE_SKIPPED = 2: the innovation covariance was not positive definite: nothing fused.
POS_REJECTED = 4  #: the position fix failed the innovation gate and was not fused
VEL_REJECTED = 8  #: the velocity fix failed the innovation gate and was not fused
POS_RESET = 16  #: position (and velocity) reset to the fix after a long run of rejections
POSITION_INVALID = 32  #: dead-reckoning time-out exceeded: the position must not be trusted
BAD_INPUT = 64  #: a non-finite IMU sample or GNSS fix, or a non-positive variance, was ignored
GNSS_INCONSISTENT = 128  #: the consistency test is in alarm and the fix was not fused ("reject")
#: a measurement source's sample failed its innovation gate and was not fused
#: (:func:`quadnav.navigation.update.update_sources`)
SOURCE_REJECTED = 256

STATUS_BITS = {
    "repaired": REPAIRED,
    "update_skipped": UPDATE_SKIPPED,
    "pos_rejected": POS_REJECTED,
    "vel_rejected": VEL_REJECTED,
    "pos_reset": POS_RESET,
    "position_invalid": POSITION_INVALID,
    "bad_input": BAD_INPUT,
    "gnss_inconsistent": GNSS_INCONSISTENT,
    "source_rejected": SOURCE_REJECTED,
}

# Layout of the monitor array (float64) that carries the aiding bookkeeping between steps.
MON_T_SINCE_POS_S = 0  #: time since the last accepted (or reset) position fix [s]
MON_POS_VALID = 1  #: 1.0 while the position is valid, 0.0 after the dead-reckoning time-out
MON_N_POS_ACCEPTED = 2
MON_N_POS_REJECTED = 3
MON_N_VEL_ACCEPTED = 4
MON_N_VEL_REJECTED = 5
MON_N_RESETS = 6
MON_N_REPAIRS = 7
MON_POS_TEST_RATIO = 8  #: largest per-axis test ratio of the last position fix (> 1: rejected)
MON_VEL_TEST_RATIO = 9  #: the same for the last velocity fix
MON_NIS = 10  #: normalised innovation squared of the last fused update
MON_NIS_DOF = 11  #: its number of degrees of freedom (3 or 6)
# GNSS consistency tests (docs/threats.md): each fix's innovation before the gate.
MON_CONS_NIS = 12  #: NIS of the last fix's whole innovation, before the gate
MON_CONS_RATIO = 13  #: the larger of NIS / threshold and window sum / its threshold
MON_CONS_ALARM = 14  #: 1.0 while the test is in alarm
MON_N_INCONSISTENT = 15  #: fixes seen in alarm
MON_RAIM_RATIO = 16  #: RAIM statistic / its threshold of the last epoch (NaN below 5 sats)
MON_RAIM_ALARM = 17  #: 1.0 while RAIM is in alarm
MON_WIN_HEAD = 18  #: next slot of the window
MON_WIN_COUNT = 19  #: fixes in the window
#: Longest consistency window [fixes]: its NIS values follow, then their degrees of freedom.
MAX_WINDOW = 50
MON_WIN_NIS = 20
MON_WIN_DOF = MON_WIN_NIS + MAX_WINDOW
MON_SIZE = MON_WIN_DOF + MAX_WINDOW
#: Largest degrees of freedom with a tabulated chi-square threshold (FusionConsts.chi2_thr).
MAX_CHI2_DOF = 6 * MAX_WINDOW + 100
#: What the fused filters do when the GNSS consistency test is in alarm.
CONSISTENCY_ACTIONS = ("report", "reject", "off")
CONS_REPORT, CONS_REJECT, CONS_OFF = range(3)
MONITOR_NAMES = (
    "time_since_position_s",
    "position_valid",
    "n_position_accepted",
    "n_position_rejected",
    "n_velocity_accepted",
    "n_velocity_rejected",
    "n_resets",
    "n_repairs",
    "position_test_ratio",
    "velocity_test_ratio",
    "nis",
    "nis_dof",
    "consistency_nis",
    "consistency_ratio",
    "consistency_alarm",
    "n_inconsistent",
    "raim_ratio",
    "raim_alarm",
    "window_head",
    "window_count",
    *(f"window_nis_{i}" for i in range(MAX_WINDOW)),
    *(f"window_dof_{i}" for i in range(MAX_WINDOW)),
)

#: Tolerance of the dead-reckoning clock: it sums ``dt`` in floating point, so a time-out of
#: 5 s reached in 500 steps of 10 ms must not fail on the last bit (PX4 counts microseconds).
CLOCK_TOLERANCE_S = 1e-6


def noise_density(sigma_per_sample: float, rate_hz: float) -> float:
    """Noise density [unit/sqrt(Hz)] of a sensor giving white samples of std ``sigma`` at a rate.

    ``N = sigma / sqrt(rate_hz)``: the mean of ``rate * dt`` such samples over ``dt`` has the
    variance ``N^2 / dt``. The simulator's 100 Hz accelerometer (0.05 m/s^2 per sample) is
    0.005 m/s^2/sqrt(Hz), its 100 Hz gyro (0.02 rad/s per sample) 0.002 rad/s/sqrt(Hz).
    """
    check_nonnegative("sigma_per_sample", sigma_per_sample)
    check_positive("rate_hz", rate_hz)
    return sigma_per_sample / math.sqrt(rate_hz)


class FusionConsts(NamedTuple):
    """Plain view of :class:`FusionParams` for compiled code."""

    n: int
    lam: float
    wm: np.ndarray  # (31,)
    wc: np.ndarray  # (31,)
    gravity_mps2: float
    accel_psd: float  # N_a^2 [m^2/s^3]
    gyro_psd: float  # N_g^2 [rad^2/s]
    accel_bias_psd: float  # [m^2/s^5]
    gyro_bias_psd: float  # [rad^2/s^3]
    gate_pos: float  # [standard deviations]
    gate_vel: float
    timeout_s: float
    reset_timeout_s: float
    angle_mask: np.ndarray  # (n,) True for yaw, averaged and differenced wrapped
    aid_psd: np.ndarray  # (n - 15,) random-walk PSD of each aid state [unit^2/s]
    cons_action: int  # CONS_REPORT, CONS_REJECT or CONS_OFF
    cons_window: int  # fixes in the windowed NIS test
    chi2_thr: np.ndarray  # (MAX_CHI2_DOF + 1,) chi-square threshold of each dof at the P_fa


class FusedSensorNoise(NamedTuple):
    """What the IMU that drives the fused filters says about its errors (SI, per axis).

    Built from an :class:`~quadnav.sensors.imu.IMUSpec` by :func:`imu_sensor_noise`; the
    ``None`` fields of :class:`FusionParams` take these values.
    """

    accel_noise_density: float  # [m/s^2/sqrt(Hz)]
    gyro_noise_density: float  # [rad/s/sqrt(Hz)]
    accel_bias_random_walk: float  # [m/s^2/sqrt(s)]
    gyro_bias_random_walk: float  # [rad/s/sqrt(s)]
    initial_accel_bias_std_mps2: tuple  # (x, y, z)
    initial_gyro_bias_std_radps: tuple  # (x, y, z)


#: Without an IMU part: the simulator's own 100 Hz strapdown accelerometer (0.05 m/s^2 per
#: sample, :func:`noise_density`) and gyro (0.02 rad/s per sample), typical MEMS bias drifts.
DEFAULT_FUSED_NOISE = FusedSensorNoise(
    accel_noise_density=0.005,
    gyro_noise_density=0.002,
    accel_bias_random_walk=1e-3,
    gyro_bias_random_walk=1e-4,
    initial_accel_bias_std_mps2=(0.1,) * 3,
    initial_gyro_bias_std_radps=(0.01,) * 3,
)


def imu_sensor_noise(imu, gyro_turn_on_calibrated: bool = False) -> FusedSensorNoise:
    """The fused filters' noise figures from an IMU part (an ``IMUConsts``, SI per axis).

    * White noise: the datasheet densities, as the filter's ``Q = N^2 dt`` assumes of the mean
      of the samples over a period.
    * Bias drift: the part's in-run bias is a first-order Gauss-Markov process of stationary
      std ``sigma_b`` and correlation time ``T_c``, whose driving noise has the density
      ``sqrt(2 sigma_b^2 / T_c)``; the filters model the bias as a random walk of that density
      (the same short-term growth; the Gauss-Markov pull back to zero is slower than an outage).
    * Initial bias: the turn-on offset and the in-run bias combined,
      ``sqrt(turn_on^2 + sigma_b^2)`` per axis (the gyro's turn-on part is left out when it is
      calibrated at start-up, ``imu.gyro_turn_on_calibrated``).
    """
    a_rw = math.sqrt(2.0 * imu.accel_bias_std_mps2**2 / imu.accel_bias_correlation_time_s)
    g_rw = math.sqrt(2.0 * imu.gyro_bias_std_radps**2 / imu.gyro_bias_correlation_time_s)
    a0 = np.sqrt(np.asarray(imu.accel_turn_on_std_mps2) ** 2 + imu.accel_bias_std_mps2**2)
    g_on = 0.0 if gyro_turn_on_calibrated else np.asarray(imu.gyro_turn_on_std_radps)
    g0 = np.sqrt(g_on**2 + imu.gyro_bias_std_radps**2) * np.ones(3)
    return FusedSensorNoise(
        accel_noise_density=float(imu.accel_noise_density_mps2_rthz),
        gyro_noise_density=float(imu.gyro_noise_density_radps_rthz),
        accel_bias_random_walk=a_rw,
        gyro_bias_random_walk=g_rw,
        initial_accel_bias_std_mps2=tuple(float(v) for v in a0),
        initial_gyro_bias_std_radps=tuple(float(v) for v in g0),
    )


@dataclass(frozen=True)
class FusionParams:
    """Tuning of the fused GNSS/INS filters, shared by both kinds (the ``[fusion]`` section).

    The kind itself (``"fused-ukf"`` or ``"fused-ekf"``) is not a field: a scenario chooses it
    with ``estimator.strategy``, and :func:`replay` and :class:`FusedNavigator` take it as an
    argument (:func:`kind_code` gives the compiled functions' code).

    Parameters
    ----------
    rate_hz : float
        Filter (prediction) rate [Hz]; PX4 predicts every 10 ms (``EKF2_PREDICT_US``). Must
        divide the physics rate when wired into the simulation.
    accel_noise_density : float or None
        White noise density of the accelerometer, ``N_a`` [m/s^2/sqrt(Hz)]. ``None`` (the
        default, as for every sensor figure below): from the IMU part that drives the filter
        (:func:`imu_sensor_noise`); without one, :data:`DEFAULT_FUSED_NOISE`.
    gyro_noise_density : float or None
        White noise density of the gyro, ``N_g`` [rad/s/sqrt(Hz)].
    accel_bias_random_walk : float or None
        Random-walk density of the accelerometer bias [m/s^2/sqrt(s)] (PX4's
        ``EKF2_ACC_B_NOISE`` is 3e-3 m/s^3, applied per prediction).
    gyro_bias_random_walk : float or None
        Random-walk density of the gyro bias [rad/s/sqrt(s)] (PX4's ``EKF2_GYR_B_NOISE`` is
        1e-3 rad/s^2).
    gravity_mps2 : float
        Gravity the navigation equations remove [m/s^2]; should equal the vehicle's.
    position_gate_sigma, velocity_gate_sigma : float
        Innovation gates in standard deviations per axis (PX4 ``EKF2_GPS_P_GATE`` and
        ``EKF2_GPS_V_GATE``, both 5).
    dead_reckoning_timeout_s : float
        Time without an accepted position fix after which the position is invalid [s]
        (PX4 ``EKF2_NOAID_TOUT`` = 5 s).
    position_reset_timeout_s : float
        Time without an accepted position fix after which a fix that fails the gate resets the
        position to it [s] (PX4 ``reset_timeout_max`` = 7 s). Must not be below the time-out.
    alpha, beta, kappa : float
        Scaled unscented transform (``fused-ukf`` only). The defaults (1, 2, 0) put the 31
        sigma points at ``sqrt(15)`` standard deviations with non-negative weights, which keeps
        the predicted covariance positive definite (as
        :class:`~quadnav.estimation.EstimatorParams` does).
    initial_position_std_m, initial_velocity_std_mps, initial_attitude_std_rad : float
        Initial standard deviations per axis (:meth:`initial_covariance`).
    initial_accel_bias_std_mps2, initial_gyro_bias_std_radps : float or None
        Initial bias standard deviations, the same on every axis; ``None``: the part's turn-on
        and in-run bias combined, per axis.
    gnss_consistency : {"report", "reject", "off"}
        The GNSS consistency tests (``docs/threats.md``): a chi-square test of each fix's
        NIS, a test of the NIS summed over the last ``consistency_window`` fixes, and RAIM
        on the pseudorange residuals where the geometry model gives five satellites or more.
        ``"report"`` (the default) records their alarms as events and changes nothing else;
        ``"reject"`` also refuses every fix while an alarm lasts (the filter dead-reckons on
        the IMU, and its position turns invalid after ``dead_reckoning_timeout_s``);
        ``"off"`` runs no test.
    consistency_window : int
        Fixes in the windowed test (1 to :data:`MAX_WINDOW`).
    consistency_false_alarm : float
        False-alarm probability of each test on each fix for a consistent filter (the
        chi-square quantile ``1 - P_fa`` of the test's degrees of freedom is its threshold).
    gnss_covariance : {"receiver", "accuracy"}
        What a fix's position covariance is taken to be: ``"receiver"`` (default) the full
        3x3 covariance the receiver reports, its multipath share inflated
        (``gnss_error_correlation_s``); ``"accuracy"`` only its reported accuracies,
        ``diag(eph^2 / 2, eph^2 / 2, epv^2)`` (``gnss.accuracy_scale``), fused as white, as
        PX4's EKF2 fuses ``hacc``/``vacc``.
    gnss_error_correlation_s : float or None
        Correlation time [s] of the share of a fix's error that the receiver says is
        multipath (:func:`quadnav.sensors.gnss.gnss_epoch`'s ``out_cov[2]``), a first-order
        Gauss-Markov process; that share of each fix's covariance is inflated by
        :func:`correlated_inflation` so that fusing every fix as if independent gains no
        more information than the correlated fixes hold. ``None`` (default): the receiver
        model's ``gnss.multipath_correlation_time_s``; 0: fuse it as white noise.
    sources : tuple of str
        Measurement sources registered from outside the package
        (``quadnav.register_source``, ``docs/extending.md``) that the run flies, by name;
        each one's ``setup`` sets its rate, gate and noise. Empty by default.
    initial_error : {"drawn", "none"}
        Where the filter starts. ``"drawn"`` (the default): at the true position, velocity and
        attitude plus an error drawn from the initial covariance (the run's ``alignment``
        random stream), as an alignment leaves one; the biases start at zero while the part's
        true biases are drawn from the same figures, so every state's initial error is a draw
        from the filter's prior, which is what a consistent filter assumes and the NEES tests
        (Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking and
        Navigation*, 2001, sec. 5.4) take for granted. ``"none"``: at the truth; the filter's
        prior is then larger than its error, and the NEES of whatever flight cannot observe
        (yaw in hover, the tilt that a horizontal bias mimics) stays below its bounds.
    """

    rate_hz: float = 100.0
    accel_noise_density: float | None = None
    gyro_noise_density: float | None = None
    accel_bias_random_walk: float | None = None
    gyro_bias_random_walk: float | None = None
    gravity_mps2: float = 9.81
    position_gate_sigma: float = 5.0
    velocity_gate_sigma: float = 5.0
    dead_reckoning_timeout_s: float = 5.0
    position_reset_timeout_s: float = 7.0
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    initial_position_std_m: float = 0.5
    initial_velocity_std_mps: float = 0.3
    initial_attitude_std_rad: float = 0.05
    initial_accel_bias_std_mps2: float | None = None
    initial_gyro_bias_std_radps: float | None = None
    initial_error: str = "drawn"
    gnss_consistency: str = "report"
    consistency_window: int = 10
    consistency_false_alarm: float = 1e-5
    gnss_covariance: str = "receiver"
    gnss_error_correlation_s: float | None = None
    sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if any(not isinstance(n, str) for n in self.sources):
            raise ScenarioError(
                "sources", f"must be registered sources' names, got {self.sources!r}"
            )
        if len(set(self.sources)) != len(self.sources):
            raise ScenarioError("sources", f"each source once, got {list(self.sources)}")
        check_choice("initial_error", self.initial_error, INITIAL_ERRORS)
        check_choice("gnss_consistency", self.gnss_consistency, CONSISTENCY_ACTIONS)
        check_int_range("consistency_window", self.consistency_window, 1, MAX_WINDOW)
        check_range("consistency_false_alarm", self.consistency_false_alarm, 1e-12, 0.5)
        check_choice("gnss_covariance", self.gnss_covariance, GNSS_COVARIANCES)
        if self.gnss_error_correlation_s is not None:
            check_range("gnss_error_correlation_s", self.gnss_error_correlation_s, 0.0, 3600.0)
        check_range("rate_hz", self.rate_hz, 1.0, 100000.0)
        for name in (
            "accel_noise_density",
            "gyro_noise_density",
            "accel_bias_random_walk",
            "gyro_bias_random_walk",
        ):
            if getattr(self, name) is not None:
                check_nonnegative(name, getattr(self, name))
        check_range("gravity_mps2", self.gravity_mps2, 0.0, 100.0)
        check_range("position_gate_sigma", self.position_gate_sigma, 1.0, 1e6)
        check_range("velocity_gate_sigma", self.velocity_gate_sigma, 1.0, 1e6)
        check_range("dead_reckoning_timeout_s", self.dead_reckoning_timeout_s, 0.01, 1e6)
        check_range(
            "position_reset_timeout_s",
            self.position_reset_timeout_s,
            self.dead_reckoning_timeout_s,
            1e6,
        )
        check_range("alpha", self.alpha, 1e-4, 10.0)
        check_range("beta", self.beta, 0.0, 10.0)
        check_range("kappa", self.kappa, -float(N_FUSED) + 1e-6, 100.0)
        for name in (
            "initial_position_std_m",
            "initial_velocity_std_mps",
            "initial_attitude_std_rad",
            "initial_accel_bias_std_mps2",
            "initial_gyro_bias_std_radps",
        ):
            if getattr(self, name) is not None:
                check_positive(name, getattr(self, name))

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def noise(self, sensor: FusedSensorNoise = DEFAULT_FUSED_NOISE) -> FusedSensorNoise:
        """The figures the filter uses: each ``None`` field takes the sensor's value."""
        vals = []
        for name in FusedSensorNoise._fields:
            mine = getattr(self, name)
            if mine is None:
                vals.append(getattr(sensor, name))
            elif name.startswith("initial_"):
                vals.append((float(mine),) * 3)
            else:
                vals.append(float(mine))
        return FusedSensorNoise(*vals)

    def initial_covariance(self, sensor: FusedSensorNoise = DEFAULT_FUSED_NOISE) -> np.ndarray:
        """Diagonal initial covariance (15, 15) from the ``initial_*_std`` fields (biases from
        ``sensor`` where those are ``None``)."""
        use = self.noise(sensor)
        s = np.concatenate(
            [
                np.full(3, self.initial_position_std_m),
                np.full(3, self.initial_velocity_std_mps),
                np.full(3, self.initial_attitude_std_rad),
                np.asarray(use.initial_accel_bias_std_mps2, dtype=float),
                np.asarray(use.initial_gyro_bias_std_radps, dtype=float),
            ]
        )
        return np.diag(s**2)

    def initial_estimate(
        self, x_true: np.ndarray, sensor: FusedSensorNoise, rng: np.random.Generator
    ) -> np.ndarray:
        """The filter's state at start-up from the true one (15,) with zero biases.

        With ``initial_error = "drawn"``: position, velocity and attitude plus a draw from
        their initial standard deviations (nine normal numbers from ``rng``, whatever the
        figures, so that changing one never changes another's draw); otherwise ``x_true``.
        """
        x = np.array(x_true, dtype=float)
        if self.initial_error == "drawn":
            sd = np.sqrt(np.diag(self.initial_covariance(sensor)))[:I_BA]
            x[:I_BA] += rng.standard_normal(I_BA) * sd
            x[I_YAW] = wrap_angle(float(x[I_YAW]))
        return x

    def consts(
        self, sensor: FusedSensorNoise = DEFAULT_FUSED_NOISE, aid_psd: np.ndarray | None = None
    ) -> FusionConsts:
        """Compiled-code view, with the figures of ``sensor`` wherever a field is ``None``.

        ``aid_psd``: random-walk PSDs of the measurement sources' aid states, which follow the
        15 core states (:func:`quadnav.navigation.sources.plan_sources`); none by default.
        """
        use = self.noise(sensor)
        aid = np.zeros(0) if aid_psd is None else np.asarray(aid_psd, dtype=float).copy()
        n = N_FUSED + aid.shape[0]
        lam, wm, wc = unscented_weights(n, self.alpha, self.beta, self.kappa)
        mask = np.zeros(n, dtype=np.bool_)
        mask[I_YAW] = True
        return FusionConsts(
            n=n,
            lam=float(lam),
            wm=wm,
            wc=wc,
            gravity_mps2=float(self.gravity_mps2),
            accel_psd=float(use.accel_noise_density) ** 2,
            gyro_psd=float(use.gyro_noise_density) ** 2,
            accel_bias_psd=float(use.accel_bias_random_walk) ** 2,
            gyro_bias_psd=float(use.gyro_bias_random_walk) ** 2,
            gate_pos=float(self.position_gate_sigma),
            gate_vel=float(self.velocity_gate_sigma),
            timeout_s=float(self.dead_reckoning_timeout_s),
            reset_timeout_s=float(self.position_reset_timeout_s),
            angle_mask=mask,
            aid_psd=aid,
            cons_action=CONSISTENCY_ACTIONS.index(self.gnss_consistency),
            cons_window=int(self.consistency_window),
            chi2_thr=chi2_thresholds(self.consistency_false_alarm),
        )


def chi2_thresholds(false_alarm: float) -> np.ndarray:
    """``(MAX_CHI2_DOF + 1,)``: the chi-square quantile ``1 - false_alarm`` of each number of
    degrees of freedom (entry 0 is ``inf``: no test)."""
    return np.array(_chi2_thresholds(float(false_alarm)))


@functools.lru_cache(maxsize=16)
def _chi2_thresholds(false_alarm: float) -> tuple:
    # Once per false-alarm rate: scipy's quantiles cost a few ms, and prepare() asks for them
    # on every run of a campaign (issue 8, item 5). chdtri is what scipy.stats.chi2.isf
    # evaluates, to the bit (tests/test_fusion.py), without importing scipy.stats: 1.7 s of
    # every run's start, against 0.3 s for scipy.special.
    from scipy.special import chdtri

    out = np.full(MAX_CHI2_DOF + 1, np.inf)
    out[1:] = chdtri(np.arange(1, MAX_CHI2_DOF + 1), false_alarm)
    return tuple(out.tolist())


class FusionWorkspace(NamedTuple):
    """Work arrays of the fused filters, so that the steps allocate (almost) nothing.

    Shapes for ``n`` states (15 and any aid states) and measurements of up to ``m = 6`` rows.
    """

    L: np.ndarray  # (n, n) Cholesky factor of P
    chi: np.ndarray  # (2n+1, n) sigma points
    dev: np.ndarray  # (2n+1, n) their steps from the mean (error coordinates)
    row: np.ndarray  # (n,) propagated state
    qdiag: np.ndarray  # (n,) process-noise variances of this step
    zchi: np.ndarray  # (2n+1, 6) measurement sigma points
    zdev: np.ndarray  # (2n+1, 6) their deviations from the predicted measurement
    z: np.ndarray  # (6,) measurement
    R: np.ndarray  # (6, 6) its covariance
    zpred: np.ndarray  # (6,) predicted measurement
    innov: np.ndarray  # (6,) innovation z - zpred
    S: np.ndarray  # (6, 6) innovation covariance
    Ls: np.ndarray  # (6, 6) its Cholesky factor
    keep: np.ndarray  # (6,) bool: rows the gate kept
    zmask: np.ndarray  # (6,) bool, all False: no measured angle
    F: np.ndarray  # (n, n) EKF transition Jacobian
    FP: np.ndarray  # (n, n)
    Kt: np.ndarray  # (6, n) EKF gain, transposed
    M: np.ndarray  # (n, n) Joseph-form temporary
    HP: np.ndarray  # (6, n) H P
    Et: np.ndarray  # (6, n) Joseph-form temporary, transposed
    y: np.ndarray  # (6,) triangular-solve temporary
    rot: np.ndarray  # (2n+1, 9) rotation matrix of each sigma point (row-major)
    d: np.ndarray  # (n,) Kalman step in the error coordinates
    H: np.ndarray  # (6, n) measurement Jacobian (EKF)
    hnz: np.ndarray  # (6, n) int64: the columns where each row of H is not zero, ascending
    hcount: np.ndarray  # (6,) int64: how many
    par: np.ndarray  # (2,) constants of a GNSS fix's rows (quadnav.navigation.sources.gnss)


def make_fusion_workspace(n: int = N_FUSED) -> FusionWorkspace:
    """Work arrays for a fused state of ``n`` entries (15 core states and any aid states)."""
    m = 6
    npts = 2 * n + 1
    return FusionWorkspace(
        L=np.zeros((n, n)),
        chi=np.zeros((npts, n)),
        dev=np.zeros((npts, n)),
        row=np.zeros(n),
        qdiag=np.zeros(n),
        zchi=np.zeros((npts, m)),
        zdev=np.zeros((npts, m)),
        z=np.zeros(m),
        R=np.zeros((m, m)),
        zpred=np.zeros(m),
        innov=np.zeros(m),
        S=np.zeros((m, m)),
        Ls=np.zeros((m, m)),
        keep=np.zeros(m, dtype=np.bool_),
        zmask=np.zeros(m, dtype=np.bool_),
        F=np.zeros((n, n)),
        FP=np.zeros((n, n)),
        Kt=np.zeros((m, n)),
        M=np.zeros((n, n)),
        HP=np.zeros((m, n)),
        Et=np.zeros((m, n)),
        y=np.zeros(m),
        rot=np.zeros((npts, 9)),
        d=np.zeros(n),
        H=np.zeros((m, n)),
        hnz=np.zeros((m, n), dtype=np.int64),
        hcount=np.zeros(m, dtype=np.int64),
        par=np.zeros(GNSS_PAR_SIZE),
    )


def initial_fused_state(
    pos_world: np.ndarray, vel_world: np.ndarray, euler_rad: np.ndarray
) -> np.ndarray:
    """The 15-state vector at start-up: given position, velocity and attitude, zero biases."""
    x = np.zeros(N_FUSED)
    x[I_POS : I_POS + 3] = pos_world
    x[I_VEL : I_VEL + 3] = vel_world
    x[I_ATT : I_ATT + 3] = euler_rad
    x[I_YAW] = wrap_angle(float(x[I_YAW]))
    return x


def make_monitor() -> np.ndarray:
    """A fresh monitor array: position valid, clock at zero, all counters zero."""
    mon = np.zeros(MON_SIZE)
    mon[MON_POS_VALID] = 1.0
    return mon


# --------------------------------------------------------------------------------------------
# Process model
# --------------------------------------------------------------------------------------------


@jit
def _process_rot(
    R0: tuple,
    x: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    gravity: float,
    out: np.ndarray,
) -> tuple:
    """The process model on a rotation matrix: ``R0`` (9-tuple, body to world) is the attitude
    of ``x``, whose Euler entries are not read. Writes position, velocity and biases of the
    new state into ``out`` (its Euler entries are left alone) and returns the new rotation."""
    h = 0.5 * dt
    D = _rot_exp(
        h * (omega_body[0] - x[12]), h * (omega_body[1] - x[13]), h * (omega_body[2] - x[14])
    )
    Rm = _mul(R0, D)
    ax, ay, az = _app(Rm, f_body[0] - x[9], f_body[1] - x[10], f_body[2] - x[11])
    az -= gravity
    hdt2 = 0.5 * dt * dt
    out[0] = x[0] + x[3] * dt + ax * hdt2
    out[1] = x[1] + x[4] * dt + ay * hdt2
    out[2] = x[2] + x[5] * dt + az * hdt2
    out[3] = x[3] + ax * dt
    out[4] = x[4] + ay * dt
    out[5] = x[5] + az * dt
    for j in range(9, N_FUSED):  # biases: constant (constant bounds keep the 15-state speed)
        out[j] = x[j]
    for j in range(N_FUSED, x.shape[0]):  # aid states: constant
        out[j] = x[j]
    return _mul(Rm, D)


@jit
def fused_process(
    x: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    gravity: float,
    out: np.ndarray,
) -> None:
    """Propagate one 15-state vector over ``dt`` with the mean IMU readings (noise-free model).

    ``f_body`` is the mean specific force [m/s^2, body], ``omega_body`` the mean body angular
    rate [rad/s, body], both as measured (biases included). Writes the new state into ``out``
    (which may not alias ``x``). The attitude moves on SO(3), ``R+ = R Exp(w dt)``, and the
    Euler angles are read back from ``R+``; see the module docstring for the equations.
    """
    R1 = _process_rot(_rot_euler(x[6], x[7], x[8]), x, f_body, omega_body, dt, gravity, out)
    out[6], out[7], out[8] = _rot_angles(R1)


@jit
def fused_process_jacobian(
    x: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    gravity: float,
    out: np.ndarray,
    F: np.ndarray,
) -> None:
    """:func:`fused_process` and its exact Jacobian ``F = d out / d x`` (15, 15), analytically.

    With ``w = omega - b_g``, ``fc = f - b_a``, ``R_m = R Exp(w dt / 2)``, the world specific
    force ``a_f = R_m fc`` and ``E(eta)`` of :func:`_euler_jac` (a change ``d_eta`` of the
    angles turns the attitude by the world-frame vector ``E d_eta``)::

        da/deta  = -[a_f]x E(eta)             da/db_a = -R_m
        da/db_g  = (dt/2) R_m [fc]x J_r(w dt/2)
        deta+/deta = E(eta+)^-1 E(eta)         deta+/db_g = -dt E(eta+)^-1 R J_l(w dt)

    and ``dv+ = dt da``, ``dp+ = dt dv + dt^2/2 da``; biases are constant (unit rows).
    """
    fused_process(x, f_body, omega_body, dt, gravity, out)
    wx = omega_body[0] - x[12]
    wy = omega_body[1] - x[13]
    wz = omega_body[2] - x[14]
    h = 0.5 * dt
    R0 = _rot_euler(x[6], x[7], x[8])
    Rm = _mul(R0, _rot_exp(h * wx, h * wy, h * wz))
    fx = f_body[0] - x[9]
    fy = f_body[1] - x[10]
    fz = f_body[2] - x[11]
    afx, afy, afz = _app(Rm, fx, fy, fz)
    E0 = _euler_jac(x[7], x[8])
    E1i = _euler_jac_inv(out[7], out[8])
    Ga = _skew_mul(-afx, -afy, -afz, E0)  # da/deta
    Gg = _mul(Rm, _skew_mul(fx, fy, fz, _so3_jac(h * wx, h * wy, h * wz, -1.0)))  # / (dt/2)
    Aee = _mul(E1i, E0)
    Aeg = _mul(E1i, _mul(R0, _so3_jac(dt * wx, dt * wy, dt * wz, 1.0)))  # / (-dt)
    for i in range(15):
        for j in range(15):
            F[i, j] = 0.0
        F[i, i] = 1.0
    for i in range(15, F.shape[0]):  # aid states: constant, uncoupled
        for j in range(F.shape[0]):
            F[i, j] = 0.0
            F[j, i] = 0.0
        F[i, i] = 1.0
    hdt2 = 0.5 * dt * dt
    for i in range(3):
        F[i, 3 + i] = dt
        for j in range(3):
            k = 3 * i + j
            F[i, 6 + j] = hdt2 * Ga[k]  # dp/deta
            F[i, 9 + j] = -hdt2 * Rm[k]  # dp/db_a
            F[i, 12 + j] = hdt2 * h * Gg[k]  # dp/db_g
            F[3 + i, 6 + j] = dt * Ga[k]  # dv/deta
            F[3 + i, 9 + j] = -dt * Rm[k]  # dv/db_a
            F[3 + i, 12 + j] = dt * h * Gg[k]  # dv/db_g
            F[6 + i, 6 + j] = Aee[k]  # deta/deta
            F[6 + i, 12 + j] = -dt * Aeg[k]  # deta/db_g


@jit
def _add_process_noise(P: np.ndarray, x: np.ndarray, dt: float, fc: FusionConsts) -> None:
    """``P += Q`` for one period ending at the state ``x``.

    Per axis ``Q_pp = N_a^2 dt^3 / 4``, ``Q_pv = N_a^2 dt^2 / 2``, ``Q_vv = N_a^2 dt`` (white
    specific-force noise; isotropic, so the same in the body and world frames) and the bias
    random walks ``N_b^2 dt``. The gyro's white noise turns the attitude by a world-frame vector
    of covariance ``N_g^2 dt I``, which is ``N_g^2 dt E^-1 E^-T`` on the Euler angles.
    """
    qa = fc.accel_psd
    qg = fc.gyro_psd * dt
    Ei = _euler_jac_inv(x[7], x[8])
    for i in range(3):
        P[i, i] += 0.25 * qa * dt * dt * dt
        P[3 + i, 3 + i] += qa * dt
        P[i, 3 + i] += 0.5 * qa * dt * dt
        P[3 + i, i] += 0.5 * qa * dt * dt
        P[9 + i, 9 + i] += fc.accel_bias_psd * dt
        P[12 + i, 12 + i] += fc.gyro_bias_psd * dt
        for j in range(3):
            a, b = 3 * i, 3 * j
            e = Ei[a] * Ei[b] + Ei[a + 1] * Ei[b + 1] + Ei[a + 2] * Ei[b + 2]
            P[6 + i, 6 + j] += qg * e


@jit
def _tilt_mean_drift(x: np.ndarray, P: np.ndarray, gravity: float) -> tuple:
    """Mean drift of the invariant velocity error from the tilt uncertainty [m/s^2, world].

    The exact invariant velocity-error dynamics are ``xi_v' = -zeta_a - [v]x zeta_g +
    (I - Exp(xi_R)) g_vec`` (module docstring). The filters keep the first-order part,
    ``[g_vec]x xi_R``; the second-order part, ``-1/2 [xi_R]x^2 g_vec``, has the non-zero mean
    ``m = -1/2 (P_R - tr(P_R) I) g_vec`` for a zero-mean tilt error of covariance ``P_R`` (the
    world-frame ``E P_eta E^T``): the truth's vertical specific force is smaller than the
    estimate's by ``g (P_Rxx + P_Ryy) / 2`` on average. Returns ``w = -m``, which the
    predictions add to the estimate's acceleration so that the error stays zero-mean (the mean
    term of a truncated second-order filter; no noise is added). Without it the vertical
    channel absorbs ``-g tr_h(P_R) / 2`` into the vertical bias at hover, and gives it back as
    a vertical-velocity error whenever a manoeuvre shrinks the tilt variance (issue 7).
    """
    E = _euler_jac(x[7], x[8])
    # P_R = E P_eta E^T (only its third column and its trace are used below).
    EP = (
        E[0] * P[6, 6] + E[1] * P[7, 6] + E[2] * P[8, 6],
        E[0] * P[6, 7] + E[1] * P[7, 7] + E[2] * P[8, 7],
        E[0] * P[6, 8] + E[1] * P[7, 8] + E[2] * P[8, 8],
        E[3] * P[6, 6] + E[4] * P[7, 6] + E[5] * P[8, 6],
        E[3] * P[6, 7] + E[4] * P[7, 7] + E[5] * P[8, 7],
        E[3] * P[6, 8] + E[4] * P[7, 8] + E[5] * P[8, 8],
        E[6] * P[6, 6] + E[7] * P[7, 6] + E[8] * P[8, 6],
        E[6] * P[6, 7] + E[7] * P[7, 7] + E[8] * P[8, 7],
        E[6] * P[6, 8] + E[7] * P[7, 8] + E[8] * P[8, 8],
    )
    PR = _mul_nt(EP, E)
    h = 0.5 * gravity
    # w = 1/2 (P_R - tr(P_R) I) g_vec with g_vec = (0, 0, -g).
    return -h * PR[2], -h * PR[5], h * (PR[0] + PR[4])


@jit
def _add_mean_drift(x: np.ndarray, w: tuple, dt: float) -> None:
    """``v += w dt``, ``p += w dt^2 / 2`` (:func:`_tilt_mean_drift`)."""
    hdt2 = 0.5 * dt * dt
    for i in range(3):
        x[i] += w[i] * hdt2
        x[3 + i] += w[i] * dt


# --------------------------------------------------------------------------------------------
# The error on the group: retraction, its inverse, and the covariance transport
# --------------------------------------------------------------------------------------------


@jit
def _retract(x: np.ndarray, R0: tuple, E0: tuple, d: np.ndarray, out: np.ndarray) -> tuple:
    """``out = x (+) d``: the state reached from ``x`` by the error-coordinate step ``d`` (15,).

    ``d`` is given in the external order; its right-invariant components are
    ``c = E(eta) d_eta`` (world-frame rotation) and ``c_v = d_v + v x c``, and::

        R+ = Exp(c) R        v+ = Exp(c) (v + c_v)        p+ = p + d_p        b+ = b + d_b

    To first order ``out = x + d``. ``R0`` and ``E0`` are ``R(eta)`` and ``E(eta)`` of ``x``.
    Writes all but the Euler entries of ``out`` (``out`` must not alias ``x`` or ``d``) and
    returns ``R+``.
    """
    cx, cy, cz = _app(E0, d[6], d[7], d[8])
    D = _rot_exp(cx, cy, cz)
    ux = x[3] + d[3] + (x[4] * cz - x[5] * cy)
    uy = x[4] + d[4] + (x[5] * cx - x[3] * cz)
    uz = x[5] + d[5] + (x[3] * cy - x[4] * cx)
    out[3], out[4], out[5] = _app(D, ux, uy, uz)
    for j in range(3):
        out[j] = x[j] + d[j]
    for j in range(9, N_FUSED):
        out[j] = x[j] + d[j]
    for j in range(N_FUSED, x.shape[0]):  # aid states: additive
        out[j] = x[j] + d[j]
    return _mul(D, R0)


@jit
def _lift(
    xc: np.ndarray, Rc: tuple, Eci: tuple, Ri: tuple, xi: np.ndarray, out: np.ndarray
) -> None:
    """Inverse of :func:`_retract`: the step ``out`` (15,) with ``xc (+) out = xi``.

    ``c = Log(R_i R_c^T)``, ``d_eta = E(eta_c)^-1 c``, ``d_v = Exp(c)^T v_i - v_c - v_c x c``,
    ``d_p``, ``d_b`` differences. ``Rc``, ``Eci``: ``R`` and ``E^-1`` of ``xc``; ``Ri``: the
    rotation of ``xi`` (its Euler entries are not read).
    """
    D = _mul_nt(Ri, Rc)
    cx, cy, cz = _rot_log(D)
    ux, uy, uz = _app_t(D, xi[3], xi[4], xi[5])
    out[3] = ux - xc[3] - (xc[4] * cz - xc[5] * cy)
    out[4] = uy - xc[4] - (xc[5] * cx - xc[3] * cz)
    out[5] = uz - xc[5] - (xc[3] * cy - xc[4] * cx)
    out[6], out[7], out[8] = _app(Eci, cx, cy, cz)
    for j in range(3):
        out[j] = xi[j] - xc[j]
    for j in range(9, N_FUSED):
        out[j] = xi[j] - xc[j]
    for j in range(N_FUSED, xc.shape[0]):  # aid states: additive
        out[j] = xi[j] - xc[j]


@jit
def _transport(
    P: np.ndarray, xa: np.ndarray, xb: np.ndarray, Ra: tuple, Rb: tuple, Ea: tuple
) -> None:
    """Carry the covariance of the error at ``xa`` over to ``xb``: ``P = M P M^T``.

    The invariant error ``T(x) e`` (module docstring) is what the correction leaves in place,
    so ``M = T(xb)^-1 T(xa)``: ``e_eta <- E(eta_b)^-1 E(eta_a) e_eta``,
    ``e_v <- e_v + [v_a - v_b]x E(eta_a) e_eta``, ``e_p`` unchanged (the position retraction is
    additive), and both biases ``<- R_b^T R_a e_b`` (their world-frame errors stay). ``Ra``,
    ``Rb``: rotations of ``xa``, ``xb``; ``Ea``: ``E(eta_a)``.
    """
    A = _mul(_euler_jac_inv(xb[7], xb[8]), Ea)
    Bv = _skew_mul(xa[3] - xb[3], xa[4] - xb[4], xa[5] - xb[5], Ea)
    C = _mul_tn(Rb, Ra)
    n = P.shape[0]  # aid states (after the 15 core ones) are additive: M is 1 on them
    for j in range(n):  # P <- M P (rows)
        a0, a1, a2 = P[6, j], P[7, j], P[8, j]
        for i in range(3):
            k = 3 * i
            P[3 + i, j] += Bv[k] * a0 + Bv[k + 1] * a1 + Bv[k + 2] * a2
            P[6 + i, j] = A[k] * a0 + A[k + 1] * a1 + A[k + 2] * a2
        for o in range(9, 15, 3):
            b0, b1, b2 = P[o, j], P[o + 1, j], P[o + 2, j]
            for i in range(3):
                P[o + i, j] = C[3 * i] * b0 + C[3 * i + 1] * b1 + C[3 * i + 2] * b2
    for j in range(n):  # P <- P M^T (columns)
        a0, a1, a2 = P[j, 6], P[j, 7], P[j, 8]
        for i in range(3):
            k = 3 * i
            P[j, 3 + i] += Bv[k] * a0 + Bv[k + 1] * a1 + Bv[k + 2] * a2
            P[j, 6 + i] = A[k] * a0 + A[k + 1] * a1 + A[k + 2] * a2
        for o in range(9, 15, 3):
            b0, b1, b2 = P[j, o], P[j, o + 1], P[j, o + 2]
            for i in range(3):
                P[j, o + i] = C[3 * i] * b0 + C[3 * i + 1] * b1 + C[3 * i + 2] * b2
    symmetrize(P)


@jit
def _correct_on_group(x: np.ndarray, P: np.ndarray, d: np.ndarray, ws: FusionWorkspace) -> None:
    """Apply the Kalman step ``d`` (15, error coordinates at ``x``) by the retraction,
    ``x <- x (+) d``, and carry ``P`` (the posterior of the error at the prior ``x``) over to the
    new estimate with :func:`_transport`."""
    R0 = _rot_euler(x[6], x[7], x[8])
    E0 = _euler_jac(x[7], x[8])
    R1 = _retract(x, R0, E0, d, ws.row)
    ws.row[6], ws.row[7], ws.row[8] = _rot_angles(R1)
    _transport(P, x, ws.row, R0, R1, E0)
    for j in range(x.shape[0]):
        x[j] = ws.row[j]


@jit
def _group_sigma_points(x: np.ndarray, ws: FusionWorkspace) -> None:
    """Put the sigma points ``ws.chi`` (drawn as ``x +- sqrt(n + lam) L_i``) on the group.

    Their steps from ``x`` go to ``ws.dev``, the points become ``x (+) dev_i``
    (:func:`_retract`; the Euler entries of ``ws.chi`` keep the step, only position, velocity
    and biases are used) and their rotations go to ``ws.rot``. Point 0 is ``x`` itself.
    """
    R0 = _rot_euler(x[6], x[7], x[8])
    E0 = _euler_jac(x[7], x[8])
    npts = ws.chi.shape[0]
    n = x.shape[0]
    for j in range(n):
        ws.dev[0, j] = 0.0
    for j in range(9):
        ws.rot[0, j] = R0[j]
    for i in range(1, npts):
        for j in range(N_FUSED):
            ws.dev[i, j] = ws.chi[i, j] - x[j]
        for j in range(N_FUSED, n):
            ws.dev[i, j] = ws.chi[i, j] - x[j]
        Ri = _retract(x, R0, E0, ws.dev[i], ws.chi[i])
        for j in range(9):
            ws.rot[i, j] = Ri[j]


@jit
def _advance_clock(mon: np.ndarray, dt: float, fc: FusionConsts) -> int:
    mon[MON_T_SINCE_POS_S] += dt
    if mon[MON_T_SINCE_POS_S] > fc.timeout_s + CLOCK_TOLERANCE_S:
        mon[MON_POS_VALID] = 0.0
    if mon[MON_POS_VALID] == 0.0:
        return POSITION_INVALID
    return OK


@jit
def _finite3(v: np.ndarray) -> bool:
    return np.isfinite(v[0]) and np.isfinite(v[1]) and np.isfinite(v[2])


@jit
def fused_ukf_predict(
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    fc: FusionConsts,
    ws: FusionWorkspace,
) -> int:
    """Unscented prediction on the group over ``dt`` [s] with the mean IMU readings of that period.

    Sigma points ``x (+) (+-sqrt(n + lam) L_i)`` (:func:`_group_sigma_points`), each propagated
    by the process model; the estimate is the propagated ``x`` and the covariance is that of
    the points' errors about it, ``P = sum_i wc_i d_i d_i^T + Q`` with ``d_i`` from
    :func:`_lift` (the UKF on Lie groups of Brossard, Barrau and Bonnabel, 2017/2020).

    Parameters
    ----------
    x, P, mon : ndarray
        State (15,), covariance (15, 15) and monitor (:data:`MON_SIZE`,), updated in place.
    f_body : ndarray (3,)
        Mean measured specific force over the period [m/s^2, body frame].
    omega_body : ndarray (3,)
        Mean measured body angular rate over the period [rad/s, body frame].
    dt : float
        Length of the period [s].

    Returns
    -------
    int
        Status bits: ``REPAIRED``, ``BAD_INPUT`` (non-finite IMU: the mean is not propagated,
        the covariance grows by Q) and ``POSITION_INVALID``.
    """
    status = _advance_clock(mon, dt, fc)
    if not (_finite3(f_body) and _finite3(omega_body)):
        _add_process_noise(P, x, dt, fc)
        return status | BAD_INPUT
    st = sigma_points(x, P, fc.lam, ws.L, ws.chi)
    if st & REPAIRED:
        mon[MON_N_REPAIRS] += 1.0
    status |= st
    drift = _tilt_mean_drift(x, P, fc.gravity_mps2)
    _group_sigma_points(x, ws)
    npts = ws.chi.shape[0]
    n = x.shape[0]
    g = fc.gravity_mps2
    for i in range(1, npts):
        Ri = _process_rot(_row(ws.rot[i]), ws.chi[i], f_body, omega_body, dt, g, ws.row)
        for j in range(9):
            ws.rot[i, j] = Ri[j]
        for j in range(n):
            ws.chi[i, j] = ws.row[j]
    Rc = _process_rot(_row(ws.rot[0]), x, f_body, omega_body, dt, g, ws.row)
    ws.row[6], ws.row[7], ws.row[8] = _rot_angles(Rc)
    for j in range(n):
        x[j] = ws.row[j]
        for k in range(n):
            P[j, k] = 0.0
    Eci = _euler_jac_inv(x[7], x[8])
    # The loops over the 15 core states keep constant bounds (the compiler unrolls and
    # vectorises them: a run without aid states keeps its speed); aid states follow.
    for i in range(1, npts):
        d = ws.dev[i]
        _lift(x, Rc, Eci, _row(ws.rot[i]), ws.chi[i], d)
        w = fc.wc[i]
        for a in range(N_FUSED):
            wa = w * d[a]
            for b in range(a, N_FUSED):
                P[a, b] += wa * d[b]
            for b in range(N_FUSED, n):
                P[a, b] += wa * d[b]
        for a in range(N_FUSED, n):
            wa = w * d[a]
            for b in range(a, n):
                P[a, b] += wa * d[b]
    for a in range(N_FUSED):
        for b in range(a):
            P[a, b] = P[b, a]
    for a in range(N_FUSED, n):
        for b in range(a):
            P[a, b] = P[b, a]
    _add_process_noise(P, x, dt, fc)
    _add_mean_drift(x, drift, dt)
    return status


@jit
def _rows_times(F: np.ndarray, A: np.ndarray, out: np.ndarray) -> None:
    """``out = F A`` for the transition Jacobian: rows 9..14 of F are unit rows."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = A[i, j] if i >= 9 else 0.0
    for i in range(9):
        for k in range(n):
            f = F[i, k]
            if f != 0.0:
                for j in range(n):
                    out[i, j] += f * A[k, j]


@jit
def fused_ekf_predict(
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    fc: FusionConsts,
    ws: FusionWorkspace,
) -> int:
    """Extended-Kalman prediction ``x = f(x, u)``, ``P = F P F^T + Q``.

    Arguments and status bits as :func:`fused_ukf_predict`. The covariance handed in is
    checked with a Cholesky factorisation (as the UKF's sigma points need anyway) and repaired
    if it is not positive definite.
    """
    status = _advance_clock(mon, dt, fc)
    if not (_finite3(f_body) and _finite3(omega_body)):
        _add_process_noise(P, x, dt, fc)
        return status | BAD_INPUT
    if not cholesky_lower(P, ws.L):
        repair_covariance(P)
        mon[MON_N_REPAIRS] += 1.0
        status |= REPAIRED
    drift = _tilt_mean_drift(x, P, fc.gravity_mps2)
    fused_process_jacobian(x, f_body, omega_body, dt, fc.gravity_mps2, ws.row, ws.F)
    _add_mean_drift(ws.row, drift, dt)
    n = x.shape[0]
    F, T = ws.F, ws.FP
    # F P F^T = F (F P)^T, two products by F done as row operations: F = I except in rows 0..8,
    # and those rows have at most 12 non-zeros, so each product touches 69 rows of 15.
    _rows_times(F, P, T)  # T = F P
    # Constant bounds over the 15 core states (unrolled and vectorised), then the aid states.
    for i in range(N_FUSED):
        for j in range(i + 1, N_FUSED):
            v = T[i, j]
            T[i, j] = T[j, i]
            T[j, i] = v
    for i in range(n):
        for j in range(max(i + 1, N_FUSED), n):
            v = T[i, j]
            T[i, j] = T[j, i]
            T[j, i] = v
    _rows_times(F, T, P)  # P = F (F P)^T
    for i in range(N_FUSED):
        for j in range(i):
            P[i, j] = P[j, i]
    for i in range(N_FUSED, n):
        for j in range(i):
            P[i, j] = P[j, i]
    _add_process_noise(P, ws.row, dt, fc)
    for j in range(n):
        x[j] = ws.row[j]
    return status


@jit
def fused_predict(
    kind: int,
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    fc: FusionConsts,
    ws: FusionWorkspace,
) -> int:
    """:func:`fused_ukf_predict` or :func:`fused_ekf_predict` by ``kind`` (FUSED_UKF, FUSED_EKF).

    A state longer than the 15 core states carries the aid states of the measurement sources
    (:mod:`quadnav.navigation.sources`) after them: constant in the model, random walks of the
    densities ``fc.aid_psd`` (``P_aa += q_a dt``), uncorrelated with the core's process noise.
    """
    if kind == FUSED_EKF:
        st = fused_ekf_predict(x, P, mon, f_body, omega_body, dt, fc, ws)
    else:
        st = fused_ukf_predict(x, P, mon, f_body, omega_body, dt, fc, ws)
    for a in range(N_FUSED, x.shape[0]):
        P[a, a] += fc.aid_psd[a - N_FUSED] * dt
    return st


# --------------------------------------------------------------------------------------------
# Measurement update: one path for GNSS and every measurement source
# --------------------------------------------------------------------------------------------
#
# A measurement is a source of quadnav.navigation.sources (GNSS is SRC_GNSS) with its
# constants ``par`` and first aid state ``a0``, and a sample ws.z[:m], ws.R[:m, :m]. Both kinds
# take the same three steps: predict_measurement (EKF: h and its Jacobian at the estimate;
# UKF: h on sigma points drawn on the group), the caller's gate (gate_ratio, per row group),
# and fuse_rows (the Kalman step with the rows kept, applied on the group).


@jit
def predict_measurement(kind: int, x: np.ndarray, P: np.ndarray, code: int, par: np.ndarray,
                        a0: int, m: int, fc: FusionConsts, ws: FusionWorkspace) -> int:  # fmt: skip
    """Predicted measurement of source ``code`` and its innovation statistics, for the sample
    in ``ws.z[:m]`` with covariance ``ws.R[:m, :m]``.

    EKF: ``ws.zpred = h(x)``, the Jacobian ``ws.H`` (m, n) w.r.t. the error coordinates,
    ``ws.HP = H P`` and ``ws.S = H P H^T + R``. UKF: sigma points on the group
    (:func:`_group_sigma_points`; their steps in ``ws.dev``), ``h`` on each point with its own
    rotation, their weighted mean ``ws.zpred``, deviations ``ws.zdev`` and covariance plus
    ``R`` in ``ws.S``. Then the innovation ``ws.innov = z - zpred`` for both. Returns the
    sigma points' status bits (``REPAIRED``; always ``OK`` for the EKF).

    The EKF's ``H`` is kept with the columns where each row is not zero
    (``ws.hnz[b, :ws.hcount[b]]``, ascending: a measurement sees a few states, GNSS one per
    row); the sums run over those columns only and start from their first term, so a row that
    selects a state copies it exactly.
    """
    # The workspace's arrays are bound to locals once, and the EKF's linearisation is written
    # out here rather than in a helper: inside loops every ``ws.<field>`` costs Numba reference
    # counting, and so does every call that is handed the whole workspace (28 arrays; about
    # 0.7 us each, measured on the GNSS update).
    z, zpred, innov, R, S = ws.z, ws.zpred, ws.innov, ws.R, ws.S
    if kind != FUSED_UKF:
        st = OK
        n = x.shape[0]
        H, HP, hnz, hcount = ws.H, ws.HP, ws.hnz, ws.hcount
        R0 = _rot_euler(x[6], x[7], x[8])
        rot0 = ws.rot[0]
        for j in range(9):
            rot0[j] = R0[j]
        source_h(code, par, a0, x, rot0, zpred)
        for b in range(m):
            for j in range(n):
                H[b, j] = 0.0
        source_jacobian(code, par, a0, x, rot0, H)
        for b in range(m):
            c = 0
            for j in range(n):
                if H[b, j] != 0.0:  # NaN too: it must reach S
                    hnz[b, c] = j
                    c += 1
            hcount[b] = c
        for b in range(m):
            if hcount[b] == 0:
                for j in range(n):
                    HP[b, j] = 0.0
            for t in range(hcount[b]):
                k = hnz[b, t]
                hbk = H[b, k]
                if t == 0:
                    for j in range(n):
                        HP[b, j] = hbk * P[k, j]
                else:
                    for j in range(n):
                        HP[b, j] += hbk * P[k, j]
        for b in range(m):
            for c in range(m):
                s_bc = R[b, c]
                for t in range(hcount[c]):
                    k = hnz[c, t]
                    s_bc += HP[b, k] * H[c, k]
                S[b, c] = s_bc
    else:
        st = sigma_points(x, P, fc.lam, ws.L, ws.chi)
        _group_sigma_points(x, ws)
        chi, rot, zchi = ws.chi, ws.rot, ws.zchi
        for i in range(chi.shape[0]):
            source_h(code, par, a0, chi[i], rot[i], zchi[i])
        innov[:m] = 0.0  # as the moments' diagonal noise: the full R is added below
        unscented_moments(
            zchi[:, :m], fc.wm, fc.wc, ws.zmask[:m], innov[:m], zpred[:m], S[:m, :m],
            ws.zdev[:, :m],
        )  # fmt: skip
        for b in range(m):
            for c in range(m):
                S[b, c] += R[b, c]
    for b in range(m):
        innov[b] = z[b] - zpred[b]
    return st


@jit
def _worse_ratio(ratio: float, nu: float, bound: float) -> float:
    """The larger of ``ratio`` and ``nu^2 / bound``; NaN sticks, a non-positive bound fails."""
    r = nu * nu / bound if bound > 0.0 else np.inf
    if r > ratio or r != r:
        return r
    return ratio


@jit
def gate_ratio(innov: np.ndarray, S: np.ndarray, r0: int, r1: int, gate_sigma: float) -> float:
    """PX4's innovation test of rows ``r0 .. r1 - 1``: the largest ``nu_i^2 / (gate^2 S_ii)``
    (innovation ``innov``, its covariance ``S``: ``ws.innov``, ``ws.S`` after
    :func:`predict_measurement`). The rows pass together if it is <= 1; NaN fails."""
    ratio = 0.0
    g2 = gate_sigma * gate_sigma
    for b in range(r0, r1):
        ratio = _worse_ratio(ratio, innov[b], g2 * S[b, b])
    return ratio


@jit
def fuse_rows(kind: int, x: np.ndarray, P: np.ndarray, m: int, fc: FusionConsts,
              ws: FusionWorkspace) -> tuple:  # fmt: skip
    """The Kalman step with the rows ``b < m`` the gate kept (``ws.keep[b]``), after
    :func:`predict_measurement`, in the error coordinates at ``x`` and applied on the group
    (:func:`_correct_on_group`).

    EKF: :func:`dense_linear_correct` (Cholesky solves, Joseph form). UKF:
    :func:`quadnav.navigation.paper_ukf.ukf_correct` with the sigma points' state steps
    ``ws.dev`` and measurement deviations ``ws.zdev``. Returns ``(status, nis, rows fused)``;
    nothing changes unless the status is ``OK`` and a row was kept.
    """
    keep = ws.keep
    ma = 0
    for b in range(m):
        if keep[b]:
            ma += 1
    if ma < m:  # a group was dropped: move the others up (a call, so only then)
        ma = _keep_rows(kind, m, x.shape[0], ws)
    if ma == 0:
        return OK, np.nan, 0
    d = ws.d
    for j in range(x.shape[0]):
        d[j] = 0.0
    if kind == FUSED_UKF:
        st, nis = ukf_correct(
            ws.d, P, ws.dev, ws.zpred[:ma], ws.S[:ma, :ma], ws.zdev[:, :ma], fc.wc,
            ws.innov[:ma], ws.Ls[:ma, :ma],
        )  # fmt: skip
        symmetrize(P)
    else:
        st, nis = dense_linear_correct(P, ma, ws)
    if st == OK:
        _correct_on_group(x, P, ws.d, ws)
    return st, nis, ma


@jit
def _keep_rows(kind: int, m: int, n: int, ws: FusionWorkspace) -> int:
    """Move the rows with ``ws.keep`` to the front, in order (in place: a row only moves up):
    innovation, prediction, ``R`` and ``S`` (rows and columns), and the EKF's ``H``, ``H P``
    and non-zero columns or the UKF's measurement deviations. Returns how many."""
    keep, innov, zpred, S, R = ws.keep, ws.innov, ws.zpred, ws.S, ws.R
    ma = 0
    for b in range(m):
        if not keep[b]:
            continue
        if ma != b:
            innov[ma] = innov[b]
            zpred[ma] = zpred[b]
            if kind == FUSED_UKF:
                zdev = ws.zdev
                for i in range(zdev.shape[0]):
                    zdev[i, ma] = zdev[i, b]
            else:
                H, HP, hnz, hcount = ws.H, ws.HP, ws.hnz, ws.hcount
                for j in range(n):
                    H[ma, j] = H[b, j]
                    HP[ma, j] = HP[b, j]
                for t in range(hcount[b]):
                    hnz[ma, t] = hnz[b, t]
                hcount[ma] = hcount[b]
        kc = 0
        for c in range(m):
            if keep[c]:
                S[ma, kc] = S[b, c]
                R[ma, kc] = R[b, c]
                kc += 1
        ma += 1
    return ma


@jit
def dense_linear_correct(P: np.ndarray, m: int, ws: FusionWorkspace) -> tuple:
    """EKF correction with ``H = ws.H[:m]`` (non-zero columns ``ws.hnz``), innovation
    ``ws.innov[:m]``, ``S = ws.S[:m, :m]`` (``R`` included), ``R = ws.R[:m, :m]`` and
    ``ws.HP = H P``.

    The gain ``K`` from Cholesky solves of ``S K^T = H P`` (no inverse); writes the Kalman step
    ``K nu`` into ``ws.d`` and the Joseph-form posterior ``(I - K H) P (I - K H)^T + K R K^T``
    (as ``M + E K^T`` with ``M = P - K H P``, ``E = K R - M H^T``) into ``P``, symmetric.
    Returns ``(status, nis)``, ``nis = nu^T S^-1 nu``.
    """
    n = P.shape[0]
    S = ws.S[:m, :m]
    Ls = ws.Ls[:m, :m]
    if not cholesky_lower(S, Ls):
        return UPDATE_SKIPPED, np.nan
    H, Bt, Kt, y, d, R, nu = ws.H, ws.HP, ws.Kt, ws.y, ws.d, ws.R, ws.innov
    hnz, hcount = ws.hnz, ws.hcount
    for a in range(n):  # S K^T = H P, column a of K^T (transposed (m, n) arrays: contiguous)
        for b in range(m):
            s = Bt[b, a]
            for c in range(b):
                s -= Ls[b, c] * y[c]
            y[b] = s / Ls[b, b]
        for b in range(m - 1, -1, -1):
            s = y[b]
            for c in range(b + 1, m):
                s -= Ls[c, b] * Kt[c, a]
            Kt[b, a] = s / Ls[b, b]
    nis = 0.0
    for b in range(m):
        s = nu[b]
        for c in range(b):
            s -= Ls[b, c] * y[c]
        y[b] = s / Ls[b, b]
        nis += y[b] * y[b]
    for a in range(n):
        d[a] = 0.0
    for b in range(m):
        nub = nu[b]
        for a in range(n):
            d[a] += Kt[b, a] * nub
    M = ws.M  # M = P - K (H P)
    for a in range(n):
        for j in range(n):
            M[a, j] = P[a, j]
    for b in range(m):
        for a in range(n):
            kab = Kt[b, a]
            for j in range(n):
                M[a, j] -= kab * Bt[b, j]
    Et = ws.Et  # E = K R - M H^T, so that P = M + E K^T (stored transposed)
    for b in range(m):
        for a in range(n):
            s = 0.0  # - M H^T first, from its first term (a GNSS row: exactly -M[a, j])
            for t in range(hcount[b]):
                j = hnz[b, t]
                v = M[a, j] * H[b, j]
                s = -v if t == 0 else s - v
            for c in range(m):
                s += R[b, c] * Kt[c, a]
            Et[b, a] = s
    for a in range(n):
        for j in range(n):
            P[a, j] = M[a, j]
    for b in range(m):
        for a in range(n):
            eab = Et[b, a]
            for j in range(a, n):
                P[a, j] += eab * Kt[b, j]
    for a in range(n):
        for j in range(a):
            P[a, j] = P[j, a]
    return OK, nis


# --------------------------------------------------------------------------------------------
# GNSS: its gate groups, its reset and its consistency tests, over the one path


@jit
def _reset_group(x: np.ndarray, P: np.ndarray, i0: int, z: np.ndarray, cov: np.ndarray) -> None:
    """Hard reset of three states to a measurement: its value and covariance, no correlation
    with the other states."""
    n = P.shape[0]
    for b in range(3):
        i = i0 + b
        x[i] = z[b]
        for j in range(n):
            P[i, j] = 0.0
            P[j, i] = 0.0
    for b in range(3):
        for c in range(3):
            P[i0 + b, i0 + c] = cov[b, c]


@jit
def _innovation_nis(S: np.ndarray, nu: np.ndarray, m: int, L: np.ndarray, y: np.ndarray) -> float:
    """``nu^T S^-1 nu`` of the first ``m`` rows by a Cholesky solve (NaN if ``S`` is not
    positive definite); ``L`` (>= m, m) and ``y`` (>= m,) are work arrays (only the entries
    this call writes are read)."""
    for j in range(m):
        d = S[j, j]
        for c in range(j):
            d -= L[j, c] * L[j, c]
        if not d > 0.0:
            return np.nan
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, m):
            v = S[i, j]
            for c in range(j):
                v -= L[i, c] * L[j, c]
            L[i, j] = v / L[j, j]
    nis = 0.0
    for i in range(m):
        v = nu[i]
        for c in range(i):
            v -= L[i, c] * y[c]
        y[i] = v / L[i, i]
        nis += y[i] * y[i]
    return nis


@jit
def consistency_test(mon: np.ndarray, nis: float, dof: int, fc: FusionConsts) -> bool:
    """The GNSS consistency tests on one fix's innovation NIS (``dof`` rows, before the gate):
    alarm when ``nis > chi2_{1-P_fa}(dof)`` or when the NIS summed over the last
    ``fc.cons_window`` fixes exceeds the quantile of their summed degrees of freedom (the
    innovations of a consistent Kalman filter are white, so the sum is chi-square: Bar-Shalom,
    Li and Kirubarajan, 2001, sec. 5.4). The single test catches a step, the window a slow
    drag whose every innovation is small. Updates the monitor; returns the alarm. A NaN NIS
    counts as an alarm."""
    w = fc.cons_window
    head = int(mon[MON_WIN_HEAD])
    mon[MON_WIN_NIS + head] = nis
    mon[MON_WIN_DOF + head] = float(dof)
    mon[MON_WIN_HEAD] = float((head + 1) % w)
    count = min(int(mon[MON_WIN_COUNT]) + 1, w)
    mon[MON_WIN_COUNT] = float(count)
    total = 0.0
    total_dof = 0
    for i in range(count):
        total += mon[MON_WIN_NIS + i]
        total_dof += int(mon[MON_WIN_DOF + i])
    ratio = nis / fc.chi2_thr[dof]
    ratio_w = total / fc.chi2_thr[min(total_dof, MAX_CHI2_DOF)]
    if ratio_w > ratio or ratio_w != ratio_w:
        ratio = ratio_w
    mon[MON_CONS_NIS] = nis
    mon[MON_CONS_RATIO] = ratio
    alarm = not ratio <= 1.0
    mon[MON_CONS_ALARM] = 1.0 if alarm else 0.0
    if alarm:
        mon[MON_N_INCONSISTENT] += 1.0
    return alarm


@jit
def raim_test(mon: np.ndarray, ss: float, dof: int, fc: FusionConsts) -> bool:
    """RAIM on one epoch: the receiver's normalised residual sum of squares ``ss`` (chi-square
    with ``dof`` = satellites - 4 for unbiased ranges) against its ``1 - P_fa`` quantile.
    Below five satellites (``dof < 1``, ``ss`` NaN) there is no test and no alarm."""
    if dof < 1 or ss != ss:
        mon[MON_RAIM_RATIO] = np.nan
        mon[MON_RAIM_ALARM] = 0.0
        return False
    ratio = ss / fc.chi2_thr[min(dof, MAX_CHI2_DOF)]
    mon[MON_RAIM_RATIO] = ratio
    alarm = ratio > 1.0
    mon[MON_RAIM_ALARM] = 1.0 if alarm else 0.0
    return alarm


@jit
def _gnss_gate(use_pos: bool, use_vel: bool, mon: np.ndarray, fc: FusionConsts,
               ws: FusionWorkspace) -> tuple:  # fmt: skip
    """PX4's per-axis innovation test of each group of a GNSS fix (position rows first, then
    velocity; gates ``fc.gate_pos``, ``fc.gate_vel``): each group is kept or dropped whole
    (``ws.keep``) and its test ratio goes to the monitor. Returns ``(pos_ok, vel_ok)``."""
    pos_ok = False
    vel_ok = False
    off = 0
    if use_pos:
        ratio = gate_ratio(ws.innov, ws.S, 0, 3, fc.gate_pos)
        mon[MON_POS_TEST_RATIO] = ratio
        pos_ok = ratio <= 1.0  # False for NaN
        off = 3
    if use_vel:
        ratio = gate_ratio(ws.innov, ws.S, off, off + 3, fc.gate_vel)
        mon[MON_VEL_TEST_RATIO] = ratio
        vel_ok = ratio <= 1.0
    keep = ws.keep
    for b in range(off):
        keep[b] = pos_ok
    for b in range(off, off + 3):
        keep[b] = vel_ok
    return pos_ok, vel_ok


@jit
def _reset_to_fix(x: np.ndarray, P: np.ndarray, mon: np.ndarray, pos_world: np.ndarray,
                  pos_cov: np.ndarray, use_vel: bool, vel_world: np.ndarray,
                  vel_cov: np.ndarray) -> None:  # fmt: skip
    """Position (and velocity, if the fix has one) reset to the fix (PX4's reset when GNSS is
    taken back); the dead-reckoning clock restarts."""
    _reset_group(x, P, I_POS, pos_world, pos_cov)
    if use_vel:
        _reset_group(x, P, I_VEL, vel_world, vel_cov)
    mon[MON_N_RESETS] += 1.0
    mon[MON_T_SINCE_POS_S] = 0.0
    mon[MON_POS_VALID] = 1.0


@jit
def _invalid_bit(mon: np.ndarray) -> int:
    """``POSITION_INVALID`` while the dead-reckoning time-out is exceeded, else ``OK``."""
    return POSITION_INVALID if mon[MON_POS_VALID] == 0.0 else OK


@jit
def _fused_update(
    kind: int,
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    pos_world: np.ndarray,
    pos_cov: np.ndarray,
    use_pos: bool,
    vel_world: np.ndarray,
    vel_cov: np.ndarray,
    use_vel: bool,
    fc: FusionConsts,
    ws: FusionWorkspace,
) -> int:
    """One GNSS fix through the measurement-update path of every source (the section above;
    the fix's rows, ``h`` and ``H`` from :mod:`quadnav.navigation.sources.gnss`), with what is
    GNSS's own: an unusable group refused (``BAD_INPUT``); the consistency tests on the whole
    innovation before the gate (``fc.cons_action``: report, or reject the fix); position and
    velocity gated as separate groups; a rejected position after the reset time-out taken as
    a reset instead; the dead-reckoning clock restarted by an accepted position. Arguments
    and status bits as :func:`fused_ukf_update`."""
    status = OK
    if use_pos and not gnss_valid_fix(pos_world, pos_cov):
        use_pos = False
        status |= BAD_INPUT
    if use_vel and not gnss_valid_fix(vel_world, vel_cov):
        use_vel = False
        status |= BAD_INPUT
    m = gnss_rows(pos_world, pos_cov, use_pos, vel_world, vel_cov, use_vel, ws.z, ws.R, ws.par)
    if m == 0:
        return status | _invalid_bit(mon)
    st = predict_measurement(kind, x, P, SRC_GNSS, ws.par, 0, m, fc, ws)
    if st & REPAIRED:
        mon[MON_N_REPAIRS] += 1.0
    status |= st
    if fc.cons_action != CONS_OFF:
        nis_all = _innovation_nis(ws.S, ws.innov, m, ws.Ls, ws.y)
        alarm = consistency_test(mon, nis_all, m, fc)
        if fc.cons_action == CONS_REJECT and (alarm or mon[MON_RAIM_ALARM] != 0.0):
            # Detected: nothing of this fix is fused; the filter keeps dead-reckoning.
            return status | GNSS_INCONSISTENT | _invalid_bit(mon)
    pos_ok, vel_ok = _gnss_gate(use_pos, use_vel, mon, fc, ws)
    if use_pos and not pos_ok:
        if mon[MON_T_SINCE_POS_S] > fc.reset_timeout_s + CLOCK_TOLERANCE_S:
            # Dead reckoning has run too long for the gate to be trusted: take the fix.
            _reset_to_fix(x, P, mon, pos_world, pos_cov, use_vel, vel_world, vel_cov)
            return status | POS_RESET
        status |= POS_REJECTED
        mon[MON_N_POS_REJECTED] += 1.0
    if use_vel and not vel_ok:
        status |= VEL_REJECTED
        mon[MON_N_VEL_REJECTED] += 1.0
    st, nis, ma = fuse_rows(kind, x, P, m, fc, ws)
    if ma > 0 and st == OK:
        mon[MON_NIS] = nis
        mon[MON_NIS_DOF] = float(ma)
        if pos_ok:
            mon[MON_N_POS_ACCEPTED] += 1.0
            mon[MON_T_SINCE_POS_S] = 0.0
            mon[MON_POS_VALID] = 1.0
        if vel_ok:
            mon[MON_N_VEL_ACCEPTED] += 1.0
    return status | st | _invalid_bit(mon)


@jit
def fused_ukf_update(
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    pos_world: np.ndarray,
    pos_cov: np.ndarray,
    use_pos: bool,
    vel_world: np.ndarray,
    vel_cov: np.ndarray,
    use_vel: bool,
    fc: FusionConsts,
    ws: FusionWorkspace,
) -> int:
    """Gated GNSS correction through the unscented transform (re-drawn sigma points).

    Parameters
    ----------
    x, P, mon : ndarray
        State, covariance and monitor, updated in place.
    pos_world, pos_cov : ndarray (3,), (3, 3)
        GNSS position [m, world] and its covariance [m^2] (full: a fix's error ellipse is
        tilted by the satellite geometry); used if ``use_pos``.
    vel_world, vel_cov : ndarray (3,), (3, 3)
        GNSS velocity [m/s, world] and its covariance [m^2/s^2]; used if ``use_vel``.

    Returns
    -------
    int
        Status bits: ``REPAIRED``, ``UPDATE_SKIPPED``, ``POS_REJECTED``, ``VEL_REJECTED``,
        ``POS_RESET``, ``POSITION_INVALID`` (after this update), ``BAD_INPUT``.

    Notes
    -----
    The GNSS measurement is linear in the state, so this update equals the linear Kalman
    update exactly (``tests/test_fusion.py`` checks it); it goes through sigma points so that a
    non-linear measurement (an antenna lever arm, a heading) can be added the same way.
    """
    return _fused_update(
        FUSED_UKF, x, P, mon, pos_world, pos_cov, use_pos, vel_world, vel_cov, use_vel, fc, ws
    )


@jit
def fused_ekf_update(
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    pos_world: np.ndarray,
    pos_cov: np.ndarray,
    use_pos: bool,
    vel_world: np.ndarray,
    vel_cov: np.ndarray,
    use_vel: bool,
    fc: FusionConsts,
    ws: FusionWorkspace,
) -> int:
    """Gated GNSS correction of the EKF (Cholesky solves, Joseph form).

    Arguments and status bits as :func:`fused_ukf_update`.
    """
    return _fused_update(
        FUSED_EKF, x, P, mon, pos_world, pos_cov, use_pos, vel_world, vel_cov, use_vel, fc, ws
    )


@jit
def fused_update(
    kind: int,
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    pos_world: np.ndarray,
    pos_cov: np.ndarray,
    use_pos: bool,
    vel_world: np.ndarray,
    vel_cov: np.ndarray,
    use_vel: bool,
    fc: FusionConsts,
    ws: FusionWorkspace,
) -> int:
    """:func:`fused_ukf_update` or :func:`fused_ekf_update` by ``kind``."""
    return _fused_update(
        kind, x, P, mon, pos_world, pos_cov, use_pos, vel_world, vel_cov, use_vel, fc, ws
    )


@jit
def fused_nav_state(x: np.ndarray, omega_body: np.ndarray, nav: np.ndarray) -> None:
    """The 12-state navigation vector the controller uses, into ``nav`` (12,).

    ``[position, Euler angles, velocity, Euler rates]`` in the order of :mod:`quadnav.frames`.
    The Euler rates come from the bias-corrected body rate ``w = omega_body - b_g`` [rad/s]
    through the ZYX kinematics ``eta' = W(eta)^-1 w``::

        phi'   = w_x + tan(theta) (sin(phi) w_y + cos(phi) w_z)
        theta' = cos(phi) w_y - sin(phi) w_z
        psi'   = (sin(phi) w_y + cos(phi) w_z) / cos(theta)
    """
    for j in range(3):
        nav[j] = x[I_POS + j]
        nav[3 + j] = x[I_ATT + j]
        nav[6 + j] = x[I_VEL + j]
    wx = omega_body[0] - x[I_BG]
    wy = omega_body[1] - x[I_BG + 1]
    wz = omega_body[2] - x[I_BG + 2]
    cph, sph = math.cos(x[I_ATT]), math.sin(x[I_ATT])
    cth = math.cos(x[I_ATT + 1])
    yz = (sph * wy + cph * wz) / cth
    nav[9] = wx + math.sin(x[I_ATT + 1]) * yz
    nav[10] = cph * wy - sph * wz
    nav[11] = yz


@jit
def fused_nav_variance(P: np.ndarray, dt: float, fc: FusionConsts, out: np.ndarray) -> None:
    """Variances (12,) of the :func:`fused_nav_state` vector, for logging next to the 12-state UKF.

    Position, attitude and velocity variances are diagonal entries of ``P``; the rate's is the
    gyro-bias variance plus the noise of a mean over ``dt``, ``N_g^2 / dt``, in body axes: the
    Euler rates' would go through ``W(eta)^-1``, which is the identity at level attitude and is
    left out here (the function has no access to the state).
    """
    for j in range(3):
        out[j] = P[I_POS + j, I_POS + j]
        out[3 + j] = P[I_ATT + j, I_ATT + j]
        out[6 + j] = P[I_VEL + j, I_VEL + j]
        out[9 + j] = P[I_BG + j, I_BG + j] + fc.gyro_psd / dt


# --------------------------------------------------------------------------------------------
# The estimators' interface (quadnav.navigation.registry)
# --------------------------------------------------------------------------------------------


class InterfaceConsts(NamedTuple):
    """A fused filter behind the estimators' interface (:func:`interface_step`): its kind
    (FUSED_UKF, FUSED_EKF), constants, workspace, monitor (:data:`MON_SIZE`,) and the status
    bits of its last call (1,), which a caller may read after each one."""

    kind: int
    fc: FusionConsts
    ws: FusionWorkspace
    mon: np.ndarray
    status: np.ndarray
    vec: np.ndarray  # (4, 3) scratch: specific force, rate, fix position, fix velocity
    mat: np.ndarray  # (2, 3, 3) scratch: the fix's position and velocity covariances


def interface_start(
    fc: FusionConsts, kind: str, x0: np.ndarray, P0: np.ndarray
) -> tuple[InterfaceConsts, np.ndarray, np.ndarray]:
    """``(consts, x, P)`` of a fused filter of ``kind`` (``"fused-ukf"``, ``"fused-ekf"``) with
    the constants ``fc`` (:meth:`FusionParams.consts`), started at ``x0`` (15,) with covariance
    ``P0`` (15, 15) (:meth:`FusionParams.initial_estimate`,
    :meth:`FusionParams.initial_covariance`), for :func:`interface_step`."""
    _, code = _resolve_kind(kind)
    c = InterfaceConsts(
        kind=code,
        fc=fc,
        ws=make_fusion_workspace(),
        mon=make_monitor(),
        status=np.zeros(1, dtype=np.int64),
        vec=np.zeros((4, 3)),
        mat=np.zeros((2, 3, 3)),
    )
    return c, np.array(x0, dtype=float), np.array(P0, dtype=float)


@jit
def interface_step(t, dt, imu, gnss, c, x, P, nav, cov) -> None:
    """One period of a fused filter through the estimators' interface
    (:mod:`quadnav.navigation.registry`): a prediction over ``dt`` on the period's mean IMU
    sample when it brings one, then the fix it brings (its velocity when it has one, a fix
    without velocity, NaN there, fused on position alone), and the estimate and covariance
    in the common layout (:func:`fused_nav_state`; the rates' variance as
    :func:`fused_nav_variance`'s, the full 3 x 3 blocks of position, attitude and velocity).

    The same filter as the loop's fused stage and :func:`replay`, without what those do around
    it (the measurement sources, the consistency tests' events, the failsafe's validity flag):
    ``compare`` times the fused filters through it and the tests replay logs with it."""
    st = OK
    # The inputs copied into the record's scratch arrays: contiguous, and nothing allocated.
    f, w, pos, vel = c.vec[0], c.vec[1], c.vec[2], c.vec[3]
    pcov, vcov = c.mat[0], c.mat[1]
    samples = imu[I_SAMPLES] > 0 and dt > 0.0
    for a in range(3):
        f[a] = imu[I_FORCE + a]
        w[a] = imu[I_RATE + a] if samples else 0.0
    if samples:
        st |= fused_predict(c.kind, x, P, c.mon, f, w, dt, c.fc, c.ws)
    if gnss[G_NEW] > 0.5:
        use_vel = not np.isnan(gnss[G_VEL])
        for a in range(3):
            pos[a] = gnss[G_POS + a]
            vel[a] = gnss[G_VEL + a] if use_vel else 0.0
            for b in range(3):
                pcov[a, b] = gnss[G_POS_COV + 3 * a + b]
                vcov[a, b] = gnss[G_VEL_COV + 3 * a + b] if use_vel else (1.0 if a == b else 0.0)
        st |= fused_update(c.kind, x, P, c.mon, pos, pcov, True, vel, vcov, use_vel, c.fc, c.ws)
    c.status[0] = st
    fused_nav_state(x, w, nav)
    cov[:, :] = 0.0
    for a in range(3):
        for b in range(3):
            cov[a, b] = P[I_POS + a, I_POS + b]
            cov[3 + a, 3 + b] = P[I_ATT + a, I_ATT + b]
            cov[6 + a, 6 + b] = P[I_VEL + a, I_VEL + b]
            cov[a, 3 + b] = cov[3 + b, a] = P[I_POS + a, I_ATT + b]
            cov[a, 6 + b] = cov[6 + b, a] = P[I_POS + a, I_VEL + b]
            cov[3 + a, 6 + b] = cov[6 + b, 3 + a] = P[I_ATT + a, I_VEL + b]
        cov[9 + a, 9 + a] = P[I_BG + a, I_BG + a] + (c.fc.gyro_psd / dt if dt > 0.0 else 0.0)


# --------------------------------------------------------------------------------------------
# Replay of recorded inputs (tests, benchmarks, offline analysis) and the Python object
# --------------------------------------------------------------------------------------------

GNSS_POS = 1  #: bit of ``gnss_flags``: a position fix ends this period
GNSS_VEL = 2  #: bit of ``gnss_flags``: a velocity fix ends this period


@jit
def replay_kernel(
    kind: int,
    x: np.ndarray,
    P: np.ndarray,
    mon: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    dt: float,
    gnss_flags: np.ndarray,
    gnss_pos: np.ndarray,
    pos_cov: np.ndarray,
    gnss_vel: np.ndarray,
    vel_cov: np.ndarray,
    fc: FusionConsts,
    ws: FusionWorkspace,
    out_x: np.ndarray,
    out_P: np.ndarray,
    out_status: np.ndarray,
    out_valid: np.ndarray,
) -> None:
    """Run ``N`` filter periods: predict with row ``k`` of the IMU arrays, then update with
    row ``k`` of the GNSS arrays (a fix valid at the end of period ``k``). Logs the posterior
    of every period into ``out_x`` (N, 15), ``out_P`` (N, 15, 15), ``out_status`` (N,) (the
    bits of both steps, or-ed, except ``POSITION_INVALID``, which is the posterior's) and
    ``out_valid`` (N,)."""
    for k in range(f_body.shape[0]):
        st = fused_predict(kind, x, P, mon, f_body[k], omega_body[k], dt, fc, ws)
        flags = gnss_flags[k]
        if flags != 0:
            # POSITION_INVALID describes the posterior: the update's word decides it.
            st = (st & ~POSITION_INVALID) | fused_update(
                kind,
                x,
                P,
                mon,
                gnss_pos[k],
                pos_cov[k],
                (flags & GNSS_POS) != 0,
                gnss_vel[k],
                vel_cov[k],
                (flags & GNSS_VEL) != 0,
                fc,
                ws,
            )
        out_x[k] = x
        out_P[k] = P
        out_status[k] = st
        out_valid[k] = mon[MON_POS_VALID] != 0.0


class FusionReplay(NamedTuple):
    """Posterior after every filter period of a :func:`replay`."""

    time_s: np.ndarray  # (N,) end of each period
    x: np.ndarray  # (N, 15)
    P: np.ndarray  # (N, 15, 15)
    status: np.ndarray  # (N,) int64 status bits
    position_valid: np.ndarray  # (N,) bool
    monitor: np.ndarray  # (MON_SIZE,) at the end
    params: FusionParams
    kind: str  # "fused-ukf" or "fused-ekf"


def as_covariance(var, n_fixes: int | None = None) -> np.ndarray:
    """Variances per axis as diagonal covariances, or full covariances as they are.

    For one fix (``n_fixes=None``): (3,) or (3, 3). For a sequence: (N, 3) or (N, 3, 3).
    """
    a = np.asarray(var, dtype=float)
    lead = () if n_fixes is None else (n_fixes,)
    if a.shape == lead + (3, 3):
        return np.ascontiguousarray(a)
    if a.shape != lead + (3,):
        raise ValueError(
            f"expected variances {lead + (3,)} or covariances {lead + (3, 3)}, got {a.shape}"
        )
    out = np.zeros(lead + (3, 3))
    for i in range(3):
        out[..., i, i] = a[..., i]
    return out


def draw_replay_start(
    params: FusionParams, sensor: FusedSensorNoise, rng: np.random.Generator,
    pos_world: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """A :func:`replay` start as a consistent filter assumes it (for NEES studies): the IMU's
    true biases drawn from the prior's bias standard deviations, and the filter's state at
    rest at ``pos_world`` [m, world] (level, yaw 0, zero biases) plus an error drawn from its
    prior (:meth:`FusionParams.initial_estimate`).

    Returns ``(x0, P0, accel_bias_mps2, gyro_bias_radps)``; draws 3 + 3 + 9 normal numbers
    from ``rng``, in that order.
    """
    P0 = params.initial_covariance(sensor)
    sd0 = np.sqrt(np.diag(P0))
    accel_bias = rng.standard_normal(3) * sd0[I_BA : I_BA + 3]
    gyro_bias = rng.standard_normal(3) * sd0[I_BG : I_BG + 3]
    at_rest = initial_fused_state(np.asarray(pos_world, dtype=float), np.zeros(3), np.zeros(3))
    return params.initial_estimate(at_rest, sensor, rng), P0, accel_bias, gyro_bias


def replay(
    params: FusionParams,
    kind: str | int,
    x0: np.ndarray,
    P0: np.ndarray,
    f_body: np.ndarray,
    omega_body: np.ndarray,
    gnss_flags: np.ndarray,
    gnss_pos: np.ndarray,
    pos_var: np.ndarray,
    gnss_vel: np.ndarray | None = None,
    vel_var: np.ndarray | None = None,
    sensor: FusedSensorNoise = DEFAULT_FUSED_NOISE,
) -> FusionReplay:
    """Run the filter of the given ``kind`` over recorded IMU means and GNSS fixes.

    Parameters
    ----------
    params : FusionParams
        Tuning; the period is ``1 / params.rate_hz``.
    kind : str or int
        ``"fused-ukf"`` or ``"fused-ekf"`` (:data:`FILTER_KINDS`), or its code ``FUSED_UKF``
        or ``FUSED_EKF``; anything else raises :class:`~quadnav.validation.ScenarioError`.
    x0, P0 : ndarray
        Initial state (15,) and covariance (15, 15) (not modified).
    f_body, omega_body : ndarray (N, 3)
        Mean specific force [m/s^2, body] and gyro rate [rad/s] of each period.
    gnss_flags : ndarray (N,) of int
        ``GNSS_POS | GNSS_VEL`` bits: which fixes arrive at the end of each period.
    gnss_pos, pos_var, gnss_vel, vel_var : ndarray (N, 3)
        Fixes [m, world; m/s, world] and their variances per axis, or their full covariances
        (N, 3, 3); rows without a flag are ignored. Velocity arrays may be omitted if no flag
        has ``GNSS_VEL``.
    sensor : FusedSensorNoise
        The IMU's figures for the ``None`` fields of ``params``.
    """
    kind_name, code = _resolve_kind(kind)
    f_body = np.ascontiguousarray(f_body, dtype=float)
    omega_body = np.ascontiguousarray(omega_body, dtype=float)
    n = f_body.shape[0]
    if omega_body.shape != (n, 3) or f_body.shape != (n, 3):
        raise ValueError("f_body and omega_body must both have shape (N, 3)")
    flags = np.ascontiguousarray(gnss_flags, dtype=np.int64)
    if gnss_vel is None or vel_var is None:
        if np.any(flags & GNSS_VEL):
            raise ValueError("GNSS_VEL flags need gnss_vel and vel_var")
        gnss_vel = np.zeros((n, 3))
        vel_var = np.ones((n, 3))
    x = np.array(x0, dtype=float)
    P = np.array(P0, dtype=float)
    mon = make_monitor()
    out_x = np.empty((n, N_FUSED))
    out_P = np.empty((n, N_FUSED, N_FUSED))
    out_status = np.empty(n, dtype=np.int64)
    out_valid = np.empty(n, dtype=np.bool_)
    dt = params.dt_s
    replay_kernel(
        code,
        x,
        P,
        mon,
        f_body,
        omega_body,
        dt,
        flags,
        np.ascontiguousarray(gnss_pos, dtype=float),
        as_covariance(pos_var, n),
        np.ascontiguousarray(gnss_vel, dtype=float),
        as_covariance(vel_var, n),
        params.consts(sensor),
        make_fusion_workspace(),
        out_x,
        out_P,
        out_status,
        out_valid,
    )
    return FusionReplay(
        time_s=dt * np.arange(1, n + 1),
        x=out_x,
        P=out_P,
        status=out_status,
        position_valid=out_valid,
        monitor=mon,
        params=params,
        kind=kind_name,
    )


class FusedNavigator:
    """A fused filter of either kind with its state, for use from Python.

    A thin holder over the compiled functions: it owns ``x``, ``P``, the monitor and a
    workspace, and passes them explicitly on every call. The simulation loop should call the
    compiled functions directly (see ``docs/fusion.md``).

    ``kind`` is ``"fused-ukf"`` or ``"fused-ekf"`` (or its int code), as for :func:`replay`;
    the object keeps the name as ``kind`` and the code as ``kind_code``.
    """

    def __init__(
        self,
        params: FusionParams,
        kind: str | int,
        pos_world: np.ndarray,
        vel_world: np.ndarray,
        euler_rad: np.ndarray,
        P0: np.ndarray | None = None,
        sensor: FusedSensorNoise = DEFAULT_FUSED_NOISE,
    ):
        self.kind, self.kind_code = _resolve_kind(kind)
        self.params = params
        self.consts = params.consts(sensor)
        self.ws = make_fusion_workspace()
        self.x = initial_fused_state(pos_world, vel_world, euler_rad)
        if P0 is None:
            self.P = params.initial_covariance(sensor)
        else:
            self.P = np.array(P0, dtype=float)
        self.mon = make_monitor()

    def predict(self, f_body: np.ndarray, omega_body: np.ndarray, dt: float | None = None) -> int:
        """Predict over ``dt`` (default the filter period) with the period's mean IMU readings."""
        step = self.params.dt_s if dt is None else float(dt)
        return int(
            fused_predict(
                self.kind_code,
                self.x,
                self.P,
                self.mon,
                np.asarray(f_body, dtype=float),
                np.asarray(omega_body, dtype=float),
                step,
                self.consts,
                self.ws,
            )
        )

    def update_gnss(
        self,
        pos_world: np.ndarray | None,
        pos_var: np.ndarray | None,
        vel_world: np.ndarray | None = None,
        vel_var: np.ndarray | None = None,
    ) -> int:
        """Correct with a GNSS fix; ``None`` leaves a group out. Returns the status bits.

        ``pos_var`` / ``vel_var``: variances per axis (3,) or a full covariance (3, 3)."""
        zero, one = np.zeros(3), np.ones(3)
        use_pos = pos_world is not None
        use_vel = vel_world is not None
        if (use_pos and pos_var is None) or (use_vel and vel_var is None):
            raise ValueError("a GNSS fix needs its variances")
        return int(
            fused_update(
                self.kind_code,
                self.x,
                self.P,
                self.mon,
                np.asarray(pos_world if use_pos else zero, dtype=float),
                as_covariance(pos_var if use_pos else one),
                use_pos,
                np.asarray(vel_world if use_vel else zero, dtype=float),
                as_covariance(vel_var if use_vel else one),
                use_vel,
                self.consts,
                self.ws,
            )
        )

    def nav_state(self, omega_body: np.ndarray) -> np.ndarray:
        """The controller's 12-state vector (:func:`fused_nav_state`)."""
        nav = np.empty(N_STATE)
        fused_nav_state(self.x, np.asarray(omega_body, dtype=float), nav)
        return nav

    @property
    def position_valid(self) -> bool:
        return bool(self.mon[MON_POS_VALID] != 0.0)

    @property
    def time_since_position_s(self) -> float:
        return float(self.mon[MON_T_SINCE_POS_S])

    def health(self) -> dict:
        """The monitor as a dictionary (:data:`MONITOR_NAMES`)."""
        return {name: float(v) for name, v in zip(MONITOR_NAMES, self.mon, strict=True)}


def decode_status(status: int) -> tuple[str, ...]:
    """Names of the bits set in a status word (:data:`STATUS_BITS`)."""
    return tuple(name for name, bit in STATUS_BITS.items() if status & bit)
