"""Autopilot failsafes on the loss of a valid position, emulated (the ``[failsafe]`` table).

What PX4 and ArduPilot do when their estimator can no longer vouch for the horizontal
position, reduced to the decisions that move the vehicle: when the position counts as lost,
when it is trusted again, and which set-point the position controller then flies. Off by
default (``kind = "none"``): a scenario without the table flies bit for bit as before, and the
control stage pays one boolean test per control tick. ``docs/failsafes.md`` gives every
parameter's source and what is not modelled.

**What "valid position" means**, from what the flight computer has (never the truth):

* fused strategies (``fused-ekf``, ``fused-ukf``): ``t_noaid``, the time since the filter last
  accepted (or reset to) a GNSS position (``MON_T_SINCE_POS_S``), and the horizontal position
  accuracy ``eph = sqrt(P_xx + P_yy)`` [m] of its covariance (PX4's ``eph``); ArduPilot's EKF
  "variances" are the square roots of the last GNSS innovation test ratios (position,
  velocity), as EKF3 reports them;
* the paper's switching: ``t_noaid`` is the time spent out of GPS mode (accelerometer mode is
  inertial dead reckoning); it has no ``eph`` or test ratio, so only the time-outs apply.

"Dead reckoning" (ArduPilot's trigger, and the survival metric's distance) is the navigation
mode not being GPS: the estimator has no GNSS source.

**PX4** (``kind = "px4"``; commander's position checks and failsafe state machine):

1. the check fails while ``t_noaid > EKF2_NOAID_TOUT`` or ``eph > COM_POS_FS_EPH``; after
   ``COM_POS_FS_DELAY`` of continuous failure the position is invalid and the failsafe fires;
2. action: Hold (the estimated position and altitude at the trigger) for ``COM_FAIL_ACT_T``,
   then Land: descend at ``MPC_LAND_SPEED`` over the held point until touch-down;
3. probation: an invalid position is trusted again only after passing the check continuously
   for the probation time, which starts at ``COM_POS_FS_PROB``, grows by ``COM_POS_FS_GAIN``
   seconds per second of failure and shrinks by one second per second of valid position
   (bounded to 1..100 s). Re-trusted during Hold, the vehicle resumes its path (at the
   reference's current time); a Land once begun is not cancelled.

**ArduPilot** (``kind = "ardupilot"``; Copter's dead-reckoning and EKF failsafes):

1. dead-reckoning failsafe (``FS_DR_ENABLE``), at the first control tick without a GNSS source:
   ``"rtl"`` flies the last known bearing home (from the estimate at the trigger to the
   take-off point, at ``WPNAV_SPEED``, at the current altitude) and lands there; ``"land"``
   lands where it is; ``"disabled"`` flies on;
2. EKF failsafe (``FS_EKF_ACTION``): after ``FS_DR_TIMEOUT`` of dead reckoning (position lost),
   or when the variances stay over ``FS_EKF_THRESH`` (velocity over twice it, or velocity and
   position over it) for 1 s (a counter up while over, down while not, as ``ekf_check`` counts
   ten 10 Hz checks); ``"land"``: descend at ``LAND_SPEED`` where it is; ``"althold"``: hold
   the estimated position and altitude; ``"report"``: an event only.

Each decision is an event of the result (``failsafe`` with the trigger code,
``failsafe_action`` with the action code, ``failsafe_cleared``), and touch-down during a Land
ends the run with ``landed`` (the touch-down speed [m/s] as its value) unless it came faster
than ``safety.crash_speed_mps``, which the ground contact reports as a crash first. The land
detector is ideal: touch-down is the first ground contact of the dynamics since the previous
control tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ..navigation.fused import I_POS, MON_POS_TEST_RATIO, MON_T_SINCE_POS_S, MON_VEL_TEST_RATIO
from ..navigation.modes import MODE_GPS
from ..validation import ScenarioError, check_choice, check_range
from .results import EVENT_CODES

#: ``failsafe.kind``.
KINDS = ("none", "px4", "ardupilot")
FS_NONE, FS_PX4, FS_ARDUPILOT = 0, 1, 2
#: ``failsafe.fs_ekf_action`` (ArduPilot ``FS_EKF_ACTION`` 0 report only, 1 Land, 2 AltHold).
EKF_ACTIONS = ("report", "land", "althold")
#: ``failsafe.fs_dr_enable`` (ArduPilot ``FS_DR_ENABLE`` 0 disabled, 1 Land, 2 RTL).
DR_ACTIONS = ("disabled", "land", "rtl")

#: Phases of the failsafe (``CTRL_STATE.fs_phase``).
PH_NORMAL, PH_HOLD, PH_LAND, PH_HOME = 0, 1, 2, 3
#: Value of a ``failsafe_action`` event: the phase it starts.
ACTION_NAMES = {PH_HOLD: "hold", PH_LAND: "land", PH_HOME: "dead_reckon_home"}
#: Value of a ``failsafe`` event: what fired.
TRIG_PX4_POSITION, TRIG_AP_DEAD_RECKONING, TRIG_AP_EKF_VARIANCE, TRIG_AP_POSITION_LOST = 1, 2, 3, 4
TRIGGER_NAMES = {
    TRIG_PX4_POSITION: "px4_position_loss",
    TRIG_AP_DEAD_RECKONING: "ardupilot_dead_reckoning",
    TRIG_AP_EKF_VARIANCE: "ardupilot_ekf_variance",
    TRIG_AP_POSITION_LOST: "ardupilot_dead_reckoning_timeout",
}

EV_FAILSAFE = np.int64(EVENT_CODES["failsafe"])
EV_FAILSAFE_ACTION = np.int64(EVENT_CODES["failsafe_action"])
EV_FAILSAFE_CLEARED = np.int64(EVENT_CODES["failsafe_cleared"])
EV_LANDED = np.int64(EVENT_CODES["landed"])

#: PX4 bounds the probation time to 1..100 s (commander ``POSVEL_PROBATION_MIN/MAX``).
PROBATION_MIN_S, PROBATION_MAX_S = 1.0, 100.0
#: ArduPilot's EKF check: ten failed 10 Hz checks (``EKF_CHECK_ITERATIONS_MAX``), 1 s.
EKF_CHECK_S = 1.0
#: Slack of the time comparisons [s]: sums of control periods are not exact in binary.
TOL_S = 1e-6


class FailsafeConsts(NamedTuple):
    """The ``[failsafe]`` table for the compiled loop (times [s], speeds [m/s])."""

    kind: int
    fused: bool
    noaid_s: float
    eph_m: float
    delay_s: float
    prob_s: float
    prob_gain: float
    act_delay_s: float
    px4_land_mps: float
    ekf_thresh: float
    ekf_action: int
    dr_action: int
    dr_timeout_s: float
    ap_land_mps: float
    rtl_speed_mps: float
    home_x: float
    home_y: float


@dataclass(frozen=True)
class FailsafeParams:
    """Emulated autopilot failsafe on the loss of a valid position (off by default).

    Parameter names are the autopilots' (lower case, with the unit appended); defaults are
    theirs (sources in ``docs/failsafes.md``).

    Parameters
    ----------
    kind : {"none", "px4", "ardupilot"}
        Which autopilot's behaviour to emulate; ``"none"``: no failsafe of this table (the
        fused filters' own ``modes.failsafe`` still applies).
    ekf2_noaid_tout_s : float
        PX4 ``EKF2_NOAID_TOUT``: longest time without GNSS position aiding before the
        horizontal position is invalid [s] (5 s).
    com_pos_fs_eph_m : float
        PX4 ``COM_POS_FS_EPH``: largest horizontal position accuracy ``eph`` accepted [m] (5 m;
        fused strategies only).
    com_pos_fs_delay_s : float
        PX4 ``COM_POS_FS_DELAY``: seconds the checks must fail before the failsafe fires (1 s).
    com_pos_fs_prob_s : float
        PX4 ``COM_POS_FS_PROB``: probation at take-off, seconds of passing checks before an
        invalid position is trusted again (30 s).
    com_pos_fs_gain : float
        PX4 ``COM_POS_FS_GAIN``: probation growth per second of failure (10).
    com_fail_act_t_s : float
        PX4 ``COM_FAIL_ACT_T``: Hold before the failsafe action (5 s; 0: land at once).
    mpc_land_speed_mps : float
        PX4 ``MPC_LAND_SPEED``: descent rate of Land [m/s] (0.7 m/s).
    fs_ekf_thresh : float
        ArduPilot ``FS_EKF_THRESH``: variance threshold of the EKF failsafe (0.8; 0 disables the
        variance check, the dead-reckoning time-out still applies).
    fs_ekf_action : {"land", "althold", "report"}
        ArduPilot ``FS_EKF_ACTION`` (1 Land, the default; 2 AltHold, emulated as a hold of the
        estimated position; 0 report only).
    fs_dr_enable : {"rtl", "land", "disabled"}
        ArduPilot ``FS_DR_ENABLE``: action when dead reckoning starts (2 RTL, the default).
    fs_dr_timeout_s : float
        ArduPilot ``FS_DR_TIMEOUT``: dead reckoning is trusted this long, then the EKF failsafe
        fires [s] (30 s).
    land_speed_mps : float
        ArduPilot ``LAND_SPEED``: final descent rate [m/s] (50 cm/s).
    wpnav_speed_mps : float
        ArduPilot ``WPNAV_SPEED`` (RTL's speed when ``RTL_SPEED = 0``) [m/s] (500 cm/s, the
        default of AC_WPNav before Copter 4.5, which raised it to 1000 cm/s).
    """

    kind: str = "none"
    ekf2_noaid_tout_s: float = 5.0
    com_pos_fs_eph_m: float = 5.0
    com_pos_fs_delay_s: float = 1.0
    com_pos_fs_prob_s: float = 30.0
    com_pos_fs_gain: float = 10.0
    com_fail_act_t_s: float = 5.0
    mpc_land_speed_mps: float = 0.7
    fs_ekf_thresh: float = 0.8
    fs_ekf_action: str = "land"
    fs_dr_enable: str = "rtl"
    fs_dr_timeout_s: float = 30.0
    land_speed_mps: float = 0.5
    wpnav_speed_mps: float = 5.0

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, KINDS)
        # Ranges of the autopilots' parameter metadata where they give one.
        check_range("ekf2_noaid_tout_s", self.ekf2_noaid_tout_s, 0.5, 10.0)
        check_range("com_pos_fs_eph_m", self.com_pos_fs_eph_m, 0.0, 1000.0)
        check_range("com_pos_fs_delay_s", self.com_pos_fs_delay_s, 1.0, 100.0)
        check_range("com_pos_fs_prob_s", self.com_pos_fs_prob_s, 1.0, 100.0)
        check_range("com_pos_fs_gain", self.com_pos_fs_gain, 0.0, 1000.0)
        check_range("com_fail_act_t_s", self.com_fail_act_t_s, 0.0, 25.0)
        check_range("mpc_land_speed_mps", self.mpc_land_speed_mps, 0.2, 10.0)
        check_range("fs_ekf_thresh", self.fs_ekf_thresh, 0.0, 1.0)
        check_choice("fs_ekf_action", self.fs_ekf_action, EKF_ACTIONS)
        check_choice("fs_dr_enable", self.fs_dr_enable, DR_ACTIONS)
        check_range("fs_dr_timeout_s", self.fs_dr_timeout_s, 0.0, 120.0)
        check_range("land_speed_mps", self.land_speed_mps, 0.3, 2.0)
        check_range("wpnav_speed_mps", self.wpnav_speed_mps, 0.2, 20.0)

    @property
    def enabled(self) -> bool:
        return self.kind != "none"

    def check_with(self, crash_speed_mps: float) -> None:
        """Cross-field check: a Land must touch down slower than a crash."""
        name, speed = (
            ("mpc_land_speed_mps", self.mpc_land_speed_mps)
            if self.kind == "px4"
            else ("land_speed_mps", self.land_speed_mps)
        )
        if self.enabled and speed >= crash_speed_mps:
            raise ScenarioError(
                name,
                f"= {speed:g} m/s lands no slower than safety.crash_speed_mps = "
                f"{crash_speed_mps:g}: every landing would be a crash",
            )

    def consts(self, fused: bool, home_xy: tuple[float, float]) -> FailsafeConsts:
        return FailsafeConsts(
            kind=KINDS.index(self.kind),
            fused=bool(fused),
            noaid_s=float(self.ekf2_noaid_tout_s),
            eph_m=float(self.com_pos_fs_eph_m),
            delay_s=float(self.com_pos_fs_delay_s),
            prob_s=float(self.com_pos_fs_prob_s),
            prob_gain=float(self.com_pos_fs_gain),
            act_delay_s=float(self.com_fail_act_t_s),
            px4_land_mps=float(self.mpc_land_speed_mps),
            ekf_thresh=float(self.fs_ekf_thresh),
            ekf_action=EKF_ACTIONS.index(self.fs_ekf_action),
            dr_action=DR_ACTIONS.index(self.fs_dr_enable),
            dr_timeout_s=float(self.fs_dr_timeout_s),
            ap_land_mps=float(self.land_speed_mps),
            rtl_speed_mps=float(self.wpnav_speed_mps),
            home_x=float(home_xy[0]),
            home_y=float(home_xy[1]),
        )


#: Fields the failsafe keeps in the controller's record (``quadnav.sim.stages.CTRL_STATE``).
STATE_FIELDS = [
    ("fs_phase", np.int64),  # PH_NORMAL, PH_HOLD, PH_LAND or PH_HOME
    ("fs_t_phase", np.float64),  # start of the phase [s]
    ("fs_p0", np.float64, 3),  # set-point origin of the phase [m, world]
    ("fs_dir", np.float64, 2),  # dead-reckon home: unit bearing to home (x, y)
    ("fs_home_m", np.float64),  # its distance [m]
    ("fs_fail_s", np.float64),  # PX4: time the checks have failed; ArduPilot: EKF-check counter
    ("fs_ok_s", np.float64),  # PX4: time the checks have passed while invalid
    ("fs_prob_s", np.float64),  # PX4: current probation time
    ("fs_invalid", np.bool_),  # PX4: position invalid (until probation passes)
    ("fs_t_noaid", np.float64),  # paper switching: time out of GPS mode [s]
    ("fs_dr", np.bool_),  # ArduPilot: dead reckoning
    ("fs_t_dr", np.float64),  # its start [s]
    ("fs_ekf_fired", np.bool_),  # ArduPilot: the EKF failsafe has fired
]


@jit
def _note(ev, kind: int, t: float, value: float, final: bool) -> None:
    """An event, with :func:`quadnav.sim.stages.record`'s contract (the last slot is kept for
    the event that ends the run; ``final`` is one)."""
    n = ev.count[0]
    if final or n < ev.kind.shape[0] - 1:
        ev.kind[n] = kind
        ev.time[n] = t
        ev.value[n] = value
        ev.count[0] = n + 1
    ev.count[1] += 1
    if final:
        ev.count[2] = kind


@jit
def _start(phase: int, t: float, x: float, y: float, z: float, ctl, ev) -> None:
    """Begin an action: its set-point origin and its event."""
    ctl.fs_phase = phase
    ctl.fs_t_phase = t
    ctl.fs_p0[0] = x
    ctl.fs_p0[1] = y
    ctl.fs_p0[2] = z
    _note(ev, EV_FAILSAFE_ACTION, t, float(phase), False)


@jit
def _px4(t: float, dt: float, fc: FailsafeConsts, t_noaid: float, eph: float, nav, ctl, ev):
    """PX4's position check with delay and probation, and its Hold-then-Land."""
    ok = t_noaid <= fc.noaid_s + TOL_S and (not fc.fused or eph <= fc.eph_m)
    if not ctl.fs_invalid:
        if ok:
            ctl.fs_fail_s = 0.0
            ctl.fs_prob_s = max(PROBATION_MIN_S, ctl.fs_prob_s - dt)
        else:
            ctl.fs_fail_s += dt
            if ctl.fs_fail_s >= fc.delay_s - TOL_S:
                ctl.fs_invalid = True
                ctl.fs_ok_s = 0.0
                if ctl.fs_phase == PH_NORMAL:
                    _note(ev, EV_FAILSAFE, t, float(TRIG_PX4_POSITION), False)
                    p = nav.nav
                    _start(PH_HOLD, t, p[0], p[1], p[2], ctl, ev)
    elif ok:
        ctl.fs_ok_s += dt
        if ctl.fs_ok_s >= ctl.fs_prob_s - TOL_S:
            ctl.fs_invalid = False
            ctl.fs_fail_s = 0.0
            if ctl.fs_phase == PH_HOLD:  # a Land once begun goes on
                ctl.fs_phase = PH_NORMAL
                _note(ev, EV_FAILSAFE_CLEARED, t, ctl.fs_prob_s, False)
    else:
        ctl.fs_ok_s = 0.0
        ctl.fs_prob_s = min(PROBATION_MAX_S, ctl.fs_prob_s + fc.prob_gain * dt)
    if ctl.fs_phase == PH_HOLD and t - ctl.fs_t_phase >= fc.act_delay_s - TOL_S:
        p0 = ctl.fs_p0
        _start(PH_LAND, t, p0[0], p0[1], p0[2], ctl, ev)


@jit
def _ardupilot_dead_reckoning(t: float, fc: FailsafeConsts, dead_reckoning: bool, nav, ctl, ev):
    """The dead-reckoning failsafe: on its start, fly the bearing home (or land)."""
    if dead_reckoning and not ctl.fs_dr:
        ctl.fs_dr = True
        ctl.fs_t_dr = t
        if ctl.fs_phase == PH_NORMAL and fc.dr_action != 0:
            _note(ev, EV_FAILSAFE, t, float(TRIG_AP_DEAD_RECKONING), False)
            p = nav.nav
            if fc.dr_action == 2:
                # The last known bearing: from the estimate now to home, kept fixed.
                dx, dy = fc.home_x - p[0], fc.home_y - p[1]
                dist = math.hypot(dx, dy)
                ctl.fs_home_m = dist
                ctl.fs_dir[0] = dx / dist if dist > 0.0 else 0.0
                ctl.fs_dir[1] = dy / dist if dist > 0.0 else 0.0
                _start(PH_HOME, t, p[0], p[1], p[2], ctl, ev)
            else:
                _start(PH_LAND, t, p[0], p[1], p[2], ctl, ev)
    elif not dead_reckoning:
        ctl.fs_dr = False


@jit
def _ardupilot(
    t: float, dt: float, fc: FailsafeConsts, dead_reckoning: bool, pos_var: float,
    vel_var: float, nav, ctl, ev,
) -> None:  # fmt: skip
    """ArduPilot Copter: the dead-reckoning failsafe, then the EKF failsafe on its time-out or
    on the variances; RTL lands once home."""
    _ardupilot_dead_reckoning(t, fc, dead_reckoning, nav, ctl, ev)
    th = fc.ekf_thresh
    over = th > 0.0 and (vel_var >= 2.0 * th or (vel_var >= th and pos_var >= th))
    ctl.fs_fail_s = ctl.fs_fail_s + dt if over else max(0.0, ctl.fs_fail_s - dt)
    lost = ctl.fs_dr and t - ctl.fs_t_dr >= fc.dr_timeout_s - TOL_S
    if (lost or ctl.fs_fail_s >= EKF_CHECK_S - TOL_S) and not ctl.fs_ekf_fired:
        ctl.fs_ekf_fired = True
        trigger = TRIG_AP_POSITION_LOST if lost else TRIG_AP_EKF_VARIANCE
        _note(ev, EV_FAILSAFE, t, float(trigger), False)
        p = nav.nav
        if fc.ekf_action == 1 and ctl.fs_phase != PH_LAND:
            _start(PH_LAND, t, p[0], p[1], p[2], ctl, ev)
        elif fc.ekf_action == 2 and ctl.fs_phase != PH_LAND:
            _start(PH_HOLD, t, p[0], p[1], p[2], ctl, ev)
    if ctl.fs_phase == PH_HOME:
        if fc.rtl_speed_mps * (t - ctl.fs_t_phase) >= ctl.fs_home_m:
            _start(PH_LAND, t, fc.home_x, fc.home_y, ctl.fs_p0[2], ctl, ev)


@jit
def failsafe_step(t: float, dt: float, fc: FailsafeConsts, nav, veh, ctl, ev, ref) -> bool:
    """One control tick of the failsafe: check the position, take decisions, and write the
    set-point ``ref`` [m, world] if the failsafe flies the vehicle (returns True then).

    Set-points: Hold ``p0``; Land ``(p0_x, p0_y, p0_z - v_land (t - t0))``, descending until
    touch-down (the reference goes below the ground so the descent never stalls above it);
    dead-reckon home ``p0 + d min(V (t - t0), |home - p0|)`` at altitude ``p0_z``, ``d`` the
    unit bearing, ``V`` the RTL speed. ``dt`` is the control period [s].
    """
    # Touch-down: a ground contact since the last control tick (the rotors may lift the
    # vehicle a hair off the ground again before this tick: a gust on the airframe's drag).
    touched = veh.touched
    veh.touched = False
    if ctl.fs_phase != PH_NORMAL and touched and veh.airborne:
        # Down (from a Land, or a hold over a drifted altitude estimate): the flight is over.
        _note(ev, EV_LANDED, t, veh.touchdown_mps, True)
        return True
    if nav.mode == MODE_GPS:
        ctl.fs_t_noaid = 0.0
    else:
        ctl.fs_t_noaid += dt
    if fc.fused:
        mon, P = nav.mon, nav.Pf
        t_noaid = mon[MON_T_SINCE_POS_S]
        eph = math.sqrt(max(0.0, P[I_POS, I_POS] + P[I_POS + 1, I_POS + 1]))
        pos_var = math.sqrt(max(0.0, mon[MON_POS_TEST_RATIO]))
        vel_var = math.sqrt(max(0.0, mon[MON_VEL_TEST_RATIO]))
    else:
        t_noaid, eph, pos_var, vel_var = ctl.fs_t_noaid, 0.0, 0.0, 0.0
    if fc.kind == FS_PX4:
        _px4(t, dt, fc, t_noaid, eph, nav, ctl, ev)
    else:
        _ardupilot(t, dt, fc, nav.mode != MODE_GPS, pos_var, vel_var, nav, ctl, ev)
    phase = ctl.fs_phase
    if phase == PH_NORMAL:
        return False
    p0 = ctl.fs_p0
    ref[0], ref[1], ref[2] = p0[0], p0[1], p0[2]
    if phase == PH_LAND:
        v = fc.px4_land_mps if fc.kind == FS_PX4 else fc.ap_land_mps
        ref[2] = p0[2] - v * (t - ctl.fs_t_phase)
    elif phase == PH_HOME:
        s = min(fc.rtl_speed_mps * (t - ctl.fs_t_phase), ctl.fs_home_m)
        ref[0] = p0[0] + ctl.fs_dir[0] * s
        ref[1] = p0[1] + ctl.fs_dir[1] * s
    return True
