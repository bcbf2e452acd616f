"""The stages of one loop tick, each a compiled function on its own small state bundle.

The loop (:mod:`quadnav.sim.loop`) calls them in the order written once in ``docs/model.md``:
sense -> select mode -> estimate -> control -> actuate -> log -> integrate. Each bundle is a
NamedTuple of arrays that its stage updates in place (a scalar lives in a one-element array,
``nav.mode``, because a tuple's fields cannot be reassigned):

* :class:`VehicleState` -- the truth: state, motor speeds, what the mixer sends and the motors
  deliver, ground contact;
* :class:`SensorState` -- the latest sample of every sensor and the IMU sums over the current
  estimator period;
* :class:`NavState` -- what the flight computer believes: the filters' states and covariances,
  the navigation mode, dead reckoning, the NEES and NIS of the latest step;
* :class:`CtrlState` -- the controller's integrals, reference and outputs;
* :class:`Clock` -- the next tick of every multi-rate part;
* :class:`EventLog` -- the event buffer and the run's end code.

Multi-rate parts run on integer tick divisors, tracked by "next tick" counters (an integer
modulo per part and tick cost more than the attitude loop).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import literally
from numba.core import types
from numba.extending import overload

from .._jit import jit, jit_inline, jit_stage, jit_stage_once
from ..control.reference import reference_at, reference_velocity
from ..control.registry import controller_step
from ..frames import N_STATE, rotation_body_to_world, wrap_angle
from ..navigation.ahrs import ahrs_align, ahrs_step, gnss_tilt_error, quat_euler
from ..navigation.consistency import TRUTH_INDEX, nees_groups
from ..navigation.fused import (
    CONS_OFF,
    FUSED_EKF,
    FUSED_UKF,
    I_ATT,
    I_POS,
    I_VEL,
    MON_CONS_ALARM,
    MON_CONS_RATIO,
    MON_NIS,
    MON_NIS_DOF,
    MON_POS_TEST_RATIO,
    MON_POS_VALID,
    MON_RAIM_ALARM,
    MON_RAIM_RATIO,
    MON_SIZE,
    MON_T_SINCE_POS_S,
    N_FUSED,
    POS_REJECTED,
    POS_RESET,
    FusionConsts,
    FusionWorkspace,
    fused_nav_state,
    fused_predict,
    fused_update,
    raim_test,
)
from ..navigation.modes import MODE_ACCEL, MODE_FAILSAFE, MODE_GPS, dead_reckon, select_mode
from ..navigation.paper_ukf import (
    N_AUG,
    REPAIRED,
    UPDATE_SKIPPED,
    UKFConsts,
    UKFWorkspace,
    augment_with_accel_bias,
    marginal_vehicle_state,
    nav_ukf_predict,
    nav_ukf_predict_inertial,
    nav_ukf_update,
)
from ..navigation.registry import (
    G_NEW,
    G_POS,
    G_POS_COV,
    G_SATS,
    G_VEL,
    G_VEL_COV,
    GNSS_WIDTH,
    I_FORCE,
    I_RATE,
    I_SAMPLES,
    estimator_step,
)
from ..navigation.rotations import _app_t, _mul, _mul_tn, _rot_euler, _rot_exp, _rot_log
from ..navigation.sources import (
    SEV_NONE,
    SEV_REJECTED,
    SMON_EVENT,
    SMON_RUN_LENGTH,
    SMON_TEST_RATIO,
    SourceBank,
    reset_bank,
)
from ..navigation.update import paper_update_sources, update_sources
from ..sensors.basic import (
    AccelConsts,
    BasicNoise,
    accel_draw,
    accelerometer_world_accel,
    gps_epoch_draw,
    gyro_draw,
)
from ..sensors.gnss import (
    CN0Consts,
    GNSSConsts,
    GNSSNoiseConsts,
    cn0_nominal_dbhz,
    gnss_epoch,
    gnss_epoch_cn0,
    gnss_noise_epoch,
    jammer_power_dbw,
    jamming_loss_db,
    range_var_scale,
)
from ..sensors.imu import IMUNoise, imu_error_sample
from ..vehicle.dynamics import AeroConsts, VehicleConsts, rk4_step, specific_force_body
from ..vehicle.mixer import MotorConsts, forces_to_inputs, mix, rotor_sum
from ..vehicle.motors import motor_lag_step
from ..vehicle.wind import WIND_FILTER_SLOTS, WindConsts
from .failsafe import STATE_FIELDS as FAILSAFE_FIELDS
from .failsafe import FailsafeConsts, failsafe_step
from .faults import LATENCY_SLOTS, FaultConsts
from .results import EVENT_CODES, EVENT_KINDS, SOURCE_EVENT_BASE
from .threats import NO_THREAT, CustomThreat, threat_step

#: Where the fused state's position, velocity and attitude groups start (NEES_GROUPS order).
FUSED_NEES_INDEX = (I_POS, I_VEL, I_ATT)

# np.int64, not int: Numba types a global Python int as a literal, and a callee taking it
# (record, end_run, due) would then compile once per distinct code.
EV_MODE_SWITCH = np.int64(EVENT_CODES["mode_switch"])
EV_COV_REPAIRED = np.int64(EVENT_CODES["covariance_repaired"])
EV_UPDATE_SKIPPED = np.int64(EVENT_CODES["update_skipped"])
EV_CRASH = np.int64(EVENT_CODES["crash"])
EV_DIVERGED = np.int64(EVENT_CODES["diverged"])
EV_LOSS_OF_CONTROL = np.int64(EVENT_CODES["loss_of_control"])
EV_NONFINITE = np.int64(EVENT_CODES["nonfinite_state"])
EV_ESTIMATOR_DIVERGED = np.int64(EVENT_CODES["estimator_diverged"])
EV_GNSS_REJECTED = np.int64(EVENT_CODES["gnss_rejected"])
EV_POSITION_RESET = np.int64(EVENT_CODES["position_reset"])
EV_POSITION_INVALID = np.int64(EVENT_CODES["position_invalid"])
EV_POSITION_VALID = np.int64(EVENT_CODES["position_valid"])
EV_COLLISION = np.int64(EVENT_CODES["collision"])
EV_INTERRUPTED = np.int64(EVENT_CODES["interrupted"])
EV_GNSS_INCONSISTENT = np.int64(EVENT_CODES["gnss_inconsistent"])
EV_GNSS_CONSISTENT = np.int64(EVENT_CODES["gnss_consistent"])
EV_RAIM_ALARM = np.int64(EVENT_CODES["raim_alarm"])
NO_EVENT = np.int64(0)
#: A source's events: ``SOURCE_EVENT_BASE + 2 code`` rejected, ``+ 1`` acceptance resumed.
EV_SOURCE_BASE = np.int64(SOURCE_EVENT_BASE)

STRATEGY_PAPER = 0
STRATEGY_FUSED_UKF = 1
STRATEGY_FUSED_EKF = 2
STRATEGY_OWN = 3  # an estimator registered from outside the package (navigation.registry)

#: What feeds accelerometer mode (``RunConsts.accel_source``), in the order of
#: :data:`quadnav.sim.tuning.ACCEL_SOURCES`: the IMU part, the ``[accelerometer]`` strapdown
#: model, or the paper's eq.-15 oracle. One decision, taken where the filter's noise is.
ACCEL_FROM_IMU, ACCEL_FROM_STRAPDOWN, ACCEL_FROM_ORACLE = (np.int64(i) for i in range(3))

#: GNSS intervals the AHRS compares the IMU over (:func:`ahrs_gnss`), and its ring of fixes.
AHRS_WINDOW_EPOCHS = 10
AHRS_RING = AHRS_WINDOW_EPOCHS + 1

# Indices of the multi-rate parts' counters (``CTRL_STATE.next``).
C_IMU, C_GPS, C_GYRO, C_ACC, C_FUS, C_EST, C_CTRL, C_LOG = (np.int64(i) for i in range(8))


class RunConsts(NamedTuple):
    """Run-level constants: tick divisors, switches and limits (see :func:`prepare`)."""

    n_ticks: int
    dt: float
    ctrl_div: int
    gps_div: int
    gyro_div: int
    acc_div: int
    est_div: int
    log_div: int
    imu_div: int
    fus_div: int
    min_satellites: int
    hysteresis: int
    has_fallback: bool
    ukf_enabled: bool
    denied_hold: bool
    yaw_ref: float
    crash_speed: float
    max_distance: float
    max_tilt: float
    strategy: int
    imu_enabled: bool
    gnss_geometry: bool
    gps_cov_from_epoch: bool  # the paper UKF takes each epoch's DOP covariance (geometry model)
    motor_alpha: float
    failsafe_descend: bool
    failsafe_descent_mps: float
    gps_h_var: float
    gps_v_var: float
    gps_vel_var: float
    # (1 + phi) / (1 - phi) - 1 on the multipath share of each fix's covariance for the fused
    # filters (quadnav.navigation.fused.correlated_inflation); 0 fuses it as white
    gnss_corr_extra: float
    gnss_accuracy_scale: float  # the receiver's eph / epv over its covariance's (1: exact)
    gnss_from_accuracy: bool  # fused filters take diag(eph^2/2, eph^2/2, epv^2) as the fix's
    accel_source: int  # ACCEL_FROM_IMU, ACCEL_FROM_STRAPDOWN or ACCEL_FROM_ORACLE
    paper_sources: bool  # the paper UKF fuses the measurement sources (estimator.fuse_sources)
    # the paper UKF's attitude from the AHRS on the IMU (quadnav.navigation.ahrs), not the
    # oracle "gyro"; its gains [1/s, 1/s^2], how long it holds a correction [s] and the
    # longest interval between two fixes it compares the IMU over [s]
    attitude_ahrs: bool
    ahrs_kp: float
    ahrs_ki: float
    ahrs_hold: float
    ahrs_gap: float
    ahrs_g: float  # gravity [m/s^2]
    lean_log: bool  # log only the columns the metrics read (buffers from make_buffers(lean=True))
    failsafe: FailsafeConsts  # the [failsafe] table (quadnav.sim.failsafe)


class RunInputs(NamedTuple):
    """A run's inputs (see :func:`prepare`): arrays computed up front, and what the loop
    draws its sensors' noise and the wind from."""

    knot_t: np.ndarray  # (K,) reference knot times [s]
    knot_p: np.ndarray  # (K, 3) reference knot positions [m]
    gps_denied: np.ndarray  # (E,) bool: epoch inside a scheduled denial
    # The sensors' noise, drawn in the loop where it is used (counter-based: quadnav.noise):
    basic_noise: BasicNoise  # the paper's GPS receiver, attitude sensor, accelerometer
    imu_noise: IMUNoise  # the IMU part
    gnss_noise: GNSSNoiseConsts  # the geometry receiver's per-satellite errors
    gnss_rows: np.ndarray  # (4, S) its latest epoch's errors (range, rate, multipath, C/N0)
    wind: WindConsts  # the wind the loop draws each tick (quadnav.vehicle.wind.blow)
    sky_az: np.ndarray  # (E, S) satellite azimuths [rad] (geometry model)
    sky_el: np.ndarray  # (E, S) elevations [rad]
    obstacles: np.ndarray  # (M, 7) obstacle boxes
    x0: np.ndarray  # (12,) initial true state
    P0: np.ndarray  # (12, 12) initial UKF covariance
    xf0: np.ndarray  # (n,) initial fused state: 15 core states, then the sources' aid states
    Pf0: np.ndarray  # (n, n) initial fused covariance
    faults: FaultConsts  # the fault schedule (quadnav.sim.faults)
    gnss_drop: np.ndarray  # (E,) bool: epoch whose fix faults.gnss_intermittent removes
    sources: SourceBank  # the measurement sources (quadnav.navigation.sources) and their noise


class LogBuffers(NamedTuple):
    time: np.ndarray
    state: np.ndarray
    nav: np.ndarray
    cov_diag: np.ndarray
    ref: np.ndarray
    att_des: np.ndarray
    mode: np.ndarray
    sats: np.ndarray
    hdop: np.ndarray
    eph: np.ndarray  # (N,) the receiver's reported horizontal accuracy [m]
    epv: np.ndarray  # (N,) and vertical [m]
    omega: np.ndarray
    u: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    nees: np.ndarray
    aid_x: np.ndarray  # (N, MAX_AID) fused aid states (NaN where none)
    aid_var: np.ndarray  # (N, MAX_AID) their variances
    cn0: np.ndarray  # (N,) mean C/N0 of the tracked satellites [dB-Hz] (NaN without a model)
    fix_type: np.ndarray  # (N,) 0 no fix, 2 two-dimensional, 3 three-dimensional
    ev_kind: np.ndarray
    ev_time: np.ndarray
    ev_value: np.ndarray
    ev_counts: np.ndarray  # (EVENT_KINDS,) int64: events of each kind, stored or not


#: Aid states logged per row (the sources' offsets and biases after the 15 core states).
MAX_AID = 4

#: Events kept per run: the first ones (a bounded sample). The rest are counted
#: (``SimulationResult.events_dropped``), each kind's count stays exact
#: (``SimulationResult.event_counts``, ``LogBuffers.ev_counts``), and the last slot is kept for
#: the event that ends the run, so the end is never lost.
EVENT_CAPACITY = 16384


def make_buffers(n_log: int, n_events: int = EVENT_CAPACITY, lean: bool = False) -> LogBuffers:
    """Log arrays for ``n_log`` rows; the kernel writes every field of every row it logs.

    ``lean``: only the columns :func:`quadnav.analysis.metrics.compute_metrics` and the
    campaign's escape times read (time, true and estimated state, reference, mode, satellites,
    NIS, NEES: 35 of the 64 values of a row); the others have no rows. For a run flown with
    ``RunConsts.lean_log`` (:func:`quadnav.sim.loop.prepare` ``lean=True``), whose ``log_row``
    skips them: the same array types, so the same compiled loop.
    """
    n_all = 0 if lean else n_log
    return LogBuffers(
        time=np.zeros(n_log),
        state=np.zeros((n_log, N_STATE)),
        nav=np.zeros((n_log, N_STATE)),
        cov_diag=np.full((n_all, N_STATE), np.nan),
        ref=np.zeros((n_log, 4)),
        att_des=np.zeros((n_all, 3)),
        mode=np.zeros(n_log, dtype=np.int8),
        sats=np.zeros(n_log, dtype=np.int16),
        hdop=np.full(n_all, np.nan),
        eph=np.full(n_all, np.nan),
        epv=np.full(n_all, np.nan),
        omega=np.zeros((n_all, 4)),
        u=np.zeros((n_all, 4)),
        nis=np.full(n_log, np.nan),
        nis_dof=np.zeros(n_log, dtype=np.int8),
        nees=np.full((n_log, 3), np.nan),
        aid_x=np.full((n_all, MAX_AID), np.nan),
        aid_var=np.full((n_all, MAX_AID), np.nan),
        cn0=np.full(n_all, np.nan),
        fix_type=np.zeros(n_all, dtype=np.int8),
        ev_kind=np.zeros(n_events, dtype=np.int16),
        ev_time=np.zeros(n_events),
        ev_value=np.zeros(n_events),
        ev_counts=np.zeros(EVENT_KINDS, dtype=np.int64),
    )


# --------------------------------------------------------------------------------------------
# State bundles: NumPy records. A record is one block of memory: a stage reads and writes its
# fields in place (``veh.x[2]``, ``nav.mode = MODE_ACCEL``) and passing it costs one pointer,
# where a tuple of arrays would reference-count every array on every call (measured: 500 ns
# per call for twenty arrays, against about 1 ns for a record).

_F = np.float64
_I = np.int64
_B = np.bool_

#: The truth.
VEHICLE_STATE = np.dtype(
    [
        ("x", _F, N_STATE),  # true state (quadnav.frames)
        ("nxt", _F, N_STATE),  # RK4 output
        ("scratch", _F, (5, N_STATE)),  # RK4 work
        ("omega_cmd", _F, 4),  # motor speeds the mixer commands [rad/s]
        ("omega", _F, 4),  # motor speeds delivered [rad/s]
        ("u_mix", _F, 4),  # U the mixer sends (known to the flight computer)
        ("u_del", _F, 4),  # U the motors deliver (differs with a motor lag)
        ("rotor", _F),  # net rotor speed of the gyroscopic term [rad/s]
        ("omega_eff", _F, 4),  # speeds of sound rotors of the same thrust (motor fault) [rad/s]
        ("airborne", _B),  # has been above 0.5 m
        ("on_ground", _B),
        ("touched", _B),  # ground contact since the failsafe last looked (sim.failsafe)
        ("touchdown_mps", _F),  # downward speed at the first of those contacts [m/s]
        # what ground contacts changed since the last IMU sample, which that sample must sense
        # (contact_impulse, sense_contact): velocity [m/s] and rotation [rad], body frame
        ("contact_dv", _F, 3),
        ("contact_rot", _F, 3),
        ("contact_pending", _B),  # either is nonzero
        # the wind's shaping filters, carried from tick to tick (quadnav.vehicle.wind.blow)
        ("wind_filter", _F, WIND_FILTER_SLOTS),
    ],
    align=True,
)
#: The latest sample of every sensor, and the IMU sums over the current estimator period.
SENSOR_STATE = np.dtype(
    [
        ("f_imu", _F, 3),  # latest IMU specific force [m/s^2, body]
        ("w_imu", _F, 3),  # latest IMU rate [rad/s]
        ("f_sum", _F, 3),  # accelerometer-mode input summed over the estimator period
        ("w_sum", _F, 3),  # IMU rates summed over the fusion period
        ("n_sum", _I),  # samples in those sums
        ("dr_f", _F, 3),  # IMU specific force summed over the dead-reckoning step
        ("n_dr", _I),
        ("gps_pos", _F, 3),  # latest fix [m]
        ("gps_vel", _F, 3),  # [m/s]
        ("gps_cov", _F, (3, 3)),  # its position covariance [m^2]
        ("gps_vel_cov", _F, (3, 3)),  # [m^2/s^2]
        ("gps_fix", _B),
        ("gps_fresh", _B),  # a fix arrived since the estimator last used one
        ("sats", _I),  # satellites of the latest epoch
        ("hdop", _F),  # NaN without geometry or fix
        ("err6", _F, 6),  # fix error work array
        ("cofactor", _F, (4, 4)),  # (G^T G)^-1 of the latest epoch
        # the receiver's position, velocity covariance and multipath share of the latest
        # epoch (quadnav.sensors.gnss.gnss_epoch's out_cov) [m^2, m^2/s^2, m^2]
        ("gnss_cov", _F, (3, 3, 3)),
        ("gyro_att", _F, 3),  # latest attitude sample [rad]
        ("gyro_rate", _F, 3),  # [rad/s]
        ("gyro_fresh", _B),
        # the AHRS (quadnav.navigation.ahrs): attitude (w, x, y, z, body to world), gyro bias
        # estimate [rad/s], the rotated specific force integrated since the last fix and the
        # latest sample's share of it [m/s, world], the tilt correction [rad, world] and its
        # time [s]; a ring of the last fixes (velocity [m/s], time [s], and the integral over
        # the interval that ended with each), its next slot and how many it holds
        ("ahrs_q", _F, 4),
        ("ahrs_bias", _F, 3),
        ("ahrs_ready", _B),
        ("ahrs_dv", _F, 3),
        ("ahrs_inc", _F, 3),
        ("ahrs_e", _F, 3),
        ("ahrs_e_t", _F),
        ("ahrs_ring_v", _F, (AHRS_RING, 3)),
        ("ahrs_ring_t", _F, AHRS_RING),
        ("ahrs_ring_dv", _F, (AHRS_RING, 3)),
        ("ahrs_slot", _I),
        ("ahrs_count", _I),
        # GNSS threats (quadnav.sim.faults, docs/threats.md)
        ("fix_type", _I),  # 0 no fix, 2 two-dimensional, 3 three-dimensional
        ("cn0", _F),  # mean C/N0 of the tracked satellites [dB-Hz], NaN without a model
        ("eph", _F),  # the receiver's reported horizontal accuracy (RMS) [m], NaN without fix
        ("epv", _F),  # and vertical [m]
        ("raim_ss", _F),  # RAIM statistic r^T W r of the latest epoch (NaN below 5 sats)
        ("raim_dof", _I),  # its degrees of freedom, satellites - 4
        ("alt_3d", _F),  # altitude and vertical variance of the last 3-D fix [m, m^2]
        ("alt_3d_var", _F),
        ("lag", _F, (LATENCY_SLOTS, 6)),  # past solutions (faults.gnss_latency)
        # the noise drawn for the latest sample of each sensor (quadnav.noise): the IMU part's
        # errors and its Gauss-Markov bias state, the paper's GPS receiver's fix error and
        # satellite count, its attitude sensor's and accelerometer's noise
        ("imu_err", _F, 6),
        ("imu_bias", _F, 6),
        ("gps_noise", _F, 6),
        ("gps_sats", _I),
        ("gyro_noise", _F, 6),
        ("acc_noise", _F, 3),
    ],
    align=True,
)


def nav_state_dtype(n_fused: int = N_FUSED) -> np.dtype:
    """The navigation bundle for a fused state of ``n_fused`` entries (15 core states and the
    aid states of the scenario's measurement sources). Its fields are typed with their shape,
    so a run with aid states compiles its own variant of the loop and one without keeps the
    15-state code (and its speed) exactly."""
    return _nav_state_dtype(int(n_fused))


def _nav_state_dtype(n_fused: int) -> np.dtype:
    return np.dtype(
        [
            ("nav", _F, N_STATE),  # what the controller acts on
            ("mode", _I),  # MODE_GPS, MODE_ACCEL or MODE_FAILSAFE
            ("x", _F, N_STATE),  # paper UKF state
            ("P", _F, (N_STATE, N_STATE)),
            ("xa", _F, N_AUG),  # paper UKF in accelerometer mode ("inertial"): + accel bias
            ("Pa", _F, (N_AUG, N_AUG)),
            ("inertial_active", _B),  # xa, Pa are the live filter
            ("xf", _F, n_fused),  # fused state
            ("Pf", _F, (n_fused, n_fused)),
            ("mon", _F, MON_SIZE),  # fused filter monitor
            ("w_mean", _F, 3),  # mean IMU rate of the last fusion period
            ("u_sum", _F, 4),  # inputs sent since the last UKF step, summed
            ("rotor_sum", _F),
            ("n_u", _I),
            ("dr_pos", _F, 3),  # dead-reckoned position [m]
            ("dr_vel", _F, 3),
            ("dr_fresh", _B),
            ("hold", _F, 3),  # failsafe hold point [m]
            ("t_failsafe", _F),  # [s]
            ("nis", _F),  # NIS of the latest update
            ("nis_dof", _I),  # its degrees of freedom
            ("nees", _F, 3),  # NEES of position, velocity, attitude after the latest step
            ("cov_fault_done", _B),  # faults.covariance has been injected
        ],
        align=True,
    )


#: What the flight computer believes (15-state fused filter; see :func:`nav_state_dtype`).
NAV_STATE = nav_state_dtype(N_FUSED)
#: The controller.
CTRL_STATE = np.dtype(
    [
        ("integral", _F, 6),
        ("u_cmd", _F, 4),
        ("ref", _F, 4),  # x, y, z [m], yaw [rad]
        ("ref_vel", _F, 3),  # the reference's velocity [m/s] (world)
        ("att_des", _F, 3),
        ("hint", _I),  # reference segment
        ("saturated", _B),
        ("steps", _I),  # control steps
        ("steps_saturated", _I),  # of which a motor sat on a limit
        ("next", _I, 8),  # next tick of each multi-rate part (C_IMU ... C_LOG)
        # An agent's velocity set-point in place of the path (the Gymnasium environment):
        ("agent", _B),  # True: the reference follows cmd
        ("cmd", _F, 4),  # east, north, up [m/s] (world), yaw rate [rad/s]
        ("max_lead_m", _F),  # how far the reference may lead the estimate, per axis [m]
        *FAILSAFE_FIELDS,  # the [failsafe] emulation's state (quadnav.sim.failsafe)
    ],
    align=True,
)


class EventLog(NamedTuple):
    """The event buffer (views of the log's), ``count``: stored, happened, end code, and
    ``per_kind``: how many of each kind happened, stored or not (``LogBuffers.ev_counts``)."""

    kind: np.ndarray
    time: np.ndarray
    value: np.ndarray
    count: np.ndarray
    per_kind: np.ndarray


class RunStates(NamedTuple):
    """One record of each bundle (1-element arrays) and the event log of one run."""

    vehicle: np.ndarray
    sensors: np.ndarray
    nav: np.ndarray
    ctrl: np.ndarray
    events: EventLog


def make_states(rc: RunConsts, inp: RunInputs, buf: LogBuffers) -> RunStates:
    """Fresh bundles for one run at the initial state."""
    x0 = inp.x0
    veh = np.zeros(1, VEHICLE_STATE)
    v = veh[0]
    v["x"] = x0
    v["on_ground"] = True
    sen = np.zeros(1, SENSOR_STATE)
    s = sen[0]
    s["gps_pos"] = x0[0:3]
    s["gps_vel"] = x0[6:9]
    s["gps_cov"] = np.diag([rc.gps_h_var, rc.gps_h_var, rc.gps_v_var])
    s["gps_vel_cov"] = np.diag(np.full(3, rc.gps_vel_var))
    s["gps_fix"] = True
    s["hdop"] = np.nan
    s["cofactor"] = np.nan
    s["gnss_cov"] = np.nan
    s["gyro_att"] = x0[3:6]
    s["gyro_rate"] = x0[9:12]
    s["ahrs_e_t"] = -np.inf
    s["fix_type"] = 3
    s["cn0"] = np.nan
    s["raim_ss"] = np.nan
    s["eph"] = np.nan
    s["epv"] = np.nan
    s["alt_3d"] = x0[2]
    s["alt_3d_var"] = rc.gps_v_var
    n_fused = inp.xf0.shape[0]
    nav = np.zeros(1, NAV_STATE if n_fused == N_FUSED else nav_state_dtype(n_fused))
    n = nav[0]
    reset_bank(inp.sources)
    n["nav"] = x0
    n["mode"] = MODE_GPS
    n["x"] = x0
    n["P"] = inp.P0
    n["xf"] = inp.xf0
    n["Pf"] = inp.Pf0
    n["mon"][MON_POS_VALID] = 1.0
    n["dr_pos"] = x0[0:3]
    n["dr_vel"] = x0[6:9]
    n["nis"] = np.nan
    n["nees"] = np.nan
    ctl = np.zeros(1, CTRL_STATE)
    ctl[0]["ref"][3] = rc.yaw_ref
    ctl[0]["fs_prob_s"] = rc.failsafe.prob_s
    buf.ev_counts[:] = 0  # the buffers may be reused from run to run (a campaign's)
    ev = EventLog(
        kind=buf.ev_kind,
        time=buf.ev_time,
        value=buf.ev_value,
        count=np.zeros(3, dtype=np.int64),
        per_kind=buf.ev_counts,
    )
    return RunStates(
        vehicle=veh,
        sensors=sen,
        nav=nav,
        ctrl=ctl,
        events=ev,
    )


# --------------------------------------------------------------------------------------------
# Events


@jit_stage
def record(ev: EventLog, kind: int, t: float, value: float) -> None:
    """Note an event. Past the buffer's capacity less one it is counted, not stored; its
    kind's count is exact either way."""
    n = ev.count[0]
    if n < ev.kind.shape[0] - 1:
        ev.kind[n] = kind
        ev.time[n] = t
        ev.value[n] = value
        ev.count[0] = n + 1
    ev.count[1] += 1
    ev.per_kind[kind] += 1


@jit_stage
def end_run(ev: EventLog, kind: int, t: float, value: float) -> None:
    """The event that ends the run: always stored (the last slot is kept for it)."""
    n = ev.count[0]
    ev.kind[n] = kind
    ev.time[n] = t
    ev.value[n] = value
    ev.count[0] = n + 1
    ev.count[1] += 1
    ev.count[2] = kind
    ev.per_kind[kind] += 1


@jit
def source_events(t: float, bank: SourceBank, ev: EventLog) -> None:
    """The sources' gate events of the step at ``t``: ``<source>_rejected`` (value: the test
    ratio) when a run of rejected samples begins, ``<source>_resumed`` (value: how many samples
    it rejected) when a sample passes again; nothing for the samples in between
    (:func:`quadnav.navigation.update.note_gate`)."""
    for s in range(bank.code.shape[0]):
        e = bank.mon[s, SMON_EVENT]
        if e != SEV_NONE:
            bank.mon[s, SMON_EVENT] = SEV_NONE
            kind = EV_SOURCE_BASE + 2 * bank.code[s]
            if e == SEV_REJECTED:
                record(ev, kind, t, bank.mon[s, SMON_TEST_RATIO])
            else:
                record(ev, kind + 1, t, bank.mon[s, SMON_RUN_LENGTH])


@jit_stage
def due(ctl, part: int, k: int, div: int) -> bool:
    """True on the ticks of a part that runs every ``div`` ticks (and moves its counter on,
    ``ctl.next[part]``)."""
    if k == ctl.next[part]:
        ctl.next[part] += div
        return True
    return False


@jit_stage
def copy_into(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:] = src`` for 1-D arrays of one length, as a loop: a slice assignment compiles a
    broadcasting check with its error message (string formatting, seconds of compile) for
    every pair of array types it meets."""
    for j in range(dst.shape[0]):
        dst[j] = src[j]


@jit_stage
def _all_finite(x: np.ndarray) -> bool:
    for j in range(x.shape[0]):
        if not np.isfinite(x[j]):
            return False
    return True


@jit_stage
def inject_covariance_fault(P: np.ndarray, kind: int, nav) -> None:
    """``faults.covariance``: corrupt the live filter's covariance once, before its step
    (``kind`` 0: negate the diagonal, 1: NaN; :data:`quadnav.sim.faults.COVARIANCE_KINDS`)."""
    nav.cov_fault_done = True
    if kind == 0:  # negative_diagonal: negative definite
        for i in range(P.shape[0]):
            P[i, i] = -abs(P[i, i]) - 1e-12
    else:  # nan
        P[0, 0] = np.nan


# --------------------------------------------------------------------------------------------
# 1. sense


@jit_inline
def sense_imu(
    k: int, t: float, rc: RunConsts, vp: VehicleConsts, air: AeroConsts, nz: IMUNoise,
    fl: FaultConsts, veh, sen,
) -> None:  # fmt: skip
    """IMU sample: true specific force and rate plus the part's errors (drawn here,
    :func:`~quadnav.sensors.imu.imu_error_sample`); summed for the
    estimator period (when the IMU drives the estimator: always for the fused filters, for the
    paper's UKF when it feeds accelerometer mode) and for the dead-reckoning step.

    On the ground the reading is that of a vehicle at rest; the sample after a touch-down
    also carries the ground's impulse (:func:`sense_contact`). Faults:
    ``faults.imu_saturation`` clips each axis of the reading to its range;
    ``faults.gyro_stuck`` repeats the previous rate on its body axis."""
    i = k // rc.imu_div
    saturated = fl.sat_from <= t < fl.sat_to
    stuck = fl.stuck_from <= t < fl.stuck_to
    ax, f_max, w_max = fl.stuck_axis, fl.sat_accel_mps2, fl.sat_rate_radps
    held = sen.w_imu[ax]
    x = veh.x
    if veh.on_ground:
        # Resting on the ground: no acceleration, the ground carries the weight.
        R = rotation_body_to_world(x[3], x[4], x[5])
        for j in range(3):
            sen.f_imu[j] = R[2, j] * vp.gravity_mps2
    else:
        copy_into(sen.f_imu, specific_force_body(x, veh.u_del[0], vp, air))
    # The gyro senses the body angular rate of the Euler-angle motion, w = W(eta) eta'.
    cph, sph = math.cos(x[3]), math.sin(x[3])
    cth, sth = math.cos(x[4]), math.sin(x[4])
    sen.w_imu[0] = x[9] - sth * x[11]
    sen.w_imu[1] = cph * x[10] + sph * cth * x[11]
    sen.w_imu[2] = -sph * x[10] + cph * cth * x[11]
    if veh.contact_pending:  # the true reading, before the part's errors and its range
        sense_contact(rc.imu_div * rc.dt, veh, sen)
    imu_error_sample(i, nz, sen.imu_bias, sen.imu_err)
    for j in range(3):
        sen.f_imu[j] += sen.imu_err[j]
        sen.w_imu[j] += sen.imu_err[3 + j]
    if saturated:
        for j in range(3):
            sen.f_imu[j] = min(max(sen.f_imu[j], -f_max), f_max)
            sen.w_imu[j] = min(max(sen.w_imu[j], -w_max), w_max)
    if stuck:
        sen.w_imu[ax] = held
    if rc.attitude_ahrs:
        ahrs_sample(t, rc, x[5], sen)
    for j in range(3):
        sen.dr_f[j] += sen.f_imu[j]
    sen.n_dr += 1
    if rc.strategy != STRATEGY_PAPER or rc.accel_source == ACCEL_FROM_IMU:
        for j in range(3):
            sen.f_sum[j] += sen.f_imu[j]
            sen.w_sum[j] += sen.w_imu[j]
        sen.n_sum += 1


@jit_inline
def sense_contact(period_s: float, veh, sen) -> None:
    """The ground's impulse at a touch-down (:func:`contact_impulse`) in the IMU sample that
    covers it: an IMU reports the mean specific force and rate over its sample period ``T``
    [s] (its anti-aliasing filter integrates an impulse, which a point sample would miss), so
    the reading gains ``dv_b / T`` [m/s^2, body] and ``d / T`` [rad/s]. With a rigid ground
    the contact takes no time and the mean over one sample is large (0.5 m/s in a 1 ms
    sample: 500 m/s^2); what a filter integrates, the velocity and the angle, is the
    truth's."""
    inv_t = 1.0 / period_s
    for j in range(3):
        sen.f_imu[j] += veh.contact_dv[j] * inv_t
        sen.w_imu[j] += veh.contact_rot[j] * inv_t
    veh.contact_dv[:] = 0.0
    veh.contact_rot[:] = 0.0
    veh.contact_pending = False


@jit_inline
def ahrs_sample(t: float, rc: RunConsts, psi0: float, sen) -> None:
    """The AHRS's step on the IMU sample just taken (:func:`~quadnav.navigation.ahrs.ahrs_step`),
    with the tilt correction of the last fix until the next is due (``rc.ahrs_hold``; without
    GNSS, the gyro alone); the first sample levels it
    (:func:`~quadnav.navigation.ahrs.ahrs_align`, heading ``psi0`` [rad])."""
    if not sen.ahrs_ready:
        ahrs_align(sen.f_imu, psi0, sen.ahrs_q, sen.ahrs_bias)
        sen.ahrs_ready = True
        return
    correct = t - sen.ahrs_e_t <= rc.ahrs_hold
    ahrs_step(
        sen.ahrs_q, sen.ahrs_bias, sen.f_imu, sen.w_imu, sen.ahrs_e, correct,
        rc.imu_div * rc.dt, rc.ahrs_kp, rc.ahrs_ki, sen.ahrs_dv, sen.ahrs_inc,
    )  # fmt: skip


@jit_stage
def ahrs_gnss(t: float, rc: RunConsts, g: float, sen) -> None:
    """The AHRS's tilt correction at a fix (:func:`~quadnav.navigation.ahrs.gnss_tilt_error`),
    over the consecutive fixes of the last :data:`AHRS_WINDOW_EPOCHS` intervals: the GNSS
    velocity change across them against the specific force integrated over the same time.
    Over one interval the fixes' velocity noise would dominate (0.1 m/s differenced over 0.1 s
    reads as 0.14 rad); over ten it is 0.014 rad, and the window is short beside the filter's
    1 / Kp. A fix after a gap of more than ``rc.ahrs_gap`` starts the ring again. The IMU sample
    of this tick belongs to the next interval (the fix is the velocity at its start)."""
    if not sen.gps_fix:
        return
    n = sen.ahrs_count
    i = sen.ahrs_slot
    last = (i - 1) % AHRS_RING
    if n > 0 and not 0.0 < t - sen.ahrs_ring_t[last] <= rc.ahrs_gap:
        n = 0
    for j in range(3):
        sen.ahrs_ring_v[i, j] = sen.gps_vel[j]
        sen.ahrs_ring_dv[i, j] = sen.ahrs_dv[j] - sen.ahrs_inc[j] if n > 0 else 0.0
        sen.ahrs_dv[j] = sen.ahrs_inc[j]
    sen.ahrs_ring_t[i] = t
    n = min(n + 1, AHRS_RING)
    sen.ahrs_count = n
    sen.ahrs_slot = (i + 1) % AHRS_RING
    if n < 2:
        return
    oldest = (i - (n - 1)) % AHRS_RING
    dv_imu = np.zeros(3)
    dv_gnss = np.empty(3)
    for m in range(1, n):
        slot = (oldest + m) % AHRS_RING
        for j in range(3):
            dv_imu[j] += sen.ahrs_ring_dv[slot, j]
    for j in range(3):
        dv_gnss[j] = sen.gps_vel[j] - sen.ahrs_ring_v[oldest, j]
    gnss_tilt_error(dv_imu, dv_gnss, t - sen.ahrs_ring_t[oldest], g, sen.ahrs_e)
    sen.ahrs_e_t = t


@jit_stage
def jamming_loss(t: float, fl: FaultConsts, x: np.ndarray) -> float:
    """C/N0 lost to ``faults.gnss_jamming`` at time ``t`` for a receiver at ``x[0:3]`` [dB]
    (0 outside the window; :func:`~quadnav.sensors.gnss.jamming_loss_db`)."""
    if not fl.jam_from <= t < fl.jam_to:
        return 0.0
    d = math.sqrt((x[0] - fl.jam_x) ** 2 + (x[1] - fl.jam_y) ** 2 + (x[2] - fl.jam_z) ** 2)
    return jamming_loss_db(jammer_power_dbw(fl.jam_eirp_dbw, fl.jam_gain_dbi, d), fl.jam_q)


@jit_stage
def cn0_consts(t: float, fl: FaultConsts, x: np.ndarray, scatter: np.ndarray) -> CN0Consts:
    """This epoch's C/N0 model for a receiver at ``x[0:3]``, with ``scatter`` (dB per
    satellite, or empty) added to each satellite's C/N0."""
    return CN0Consts(
        jamming_loss(t, fl, x), fl.cn0_horizon_dbhz, fl.cn0_zenith_dbhz, fl.cn0_threshold_dbhz,
        fl.dll_spacing_chips, scatter,
    )  # fmt: skip


@jit_stage
def gnss_fix_geometry(
    k: int, t: float, rc: RunConsts, gc: GNSSConsts, inp: RunInputs, veh, sen
) -> None:  # fmt: skip
    """GPS epoch, geometry model: satellites above the mask and not blocked, the fix error
    from their pseudorange errors, and the covariance the receiver reports for it (its
    weighting, :attr:`quadnav.sensors.gnss.GNSSParams.weighting`: by default each satellite's
    own variance, multipath included, ``(G^T W G)^-1``). With ``faults.gnss_jamming``
    configured, satellites below the tracking threshold are lost and the weak ones' variances
    grow with their C/N0 loss. With ``gnss.nlos`` a blocked satellite can be tracked through a
    reflection, its range biased (the truth's position and velocity give the excess path), and
    the C/N0 model runs too (a jammer or not): the reflection's loss decides whether it is
    tracked and how much its range is worth."""
    e = k // rc.gps_div
    x = veh.x
    fl = inp.faults
    rows = inp.gnss_rows  # this epoch's errors (sense_gnss drew them)
    if fl.jam_on or gc.nlos:
        scatter = rows[3] if inp.gnss_noise.cn0_on else np.zeros(0)
        ep = gnss_epoch_cn0(
            x[0:3], x[6:9], inp.sky_az[e], inp.sky_el[e], inp.obstacles, gc,
            rows[0], rows[1], rows[2], sen.err6, sen.cofactor,
            sen.gnss_cov, cn0_consts(t, fl, x, scatter),
        )  # fmt: skip
    else:
        ep = gnss_epoch(
            x[0:3], x[6:9], inp.sky_az[e], inp.sky_el[e], inp.obstacles, gc,
            rows[0], rows[1], rows[2], sen.err6, sen.cofactor,
            sen.gnss_cov,
        )  # fmt: skip
    sen.sats = ep.n_visible
    sen.gps_fix = ep.fix
    sen.hdop = ep.hdop
    sen.cn0 = ep.cn0_mean_dbhz
    # RAIM: the residuals weighted by the variances the receiver believes its ranges have
    sen.raim_ss = ep.raim_statistic
    sen.raim_dof = ep.n_visible - 4
    if ep.fix:
        for a in range(3):
            for b in range(3):
                sen.gps_cov[a, b] = sen.gnss_cov[0, a, b]
                sen.gps_vel_cov[a, b] = sen.gnss_cov[1, a, b]
    gnss_output(e, rc, inp, veh, sen)


@jit_stage
def jam_simple(t: float, rc: RunConsts, fl: FaultConsts, veh, sen) -> None:
    """``faults.gnss_jamming`` on the paper's receiver: its ``sats`` satellites have nominal
    C/N0 spread evenly over the elevation range (satellite ``i`` of ``n`` at ``sin(el) = (i +
    1/2) / n``); those still above the threshold are tracked, the fix error grows by their
    mean variance scale, and so does the reported covariance."""
    cc = cn0_consts(t, fl, veh.x, np.zeros(0))  # the paper's receiver: no scatter
    n = sen.sats
    tracked = 0
    cn0_sum = 0.0
    vr = 0.0
    vv = 0.0
    for i in range(n):
        nom = cn0_nominal_dbhz(math.asin((i + 0.5) / n), cc.horizon_dbhz, cc.zenith_dbhz)
        eff = nom - cc.loss_db
        if eff >= cc.threshold_dbhz:
            tracked += 1
            cn0_sum += eff
            vr += range_var_scale(nom, eff, cc.spacing_chips)
            vv += 10.0 ** ((nom - eff) / 10.0)
    sen.sats = tracked
    sen.gps_fix = tracked >= 4
    sen.cn0 = cn0_sum / tracked if tracked > 0 else np.nan
    vr = vr / tracked if tracked > 0 else 1.0
    vv = vv / tracked if tracked > 0 else 1.0
    for j in range(3):
        sen.err6[j] *= math.sqrt(vr)
        sen.err6[3 + j] *= math.sqrt(vv)
    sen.gps_cov[:, :] = 0.0
    sen.gps_vel_cov[:, :] = 0.0
    for j in range(3):
        sen.gps_cov[j, j] = (rc.gps_h_var if j < 2 else rc.gps_v_var) * vr
        sen.gps_vel_cov[j, j] = rc.gps_vel_var * vv


@jit_stage
def gnss_fix_simple(k: int, t: float, rc: RunConsts, inp: RunInputs, veh, sen) -> None:
    """GPS epoch, the paper's receiver: a satellite count and white noise on the fix."""
    e = k // rc.gps_div
    sen.sats = sen.gps_sats
    sen.gps_fix = sen.sats >= 4
    for j in range(6):
        sen.err6[j] = sen.gps_noise[j]
    if inp.faults.jam_on:
        jam_simple(t, rc, inp.faults, veh, sen)
    gnss_output(e, rc, inp, veh, sen)


@jit_stage
def gnss_output(e: int, rc: RunConsts, inp: RunInputs, veh, sen) -> None:
    """What the receiver reports: truth plus the fix error, or, without a fix, about zero (the
    paper's Fig. 8 behaviour) or its last fix (``gps.denied_output = "hold"``). An epoch that
    ``faults.gnss_intermittent`` drops has no fix and keeps its satellite count."""
    x = veh.x
    if inp.gps_denied[e]:
        sen.sats = sen.gps_sats
        sen.gps_fix = False
    elif inp.gnss_drop[e]:
        sen.gps_fix = False
    if sen.gps_fix:
        for j in range(3):
            sen.gps_pos[j] = x[j] + sen.err6[j]
            sen.gps_vel[j] = x[6 + j] + sen.err6[3 + j]
    elif not rc.denied_hold:
        for j in range(3):
            sen.gps_pos[j] = sen.gps_noise[j]
            sen.gps_vel[j] = sen.gps_noise[3 + j]
    sen.gps_fresh = True


def gnss_fix(k, t, rc, gc, inp, veh, sen, geometry) -> None:
    """The receiver's fix of epoch ``k``: :func:`gnss_fix_geometry` or :func:`gnss_fix_simple`.

    ``geometry`` must be a compile-time constant (the loop's :class:`~quadnav.sim.loop.KernelKey`):
    the model is chosen when the caller is compiled, so the other one is not compiled at all
    (the geometry's satellites and ray casting are several seconds of a first compile)."""
    raise NotImplementedError("gnss_fix is called from compiled code only")


@overload(gnss_fix, prefer_literal=True)
def _gnss_fix(k, t, rc, gc, inp, veh, sen, geometry):
    if not isinstance(geometry, types.BooleanLiteral):
        raise TypeError("gnss_fix: geometry must be a compile-time constant")
    if geometry.literal_value:
        return lambda k, t, rc, gc, inp, veh, sen, geometry: gnss_fix_geometry(
            k, t, rc, gc, inp, veh, sen
        )
    return lambda k, t, rc, gc, inp, veh, sen, geometry: gnss_fix_simple(k, t, rc, inp, veh, sen)


@jit_stage
def gnss_threats(e: int, t: float, fl: FaultConsts, sen) -> None:
    """The threats that act on the formed solution, in the order a receiver meets them: the
    spoofer's drag (``faults.gnss_spoofing``: offset ``min(rate (t - start), max)`` along its
    direction, velocity ``rate`` along it while the offset grows), the output latency
    (``faults.gnss_latency``: a ring of past solutions), the 2-D fix (``faults.gnss_2d``)."""
    if fl.spoof_from <= t < fl.spoof_to and sen.gps_fix:
        tau = t - fl.spoof_from
        ramp = fl.spoof_ramp_s
        if tau < ramp:  # building up speed at rate / ramp [m/s^2]
            grow = 0.5 * fl.spoof_rate_mps * tau * tau / ramp
            rate = fl.spoof_rate_mps * tau / ramp
        else:
            grow = fl.spoof_rate_mps * (tau - 0.5 * ramp)
            rate = fl.spoof_rate_mps
        moving = grow < fl.spoof_max_m
        off = grow if moving else fl.spoof_max_m
        rate = rate if moving else 0.0
        for j, dj in enumerate((fl.spoof_dx, fl.spoof_dy, fl.spoof_dz)):
            sen.gps_pos[j] += off * dj
            sen.gps_vel[j] += rate * dj
    if fl.lat_epochs > 0:
        slot = e % LATENCY_SLOTS
        for j in range(3):
            sen.lag[slot, j] = sen.gps_pos[j]
            sen.lag[slot, 3 + j] = sen.gps_vel[j]
        if fl.lat_from <= t < fl.lat_to:
            old = max(e - fl.lat_epochs, 0) % LATENCY_SLOTS
            for j in range(3):
                sen.gps_pos[j] = sen.lag[old, j]
                sen.gps_vel[j] = sen.lag[old, 3 + j]
    sen.fix_type = 3 if sen.gps_fix else 0
    if fl.twod_on and sen.gps_fix:
        if fl.twod_from <= t < fl.twod_to:
            # A 2-D solution: the altitude is held at the last 3-D fix's, no vertical rate.
            sen.fix_type = 2
            sen.gps_pos[2] = sen.alt_3d
            sen.gps_vel[2] = 0.0
            for j in range(3):
                sen.gps_cov[2, j] = 0.0
                sen.gps_cov[j, 2] = 0.0
            sen.gps_cov[2, 2] = fl.twod_vertical_var_m2
        else:
            sen.alt_3d = sen.gps_pos[2]


@jit
def sense_gnss(
    k: int, t: float, rc: RunConsts, gc: GNSSConsts, inp: RunInputs, veh, sen, geometry: bool,
    tc: CustomThreat, threat: str,
) -> None:  # fmt: skip
    """GPS epoch: the receiver's fix from the geometry model or the paper's simple one
    (``geometry``, a constant of the loop's variant: the other model is not compiled).
    Faults: ``faults.gnss_freeze`` repeats the last output whole (each epoch marked new);
    ``faults.gnss_jump`` moves the reported position by its offset [m, world]; then the
    threats of :func:`gnss_threats`, then a registered threat's (``threat``, its compile key,
    a constant of the loop's variant: :mod:`quadnav.sim.threats`; ``tc`` its window and
    constants). The epoch's noise is drawn first, frozen or not (the geometry receiver's
    errors are correlated from epoch to epoch)."""
    e = k // rc.gps_div
    sen.gps_sats = gps_epoch_draw(e, inp.basic_noise, inp.gps_denied[e], sen.gps_noise)
    if geometry:
        gnss_noise_epoch(e, inp.gnss_noise, inp.gnss_rows)
    fl = inp.faults
    if fl.freeze_from <= t < fl.freeze_to:
        sen.gps_fresh = True
        return
    gnss_fix(k, t, rc, gc, inp, veh, sen, literally(geometry))
    if fl.jump_from <= t < fl.jump_to and sen.gps_fix:
        sen.gps_pos[0] += fl.jump_x
        sen.gps_pos[1] += fl.jump_y
        sen.gps_pos[2] += fl.jump_z
    gnss_threats(k // rc.gps_div, t, fl, sen)
    custom_threat(e, t, tc, veh, sen, literally(threat))
    report_accuracy(rc, sen)
    if rc.attitude_ahrs:
        ahrs_gnss(t, rc, rc.ahrs_g, sen)


def custom_threat(e, t, tc, veh, sen, threat) -> None:
    """A registered threat (:mod:`quadnav.sim.threats`) on epoch ``e``'s output, inside its
    window: the output handed to it in the interface's layout (:func:`threat_input`), what it
    writes taken back (:func:`threat_output`). ``threat`` must be a compile-time constant: a
    run without one compiles nothing here."""
    raise NotImplementedError("custom_threat is called from compiled code only")


@overload(custom_threat, prefer_literal=True)
def _custom_threat(e, t, tc, veh, sen, threat):
    if not isinstance(threat, types.StringLiteral):
        raise TypeError("custom_threat: threat must be a compile-time constant")
    if threat.literal_value == NO_THREAT:
        return lambda e, t, tc, veh, sen, threat: None

    def act(e, t, tc, veh, sen, threat):
        if tc.start_s <= t < tc.end_s:
            gnss = np.empty(GNSS_WIDTH)
            threat_input(sen, gnss)
            threat_step(threat, t, e, tc.consts, veh.x, gnss)
            threat_output(gnss, sen)

    return act


@jit_stage
def threat_input(sen, gnss: np.ndarray) -> None:
    """The receiver's output in the threats' (and estimators') layout: ``G_NEW`` 1.0 with a
    fix, position, velocity, their reported covariances (row-major), satellites used."""
    gnss[G_NEW] = 1.0 if sen.gps_fix else 0.0
    for a in range(3):
        gnss[G_POS + a] = sen.gps_pos[a]
        gnss[G_VEL + a] = sen.gps_vel[a]
        for b in range(3):
            gnss[G_POS_COV + 3 * a + b] = sen.gps_cov[a, b]
            gnss[G_VEL_COV + 3 * a + b] = sen.gps_vel_cov[a, b]
    gnss[G_SATS] = sen.sats


@jit_stage
def threat_output(gnss: np.ndarray, sen) -> None:
    """What a threat wrote, as the receiver's output (:func:`threat_input`'s layout): the fix
    lost or made (a fix made is 3-D), position, velocity, covariances and satellite count."""
    fix = gnss[G_NEW] != 0.0
    if fix != sen.gps_fix:
        sen.fix_type = 3 if fix else 0
    sen.gps_fix = fix
    for a in range(3):
        sen.gps_pos[a] = gnss[G_POS + a]
        sen.gps_vel[a] = gnss[G_VEL + a]
        for b in range(3):
            sen.gps_cov[a, b] = gnss[G_POS_COV + 3 * a + b]
            sen.gps_vel_cov[a, b] = gnss[G_VEL_COV + 3 * a + b]
    sen.sats = int(gnss[G_SATS])


@jit_stage
def report_accuracy(rc: RunConsts, sen) -> None:
    """The receiver's reported accuracies of its output (after the threats: a 2-D fix reports
    its held altitude's variance): ``eph = s sqrt(C_ee + C_nn)``, ``epv = s sqrt(C_uu)`` [m]
    of the covariance ``C`` it reports, ``s`` = ``gnss.accuracy_scale`` (1 for the paper's
    receiver); NaN without a fix."""
    if not sen.gps_fix:
        sen.eph = np.nan
        sen.epv = np.nan
        return
    s = rc.gnss_accuracy_scale
    sen.eph = s * math.sqrt(max(sen.gps_cov[0, 0] + sen.gps_cov[1, 1], 0.0))
    sen.epv = s * math.sqrt(max(sen.gps_cov[2, 2], 0.0))


@jit_stage
def sense_gyro(k: int, t: float, rc: RunConsts, bn: BasicNoise, fl: FaultConsts, veh, sen) -> None:
    """The paper UKF's attitude measurement. With ``rc.attitude_ahrs`` the AHRS's Euler angles
    and the Euler rates ``W(eta)^-1 (w - b_hat)`` of its bias-corrected IMU rate (a stuck gyro
    axis is already in the IMU's reading). Otherwise the paper's oracle "gyro": the true Euler
    angles and rates with white noise; the stuck axis of ``faults.gyro_stuck`` repeats its
    previous angle and rate."""
    if rc.attitude_ahrs:
        if sen.ahrs_ready:
            ahrs_output(sen)
        sen.gyro_fresh = True
        return
    i = k // rc.gyro_div
    stuck, ax = fl.stuck_from <= t < fl.stuck_to, fl.stuck_axis
    att, rate = sen.gyro_att[ax], sen.gyro_rate[ax]
    gyro_draw(i, bn, sen.gyro_noise)
    for j in range(3):
        sen.gyro_att[j] = veh.x[3 + j] + sen.gyro_noise[j]
        sen.gyro_rate[j] = veh.x[9 + j] + sen.gyro_noise[3 + j]
    if stuck:
        sen.gyro_att[ax] = att
        sen.gyro_rate[ax] = rate
    sen.gyro_fresh = True


@jit_inline
def ahrs_output(sen) -> None:
    """The AHRS's attitude and Euler rates into ``sen.gyro_att``, ``sen.gyro_rate``."""
    phi, theta, psi = quat_euler(sen.ahrs_q)
    sen.gyro_att[0], sen.gyro_att[1], sen.gyro_att[2] = phi, theta, psi
    p = sen.w_imu[0] - sen.ahrs_bias[0]
    q = sen.w_imu[1] - sen.ahrs_bias[1]
    r = sen.w_imu[2] - sen.ahrs_bias[2]
    cph, sph = math.cos(phi), math.sin(phi)
    cth, tth = math.cos(theta), math.tan(theta)
    sen.gyro_rate[0] = p + (sph * q + cph * r) * tth
    sen.gyro_rate[1] = cph * q - sph * r
    sen.gyro_rate[2] = (sph * q + cph * r) / cth


# --------------------------------------------------------------------------------------------
# 2. select mode (the paper's switching) and accelerometer-mode dead reckoning


@jit_stage
def select_mode_paper(t: float, rc: RunConsts, sen, nav, ev: EventLog):
    """On a GPS epoch, GPS or accelerometer mode from the satellite count (paper section 3).

    Dead reckoning starts from the last good state: with the UKF its estimate at the switch;
    without it the newest good fix, which each accelerometer sample carries forward.
    """
    mode = nav.mode
    new = select_mode(mode, sen.sats, rc.min_satellites, rc.hysteresis, rc.has_fallback)
    if new == MODE_GPS and sen.gps_fix and not rc.ukf_enabled:
        copy_into(nav.dr_pos, sen.gps_pos)
        copy_into(nav.dr_vel, sen.gps_vel)
    if new != mode:
        if new == MODE_ACCEL and rc.ukf_enabled:
            for j in range(3):
                nav.dr_pos[j] = nav.x[j]
                nav.dr_vel[j] = nav.x[6 + j]
        nav.mode = new
        record(ev, EV_MODE_SWITCH, t, float(new))


@jit_stage
def accelerometer_sample(
    k: int, rc: RunConsts, vp: VehicleConsts, air: AeroConsts, ac: AccelConsts,
    inertial: bool, bn: BasicNoise, veh, sen, nav,
) -> None:  # fmt: skip
    """An accelerometer-mode sample: advance the raw dead reckoning and, for the UKF's
    ``inertial`` formulation without an IMU part, add the sample to the estimator's input.

    The IMU part's samples reach the estimator through :func:`sense_imu` instead. The paper's
    accelerometer model reads the truth (eq. 15 on the true thrust and attitude, an oracle).
    """
    if nav.mode != MODE_ACCEL and rc.ukf_enabled:
        sen.dr_f[:] = 0.0
        sen.n_dr = 0
        return
    dt_acc = rc.acc_div * rc.dt
    g = vp.gravity_mps2
    att = np.empty(3)  # the attitude the flight computer believes
    for j in range(3):
        att[j] = nav.nav[3 + j] if rc.ukf_enabled else sen.gyro_att[j]
    if rc.accel_source == ACCEL_FROM_IMU and sen.n_dr > 0:
        # Strapdown on the IMU: its mean specific force over the step, rotated.
        R = rotation_body_to_world(att[0], att[1], att[2])
        f, n = sen.dr_f, sen.n_dr
        ax = (R[0, 0] * f[0] + R[0, 1] * f[1] + R[0, 2] * f[2]) / n
        ay = (R[1, 0] * f[0] + R[1, 1] * f[1] + R[1, 2] * f[2]) / n
        az = (R[2, 0] * f[0] + R[2, 1] * f[1] + R[2, 2] * f[2]) / n - g
    else:
        accel_draw(k // rc.acc_div, bn, sen.acc_noise)
        ax, ay, az = accelerometer_world_accel(veh.x, veh.u_del[0], sen.acc_noise, att, ac, vp, air)
        if rc.ukf_enabled and inertial and rc.accel_source != ACCEL_FROM_IMU:
            if rc.accel_source == ACCEL_FROM_ORACLE:
                sen.f_sum[0] += ax
                sen.f_sum[1] += ay
                sen.f_sum[2] += az
            else:  # the body-frame reading, before the rotation by the believed attitude
                R = rotation_body_to_world(att[0], att[1], att[2])
                for j in range(3):
                    sen.f_sum[j] += R[0, j] * ax + R[1, j] * ay + R[2, j] * (az + g)
            sen.n_sum += 1
    dead_reckon(nav.dr_pos, nav.dr_vel, ax, ay, az, dt_acc)
    nav.dr_fresh = True
    sen.dr_f[:] = 0.0
    sen.n_dr = 0


# --------------------------------------------------------------------------------------------
# 3. estimate


@jit_inline
def gnss_fix_covariance(sen, extra: float, out: np.ndarray) -> None:
    """The covariance [m^2] a filter fuses the latest fix with, into ``out`` (3, 3): the
    receiver's, its multipath share inflated by ``1 + extra`` (``rc.gnss_corr_extra``, 0
    without the geometry receiver). The share is time-correlated: fused at 10 Hz as white it
    would count each fix as new information (quadnav.navigation.fused.correlated_inflation)."""
    for a in range(3):
        for b in range(3):
            out[a, b] = sen.gps_cov[a, b]
            if extra > 0.0:
                out[a, b] += extra * sen.gnss_cov[2, a, b]


@jit_stage
def paper_ukf_step(
    x, P, t: float, dt_est: float, accel_in_world: bool, gps_cov_from_epoch: bool,
    corr_extra: float, vp: VehicleConsts, air_model: AeroConsts, uc: UKFConsts, ws: UKFWorkspace,
    sen, nav, ev: EventLog, inertial: bool,
) -> None:  # fmt: skip
    """The paper's UKF (eqs. 32-34) on ``(x, P)``: predict ``dt_est`` [s] with the inputs sent
    since its last step, correct with the position of the active mode and the gyro's attitude
    (the epoch's own covariance with ``gps_cov_from_epoch``, else the configured one; its
    multipath share inflated by ``1 + corr_extra`` for its time correlation, as the fused
    filters do: :func:`quadnav.navigation.fused.correlated_inflation`).

    ``(x, P)`` is the 12-state filter, or in accelerometer mode with the ``inertial``
    formulation the 15-state one (``nav.xa``, ``nav.Pa``): then the accelerometer drives the
    translational prediction (its mean reading a world-frame acceleration with
    ``accel_in_world``) and only the attitude corrects it. With the ``paper`` formulation the
    dead-reckoned position is fused as a fix (``docs/consistency.md`` explains why that is
    overconfident).

    It takes what it uses, not the run's constant tuples; the estimate stage around it
    (:func:`estimate_paper`) applies the fault schedule before it and the measurement sources
    after it.
    """
    n_u = nav.n_u
    if n_u > 0:
        for j in range(4):
            nav.u_sum[j] /= n_u
        rotor = nav.rotor_sum / n_u
        if inertial and sen.n_sum > 0:
            for j in range(3):
                sen.f_sum[j] /= sen.n_sum
            st = nav_ukf_predict_inertial(
                x, P, nav.u_sum, rotor, sen.f_sum, accel_in_world, dt_est, vp, air_model, uc, ws
            )
        else:
            st = nav_ukf_predict(x, P, nav.u_sum, rotor, dt_est, vp, air_model, uc, ws)
        if st & REPAIRED:
            record(ev, EV_COV_REPAIRED, t, 0.0)
    use_att = sen.gyro_fresh
    if nav.mode == MODE_GPS:
        # Every fresh epoch, as the paper's GPS mode does: with strategy "gps_only" and no
        # fix this is the receiver's near-zero output, which is how Fig. 8 flies away.
        use_pos = sen.gps_fresh
        pos_cov = np.empty((3, 3))
        if gps_cov_from_epoch:
            gnss_fix_covariance(sen, corr_extra, pos_cov)
        else:
            pos_cov[:, :] = uc.r_pos_gps
        st, nis = nav_ukf_update(
            x, P, sen.gps_pos, use_pos, pos_cov, sen.gyro_att, use_att, uc.r_att[:], uc, ws
        )
    else:
        use_pos = nav.dr_fresh and not inertial  # the paper's dead-reckoned "fix"
        st, nis = nav_ukf_update(
            x, P, nav.dr_pos, use_pos, uc.r_pos_dr[:], sen.gyro_att, use_att, uc.r_att[:], uc, ws
        )
    nav.nis = nis  # NaN when nothing was new
    nav.nis_dof = 3 * (int(use_pos) + int(use_att))
    if st & REPAIRED:
        record(ev, EV_COV_REPAIRED, t, 1.0)
    if st & UPDATE_SKIPPED:
        record(ev, EV_UPDATE_SKIPPED, t, 0.0)


@jit_stage
def _paper_sources_step(x, P, t: float, srcs: SourceBank, uc: UKFConsts, ws: UKFWorkspace, ev):
    st = paper_update_sources(x, P, t, srcs, uc, ws)
    if st & REPAIRED:
        record(ev, EV_COV_REPAIRED, t, 3.0)
    if st & UPDATE_SKIPPED:
        record(ev, EV_UPDATE_SKIPPED, t, 3.0)
    source_events(t, srcs, ev)


def paper_sources_step(x, P, t, srcs, uc, ws, ev, fuse_sources) -> None:
    """With ``estimator.fuse_sources`` the paper UKF's correction with the fresh samples of
    the measurement sources (:func:`quadnav.navigation.update.paper_update_sources`), and their
    gate events; nothing without. ``fuse_sources`` must be a compile-time constant (the loop's
    :class:`~quadnav.sim.loop.KernelKey`), so a run without it does not compile the path."""
    raise NotImplementedError("paper_sources_step is called from compiled code only")


@overload(paper_sources_step, prefer_literal=True)
def _paper_sources_step_choice(x, P, t, srcs, uc, ws, ev, fuse_sources):
    if not isinstance(fuse_sources, types.BooleanLiteral):
        raise TypeError("paper_sources_step: fuse_sources must be a compile-time constant")
    if fuse_sources.literal_value:
        return lambda x, P, t, srcs, uc, ws, ev, fuse_sources: _paper_sources_step(
            x, P, t, srcs, uc, ws, ev
        )
    return lambda x, P, t, srcs, uc, ws, ev, fuse_sources: None


@jit_stage_once
def begin_paper_ukf_step(uc: UKFConsts, nav) -> bool:
    """Which filter the paper UKF's step runs on; True: the 15-state accelerometer-mode one.

    Accelerometer mode with the ``inertial`` formulation: at the switch the accelerometer bias
    joins the state with its datasheet prior (``nav.xa``, ``nav.Pa``). The step itself is
    :func:`paper_ukf_step` and :func:`end_paper_ukf_step` closes it; the estimate stage calls the
    three in turn (:func:`estimate_paper`, inlined: no call level more for the filter's tuples).
    """
    inertial = uc.inertial and nav.mode == MODE_ACCEL
    if inertial and not nav.inertial_active:
        augment_with_accel_bias(nav.x, nav.P, uc.accel_bias_var[:], nav.xa, nav.Pa)
    nav.inertial_active = inertial
    return inertial


@jit_stage_once
def end_paper_ukf_step(t: float, veh, sen, nav, ev: EventLog) -> None:
    """After a paper UKF step: back to the vehicle's 12 states, clear what was consumed, check
    the estimate and take its NEES against the truth."""
    if nav.inertial_active:
        marginal_vehicle_state(nav.xa, nav.Pa, nav.x, nav.P)
    sen.gps_fresh = False
    sen.gyro_fresh = False
    nav.dr_fresh = False
    nav.u_sum[:] = 0.0
    nav.rotor_sum = 0.0
    nav.n_u = 0
    sen.f_sum[:] = 0.0
    sen.w_sum[:] = 0.0
    sen.n_sum = 0
    if not _all_finite(nav.x) and ev.count[2] == 0:
        end_run(ev, EV_ESTIMATOR_DIVERGED, t, 0.0)
    copy_into(nav.nav, nav.x)
    nees_groups(nav.x, nav.P, TRUTH_INDEX, veh.x, nav.nees)


@jit_stage
def gnss_checks_fused(
    t: float, rc: RunConsts, fc: FusionConsts, fws: FusionWorkspace, sen, nav, ev: EventLog
) -> int:  # fmt: skip
    """A fused filter's GNSS correction with its consistency tests (RAIM on the geometry
    model's residuals, then the NIS tests inside :func:`fused_update`), recording the onset
    of an alarm (``gnss_inconsistent``, ``raim_alarm``, with the test ratio) and its end
    (``gnss_consistent``). Returns the update's status bits."""
    kind = FUSED_EKF if rc.strategy == STRATEGY_FUSED_EKF else FUSED_UKF
    mon = nav.mon
    was_alarm = mon[MON_CONS_ALARM] != 0.0
    was_raim = mon[MON_RAIM_ALARM] != 0.0
    if rc.gnss_geometry and fc.cons_action != CONS_OFF:
        if raim_test(mon, sen.raim_ss, sen.raim_dof, fc) and not was_raim:
            record(ev, EV_RAIM_ALARM, t, mon[MON_RAIM_RATIO])
    R = np.empty((3, 3))
    gnss_fix_covariance(sen, rc.gnss_corr_extra, R)
    if rc.gnss_from_accuracy:  # what PX4's EKF2 fuses: the receiver's hAcc / vAcc alone
        R[:, :] = 0.0
        R[0, 0] = R[1, 1] = 0.5 * sen.eph * sen.eph
        R[2, 2] = sen.epv * sen.epv
    st = fused_update(  # sliced, as in estimate_fused
        kind, nav.xf[:], nav.Pf[:], mon, sen.gps_pos, R, True, sen.gps_vel,
        sen.gps_vel_cov, True, fc, fws,
    )  # fmt: skip
    alarm = mon[MON_CONS_ALARM] != 0.0
    if alarm and not was_alarm:
        record(ev, EV_GNSS_INCONSISTENT, t, mon[MON_CONS_RATIO])
    elif was_alarm and not alarm:
        record(ev, EV_GNSS_CONSISTENT, t, mon[MON_CONS_RATIO])
    nav.nis = mon[MON_NIS]
    nav.nis_dof = int(mon[MON_NIS_DOF])
    return st


@jit_stage_once
def fused_source_updates(
    rc: RunConsts, fc: FusionConsts, fws: FusionWorkspace, srcs: SourceBank, nav
) -> int:  # fmt: skip
    """A fused filter's updates with the fresh samples of the measurement sources
    (:func:`quadnav.navigation.update.update_sources`); returns their status bits. A stage of
    its own so that a first compile can compile it on the other core
    (:mod:`quadnav.sim.compiling`)."""
    kind = FUSED_EKF if rc.strategy == STRATEGY_FUSED_EKF else FUSED_UKF
    return update_sources(kind, nav.xf[:], nav.Pf[:], srcs, fc, fws, nav.mon)


@jit_stage_once
def estimate_fused(
    t: float, rc: RunConsts, fc: FusionConsts, fws: FusionWorkspace, srcs: SourceBank, veh,
    sen, nav, ev: EventLog, fl: FaultConsts,
) -> None:  # fmt: skip
    """A fused GNSS/INS filter (``fused-ukf`` or ``fused-ekf``): predict with the period's mean
    IMU readings, correct with a fix that passes the gate and with the fresh samples of the
    scenario's measurement sources (``srcs``, :func:`quadnav.navigation.update.update_sources`),
    declare the position invalid after the dead-reckoning time-out (failsafe).
    ``faults.covariance`` (``fl``) corrupts the covariance before the step it falls in."""
    kind = FUSED_EKF if rc.strategy == STRATEGY_FUSED_EKF else FUSED_UKF
    dt_fus = rc.fus_div * rc.dt
    # Sliced: a record's array fields are typed with their shape, and each size of the fused
    # state (the sources' aid states) would otherwise compile the whole filter again.
    xf, Pf, mon = nav.xf[:], nav.Pf[:], nav.mon
    if not nav.cov_fault_done and t >= fl.cov_from:
        inject_covariance_fault(Pf, fl.cov_kind, nav)
    st = 0
    was_valid = mon[MON_POS_VALID] > 0.5
    n = sen.n_sum
    if n > 0:
        for j in range(3):
            sen.f_sum[j] /= n
            nav.w_mean[j] = sen.w_sum[j] / n
        # An IMU sample taken at tick k covers the tick before it (the thrust that acted
        # then), so the samples of ticks k-d+1..k span exactly this step's period. The one of
        # tick 0 covers the time before the run: the filter starts at t = 0 and does not
        # predict with it (harmless when the run starts at rest, a period's lead otherwise).
        if t > 0.0:
            st |= fused_predict(kind, xf, Pf, mon, sen.f_sum, nav.w_mean, dt_fus, fc, fws)
        sen.f_sum[:] = 0.0
        sen.w_sum[:] = 0.0
        sen.n_sum = 0
    # Only 3-D fixes are fused (PX4 EKF2 and ArduPilot EKF3 refuse a fix type below 3).
    if sen.gps_fresh and sen.gps_fix and sen.fix_type >= 3:
        st |= gnss_checks_fused(t, rc, fc, fws, sen, nav, ev)
    sen.gps_fresh = False
    st |= fused_source_updates(rc, fc, fws, srcs, nav)
    source_events(t, srcs, ev)
    if st & REPAIRED:
        record(ev, EV_COV_REPAIRED, t, 2.0)
    if st & UPDATE_SKIPPED:
        record(ev, EV_UPDATE_SKIPPED, t, 2.0)
    if st & POS_REJECTED:
        record(ev, EV_GNSS_REJECTED, t, mon[MON_POS_TEST_RATIO])
    if st & POS_RESET:
        record(ev, EV_POSITION_RESET, t, 0.0)
    valid = mon[MON_POS_VALID] > 0.5
    if was_valid and not valid:
        record(ev, EV_POSITION_INVALID, t, mon[MON_T_SINCE_POS_S])
    elif valid and not was_valid:
        record(ev, EV_POSITION_VALID, t, 0.0)
    fused_nav_state(xf, nav.w_mean, nav.nav)
    if not valid:
        new = MODE_FAILSAFE
    elif sen.gps_fix:
        new = MODE_GPS
    else:
        new = MODE_ACCEL
    if new != nav.mode:
        if new == MODE_FAILSAFE:
            copy_into(nav.hold, nav.nav[0:3])
            nav.t_failsafe = t
        nav.mode = new
        record(ev, EV_MODE_SWITCH, t, float(new))
    if not _all_finite(xf) and ev.count[2] == 0:
        end_run(ev, EV_ESTIMATOR_DIVERGED, t, 0.0)
    nees_groups(xf, Pf, FUSED_NEES_INDEX, veh.x, nav.nees)


@jit_stage_once
def estimate_raw(sen, nav) -> None:
    """Without the UKF the controller acts on the raw measurements of the active mode."""
    gps = nav.mode == MODE_GPS
    for j in range(3):
        nav.nav[j] = sen.gps_pos[j] if gps else nav.dr_pos[j]
        nav.nav[3 + j] = sen.gyro_att[j]
        nav.nav[6 + j] = sen.gps_vel[j] if gps else nav.dr_vel[j]
        nav.nav[9 + j] = sen.gyro_rate[j]


@jit_stage_once
def estimate_paper(
    t: float, rc: RunConsts, vp: VehicleConsts, air_model: AeroConsts, uc: UKFConsts,
    ws: UKFWorkspace, fl: FaultConsts, srcs: SourceBank, veh, sen, nav, ev: EventLog,
    sources: bool,
) -> None:  # fmt: skip
    """3. estimate, the paper's way, on an estimator tick: the UKF step (eqs. 32-34) between
    :func:`begin_paper_ukf_step` and :func:`end_paper_ukf_step`; ``sources``, a constant of
    the loop's variant, fuses the measurement sources too. Called on estimator ticks only:
    each call of an inlined stage counts a reference to every array it is given."""
    # Sliced: a record's array fields are typed with their shape, and the 12- and 15-state
    # filters would otherwise compile the whole UKF twice (as a literal True or False would:
    # ``inertial`` is a run-time bool).
    inertial = begin_paper_ukf_step(uc, nav)
    if inertial:
        x, P = nav.xa[:], nav.Pa[:]
    else:
        x, P = nav.x[:], nav.P[:]
    if not nav.cov_fault_done and t >= fl.cov_from:
        # faults.covariance corrupts P before the step it falls in; the prediction's Cholesky
        # check then repairs it (covariance_repaired).
        inject_covariance_fault(P, fl.cov_kind, nav)
    paper_ukf_step(
        x, P, t, rc.est_div * rc.dt, rc.accel_source == ACCEL_FROM_ORACLE, rc.gps_cov_from_epoch,
        rc.gnss_corr_extra, vp, air_model, uc, ws, sen, nav, ev, inertial,
    )  # fmt: skip
    # With estimator.fuse_sources (rc.paper_sources, the constant ``sources``) the fresh
    # samples of the measurement sources follow (quadnav.navigation.update).
    paper_sources_step(x, P, t, srcs, uc, ws, ev, sources)
    end_paper_ukf_step(t, veh, sen, nav, ev)


class OwnEstimatorWork(NamedTuple):
    """A registered estimator's arrays in the loop (:mod:`quadnav.navigation.registry`): its
    own state and covariance, and the period's IMU and GNSS inputs handed to it."""

    x: np.ndarray
    P: np.ndarray
    imu: np.ndarray
    gnss: np.ndarray


@jit_stage
def own_estimator_inputs(t: float, rc: RunConsts, sen, imu: np.ndarray, gnss: np.ndarray) -> None:
    """The period's mean IMU sample and the latest GNSS fix, in the layouts of the estimators'
    interface (:mod:`quadnav.navigation.registry`), into ``imu`` and ``gnss``; the sums and
    the fix's freshness consumed as a fused filter consumes them (:func:`estimate_fused`)."""
    n = sen.n_sum
    # The sample of tick 0 covers the time before the run (estimate_fused): not handed on.
    use = n > 0 and t > 0.0
    for j in range(3):
        imu[I_FORCE + j] = sen.f_sum[j] / n if use else 0.0
        imu[I_RATE + j] = sen.w_sum[j] / n if use else 0.0
    imu[I_SAMPLES] = n if use else 0
    sen.f_sum[:] = 0.0
    sen.w_sum[:] = 0.0
    sen.n_sum = 0
    new = sen.gps_fresh and sen.gps_fix and sen.fix_type >= 3
    gnss[G_NEW] = 1.0 if new else 0.0
    R = np.empty((3, 3))
    gnss_fix_covariance(sen, rc.gnss_corr_extra, R)
    for a in range(3):
        gnss[G_POS + a] = sen.gps_pos[a]
        gnss[G_VEL + a] = sen.gps_vel[a]
        for b in range(3):
            gnss[G_POS_COV + 3 * a + b] = R[a, b]
            gnss[G_VEL_COV + 3 * a + b] = sen.gps_vel_cov[a, b]
    gnss[G_SATS] = sen.sats
    sen.gps_fresh = False


@jit_stage
def estimate_own(
    t: float, rc: RunConsts, key: str, consts, work: OwnEstimatorWork, veh, sen, nav,
    ev: EventLog,
) -> None:  # fmt: skip
    """3. estimate with a registered estimator (``key``, its compile key: a compile-time
    constant of the loop's variant): its inputs (:func:`own_estimator_inputs`), its step,
    then what the loop does after any estimator: the mode (GPS while the receiver has a fix,
    else accelerometer), a non-finite estimate ends the run, the NEES of what it claims
    against the truth. It writes ``nav.nav`` and ``nav.P`` (the common 12-state layout)."""
    own_estimator_inputs(t, rc, sen, work.imu, work.gnss)
    # Sliced: the record's fields as plain arrays, what the interface promises.
    estimator_step(
        key, t, rc.fus_div * rc.dt, work.imu, work.gnss, consts, work.x, work.P, nav.nav[:],
        nav.P[:],
    )  # fmt: skip
    after_own_estimate(t, veh, sen, nav, ev)


class EstimatorIO(NamedTuple):
    """What the loop shares with a registered estimator's step when the loop pauses for it
    (:func:`quadnav.sim.loop.interface_driver`): the period's IMU and GNSS inputs, and the
    wind of the tick it paused in [m/s, world] (a tick's wind is drawn once, so the tick
    resumes in the air it started in)."""

    imu: np.ndarray
    gnss: np.ndarray
    wind: np.ndarray


@jit_stage
def pause_for_estimate(t: float, rc: RunConsts, air, sen, io: EstimatorIO) -> None:
    """3. estimate, first half, with an estimator the loop pauses for: its inputs
    (:func:`own_estimator_inputs`) and the tick's wind, kept for the second half."""
    own_estimator_inputs(t, rc, sen, io.imu, io.gnss)
    io.wind[0], io.wind[1], io.wind[2] = air.wind_x, air.wind_y, air.wind_z


@jit_stage
def after_own_estimate(t: float, veh, sen, nav, ev: EventLog) -> None:
    """What the loop does after a registered estimator's step (:func:`estimate_own`): the
    mode (GPS while the receiver has a fix, else accelerometer), a non-finite estimate ends
    the run, the NEES of what it claims against the truth."""
    new = MODE_GPS if sen.gps_fix else MODE_ACCEL
    if new != nav.mode:
        nav.mode = new
        record(ev, EV_MODE_SWITCH, t, float(new))
    if not _all_finite(nav.nav) and ev.count[2] == 0:
        end_run(ev, EV_ESTIMATOR_DIVERGED, t, 0.0)
    nees_groups(nav.nav, nav.P, TRUTH_INDEX, veh.x, nav.nees)


# --------------------------------------------------------------------------------------------
# 4. control and 5. actuate


@jit_stage
def agent_reference(dt_ctrl: float, nav, ctl) -> None:
    """The reference moved by an agent's velocity set-point ``ctl.cmd`` over one control
    period: east, north, up [m/s, world] and yaw rate [rad/s].

    The position reference advances by ``cmd * dt`` but stays within ``ctl.max_lead_m`` of the
    *estimated* position on each axis (so it does not run away from a vehicle that cannot keep
    up) and above the ground; the yaw reference advances by the yaw rate.
    """
    ref, lim = ctl.ref, ctl.max_lead_m
    for j in range(3):
        lead = ref[j] + ctl.cmd[j] * dt_ctrl - nav.nav[j]
        ref[j] = nav.nav[j] + min(lim, max(-lim, lead))
    if ref[2] < 0.0:
        ref[2] = 0.0
    ref[3] = wrap_angle(ref[3] + ctl.cmd[3] * dt_ctrl)


def failsafe_emulation(t, dt, fs, nav, veh, ctl, ev, ref, emulate) -> bool:
    """:func:`quadnav.sim.failsafe.failsafe_step` when ``emulate`` (a compile-time constant:
    a scenario without a ``[failsafe]`` table does not compile the emulation), else False."""
    raise NotImplementedError("failsafe_emulation is called from compiled code only")


@overload(failsafe_emulation, prefer_literal=True)
def _failsafe_emulation(t, dt, fs, nav, veh, ctl, ev, ref, emulate):
    if not isinstance(emulate, types.BooleanLiteral):
        raise TypeError("failsafe_emulation: emulate must be a compile-time constant")
    if emulate.literal_value:
        return lambda t, dt, fs, nav, veh, ctl, ev, ref, emulate: failsafe_step(
            t, dt, fs, nav, veh, ctl, ev, ref
        )
    return lambda t, dt, fs, nav, veh, ctl, ev, ref, emulate: False


@jit_stage
def control_step(
    t: float, rc: RunConsts, vp: VehicleConsts, mc: MotorConsts, cc, knot_t: np.ndarray,
    knot_p: np.ndarray, nav, ctl, veh, ev: EventLog, emulate: bool, law: str,
) -> None:  # fmt: skip
    """The controller ``law`` (``control.law``, a compile-time constant of the loop's variant:
    :mod:`quadnav.control.registry`; the paper's PI-D, eqs. 22-31, by default) toward the path
    (or an agent's set-point, ``ctl.agent``), or a failsafe's set-point, then the mixer (eq. 16)
    turns U into motor speeds within their limits. With a ``[failsafe]`` table (``emulate``,
    also a compile-time constant) its emulation (:mod:`quadnav.sim.failsafe`) decides instead
    of ``modes.failsafe``; it may end the run (``landed``). The reference's velocity
    (``ctl.ref_vel``) is the path's slope, an agent's set-point, or zero where a failsafe holds
    (its descent rate while it descends)."""
    ref, ref_vel = ctl.ref, ctl.ref_vel
    dt_ctrl = rc.ctrl_div * rc.dt
    if rc.failsafe.kind != 0 and failsafe_emulation(
        t, dt_ctrl, rc.failsafe, nav, veh, ctl, ev, ref, emulate
    ):
        if ev.count[2] != 0:
            return
        ref_vel[:] = 0.0
    elif rc.failsafe.kind == 0 and nav.mode == MODE_FAILSAFE:
        # No trustworthy position: hold where the estimate last was, and descend.
        ref[0] = nav.hold[0]
        ref[1] = nav.hold[1]
        ref[2] = nav.hold[2]
        ref_vel[:] = 0.0
        if rc.failsafe_descend:
            ref[2] = max(0.0, nav.hold[2] - rc.failsafe_descent_mps * (t - nav.t_failsafe))
            if ref[2] > 0.0:
                ref_vel[2] = -rc.failsafe_descent_mps
    elif ctl.agent:
        agent_reference(dt_ctrl, nav, ctl)
        for j in range(3):
            ref_vel[j] = ctl.cmd[j]
    else:
        ctl.hint = reference_at(t, knot_t, knot_p, ctl.hint, ref[0:3])
        reference_velocity(knot_t, knot_p, ctl.hint, ref_vel)
    controller_step(
        law, ref, ref_vel, nav.nav, ctl.integral, dt_ctrl, ctl.saturated, cc, vp, ctl.u_cmd,
        ctl.att_des,
    )  # fmt: skip
    ctl.saturated = mix(ctl.u_cmd, vp, mc, veh.omega_cmd, veh.u_mix)
    ctl.steps += 1
    if ctl.saturated:
        ctl.steps_saturated += 1


@jit_stage_once
def actuate(
    t: float, rc: RunConsts, vp: VehicleConsts, mc: MotorConsts, fl: FaultConsts, veh
) -> None:
    """Motors follow their commands (first-order lag, or at once) and deliver U; a motor of
    ``faults.motor`` delivers its share of it (:func:`motor_fault`)."""
    if rc.motor_alpha > 0.0:
        motor_lag_step(veh.omega, veh.omega_cmd, rc.motor_alpha, mc, veh.omega)
        forces_to_inputs(veh.omega, vp, veh.u_del)
    else:
        copy_into(veh.omega, veh.omega_cmd)
        copy_into(veh.u_del, veh.u_mix)
    veh.rotor = rotor_sum(veh.omega)
    if fl.motor_from <= t < fl.motor_to:
        motor_fault(vp, fl.motor, fl.motor_efficiency, fl.motor_speed_factor, veh)


@jit_stage
def motor_fault(vp: VehicleConsts, m: int, efficiency: float, speed_factor: float, veh) -> None:
    """``faults.motor``, after :func:`actuate`: rotor ``m`` (0-based) makes ``efficiency``
    times its thrust and torque, those of a sound rotor at ``speed_factor = sqrt(efficiency)``
    times its speed (``veh.omega_eff``); a lost one (efficiency 0) stops."""
    if efficiency == 0.0:
        veh.omega[m] = 0.0
    copy_into(veh.omega_eff, veh.omega)
    veh.omega_eff[m] *= speed_factor
    forces_to_inputs(veh.omega_eff, vp, veh.u_del)
    veh.rotor = rotor_sum(veh.omega)


# --------------------------------------------------------------------------------------------
# 6. integrate and 7. log


@jit_stage
def step_true_dynamics(vp: VehicleConsts, air: AeroConsts, dt: float, veh) -> None:
    """``veh.nxt``: the true state ``veh.x`` a time step ``dt`` [s] on, by one RK4 step of the
    dynamics (eqs. 1-9, :func:`~quadnav.vehicle.dynamics.rk4_step`) with the motors' delivered
    inputs ``veh.u_del`` held and the air ``air`` (drag and the tick's wind).

    A function of its own although the loop calls it every tick: RK4 inlines the dynamics
    four times, and inlined into the loop that code would be compiled as part of the loop's
    own, the one compile of a first run that no second core can share
    (:mod:`quadnav.sim.compiling`). Called, it cost fig9 no measurable time (0.261-0.264 s
    before, 0.262 s after); a loop without the UKF pays more of it (README, Speed)."""
    rk4_step(veh.x, veh.u_del, veh.rotor, vp, air, dt, veh.nxt, veh.scratch)


@jit_inline
def contact_impulse(
    phi0: float, theta0: float, vx0: float, vy0: float, vz0: float, veh
) -> None:  # fmt: skip
    """Add a touch-down's change of the true state to what the next IMU sample must sense.

    The tick began airborne at roll, pitch ``phi0, theta0`` [rad] and velocity ``v0 = (vx0,
    vy0, vz0)`` [m/s, world] and ended at rest on the ground: level, stopped
    (:func:`integrate`). The sample that covers the tick reads a vehicle at rest
    (:func:`sense_imu`): no change of velocity and, but for the yaw rate it still senses,
    none of attitude. The ground's impulse did the rest, and an accelerometer and a gyro
    integrate it like any other force and rotation:

    * rotation ``d = Log(R0^T R1)`` [rad, body], ``R0 = R(phi0, theta0, psi)``, ``R1 = R(0, 0,
      psi)``, ``psi`` the yaw after the tick (the yaw's own motion is sensed through the
      rate): ``R1 = R0 Exp(d)``, how the filters integrate a gyro rate
      (:mod:`quadnav.navigation.fused`);
    * velocity ``dv = -v0`` [m/s, world], in the body frame ``Rm^T dv`` with ``Rm = R0
      Exp(d / 2)``: a rigid ground stops and levels the vehicle in no time, so when within
      that instant the impulse acts is not defined; the midpoint of the rotation is the
      symmetric choice and the one the filters' strapdown step makes (the period's mean
      specific force rotated at ``R Exp(w dt / 2)``). At the end of the rotation instead, a
      13 m/s slide stopped while levelling from 31 degrees of roll and of pitch put 4.8 m/s
      into the filters' vertical velocity (``threat-spoofing``, fused-ekf, seed 114).

    Without it the filters saw the vehicle stop at touch-down without any force that stopped
    it: their vertical velocity kept the descent rate (0.5 m/s against a 0.03 m/s standard
    deviation on ``threat-jamming``) and the controller, holding what it took for a vehicle
    at rest, climbed at that rate (docs/consistency.md)."""
    psi = veh.x[5]
    R0 = _rot_euler(phi0, theta0, psi)
    d = _rot_log(_mul_tn(R0, _rot_euler(0.0, 0.0, psi)))
    Rm = _mul(R0, _rot_exp(0.5 * d[0], 0.5 * d[1], 0.5 * d[2]))
    dv = _app_t(Rm, -vx0, -vy0, -vz0)
    for j in range(3):
        veh.contact_dv[j] += dv[j]
        veh.contact_rot[j] += d[j]
    veh.contact_pending = True


@jit_inline
def integrate(
    rc: RunConsts, vp: VehicleConsts, air: AeroConsts, obstacles: np.ndarray, x0: np.ndarray,
    veh, nav,
) -> tuple:  # fmt: skip
    """One RK4 step of the true dynamics, ground contact, and the checks that end a run.

    Returns ``(end_code, value)``: 0 while the flight goes on, else the event that ends it.
    """
    x = veh.x
    # the tick's start, for what a contact changes (contact_impulse)
    was_on_ground = veh.on_ground
    phi0, theta0, vx0, vy0, vz0 = x[3], x[4], x[6], x[7], x[8]
    step_true_dynamics(vp, air, rc.dt, veh)
    copy_into(x, veh.nxt)
    for j in range(4):
        nav.u_sum[j] += veh.u_mix[j]
    nav.rotor_sum += veh.rotor
    nav.n_u += 1
    if x[2] > 0.5:
        veh.airborne = True
    veh.on_ground = False
    if x[2] <= 0.0:
        # Ground contact: a flat, rigid ground. A fast touchdown after take-off is a crash.
        crash = veh.airborne and -x[8] > rc.crash_speed
        speed = -x[8]
        if not veh.touched:  # the first contact since the failsafe looked: the touch-down
            veh.touchdown_mps = max(speed, 0.0)
        veh.touched = True
        if x[8] <= 0.0:
            veh.on_ground = True
            x[2] = 0.0
            for j in (3, 4, 6, 7, 8, 9, 10):
                x[j] = 0.0
            if not was_on_ground:  # a touch-down: the ground stopped a moving vehicle
                contact_impulse(phi0, theta0, vx0, vy0, vz0, veh)
        if crash:
            return EV_CRASH, speed
    dist = math.hypot(x[0] - x0[0], x[1] - x0[1])
    if not _all_finite(x):
        return EV_NONFINITE, 0.0
    if dist > rc.max_distance:
        return EV_DIVERGED, dist
    if abs(x[3]) > rc.max_tilt or abs(x[4]) > rc.max_tilt:
        return EV_LOSS_OF_CONTROL, max(abs(x[3]), abs(x[4]))
    if obstacles.shape[0] > 0:
        hit = obstacle_containing(x, obstacles)
        if hit >= 0:
            return EV_COLLISION, float(hit)
    return NO_EVENT, 0.0


@jit_stage
def obstacle_containing(pos: np.ndarray, obstacles: np.ndarray) -> int:
    """Index of the obstacle (row of the ``(m, 7)`` array) that ``pos`` is inside, or -1."""
    for i in range(obstacles.shape[0]):
        o = obstacles[i]
        if o[0] <= pos[0] <= o[1] and o[2] <= pos[1] <= o[3] and o[4] <= pos[2] <= o[5]:
            return i
    return -1


@jit_stage
def log_row(
    buf: LogBuffers, i: int, t: float, rc: RunConsts, veh, sen,
    nav, ctl,
) -> None:  # fmt: skip
    """Row ``i`` of the log: the state at ``t`` and the decisions taken at ``t``."""
    buf.time[i] = t
    copy_into(buf.state[i], veh.x)
    copy_into(buf.nav[i], nav.nav)
    copy_into(buf.ref[i], ctl.ref)
    buf.mode[i] = nav.mode
    buf.sats[i] = sen.sats
    buf.nis[i] = nav.nis
    buf.nis_dof[i] = nav.nis_dof
    for j in range(3):
        buf.nees[i, j] = nav.nees[j]
    if rc.lean_log:  # what the metrics do not read has no rows (make_buffers(lean=True))
        return
    for j in range(N_STATE):
        buf.cov_diag[i, j] = np.nan
    if rc.strategy == STRATEGY_FUSED_UKF or rc.strategy == STRATEGY_FUSED_EKF:
        # fused 15-state: position, velocity, attitude map across
        P = nav.Pf
        for j in range(3):
            buf.cov_diag[i, j] = P[I_POS + j, I_POS + j]
            buf.cov_diag[i, 6 + j] = P[I_VEL + j, I_VEL + j]
            buf.cov_diag[i, 3 + j] = P[I_ATT + j, I_ATT + j]
        for a in range(min(P.shape[0] - N_FUSED, MAX_AID)):
            buf.aid_x[i, a] = nav.xf[N_FUSED + a]
            buf.aid_var[i, a] = P[N_FUSED + a, N_FUSED + a]
    elif rc.ukf_enabled or rc.strategy == STRATEGY_OWN:  # 12 states in the same order
        for j in range(N_STATE):
            buf.cov_diag[i, j] = nav.P[j, j]
    copy_into(buf.att_des[i], ctl.att_des)
    buf.hdop[i] = sen.hdop
    buf.eph[i] = sen.eph
    buf.epv[i] = sen.epv
    copy_into(buf.omega[i], veh.omega)
    copy_into(buf.u[i], veh.u_del)
    buf.cn0[i] = sen.cn0
    buf.fix_type[i] = sen.fix_type
