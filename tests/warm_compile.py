"""Compile what the test suite needs, in two groups that run side by side (python -m ...).

On a fresh machine the suite spends minutes compiling the simulation's loops; run one after
the other, in whichever test needs them first, on two cores that is twice the wall time it
has to be. ``conftest.pytest_sessionstart`` starts one process per group before any test
runs, so both cores compile at once and the tests then load the cache. With a warm cache each
process only imports and loads (a couple of seconds).

The loop is compiled per :class:`quadnav.sim.loop.KernelKey` (the stages a scenario uses), so
each group flies one short run of every variant the tests meet. Group ``paper``: the paper
scenarios' loop, with a strapdown IMU, with GNSS geometry and an IMU (``urban-delivery``), the
paper UKF fusing a barometer; then the fused loop with a barometer (a source adds states, and
so its own specialisation), the paper loop with a failsafe, the fused loop with a
magnetometer. Group ``fused``: the fused strategies' loop, with GNSS geometry, the fused
filters' replay, the fused loop with a failsafe, then the estimator-cost loops of ``quadnav
compare``. From an empty cache on a quiet 2-core machine: 5 min 50 s and 4 min 12 s. (Split
by filter family instead, 5 min 53 s and 7 min 41 s: a fused state of each size compiles the
fused filters again, so that group grew; with the paper loop's failsafe moved to group
``fused`` the clean-clone CI's warm-up took about 9 min.)
"""

import sys

import numpy as np

import quadnav

SHORT = {"physics.duration_s": 1.0}
#: For a scenario whose GPS denial would end after the short run.
NO_DENIAL = {"gps.denial.duration_s": 0.0}


def paper() -> None:
    quadnav.simulate(quadnav.load_scenario("fig7-gps", SHORT))
    quadnav.simulate(quadnav.load_scenario("fig7-gps", {**SHORT, "imu.preset": "icm42688p"}))
    quadnav.simulate(quadnav.load_scenario("urban-delivery", SHORT))
    baro = quadnav.load_scenario("outage-barometer", {**SHORT, "gps.denial.duration_s": 0.0})
    quadnav.simulate(
        baro.with_overrides(
            {
                "estimator.strategy": "paper-switching",
                "estimator.fuse_sources": True,
                "accelerometer.model": "strapdown",
            }
        )
    )
    quadnav.simulate(baro)
    # A paper flight with an autopilot failsafe emulated (KernelKey.failsafe); the fused loop
    # with a magnetometer (its hard-iron states: a fused state of its own size).
    quadnav.simulate(quadnav.load_scenario("fig7-gps", {**SHORT, "failsafe.kind": "px4"}))
    quadnav.simulate(quadnav.load_scenario("outage-magnetometer", {**SHORT, **NO_DENIAL}))


def fused() -> None:
    from quadnav.navigation.fused import FusionParams, initial_fused_state, replay

    quadnav.simulate(
        quadnav.load_scenario(
            "fig7-gps", {**SHORT, "estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"}
        )
    )
    quadnav.simulate(
        quadnav.load_scenario("urban-delivery", {**SHORT, "estimator.strategy": "fused-ekf"})
    )
    params = FusionParams()
    x0 = initial_fused_state(np.zeros(3), np.zeros(3), np.zeros(3))
    f = np.tile([0.0, 0.0, 9.81], (10, 1))
    flags = np.zeros(10, dtype=np.int64)
    replay(params, "fused-ekf", x0, params.initial_covariance(), f, np.zeros((10, 3)), flags,
           np.zeros((10, 3)), np.ones((10, 3)))  # fmt: skip
    # The fused loop with the failsafe emulation (tests/test_failsafe.py).
    quadnav.simulate(quadnav.load_scenario("failsafe-px4", {**SHORT, **NO_DENIAL}))
    from quadnav.analysis.compare import estimator_step_cost_us

    sc = quadnav.load_scenario("fig7-gps", SHORT)
    for strategy in ("paper-switching", "fused-ekf"):
        estimator_step_cost_us(sc, strategy, n_steps=10, repeats=1)


if __name__ == "__main__":
    {"paper": paper, "fused": fused}[sys.argv[1]]()
