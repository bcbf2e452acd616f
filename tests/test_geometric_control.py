"""The geometric SE(3) controller (``control.law = "geometric"``) against closed forms, and in
closed loop on the ideal plant and in the simulator."""

import math

import numpy as np
import pytest
from test_actuators_control import closed_loop

import quadnav
from quadnav.control.geometric import GeometricParams, geometric_update
from quadnav.control.pid import ControlParams
from quadnav.control.registry import CONTROLLERS
from quadnav.frames import rotation_body_to_world
from quadnav.validation import ScenarioError
from quadnav.vehicle.dynamics import VehicleParams

VC = VehicleParams().consts()
GEO = ControlParams(law="geometric")
GC = GEO.consts()
G = VC.gravity_mps2


def _step(ref, nav, ref_vel=(0.0, 0.0, 0.0), memory=None, gc=GC):
    u = np.zeros(4)
    att = np.zeros(3)
    mem = np.zeros(6) if memory is None else memory
    ref_vel = np.asarray(ref_vel, dtype=float)
    geometric_update(np.asarray(ref, float), ref_vel, np.asarray(nav, float), mem, 0.01, False,
                     gc, VC, u, att)  # fmt: skip
    return u, att


def test_hover_on_the_reference_asks_for_the_weight_and_no_torque():
    nav = np.zeros(12)
    nav[2] = 10.0
    u, att = _step([0, 0, 10.0, 0.0], nav)
    assert u[0] == pytest.approx(VC.mass_kg * G, rel=1e-15)
    np.testing.assert_allclose(u[1:], 0.0, atol=1e-15)
    np.testing.assert_allclose(att, 0.0, atol=1e-15)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("delta", [0.05, -0.3, 0.7])
def test_attitude_error_is_sine_of_the_angle_about_its_axis(axis, delta):
    """A rotation by ``delta`` about one body axis from the desired (level, heading 0)
    attitude: ``e_R = sin(delta)`` on that axis, so the torque is ``-J k_R sin(delta)``, and
    the thrust is the weight's projection on the tilted axis."""
    nav = np.zeros(12)
    nav[2] = 10.0
    nav[3 + axis] = delta
    u, _ = _step([0, 0, 10.0, 0.0], nav)
    J = (VC.ixx, VC.iyy, VC.izz)[axis]
    want = np.zeros(3)
    want[axis] = -J * GC.kr[axis] * math.sin(delta)
    np.testing.assert_allclose(u[1:], want, rtol=1e-12, atol=1e-15)
    tilt = math.cos(delta) if axis < 2 else 1.0
    assert u[0] == pytest.approx(VC.mass_kg * G * tilt, rel=1e-12)


def test_rates_are_damped_and_the_gyroscopic_torque_cancelled():
    nav = np.zeros(12)
    nav[2] = 10.0
    w = np.array([0.3, -0.2, 0.5])
    nav[9:12] = w
    u, _ = _step([0, 0, 10.0, 0.0], nav)
    J = np.array([VC.ixx, VC.iyy, VC.izz])
    want = J * (-GC.kw * w) + np.cross(w, J * w)
    np.testing.assert_allclose(u[1:], want, rtol=1e-12, atol=1e-16)


def test_a_position_error_tilts_the_thrust_toward_the_reference():
    nav = np.zeros(12)
    nav[2] = 10.0
    # the first step's integral: k_i e dt (dt 0.01 s)
    fx = GC.kx[0] + GC.ki[0] * 0.01
    _, att = _step([1.0, 0.0, 10.0, 0.0], nav)  # 1 m ahead on x
    assert att[1] == pytest.approx(math.atan2(fx, G), rel=1e-12)  # pitch forward
    assert att[0] == pytest.approx(0.0, abs=1e-15)
    _, att = _step([0.0, 1.0, 10.0, 0.0], nav)  # 1 m to the left (+y): roll left is negative
    assert att[0] == pytest.approx(-math.atan2(fx, G), rel=1e-12)


def test_desired_thrust_axis_is_the_desired_force_whatever_the_heading():
    """b_3d is the desired force's direction and R_d is the rotation with the reference
    heading (Lee et al.'s construction)."""
    nav = np.zeros(12)
    nav[2] = 10.0
    for psi in (-2.5, 0.0, 1.0, 3.0):
        _, att = _step([0.8, -0.4, 10.5, psi], nav)
        Rd = rotation_body_to_world(*att)
        e = np.array([0.8, -0.4, 0.5])  # the reference less the position
        f = (GC.kx + GC.ki * 0.01) * e + [0.0, 0.0, G]
        np.testing.assert_allclose(Rd[:, 2], f / np.linalg.norm(f), rtol=1e-12, atol=1e-14)
        # b_2d is normal to the heading: b_1d lies in the plane of the heading and b_3d.
        heading = np.array([math.cos(psi), math.sin(psi), 0.0])
        assert Rd[:, 1] @ heading == pytest.approx(0.0, abs=1e-14)
        assert Rd[:, 0] @ heading > 0.0
        np.testing.assert_allclose(Rd.T @ Rd, np.eye(3), atol=1e-14)


def test_tilt_and_thrust_limits_hold_for_a_wild_error():
    nav = np.zeros(12)
    nav[2] = 10.0
    _, att = _step([500.0, 300.0, 10.0, 0.0], nav)
    R = rotation_body_to_world(*att)
    assert math.acos(R[2, 2]) == pytest.approx(GC.tilt_limit_rad, rel=1e-12)
    u, _ = _step([0.0, 0.0, -500.0, 0.0], nav)  # asked to fall: at least min_thrust_g
    assert u[0] == pytest.approx(VC.mass_kg * G * GC.min_thrust_g, rel=1e-12)


def test_horizontal_step_settles_as_its_gains_say():
    """A 1 m step on the ideal plant. Without the integral the loop is the second-order
    ``s^2 + 2 zeta omega s + omega^2`` (omega 1.2 rad/s, zeta 0.9): no overshoot beyond
    ``exp(-pi zeta / sqrt(1 - zeta^2)) = 0.15 %`` and 2 % reached after about
    ``4 / (zeta omega) = 3.7 s``. With the default integral it overshoots by under 5 % and
    comes back."""
    x0 = np.zeros(12)
    x0[2] = 10.0
    pd = ControlParams(law="geometric", geometric=GeometricParams(ki_xy_ps3=0.0))
    tr = closed_loop([1.0, 0.0, 10.0, 0.0], 12.0, x0, params=pd)
    x = tr[:, 0]
    assert x.max() < 1.0 + 0.005
    t_settle = np.nonzero(np.abs(x - 1.0) > 0.02)[0].max() * 1e-3
    assert 3.3 < t_settle < 4.5
    assert abs(x[-1] - 1.0) < 1e-3
    assert np.abs(tr[:, 2] - 10.0).max() < 0.01  # altitude held through the manoeuvre
    x = closed_loop([1.0, 0.0, 10.0, 0.0], 30.0, x0, params=GEO)[:, 0]
    assert 1.02 < x.max() < 1.05
    assert abs(x[-1] - 1.0) < 0.03


def test_moving_reference_is_followed_without_the_pid_lag():
    """A reference moving at 0.5 m/s: the velocity feed-forward removes the lag the paper's
    PI-D shows (about Kd v / Kp = 0.7 m, :mod:`quadnav.control.reference`)."""
    x0 = np.zeros(12)
    x0[2] = 10.0
    v = (0.5, 0.0, 0.0)
    geo = closed_loop([0.0, 0.0, 10.0, 0.0], 20.0, x0, params=GEO, ref_vel=v)
    pid = closed_loop([0.0, 0.0, 10.0, 0.0], 20.0, x0, ref_vel=v)
    t_end = 20.0
    ref_x = 0.5 * t_end
    assert abs(geo[-1, 0] - ref_x) < 0.03
    assert 0.5 < ref_x - pid[-1, 0] < 0.9  # the PI-D's lag, for contrast


def test_unknown_law_and_unstable_integral_are_refused():
    with pytest.raises(ScenarioError, match="law.*'pid', 'geometric'"):
        ControlParams(law="lqr")
    with pytest.raises(ScenarioError, match="ki_xy_ps3"):
        GeometricParams(ki_xy_ps3=5.0)
    with pytest.raises(ScenarioError, match="control.law"):
        quadnav.load_scenario("fig7-gps", {"control.law": "nope"})


def test_registry_lists_both_controllers_with_their_consts():
    assert list(CONTROLLERS)[:2] == ["pid", "geometric"]
    assert type(ControlParams().consts()).__name__ == "ControlConsts"
    assert type(GEO.consts()).__name__ == "GeometricConsts"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "over"),
    [
        ("fig7-gps", {}),
        ("urban-delivery", {"estimator.strategy": "fused-ekf"}),
    ],
    ids=["fig7-paper-ukf", "urban-fused-ekf"],
)
def test_geometric_controller_flies_the_shipped_paths(name, over):
    """In the loop, on the estimate: it completes, follows the path at least as closely as
    the PI-D, and the same seed gives the same flight bit for bit."""
    short = {"physics.duration_s": 60.0, **over}
    geo = {**short, "control.law": "geometric"}
    a = quadnav.simulate(quadnav.load_scenario(name, geo), seed=3)
    b = quadnav.simulate(quadnav.load_scenario(name, geo), seed=3)
    pid = quadnav.simulate(quadnav.load_scenario(name, short), seed=3)
    assert a.end_reason == "completed"
    np.testing.assert_array_equal(a.state, b.state)
    rms_geo = a.metrics()["rms_horizontal_tracking_error_m"]
    rms_pid = pid.metrics()["rms_horizontal_tracking_error_m"]
    assert rms_geo <= rms_pid
