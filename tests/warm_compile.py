"""Compile what the test suite needs, in two groups that run side by side (python -m ...).

On a fresh machine the suite spends minutes compiling the simulation's loops; run one after
the other, in whichever test needs them first, on two cores that is twice the wall time it
has to be. ``conftest.pytest_sessionstart`` starts one process per group before any test
runs, so both cores compile at once and the tests then load the cache. With a warm cache each
process only imports and loads (a couple of seconds).

The loop is compiled per :class:`quadnav.sim.loop.KernelKey` (the stages a scenario uses), so
each group flies one short run of every variant the tests meet. The groups are the two filter
families, so that each family's filter (the paper UKF; the fused filters, whose functions
every size of the fused state shares) compiles in one process only. Group ``paper``: the
paper scenarios' loop, with a strapdown IMU, with GNSS geometry and an IMU
(``urban-delivery``), the paper UKF fusing a barometer, the paper loop with a failsafe and
with the geometric controller, the estimator-cost loop of ``quadnav compare``, and the loop
that pauses for an estimator registered from outside the package (one for all of them). Group
``fused``: the fused strategies' loop, with GNSS geometry (also with the geometric
controller), the fused filters' replay, the fused loop with a failsafe, with a barometer and
with a magnetometer (a source adds states: a loop of its own), and the fused estimator-cost
loop.

Each variant prints one line on standard error when it is ready (``warm_compile[paper]:
fig7-gps (paper) ready in 41.2 s``), flushed: on a fresh machine the minutes before the first
test are otherwise silent. ``pytest_sessionstart`` runs before pytest captures anything, so
the lines reach the terminal with or without ``-s``.
"""

import sys
import time

import numpy as np
from numba import njit

import quadnav

SHORT = {"physics.duration_s": 1.0}
#: For a scenario whose GPS denial would end after the short run.
NO_DENIAL = {"gps.denial.duration_s": 0.0}
#: The group this process compiles (the label of its progress lines).
GROUP = ""


def ready(label: str, build, *args, **kwargs):
    """Run ``build`` (one loop variant: compiled, or loaded from the cache) and say on
    standard error how long it took, so that a fresh machine's minutes of compiling show."""
    t0 = time.perf_counter()
    out = build(*args, **kwargs)
    print(
        f"warm_compile[{GROUP}]: {label} ready in {time.perf_counter() - t0:.1f} s",
        file=sys.stderr,
        flush=True,
    )
    return out


def fly(label: str, name: str, overrides: dict) -> None:
    """Fly one short run of scenario ``name`` with ``overrides`` (its loop variant)."""
    ready(label, quadnav.simulate, quadnav.load_scenario(name, overrides))


@njit
def _hold(t, dt, imu, gnss, consts, x, P, nav, cov):
    """An estimator that holds its start (the paused loop's types are the same for all)."""
    nav[:] = x
    cov[:, :] = P


def _hold_start(scenario, x0):
    return (), x0.copy(), np.eye(12)


def paper() -> None:
    from quadnav.analysis.compare import estimator_step_cost_us
    from quadnav.navigation.registry import register_estimator

    fly("fig7-gps (paper)", "fig7-gps", SHORT)
    # the IMU part read: accelerometer mode on it, the AHRS (with the oracle accelerometer
    # the part is not sampled, and the run is the plain paper loop's)
    imu = {"imu.preset": "icm42688p", "accelerometer.model": "strapdown"}
    fly("fig7-gps (paper, strapdown IMU)", "fig7-gps", {**SHORT, **imu})
    fly("urban-delivery (paper, GNSS geometry)", "urban-delivery", SHORT)
    baro = quadnav.load_scenario("outage-barometer", {**SHORT, **NO_DENIAL})
    baro = baro.with_overrides(
        {
            "estimator.strategy": "paper-switching",
            "estimator.fuse_sources": True,
            "accelerometer.model": "strapdown",
        }
    )
    ready("outage-barometer (paper UKF + barometer)", quadnav.simulate, baro)
    # A paper flight with an autopilot failsafe emulated (KernelKey.failsafe), and one with
    # the geometric controller (KernelKey.controller).
    fly("fig7-gps (paper, px4 failsafe)", "fig7-gps", {**SHORT, "failsafe.kind": "px4"})
    fly("fig7-gps (paper, geometric)", "fig7-gps", {**SHORT, "control.law": "geometric"})
    ready(
        "estimator cost (paper-switching)",
        estimator_step_cost_us,
        quadnav.load_scenario("fig7-gps", SHORT),
        "paper-switching",
        n_steps=10,
        repeats=1,
    )
    register_estimator("warm-hold", _hold, _hold_start)
    fly(
        "urban-delivery (paused for a registered estimator)",
        "urban-delivery",
        {**SHORT, "estimator.strategy": "warm-hold"},
    )


def fused() -> None:
    from quadnav.analysis.compare import estimator_step_cost_us
    from quadnav.navigation.fused import FusionParams, initial_fused_state, replay

    ekf = {**SHORT, "estimator.strategy": "fused-ekf"}
    fly("fig7-gps (fused-ekf)", "fig7-gps", {**ekf, "imu.preset": "icm42688p"})
    fly("urban-delivery (fused-ekf, GNSS geometry)", "urban-delivery", ekf)
    fly(
        "urban-delivery (fused-ekf, geometric)",
        "urban-delivery",
        {**ekf, "control.law": "geometric"},
    )
    params = FusionParams()
    x0 = initial_fused_state(np.zeros(3), np.zeros(3), np.zeros(3))
    f = np.tile([0.0, 0.0, 9.81], (10, 1))
    flags = np.zeros(10, dtype=np.int64)
    ready("fused replay", replay, params, "fused-ekf", x0, params.initial_covariance(), f,
          np.zeros((10, 3)), flags, np.zeros((10, 3)), np.ones((10, 3)))  # fmt: skip
    # The fused loop with the failsafe emulation (tests/test_failsafe.py), with a barometer
    # and with a magnetometer (their aid states: fused states of their own sizes).
    fly("failsafe-px4 (fused, failsafe)", "failsafe-px4", {**SHORT, **NO_DENIAL})
    fly("outage-barometer (fused + barometer)", "outage-barometer", {**SHORT, **NO_DENIAL})
    fly("outage-magnetometer (fused + magnetometer)", "outage-magnetometer", {**SHORT, **NO_DENIAL})
    ready(
        "estimator cost (fused-ekf)",
        estimator_step_cost_us,
        quadnav.load_scenario("fig7-gps", SHORT),
        "fused-ekf",
        n_steps=10,
        repeats=1,
    )


if __name__ == "__main__":
    GROUP = sys.argv[1]
    t_start = time.perf_counter()
    {"paper": paper, "fused": fused}[GROUP]()
    print(
        f"warm_compile[{GROUP}]: all ready in {time.perf_counter() - t_start:.1f} s",
        file=sys.stderr,
        flush=True,
    )
