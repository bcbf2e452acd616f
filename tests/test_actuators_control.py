"""Mixer, motor limits and the PI-D controller's closed-loop behaviour."""

import math

import numpy as np
import pytest

from quadnav.control.pid import ControlParams, pid_update
from quadnav.control.registry import CONTROLLERS
from quadnav.vehicle.dynamics import paper_table1, rk4_step, still_air
from quadnav.vehicle.mixer import MotorParams, forces_to_inputs, mix

VP = paper_table1()
VC = VP.consts()
NO_VEL = np.zeros(3)  # the PI-D does not read the reference's velocity
MC = MotorParams().consts()
W = VP.mass_kg * VP.gravity_mps2
AIR = still_air()


def test_default_motor_limit_gives_thrust_to_weight_of_about_two():
    twr = MotorParams().thrust_to_weight(VP.mass_kg, VP.gravity_mps2, VP.thrust_coeff_N_s2)
    assert 1.9 < twr < 2.1


def test_mixer_hover_gives_equal_speeds():
    omega = np.empty(4)
    u = np.empty(4)
    sat = mix(np.array([W, 0, 0, 0]), VC, MC, omega, u)
    assert not sat
    np.testing.assert_allclose(omega, VP.hover_speed_radps, rtol=1e-12)
    np.testing.assert_allclose(u, [W, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_mixer_inverts_eq16_within_limits(seed):
    rng = np.random.default_rng(seed)
    u_cmd = np.array([W, *rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.01, 0.01)])
    omega = np.empty(4)
    u = np.empty(4)
    assert not mix(u_cmd, VC, MC, omega, u)
    np.testing.assert_allclose(u, u_cmd, rtol=1e-10, atol=1e-12)
    again = np.empty(4)
    forces_to_inputs(omega, VC, again)
    np.testing.assert_allclose(again, u_cmd, rtol=1e-10, atol=1e-12)


def test_mixer_clips_and_reports_what_is_delivered():
    omega = np.empty(4)
    u = np.empty(4)
    assert mix(np.array([10 * W, 0, 0, 0]), VC, MC, omega, u)
    np.testing.assert_allclose(omega, MotorParams().max_speed_radps)
    assert u[0] == pytest.approx(4 * VP.thrust_coeff_N_s2 * MotorParams().max_speed_radps ** 2)
    # Negative thrust cannot be delivered: the motors stop.
    assert mix(np.array([-1.0, 0, 0, 0]), VC, MC, omega, u)
    np.testing.assert_allclose(omega, 0.0)
    np.testing.assert_allclose(u, 0.0)


def closed_loop(ref, seconds, x0=None, params=None, ref_vel=(0.0, 0.0, 0.0)):
    """The controller ``params.law`` (the PI-D by default) on the true state (ideal sensors),
    1 kHz physics, 100 Hz control, toward a fixed ``ref`` moving at ``ref_vel``."""
    params = params or ControlParams()
    cc = params.consts()
    update = CONTROLLERS[params.law].update
    ref = np.array(ref, dtype=float)
    ref_vel = np.asarray(ref_vel, dtype=float)
    x = np.zeros(12) if x0 is None else np.array(x0, dtype=float)
    out = np.empty(12)
    scratch = np.empty((5, 12))
    integral = np.zeros(6)
    u_cmd = np.zeros(4)
    u = np.zeros(4)
    omega = np.zeros(4)
    att_des = np.zeros(3)
    sat = False
    trace = []
    for k in range(round(seconds * 1000)):
        if k % 10 == 0:
            update(ref, ref_vel, x, integral, 0.01, sat, cc, VC, u_cmd, att_des)
            sat = mix(u_cmd, VC, MC, omega, u)
        rk4_step(x, u, 0.0, VC, AIR, 1e-3, out, scratch)
        ref[0:3] += ref_vel * 1e-3
        x[:] = out
        trace.append(x.copy())
    return np.array(trace)


def test_altitude_step_settles_without_large_overshoot():
    x0 = np.zeros(12)
    x0[2] = 10.0
    tr = closed_loop([0, 0, 11.0, 0], 15.0, x0)
    z = tr[:, 2]
    # zeta ~ 1.1 for PD; the integral's slow zero adds ~10 % overshoot that decays in seconds.
    assert z.max() < 11.0 + 0.15
    assert abs(z[2000] - 11.0) < 0.25  # mostly there after 2 s
    np.testing.assert_allclose(z[-1000:], 11.0, atol=0.02)  # settled in the last second


def test_horizontal_step_settles():
    x0 = np.zeros(12)
    x0[2] = 10.0
    tr = closed_loop([2.0, -1.0, 10.0, 0], 15.0, x0)
    np.testing.assert_allclose(tr[-1000:, 0], 2.0, atol=0.05)
    np.testing.assert_allclose(tr[-1000:, 1], -1.0, atol=0.05)
    np.testing.assert_allclose(tr[-1000:, 2], 10.0, atol=0.05)
    # The tilt limit holds throughout.
    assert np.abs(tr[:, 3:5]).max() < math.radians(ControlParams().tilt_limit_deg) + 0.05


def test_yaw_step_settles():
    x0 = np.zeros(12)
    x0[2] = 10.0
    # Table 1's yaw gains are heavily over-damped (poles near -0.26 and -40 rad/s), so yaw is
    # slow: a 0.5 rad step overshoots ~13 % through the integral and settles within a minute.
    tr = closed_loop([0, 0, 10.0, 0.5], 60.0, x0)
    assert tr[:, 5].max() < 0.5 * 1.15
    assert tr[-1, 5] == pytest.approx(0.5, abs=0.01)


def test_tilt_limit_bounds_the_desired_attitude():
    cc = ControlParams(tilt_limit_deg=10.0).consts()
    nav = np.zeros(12)
    nav[2] = 10.0
    att = np.zeros(3)
    pid_update(
        np.array([100.0, 100.0, 10.0, 0.0]),
        NO_VEL,
        nav,
        np.zeros(6),
        0.01,
        False,
        cc,
        VC,
        np.zeros(4),
        att,
    )
    assert abs(att[0]) == pytest.approx(math.radians(10.0))
    assert abs(att[1]) == pytest.approx(math.radians(10.0))


def test_integral_anti_windup():
    params = ControlParams()
    cc = params.consts()
    nav = np.zeros(12)
    integral = np.zeros(6)
    for _ in range(10000):  # a large, persistent altitude error
        pid_update(
            np.array([0.0, 0.0, 50.0, 0.0]),
            NO_VEL,
            nav,
            integral,
            0.01,
            False,
            cc,
            VC,
            np.zeros(4),
            np.zeros(3),
        )
    assert params.ki_z * integral[2] == pytest.approx(params.max_integral_accel_mps2)
    frozen = integral.copy()
    pid_update(
        np.array([0.0, 0.0, -50.0, 0.0]),
        NO_VEL,
        nav,
        integral,
        0.01,
        True,
        cc,
        VC,
        np.zeros(4),
        np.zeros(3),
    )
    assert integral[2] == frozen[2]  # no integration while the motors saturate


def test_controller_sees_only_the_navigation_state():
    # The same navigation input gives the same command whatever the (unseen) truth is.
    cc = ControlParams().consts()
    nav = np.zeros(12)
    nav[2] = 9.0
    outs = []
    for _ in range(2):
        u = np.zeros(4)
        pid_update(
            np.array([1.0, 0.0, 10.0, 0.0]),
            NO_VEL,
            nav,
            np.zeros(6),
            0.01,
            False,
            cc,
            VC,
            u,
            np.zeros(3),
        )
        outs.append(u)
    np.testing.assert_array_equal(outs[0], outs[1])
