"""An estimator registered from outside the package flies in the one loop that pauses for it
(compile key ``interface``, cached) with a driver that calls its step between the pauses: the
same flight, to the bit, as the loop calling the same step itself.

The same code flown both ways is the built-in ESKF: ``eskf`` is called inside its own loop
variant, and its ``step`` and ``start`` registered under another name fly through the driver.
"""

import dataclasses

import numpy as np
import pytest

import quadnav
from quadnav.navigation import eskf, registry
from quadnav.navigation.fused import make_fusion_workspace
from quadnav.navigation.paper_ukf import make_workspace
from quadnav.navigation.registry import INTERFACE_FAMILY, register_estimator
from quadnav.sim.loop import (
    CLOCK_DONE,
    CLOCK_LOGGED,
    CLOCK_PAUSED,
    CLOCK_TICK,
    make_buffers,
    make_clock,
    paused_key,
    prepare,
    ready_kernel_call,
)

OUTSIDE = "eskf-outside"


@pytest.fixture
def outside():
    """The ESKF's own functions registered as a user would register them; taken back after."""
    before = dict(registry.ESTIMATORS), dict(registry._BY_KEY)
    register_estimator(OUTSIDE, eskf.eskf_step, eskf.start, "the ESKF through the driver")
    yield OUTSIDE
    registry.ESTIMATORS.clear()
    registry.ESTIMATORS.update(before[0])
    registry._BY_KEY.clear()
    registry._BY_KEY.update(before[1])


def _arrays_and_events(res) -> dict:
    out = {
        f.name: getattr(res, f.name)
        for f in dataclasses.fields(res)
        if isinstance(getattr(res, f.name), np.ndarray)
    }
    out["events"] = [(e.time_s, e.kind, e.value) for e in res.events]
    return out


def _assert_same_flight(a, b) -> None:
    fa, fb = _arrays_and_events(a), _arrays_and_events(b)
    assert fa.keys() == fb.keys()
    for name in fa:
        if name == "events":
            assert fa[name] == fb[name]
        else:
            assert np.array_equal(fa[name], fb[name], equal_nan=True), name
    assert a.end_reason == b.end_reason


def test_only_an_estimator_from_outside_gets_the_paused_loop(outside):
    sc = quadnav.load_scenario("urban-delivery", {"estimator.strategy": outside})
    pr = prepare(sc, 0)
    assert paused_key(pr.key) == pr.key._replace(estimator=INTERFACE_FAMILY)
    for builtin in ("eskf", "fused-ekf", "paper-switching"):
        key = prepare(sc.with_overrides({"estimator.strategy": builtin}), 0).key
        assert paused_key(key) is None


@pytest.mark.slow  # the paused loop's first compile on a cold cache (~30 s), then seconds
@pytest.mark.parametrize(
    "name, fields",
    [
        # buildings, wind (the tick resumes in the wind it was drawn in), fixes and outages
        ("urban-delivery", {"physics.duration_s": 30.0}),
        # jammed: the run ends on an event the driver's loop must stop at
        ("threat-jamming", {"imu.preset": "icm42688p"}),
    ],
)
def test_the_driver_flies_the_flight_the_loop_flies(outside, name, fields):
    sc = quadnav.load_scenario(name, fields)
    inside = quadnav.simulate(sc.with_overrides({"estimator.strategy": "eskf"}), seed=2)
    driven = quadnav.simulate(sc.with_overrides({"estimator.strategy": outside}), seed=2)
    _assert_same_flight(inside, driven)
    assert len(driven.time) > 100


@pytest.mark.slow
def test_a_run_in_pieces_pauses_and_resumes_where_it_stopped(outside):
    """Called a few ticks at a time (as the Gymnasium environment calls it), with pieces that
    end on an estimator period and in the middle of one, the driver gives the whole run's
    flight; after every call the loop is not left paused."""
    sc = quadnav.load_scenario(
        "urban-delivery", {"estimator.strategy": outside, "physics.duration_s": 6.0}
    )
    whole = quadnav.simulate(sc, seed=4)
    pr = prepare(sc, 4)
    buf = make_buffers(pr.n_log)
    clock = make_clock()
    run, args, st = ready_kernel_call(pr, buf, make_workspace(), make_fusion_workspace(), clock)
    pieces = [1, 9, 10, 7, 33, 100, 3]  # fusion at 100 Hz on a 1 kHz loop: every 10th tick
    i = 0
    while not clock[CLOCK_DONE]:
        n = pieces[i % len(pieces)]
        before = int(clock[CLOCK_TICK])
        ran = run(*args[:-1], n)
        assert ran == n or clock[CLOCK_DONE], (ran, n)
        assert clock[CLOCK_PAUSED] == 0 and clock[CLOCK_TICK] == before + ran
        i += 1
    n_log = int(clock[CLOCK_LOGGED])
    assert n_log == len(whole.time)
    assert np.array_equal(buf.state[:n_log], whole.state)
    assert np.array_equal(buf.nav[:n_log], whole.estimate, equal_nan=True)


@pytest.mark.slow
def test_the_gymnasium_environment_flies_it_as_simulate_does(outside):
    """The environment calls the loop a step at a time; with the scenario's own controller the
    flight is quadnav.simulate's."""
    pytest.importorskip("gymnasium")
    from quadnav.gym.env import GNSSDeniedEnv

    sc = quadnav.load_scenario(
        "urban-delivery", {"estimator.strategy": outside, "physics.duration_s": 8.0}
    )
    env = GNSSDeniedEnv(sc, autopilot=True, action_rate_hz=40.0)  # 25 ticks: 2.5 periods
    env.reset(seed=6)
    while True:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    _assert_same_flight(env.unwrapped.result(), quadnav.simulate(sc, seed=6))
