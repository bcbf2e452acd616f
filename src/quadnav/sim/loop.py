"""The closed loop: the loop body over the stages, and the :func:`simulate` entry point.

Order within each physics tick ``k`` (time ``t = k / physics.rate_hz``), written down once
(each step is a function of :mod:`quadnav.sim.stages`):

1. **sense** -- sensors whose rate divides the tick produce a sample: IMU
   (:func:`~quadnav.sim.stages.sense_imu`), GPS epoch (``gnss_fix_simple`` or
   ``gnss_fix_geometry``), gyroscope (``sense_gyro``), and with a fused filter (or the
   paper's UKF with ``estimator.fuse_sources``) the scenario's measurement sources, the
   barometer for one (``sense_sources``, :mod:`quadnav.navigation.sources`);
2. **select mode** -- on a GPS epoch the paper's selector picks GPS or accelerometer mode from
   the satellite count (``select_mode_paper``); each accelerometer sample advances dead
   reckoning (``accelerometer_sample``). The fused filters choose their mode themselves;
3. **estimate** -- on an estimator tick the paper's UKF (``estimate_paper``), a fused filter
   (``estimate_fused``) or an estimator on the estimators' interface (``estimate_own``,
   :mod:`quadnav.navigation.registry`; one registered from outside the package is called
   where the loop pauses for it, :func:`interface_driver`) predicts and corrects (GNSS,
   then the sources' fresh samples, whose gate rejections become events:
   ``source_events``), and the NEES of its estimate is taken against the truth; without the
   paper's UKF the navigation state is the raw measurements (``estimate_raw``);
4. **control** -- on a control tick the controller (``control.law``: the paper's PI-D by
   default) computes U1..U4 from the navigation state and the mixer turns them into motor
   commands (``control_step``);
5. **actuate** -- the motors follow their commands and deliver U (``actuate``);
6. **log** -- on a log tick the state at ``t`` and the decisions taken at ``t`` are recorded
   (``log_row``: before integrating, so each row is consistent in time; a campaign's lean
   log, ``RunConsts.lean_log``, records only what the metrics read);
7. **integrate** -- one RK4 step of the true dynamics, then ground contact and the checks that
   may end the run with an event (``integrate``).
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import math
import types
from typing import NamedTuple

import numba
import numpy as np

from .._jit import jit_nogil, jit_stage_once
from ..control.registry import compile_key, is_builtin_key
from ..frames import N_STATE
from ..navigation.fused import (
    N_FUSED,
    FusionConsts,
    FusionWorkspace,
    correlated_inflation,
    initial_fused_state,
    make_fusion_workspace,
)
from ..navigation.paper_ukf import STRATEGIES as ESTIMATION_STRATEGIES
from ..navigation.paper_ukf import UKFConsts, UKFWorkspace, make_workspace
from ..navigation.registry import (
    FUSED_FAMILY,
    GNSS_WIDTH,
    IMU_WIDTH,
    INTERFACE_FAMILY,
    PAPER_FAMILY,
    estimator_step,
    get_estimator,
    is_builtin_estimator_key,
)
from ..navigation.sources import plan_sources, sense_sources, source_streams
from ..navigation.sources.outside import stream_index as source_stream_index
from ..noise import run_generator, stream_key
from ..progress import RunProgress, StopOnInterrupt, label_compiles
from ..sensors.basic import AccelConsts, accel_bias, basic_noise
from ..sensors.gnss import GNSSConsts, gnss_noise_consts, gnss_sky
from ..sensors.imu import IMUNoise, imu_noise
from ..validation import ScenarioError, check_seed
from ..vehicle.dynamics import AeroConsts, VehicleConsts, still_air, with_wind
from ..vehicle.mixer import MotorConsts
from ..vehicle.motors import motor_lag_factor
from ..vehicle.wind import WIND_STILL, air_at, wind_consts
from .compiling import compile_kernel, type_only, typing_only
from .faults import fault_consts, fault_window, gnss_drop_epochs, gust_rows, imu_bias_step
from .results import SimulationResult
from .scenarios import RATED_SECTIONS, Scenario, load_scenario
from .stages import (
    C_ACC,
    C_CTRL,
    C_EST,
    C_FUS,
    C_GPS,
    C_GYRO,
    C_IMU,
    C_LOG,
    EV_INTERRUPTED,
    STRATEGY_OWN,
    EstimatorIO,
    EventLog,
    LogBuffers,
    OwnEstimatorWork,
    RunConsts,
    RunInputs,
    accelerometer_sample,
    actuate,
    after_own_estimate,
    control_step,
    due,
    end_run,
    estimate_fused,
    estimate_own,
    estimate_paper,
    estimate_raw,
    fused_source_updates,
    integrate,
    log_row,
    make_buffers,
    make_states,
    pause_for_estimate,
    select_mode_paper,
    sense_gnss,
    sense_gyro,
    sense_imu,
)
from .threats import NO_THREAT, CustomThreat, get_threat, is_builtin_threat_key
from .tuning import (
    ACCEL_SOURCES,
    accelerometer_mode_source,
    attitude_source,
    fused_sensor_noise,
    imu_read,
    paper_ukf_sensor_noise,
)

#: Random streams, each a child of ``SeedSequence(seed)`` at a fixed index (``spawn_key``): the
#: loop's own streams, the measurement sources' from :data:`SOURCE_STREAM_FIRST` in registry
#: order (a new source takes the next index), later streams at their own index past the sources'
#: range. Adding a stream or a source never changes another stream's numbers, and so never
#: changes a run flown without it.
STREAM_INDEX = {
    name: i
    for i, name in enumerate(("gps", "gyro", "accelerometer", "imu", "gnss", "wind", "alignment"))
}
SOURCE_STREAM_FIRST = len(STREAM_INDEX)
#: First index after the sources' range (room for 57 sources).
LATER_STREAM_FIRST = 64
STREAM_INDEX.update({name: SOURCE_STREAM_FIRST + j for j, name in enumerate(source_streams())})
assert len(STREAM_INDEX) <= LATER_STREAM_FIRST, "more sources than stream indices reserved"
STREAM_INDEX["gnss_threats"] = LATER_STREAM_FIRST  # faults.gnss_intermittent's random drops
STREAM_INDEX["threat"] = LATER_STREAM_FIRST + 1  # a registered threat's (its start's rng)
STREAMS = tuple(STREAM_INDEX)

__all__ = [
    "LogBuffers",
    "LoopConsts",
    "LoopState",
    "estimator_arguments",
    "make_buffers",
    "make_clock",
    "prepare",
    "run_prepared",
    "simulate",
]


class LoopConsts(NamedTuple):
    """What the loop reads and a run never changes: one record per block (the kernel's first
    argument, :func:`kernel_call`)."""

    run: RunConsts  # rates, switches and figures the stages share (quadnav.sim.stages)
    vehicle: VehicleConsts  # the airframe (quadnav.vehicle.dynamics)
    motors: MotorConsts  # the mixer and motors (quadnav.vehicle.mixer)
    controller: tuple  # control.law's constants (quadnav.control.registry)
    estimator: tuple  # the estimator's constants (estimator_arguments)
    accelerometer: AccelConsts  # the paper's accelerometer mode (quadnav.sensors.basic)
    gnss: GNSSConsts  # the geometry receiver (quadnav.sensors.gnss)
    airframe: AeroConsts  # the airframe's drag; the wind is drawn from inputs.wind each tick
    air_model: AeroConsts  # the paper UKF's model of the air
    threat: CustomThreat  # a registered GNSS threat's window and constants (quadnav.sim.threats)


class LoopState(NamedTuple):
    """What the loop changes (the kernel's third argument): each block's state bundle (a
    1-element record array, :mod:`quadnav.bundles`), the estimator's work arrays, the event
    log, the log buffers and the ``clock`` it shares with its caller (:func:`make_clock`)."""

    vehicle: np.ndarray  # VEHICLE_STATE
    sensors: np.ndarray  # SENSOR_STATE
    navigation: np.ndarray  # NAV_STATE
    control: np.ndarray  # CTRL_STATE
    estimator: tuple  # the estimator's work arrays (estimator_arguments)
    events: EventLog
    log: LogBuffers
    # (6,) int64: CLOCK_PROGRESS, CLOCK_STOP, CLOCK_TICK, CLOCK_LOGGED, CLOCK_DONE,
    # CLOCK_PAUSED
    clock: np.ndarray


class KernelKey(NamedTuple):
    """What the loop is compiled for: the stages a scenario can use (:func:`kernel_key`).

    The fields are closure constants of :func:`_make_kernel`: Numba prunes the branches that
    cannot run before it types the loop, and the stages take them as compile-time constants
    (``gnss_fix``, ``paper_sources_step``, ``failsafe_emulation`` in :mod:`quadnav.sim.stages`).
    A paper scenario does not compile the fused filters, a fused one not the paper's UKF, a
    registered estimator neither;
    without an IMU the strapdown sampling is left out, the simple receiver does without the
    satellite geometry and its ray casting, a paper UKF without sources without their update,
    a scenario without ``[failsafe]`` without the emulation. Each variant has its own cache
    entry and the stages keep theirs, so a second variant compiles the loop body and what only
    it uses (``benchmarks/bench_compile.py`` times a first run).
    """

    estimator: str  # the estimator's compile key (quadnav.navigation.registry): its family
    imu: bool  # a strapdown IMU is sampled (``imu.preset`` set and read: tuning.imu_read)
    geometry: bool  # GNSS from satellite geometry, not the paper's simple receiver
    paper_sources: bool  # the paper UKF fuses the measurement sources (estimator.fuse_sources)
    failsafe: bool  # an autopilot failsafe is emulated ([failsafe] kind, quadnav.sim.failsafe)
    controller: str  # control.law's compile key (quadnav.control.registry.compile_key)
    threat: str = NO_THREAT  # a registered GNSS threat's compile key (quadnav.sim.threats)


def kernel_key(rc: RunConsts, estimator: str, controller: str, threat: str) -> KernelKey:
    """The variant of the loop a run needs (``estimator``, ``controller``, ``threat``: the
    compile keys of its ``estimator.strategy``, ``control.law`` and registered threat,
    :mod:`quadnav.navigation.registry`, :func:`quadnav.control.registry.compile_key`,
    :mod:`quadnav.sim.threats`)."""
    return KernelKey(
        estimator=str(estimator),
        imu=bool(rc.imu_enabled),
        geometry=bool(rc.gnss_geometry),
        paper_sources=estimator == PAPER_FAMILY and bool(rc.paper_sources),
        failsafe=rc.failsafe.kind != 0,
        controller=str(controller),
        threat=str(threat),
    )


def _family(estimator: str) -> tuple[bool, bool, bool, bool]:
    """Whether the estimator's compile key is the paper's, the fused filters', another
    called in the loop (a built-in on the interface: ``eskf``), or the loop that pauses for
    an estimator registered from outside the package (:func:`interface_driver`)."""
    paper, fused = estimator == PAPER_FAMILY, estimator == FUSED_FAMILY
    paused = estimator == INTERFACE_FAMILY
    return paper, fused, not (paper or fused or paused), paused


def _make_kernel(
    ESTIMATOR: str, IMU: bool, GEOMETRY: bool, PAPER_SOURCES: bool, FAILSAFE: bool,
    CONTROLLER: str, THREAT: str = NO_THREAT, decorate=jit_nogil,
):  # fmt: skip
    """The loop body for the stages a scenario uses (the fields of :class:`KernelKey`, closure
    constants: plain values, or the loop is not cached). ``decorate``: :func:`type_stages`."""
    PAPER, FUSED, OWN, PAUSES = _family(ESTIMATOR)  # as the branches below read it

    @decorate
    def run_kernel(c: LoopConsts, inp: RunInputs, s: LoopState, n_steps: int) -> int:
        """Fly up to ``n_steps`` ticks from tick ``s.clock[CLOCK_TICK]``; returns the ticks run.
        ``c``: what the run never changes, a record per block; ``inp``: the run's inputs drawn
        or built before it; ``s``: what the loop changes, its ``clock`` shared with the caller
        (:func:`make_clock`, which says what each slot holds)."""
        # Each block's record, and below the run's input arrays, taken out of their tuples once,
        # before the ticks: a read of a member in the tick loop counts a reference every tick.
        rc, vp, mc, cc, ec = c.run, c.vehicle, c.motors, c.controller, c.estimator
        ac, gc, air0, air_model = c.accelerometer, c.gnss, c.airframe, c.air_model
        ew, ev, buf, clock = s.estimator, s.events, s.log, s.clock
        veh, sen, nav, ctl = s.vehicle[0], s.sensors[0], s.navigation[0], s.control[0]
        if clock[CLOCK_DONE] != 0:
            return 0
        fl = inp.faults
        wind, obstacles, x0, imu_noise = inp.wind, inp.obstacles, inp.x0, inp.imu_noise
        wind_kind, wind_key, wind_c, wind_filter = wind.kind, wind.key, wind.c, veh.wind_filter
        still = wind_kind == WIND_STILL  # the airframe's own drag each tick, nothing drawn
        basic_noise = inp.basic_noise
        knot_t, knot_p, srcs = inp.knot_t, inp.knot_p, inp.sources
        # The paper UKF without estimator.fuse_sources gets no sources (a constant None): a
        # bank passed on is 15 arrays counted at every estimator step.
        paper_srcs = inp.sources if PAPER_SOURCES else None
        n_log = clock[CLOCK_LOGGED]
        k0 = clock[CLOCK_TICK]
        src_due = k0  # the first tick asks the sources when they are due
        # A loop paused for an estimator's step resumes in that tick, after the estimate's inputs.
        resume = PAUSES and clock[CLOCK_PAUSED] != 0
        k = k0
        for k in range(k0, min(k0 + n_steps, rc.n_ticks + 1)):
            t = k * rc.dt
            if PAUSES and resume:
                resume = False
                clock[CLOCK_PAUSED] = 0
                air = air0 if still else with_wind(air0, ew.wind[0], ew.wind[1], ew.wind[2])
                after_own_estimate(t, veh, sen, nav, ev)
            else:
                if k & 4095 == 0:
                    clock[CLOCK_PROGRESS] = k
                    if clock[CLOCK_STOP] != 0:
                        end_run(ev, EV_INTERRUPTED, t, 0.0)
                        break
                air = air0 if still else air_at(air0, wind_kind, wind_key, wind_c, k, wind_filter)
                # 1. sense
                if IMU and due(ctl, C_IMU, k, rc.imu_div):
                    sense_imu(k, t, rc, vp, air, imu_noise, fl, veh, sen)
                new_epoch = due(ctl, C_GPS, k, rc.gps_div)
                if new_epoch:
                    sense_gnss(k, t, rc, gc, inp, veh, sen, GEOMETRY, c.threat, THREAT)
                if due(ctl, C_GYRO, k, rc.gyro_div):
                    sense_gyro(k, t, rc, basic_noise, fl, veh, sen)
                if (FUSED or PAPER_SOURCES) and k >= src_due:
                    src_due = sense_sources(k, srcs, veh.x, obstacles)  # navigation.sources
                # 2. select mode
                if PAPER and new_epoch:
                    select_mode_paper(t, rc, sen, nav, ev)
                if PAPER and due(ctl, C_ACC, k, rc.acc_div):
                    accelerometer_sample(
                        k, rc, vp, air, ac, ec.inertial, basic_noise, veh, sen, nav
                    )  # fmt: skip
                # 3. estimate
                if FUSED:
                    if due(ctl, C_FUS, k, rc.fus_div):
                        estimate_fused(t, rc, ec, ew, srcs, veh, sen, nav, ev, fl)
                elif OWN:
                    if due(ctl, C_FUS, k, rc.fus_div):
                        estimate_own(t, rc, ESTIMATOR, ec, ew, veh, sen, nav, ev)
                elif PAUSES:
                    if due(ctl, C_FUS, k, rc.fus_div):  # the step is the driver's (its docstring)
                        pause_for_estimate(t, rc, air, sen, ew)
                        clock[CLOCK_PAUSED] = 1
                        break
                elif not rc.ukf_enabled:
                    estimate_raw(sen, nav)
                elif due(ctl, C_EST, k, rc.est_div):
                    estimate_paper(
                        t, rc, vp, air_model, ec, ew, fl, paper_srcs, veh, sen, nav, ev,
                        PAPER_SOURCES,
                    )  # fmt: skip
            # 4. control, 5. actuate
            if due(ctl, C_CTRL, k, rc.ctrl_div) and ev.count[2] == 0:
                control_step(
                    t, rc, vp, mc, cc, knot_t, knot_p, nav, ctl, veh, ev, FAILSAFE, CONTROLLER
                )  # fmt: skip
            actuate(t, rc, vp, mc, fl, veh)
            # 6. log
            if due(ctl, C_LOG, k, rc.log_div) and n_log < buf.time.shape[0]:
                log_row(buf, n_log, t, rc, veh, sen, nav, ctl)
                n_log += 1
            if k == rc.n_ticks or ev.count[2] != 0:
                clock[CLOCK_DONE] = 1
                break
            # 7. integrate
            code, value = integrate(rc, vp, air, obstacles, x0, veh, nav)
            if code != 0:
                end_run(ev, code, t + rc.dt, value)
                # Record the final state so the end of the flight is visible in the log.
                if n_log < buf.time.shape[0]:
                    log_row(buf, n_log, t + rc.dt, rc, veh, sen, nav, ctl)
                    n_log += 1
                clock[CLOCK_DONE] = 1
                break
        if ev.count[2] == EV_INTERRUPTED:
            clock[CLOCK_DONE] = 1
        elif clock[CLOCK_DONE] != 0:
            clock[CLOCK_PROGRESS] = rc.n_ticks
        ran = k - k0 + (1 if n_steps > 0 and clock[CLOCK_PAUSED] == 0 else 0)  # paused: not yet
        clock[CLOCK_TICK] = k0 + ran
        clock[CLOCK_LOGGED] = n_log
        return ran

    return run_kernel


@jit_stage_once
def _no_fused_estimate(t, rc, fc, fws, srcs, veh, sen, nav, ev, fl) -> None:
    """Stand-in for :func:`~quadnav.sim.stages.estimate_fused` (:func:`type_stages`): its
    source updates only, the part the estimator's own typing reaches last."""
    fused_source_updates(rc, fc, fws, srcs, nav)


@jit_stage_once
def _no_paper_estimate(t, rc, vp, air_model, uc, ws, fl, srcs, veh, sen, nav, ev, sources):
    """Stand-in for :func:`~quadnav.sim.stages.estimate_paper` (:func:`type_stages`)."""


@jit_stage_once
def _no_own_estimate(t, rc, key, consts, work, veh, sen, nav, ev):
    """Stand-in for :func:`~quadnav.sim.stages.estimate_own` (:func:`type_stages`)."""


def type_stages(key: tuple, sig: tuple) -> None:
    """Type the loop of variant ``key`` for the argument types ``sig`` with the estimator
    left out (stand-ins for its stages), which compiles and caches every other stage's
    callees (:mod:`quadnav.sim.compiling`). The stand-ins take the stages' names only while
    that loop is typed (Numba reads a function's globals when it compiles it)."""
    global estimate_fused, estimate_paper, estimate_own  # noqa: PLW0603
    stages = estimate_fused, estimate_paper, estimate_own
    estimate_fused, estimate_paper = _no_fused_estimate, _no_paper_estimate
    estimate_own = _no_own_estimate
    try:
        type_only(_make_kernel(*key, decorate=typing_only), sig)
    finally:
        estimate_fused, estimate_paper, estimate_own = stages


def estimator_typing(
    ESTIMATOR: str, IMU: bool, GEOMETRY: bool, PAPER_SOURCES: bool, FAILSAFE: bool,
    CONTROLLER: str, THREAT: str = NO_THREAT,
):  # fmt: skip
    """The loop's estimate stage of a built-in estimator's variant alone, called as the loop
    calls it (the same arguments from the same expressions), to be typed only
    (:mod:`quadnav.sim.compiling`): typing it compiles the estimator's callees with the loop's
    argument types."""
    _, FUSED, OWN, PAUSES = _family(ESTIMATOR)

    @typing_only
    def estimate_only(c, inp, s, n_steps) -> None:
        rc, vp, ec, air_model = c.run, c.vehicle, c.estimator, c.air_model
        ew, ev, clock = s.estimator, s.events, s.clock
        veh, sen, nav = s.vehicle[0], s.sensors[0], s.navigation[0]
        fl = inp.faults
        t = clock[CLOCK_TICK] * rc.dt
        if FUSED:
            estimate_fused(t, rc, ec, ew, inp.sources, veh, sen, nav, ev, fl)
        elif OWN:
            estimate_own(t, rc, ESTIMATOR, ec, ew, veh, sen, nav, ev)
        elif not PAUSES:  # the interface's loop calls no estimator: its driver does
            paper_srcs = inp.sources if PAPER_SOURCES else None
            estimate_paper(
                t, rc, vp, air_model, ec, ew, fl, paper_srcs, veh, sen, nav, ev, PAPER_SOURCES
            )  # fmt: skip

    return estimate_only


_KERNELS: dict = {}

#: Slots of the ``clock`` the loop shares with its caller (int64): the tick reached, every 4096
#: ticks, for the progress line; a stop request (non-zero, set from another thread, e.g. on
#: Ctrl-C: the run stops there with an ``interrupted`` event); the next tick to run; the rows
#: logged; 1 once the run is over (at its duration or at the event that ended it); 1 while the
#: loop is paused for an estimator's step (:func:`interface_driver`). :func:`simulate` runs a
#: whole flight in one call, the Gymnasium environment a step at a time.
CLOCK_PROGRESS, CLOCK_STOP, CLOCK_TICK, CLOCK_LOGGED, CLOCK_DONE, CLOCK_PAUSED = range(6)


def make_clock() -> np.ndarray:
    """A fresh ``clock`` for :func:`run_kernel <kernel_for>`: tick 0, nothing logged."""
    return np.zeros(6, dtype=np.int64)


def builtin_key(key: KernelKey) -> bool:
    """True if every component of the variant is built in: its loop is cached on disk and a
    first compile may use a helper process (:mod:`quadnav.sim.compiling`)."""
    return (
        is_builtin_key(key.controller)
        and is_builtin_estimator_key(key.estimator)
        and is_builtin_threat_key(key.threat)
    )


def paused_key(key: KernelKey) -> KernelKey | None:
    """The variant of the loop that pauses for the estimator of ``key``, if it is one
    registered from outside the package (:func:`interface_driver`), else ``None``."""
    if is_builtin_estimator_key(key.estimator):
        return None
    return key._replace(estimator=INTERFACE_FAMILY)


def kernel_for(key: KernelKey):
    """The compiled loop for a run's :func:`kernel_key` (built once per process): for an
    estimator registered from outside the package, its driver (:func:`interface_driver`)."""
    if key not in _KERNELS:
        paused = paused_key(key)
        if paused is not None:
            _KERNELS[key] = interface_driver(kernel_for(paused), key.estimator)
        elif builtin_key(key):
            _KERNELS[key] = _make_kernel(*key)
        else:
            _KERNELS[key] = _uncached_kernel(key)
        label_compiles(_KERNELS[key], describe_key(key))
    return _KERNELS[key]


def interface_driver(loop, ESTIMATOR: str):
    """The loop of an estimator registered from outside the package: ``loop``, the variant
    that pauses at each of its periods (compile key ``interface``, cached on disk, the same
    for every such estimator), and between its pauses the estimator's ``step`` (compile key
    ``ESTIMATOR``, :mod:`quadnav.navigation.registry`), called as the loop would call it.

    Only this driver is compiled for the estimator, in each process, without the cache (its
    constants are a type of the user's): seconds, not the loop's half minute. Same flight as
    the loop calling the step itself, to the bit; a pause costs a call of the loop (its
    records unpacked again), 1.7 us a period (``benchmarks/bench_interface.py``). The
    arguments are the loop's,
    with the estimator's own record (:class:`OwnEstimator`) before the ticks to run."""

    def drive(c: LoopConsts, inp: RunInputs, s: LoopState, own, n_steps: int) -> int:
        rc, io, clock = c.run, s.estimator, s.clock
        nav = s.navigation[0]
        ran = 0
        while True:
            ran += loop(c, inp, s, n_steps - ran)
            if clock[CLOCK_PAUSED] == 0:
                return ran
            # Sliced: the record's fields as plain arrays, what the interface promises.
            estimator_step(
                ESTIMATOR, clock[CLOCK_TICK] * rc.dt, rc.fus_div * rc.dt, io.imu, io.gnss,
                own.consts, own.x, own.P, nav.nav[:], nav.P[:],
            )  # fmt: skip

    return numba.njit(cache=False, error_model="numpy", nogil=True, no_cfunc_wrapper=True)(drive)


def describe_key(key: KernelKey) -> str:
    """A loop variant in words, for the compile lines: "the loop for the paper UKF, IMU
    part, GNSS from geometry"."""
    paper, fused, _, paused = _family(key.estimator)
    if paper or fused:
        what = ["the paper UKF" if paper else "the fused filters"]
    elif paused:
        what = ["estimators registered from outside the package"]
    else:
        what = [f"estimator {key.estimator.split('@')[0]!r}"]
    switches = (
        (key.imu, "IMU part"),
        (key.geometry, "GNSS from geometry"),
        (key.paper_sources, "measurement sources"),
        (key.failsafe, "failsafe"),
    )
    what += [text for on, text in switches if on]
    if key.controller != "pid":
        what.append(f"controller {key.controller.split('@')[0]!r}")
    if key.threat != NO_THREAT:
        what.append(f"threat {key.threat.split('@')[0]!r}")
    return "the loop for " + ", ".join(what)


def _uncached(fn):
    """``fn``'s Python function compiled as a stage, but without the cache."""
    return numba.njit(
        cache=False, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True
    )(fn.py_func)


def _uncached_kernel(key: KernelKey):
    """The loop for a component registered from outside the package, compiled without the
    cache: Numba keeps every compiled signature of a function in one index file, and one that
    names a user's type (their constants record) would make that file unreadable to every
    process without their module. The loop and the stage that calls the component
    (``control_step``, ``estimate_own``) are compiled in this process for the run; every other
    stage still comes from the cache. Same code, same results."""
    plain = _make_kernel(*key, decorate=lambda f: f)
    names = dict(plain.__globals__)
    if not is_builtin_key(key.controller):
        names["control_step"] = _uncached(control_step)
    if not is_builtin_threat_key(key.threat):
        # the receiver's stage calls the threat through custom_threat, an overload compiled
        # into it: an uncached copy of that stage alone holds the user's types
        names["sense_gnss"] = _uncached(sense_gnss)
    if not is_builtin_estimator_key(key.estimator):
        names["estimate_own"] = _uncached(estimate_own)
    fn = types.FunctionType(
        plain.__code__, names, plain.__name__, plain.__defaults__, plain.__closure__
    )
    return numba.njit(cache=False, error_model="numpy", nogil=True, no_cfunc_wrapper=True)(fn)


class OwnEstimator(NamedTuple):
    """An estimator's own constants, state and covariance (what its ``start`` returned), for
    the driver that calls it between the loop's pauses (:func:`interface_driver`)."""

    consts: tuple
    x: np.ndarray
    P: np.ndarray


def estimator_arguments(pr: PreparedRun, ws: UKFWorkspace, fws: FusionWorkspace) -> tuple:
    """The estimator's constants and work arrays the run's loop takes (``ec``, ``ew``): the
    paper UKF's, a fused filter's (``fws``, or fresh ones of the size of a state with aid
    states), or an estimator on the interface's own (fresh state and covariance from its
    ``start``; for one registered from outside the package, nothing and the arrays it shares
    with the loop when the loop pauses for it, its own in the driver's :class:`OwnEstimator`
    instead). Only the family's own: the fused workspace alone is 31 arrays, each a few
    hundred instructions of the compiled entry point to unpack."""
    if pr.key.estimator == PAPER_FAMILY:
        return pr.uc, ws
    if pr.key.estimator == FUSED_FAMILY:
        n_fused = pr.inputs.xf0.shape[0]
        if fws.d.shape[0] != n_fused:  # aid states: work arrays of their size
            fws = make_fusion_workspace(n_fused)
        return pr.fc, fws
    imu, gnss = np.zeros(IMU_WIDTH), np.zeros(GNSS_WIDTH)
    if paused_key(pr.key) is not None:
        return (), EstimatorIO(imu=imu, gnss=gnss, wind=np.zeros(3))
    consts, x, P = pr.own
    return consts, OwnEstimatorWork(x=x.copy(), P=P.copy(), imu=imu, gnss=gnss)


class PreparedRun(NamedTuple):
    """Everything the kernel needs for one (scenario, seed), built in NumPy."""

    key: KernelKey  # the loop's variant (kernel_key)
    own: tuple | None  # a registered estimator's (consts, x0, P0) from its start, else None
    rc: RunConsts
    vp: VehicleConsts
    mc: MotorConsts
    cc: tuple  # the controller's constants record (control.law)
    uc: UKFConsts
    ac: AccelConsts
    gc: GNSSConsts
    fc: FusionConsts
    air: AeroConsts
    air_model: AeroConsts
    tc: CustomThreat  # a registered GNSS threat's window and constants (custom_threat_start)
    inputs: RunInputs
    n_log: int


_EMPTY2 = np.zeros((1, 1))
_EMPTY1 = np.zeros(0)


def _with_aid_states(x: np.ndarray, n_aid: int) -> np.ndarray:
    """The fused state with the sources' aid states appended, starting at zero."""
    if n_aid == 0:
        return x
    return np.concatenate([x, np.zeros(n_aid)])


def _with_aid_covariance(P: np.ndarray, std0: np.ndarray) -> np.ndarray:
    """The initial covariance with the aid states' variances appended (uncorrelated)."""
    if std0.shape[0] == 0:
        return P
    n = P.shape[0] + std0.shape[0]
    out = np.zeros((n, n))
    out[: P.shape[0], : P.shape[0]] = P
    out[P.shape[0] :, P.shape[0] :] = np.diag(std0**2)
    return out


def gnss_correlation_extra(s: Scenario) -> float:
    """``(1 + phi) / (1 - phi) - 1`` for the multipath share of the geometry receiver's fix
    covariance (:func:`quadnav.navigation.fused.correlated_inflation`, ``T`` the fix interval,
    ``tau`` the fusion's ``gnss_error_correlation_s`` or, by default, the receiver model's
    multipath correlation time); 0 for the paper's receiver, which has no multipath."""
    if s.gps.model != "geometry":
        return 0.0
    tau = s.fusion.gnss_error_correlation_s
    tau = s.gnss.multipath_correlation_time_s if tau is None else tau
    return correlated_inflation(1.0 / s.gps.rate_hz, tau) - 1.0


#: The AHRS holds each fix's tilt correction until the next fix is due (and a little more),
#: and compares the IMU with the GNSS velocity across fixes at most this many epochs apart
#: (two and a half: one lost epoch is bridged).
AHRS_HOLD_EPOCHS = 1.5
AHRS_GAP_EPOCHS = 2.5


def _run_consts(s: Scenario, n_ticks: int, dt: float, div: dict, lean: bool) -> RunConsts:
    """The run's scalar constants for compiled code (rates as tick divisors, switches, limits)."""
    geometry = s.gps.model == "geometry"
    ahrs = attitude_source(s) == "ahrs"
    return RunConsts(
        n_ticks=n_ticks,
        dt=dt,
        ctrl_div=div["control"],
        gps_div=div["gps"],
        gyro_div=div["gyro"],
        acc_div=div["accelerometer"],
        est_div=div["estimator"],
        log_div=div["log"],
        imu_div=div["imu"],
        fus_div=div["fusion"],
        min_satellites=s.modes.min_satellites,
        hysteresis=s.modes.hysteresis,
        has_fallback=s.modes.has_fallback,
        ukf_enabled=s.estimator.enabled,
        denied_hold=s.gps.denied_output == "hold",
        yaw_ref=math.radians(s.trajectory.yaw_deg),
        crash_speed=s.safety.crash_speed_mps,
        max_distance=s.safety.max_distance_m,
        max_tilt=math.radians(s.safety.max_tilt_deg),
        strategy=ESTIMATION_STRATEGIES.index(s.estimator.strategy)
        if not s.own_estimator
        else STRATEGY_OWN,
        imu_enabled=imu_read(s),  # an IMU part nothing reads is not sampled
        gnss_geometry=geometry,
        gps_cov_from_epoch=geometry and s.estimator.gps_position_std_m is None,
        motor_alpha=motor_lag_factor(dt, s.motors.time_constant_s),
        failsafe_descend=s.modes.failsafe == "descend",
        failsafe_descent_mps=s.modes.failsafe_descent_mps,
        gps_h_var=s.gps.horizontal_noise_m**2,
        gps_v_var=s.gps.vertical_noise_m**2,
        gps_vel_var=s.gps.velocity_noise_mps**2,
        gnss_corr_extra=gnss_correlation_extra(s),
        gnss_accuracy_scale=s.gnss.accuracy_scale if geometry else 1.0,
        gnss_from_accuracy=s.fusion.gnss_covariance == "accuracy",
        accel_source=ACCEL_SOURCES.index(accelerometer_mode_source(s)),
        paper_sources=s.estimator.fuse_sources,
        attitude_ahrs=ahrs,
        ahrs_kp=s.estimator.ahrs_kp,
        ahrs_ki=s.estimator.ahrs_ki,
        ahrs_hold=AHRS_HOLD_EPOCHS / s.gps.rate_hz,
        ahrs_gap=AHRS_GAP_EPOCHS / s.gps.rate_hz,
        ahrs_g=s.vehicle.gravity_mps2,
        lean_log=bool(lean),
        failsafe=s.failsafe.consts(s.fused, s.trajectory.start_xy_m),
    )


@functools.lru_cache(maxsize=4)
def _sky(params, n_epochs: int, rate_hz: float):
    """:func:`~quadnav.sensors.gnss.gnss_sky`, computed once per receiver set-up and length:
    the sky does not depend on the seed, and a campaign flies many seeds of one grid point
    (it was 14 % of an urban-delivery run). The arrays are shared between runs; the loop only
    reads them."""
    return gnss_sky(params, n_epochs, rate_hz)


def prepare(scenario: Scenario, seed: int, lean: bool = False) -> PreparedRun:
    """Resolve a scenario and seed into compiled-code inputs, drawing all sensor noise.

    Every sensor, the GNSS errors and the wind draw from their own child of
    ``SeedSequence(seed)`` (:data:`STREAMS`), so changing one never shifts another's noise;
    each is a counter-based stream (:mod:`quadnav.noise`) keyed by that child.
    ``lean``: log only what the metrics read, into buffers from ``make_buffers(n, lean=True)``
    (the campaign runs; the flight is the same).
    """
    s = scenario
    rate = s.physics.rate_hz
    n_ticks = int(round(s.physics.duration_s * rate))
    dt = 1.0 / rate
    div = {name: s.ticks(name) for name in RATED_SECTIONS}
    rc = _run_consts(s, n_ticks, dt, div, lean)
    geometry = rc.gnss_geometry
    key = {name: stream_key(seed, i) for name, i in STREAM_INDEX.items()}
    # a registered source's stream is keyed by its name (navigation.sources.outside)
    key.update({name: stream_key(seed, source_stream_index(name)) for name in s.fusion.sources})
    n_gps = n_ticks // div["gps"] + 1
    gps_period = div["gps"] * dt
    t_gps = np.arange(n_gps) * gps_period
    d = s.gps.denial
    denied = (d.duration_s > 0) & (t_gps >= d.start_s) & (t_gps < d.end_s)
    basic = basic_noise(s.gps, s.gyro, s.accelerometer, key["gps"], key["gyro"],
                        key["accelerometer"])  # fmt: skip
    imu_noise = _imu_noise(s, key["imu"], div["imu"] * dt)
    gnss_nc = gnss_noise_consts(s.gnss, 1.0 / gps_period, key["gnss"])
    if geometry:
        sky = _sky(s.gnss, n_gps, 1.0 / gps_period)
        sky_az, sky_el = sky.az_rad, sky.el_rad
        obstacles = s.world.obstacles()
    else:
        sky_az = sky_el = _EMPTY2
        obstacles = (
            s.world.obstacles() if s.world.buildings or s.world.bridges else np.zeros((0, 7))
        )
    # The wind is drawn by the loop tick by tick (vehicle.wind.blow): a run that ends early
    # draws only what it flew, and nothing is drawn here.
    wind = wind_consts(s.wind, rate, key["wind"], gust_rows(s, dt))
    knot_t, knot_p = s.trajectory.knots()
    fused_noise = fused_sensor_noise(s)
    srcs = plan_sources(s, n_ticks, key, N_FUSED)
    # Only the fused filters carry the sources' aid states; the paper UKF calibrates them
    # instead (estimator.fuse_sources), and its runs keep the loop's usual record types.
    aid_std0, aid_psd = (srcs.state_std0, srcs.state_psd) if s.fused else (_EMPTY1, _EMPTY1)
    x0 = np.zeros(N_STATE)
    x0[0], x0[1] = s.trajectory.start_xy_m
    x0[5] = math.radians(s.trajectory.yaw_deg)
    inputs = RunInputs(
        knot_t=knot_t,
        knot_p=knot_p,
        gps_denied=denied,
        basic_noise=basic,
        imu_noise=imu_noise,
        gnss_noise=gnss_nc,
        gnss_rows=np.zeros((4, sky_az.shape[1])),
        wind=wind,
        sky_az=sky_az,
        sky_el=sky_el,
        obstacles=obstacles,
        x0=x0,
        P0=s.estimator.initial_covariance(),
        xf0=_with_aid_states(
            s.fusion.initial_estimate(
                initial_fused_state(x0[0:3], x0[6:9], x0[3:6]),
                fused_noise,
                run_generator(key["alignment"]),
            ),
            aid_std0.shape[0],
        ),
        Pf0=_with_aid_covariance(s.fusion.initial_covariance(fused_noise), aid_std0),
        faults=fault_consts(s),
        gnss_drop=gnss_drop_epochs(s, n_gps, gps_period, key["gnss_threats"]),
        sources=srcs.bank,
    )
    estimator = get_estimator(s.estimator.strategy)
    tc, threat_key = custom_threat_start(s, run_generator(key["threat"]))
    return PreparedRun(
        key=kernel_key(rc, estimator.key, compile_key(s.control.law), threat_key),
        own=own_estimator_start(s, estimator, x0, run_generator(key["alignment"]))
        if estimator.interfaced
        else None,
        rc=rc,
        vp=s.vehicle.consts(),
        mc=s.motors.consts(),
        cc=s.control.consts(),
        uc=s.estimator.consts(paper_ukf_sensor_noise(s)),
        ac=AccelConsts(
            s.accelerometer.model_code, accel_bias(s.accelerometer, key["accelerometer"])
        ),
        gc=s.gnss.consts(),
        fc=s.fusion.consts(fused_noise, aid_psd),
        air=still_air(s.drag),
        air_model=still_air(s.drag),
        tc=tc,
        inputs=inputs,
        n_log=n_ticks // div["log"] + 2,
    )


def custom_threat_start(s: Scenario, rng: np.random.Generator) -> tuple[CustomThreat, str]:
    """The run's registered GNSS threat (``[faults.gnss_custom]``, :mod:`quadnav.sim.threats`):
    its window, the constants its ``start(scenario, rng)`` returns, and its compile key; a
    run without one gets an empty record and :data:`NO_THREAT`. A ``start`` that fails or
    returns what compiled code cannot take is a one-line :class:`ScenarioError`."""
    f = s.faults.gnss_custom
    start, end = fault_window(f)
    if f.start_s is None:
        return CustomThreat(start_s=start, end_s=end, consts=()), NO_THREAT
    threat = get_threat(f.threat)
    try:
        consts = threat.start(s, rng)
        numba.typeof(consts)
    except ScenarioError:
        raise
    except Exception as exc:  # noqa: BLE001 -- the user's start, whatever it raises
        raise ScenarioError(
            "faults.gnss_custom.threat", f"{f.threat!r}: its start failed: {exc}"
        ) from None
    return CustomThreat(start_s=start, end_s=end, consts=consts), threat.key


def _imu_noise(s: Scenario, key: np.ndarray, period_s: float) -> IMUNoise:
    """The IMU part's :class:`~quadnav.sensors.imu.IMUNoise` (a zero one without the part:
    the loop's variant without an IMU never draws it), with ``faults.imu_bias``'s step."""
    if not s.imu.enabled:
        z2, z6 = np.zeros(2), np.zeros(6)
        return IMUNoise(
            key=key,
            sigma=z2,
            phi=z2,
            q=z2,
            k_white=z2,
            on=z6,
            remove_gyro_on=False,
            period_s=period_s,
            step_from=math.inf,
            step_to=math.inf,
            step=z6,
        )
    window, step = imu_bias_step(s)
    return imu_noise(s.imu.spec(), key, s.imu.rate_hz, period_s, s.imu.gyro_turn_on_calibrated,
                     window, step)  # fmt: skip


def own_estimator_start(
    s: Scenario, estimator, x0: np.ndarray, rng: np.random.Generator | None = None
) -> tuple | None:
    """An interfaced estimator's ``(consts, x, P)`` for the run (its ``start``, called with
    the scenario, the true initial state and, if it takes a third argument, ``rng``: the run's
    ``alignment`` stream, which the fused filters draw their initial error from; ``None`` in
    a log replay), checked; ``None`` for the paper's and the fused filters. What is not
    a state vector and a matching square covariance is a
    :class:`~quadnav.validation.ScenarioError` naming the estimator."""
    if not estimator.interfaced:
        return None
    what = f"estimator {estimator.name!r}"
    args = (s, x0.copy(), rng) if _takes_rng(estimator.start) else (s, x0.copy())
    try:
        out = estimator.start(*args)
    except ScenarioError:
        raise
    except Exception as exc:  # noqa: BLE001 -- the user's start, whatever it raises
        raise ScenarioError("estimator.strategy", f"{what}: start failed: {exc}") from None
    if not (isinstance(out, tuple) and len(out) == 3):
        raise ScenarioError("estimator.strategy", f"{what}: start must return (consts, x, P)")
    consts, x, P = out
    x = np.ascontiguousarray(x, dtype=np.float64)
    P = np.ascontiguousarray(P, dtype=np.float64)
    if x.ndim != 1 or P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise ScenarioError(
            "estimator.strategy",
            f"{what}: start gave x of shape {x.shape} and P of shape {P.shape}; "
            "x must be (n,) and P (m, m) (an error state's size may differ from the state's)",
        )
    return consts, x, P


def _takes_rng(start) -> bool:
    """Whether an estimator's ``start`` takes a third positional argument (the generator)."""
    try:
        params = inspect.signature(start).parameters.values()
    except (TypeError, ValueError):
        return False
    kinds = [p.kind for p in params]
    if inspect.Parameter.VAR_POSITIONAL in kinds:
        return True
    positional = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return sum(k in positional for k in kinds) >= 3


def kernel_call(
    pr: PreparedRun, buf: LogBuffers, ws: UKFWorkspace, fws: FusionWorkspace, clock: np.ndarray
) -> tuple:
    """The loop a prepared run needs (:func:`kernel_for`), the arguments to call it with, and
    the run's state bundles among them (:func:`~quadnav.sim.stages.make_states`)."""
    if (buf.cov_diag.shape[0] != buf.time.shape[0]) != pr.rc.lean_log:
        raise ValueError("lean log buffers need a lean run and the other way round")
    st = make_states(pr.rc, pr.inputs, buf)
    ec, ew = estimator_arguments(pr, ws, fws)
    consts = LoopConsts(
        run=pr.rc,
        vehicle=pr.vp,
        motors=pr.mc,
        controller=pr.cc,
        estimator=ec,
        accelerometer=pr.ac,
        gnss=pr.gc,
        airframe=pr.air,
        air_model=pr.air_model,
        threat=pr.tc,
    )
    state = LoopState(
        vehicle=st.vehicle,
        sensors=st.sensors,
        navigation=st.nav,
        control=st.ctrl,
        estimator=ew,
        events=st.events,
        log=buf,
        clock=clock,
    )
    n_steps = pr.rc.n_ticks + 1
    if paused_key(pr.key) is None:
        return kernel_for(pr.key), (consts, pr.inputs, state, n_steps), st
    consts0, x, P = pr.own
    own = OwnEstimator(consts=consts0, x=x.copy(), P=P.copy())
    return kernel_for(pr.key), (consts, pr.inputs, state, own, n_steps), st


def ready_kernel_call(
    pr: PreparedRun, buf: LogBuffers, ws: UKFWorkspace, fws: FusionWorkspace, clock: np.ndarray
) -> tuple:
    """:func:`kernel_call`, the loop made ready for those arguments: compiled already, loaded
    from the cache, or compiled now (a first run: on two cores, :func:`compile_kernel`). For
    an estimator registered from outside the package, the loop that pauses for it first (a
    built-in variant: cached, on two cores), then its driver."""
    run_kernel, args, st = kernel_call(pr, buf, ws, fws, clock)
    layout = tuple(a.dtype for a in (st.vehicle, st.sensors, st.nav, st.ctrl))
    paused = paused_key(pr.key)
    if paused is not None:
        loop_args = (*args[:3], args[-1])
        compile_kernel(kernel_for(paused), paused, loop_args, layout, builtin_key(paused))
    # A component registered from outside the package is unknown to a helper process.
    compile_kernel(run_kernel, pr.key, args, layout, builtin_key(pr.key))
    return run_kernel, args, st


def run_prepared(
    pr: PreparedRun, buf: LogBuffers, ws: UKFWorkspace, fws: FusionWorkspace, clock: np.ndarray
) -> tuple:
    """Fly a prepared run into ``buf`` (``clock``: from :func:`make_clock`, which a progress
    line or a stop request may watch): one call of the kernel.

    Returns ``(n_logged, n_events_stored, n_events_happened, end_code, saturated_steps,
    control_steps)``.
    """
    run_kernel, args, st = ready_kernel_call(pr, buf, ws, fws, clock)
    run_kernel(*args)
    n_log = int(clock[CLOCK_LOGGED])
    ctl = st.ctrl[0]
    n_ev, n_happened, end_code = (int(c) for c in st.events.count)
    return n_log, n_ev, n_happened, end_code, int(ctl["steps_saturated"]), int(ctl["steps"])


def simulate(
    scenario: Scenario | str, seed: int | None = None, progress: bool | str = False
) -> SimulationResult:
    """Fly one scenario and return its :class:`~quadnav.results.SimulationResult`.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario object, a built-in scenario name or a path to a TOML file.
    seed : int, optional
        Seed of the run's random streams, an integer from 0 to 2**63 - 1 (what a saved result's
        scenario holds; another is a :class:`~quadnav.validation.ScenarioError`); defaults to
        ``scenario.seed``. The same scenario and seed give bit-for-bit identical results.
    progress : bool or str
        Show progress on stderr if the run takes longer than a second (a string is the label).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if seed is None:
        seed = scenario.seed
    # Checked before flying: what simulate accepts, the result's scenario.toml can hold.
    seed = check_seed("seed", seed)
    from .budget import check_memory  # before any allocation: refuse what cannot fit

    check_memory(scenario)
    pr = prepare(scenario, seed)
    buf = make_buffers(pr.n_log)
    label = progress if isinstance(progress, str) else scenario.name
    clock = make_clock()
    watcher = RunProgress(label, pr.rc.n_ticks, scenario.physics.duration_s, counter=clock)
    # Ctrl-C stops the compiled loop at its next progress check (an "interrupted" event); Python
    # then raises KeyboardInterrupt as usual.
    with StopOnInterrupt(clock), watcher if progress else contextlib.nullcontext():
        out = run_prepared(pr, buf, make_workspace(), make_fusion_workspace(), clock)
    return SimulationResult.from_buffers(scenario, seed, buf, *out)
