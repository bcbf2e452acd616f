"""The paper's Table 2 aids and the magnetometer as measurement sources (issue 9, items 1 and 6).

* geometry: no range or beacon fix beyond the maximum range, a building between station and
  vehicle removes the range (or biases it late with an NLOS model), a box behind the station
  does not; the map's legs and their active windows;
* the Jacobian of every aid against finite differences of its ``h`` through the filters'
  retraction (attitude included, for the beacons and the magnetometer);
* the scenario tables: off by default, validated, refused with the paper's switching;
* short outage flights: each aid keeps the fused filter's position error (heading error for
  the magnetometer) below the run without it, NEES plausible (slow: more seeds, both kinds).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import quadnav
from quadnav.navigation.fused import (
    N_FUSED,
    _euler_jac,
    _retract,
    _rot_angles,
    _rot_euler,
    make_fusion_workspace,
)
from quadnav.navigation.paper_ukf import make_workspace
from quadnav.navigation.sources import (
    MAX_DIM,
    REGISTRY,
    SMON_N_ACCEPTED,
    plan_sources,
    source_h,
    source_jacobian,
)
from quadnav.navigation.sources import beacons as src_beacons
from quadnav.navigation.sources import magnetometer as src_mag
from quadnav.navigation.sources import map_aid as src_map
from quadnav.navigation.sources import ranging as src_ranging
from quadnav.noise import stream_key
from quadnav.sensors.gnss import Box, obstacle_array
from quadnav.sensors.magnetometer import field_world
from quadnav.sensors.map_aid import route_legs
from quadnav.sensors.ranging import segment_blocked
from quadnav.sim.loop import STREAM_INDEX, STREAMS, make_buffers, make_clock, prepare, run_prepared
from quadnav.validation import ScenarioError

ALL_AIDS = {
    "estimator.strategy": "fused-ekf",
    "imu.preset": "icm42688p",
    "ranging.stations_m": [[-5.0, -5.0, 1.5], [25.0, -5.0, 1.5]],
    "beacons.positions_m": [[0.0, 0.0, 0.0]],
    "map.enabled": True,
    "magnetometer.preset": "lis3mdl",
}

#: A building 10-12 m east of the origin, 20 m tall, across y = -5..5.
WORLD = obstacle_array([Box(10.0, 12.0, -5.0, 5.0, 20.0)])
NO_WORLD = np.zeros((0, 7))


def _truth(p, euler=(0.0, 0.0, 0.0)):
    x = np.zeros(12)
    x[0:3] = p
    x[3:6] = euler
    return x


def _zR():
    return np.zeros(MAX_DIM), np.zeros((MAX_DIM, MAX_DIM))


# ---------------------------------------------------------------------------------------------
# Geometry


def test_segment_blocked_by_a_building_between_only():
    p = np.array([20.0, 0.0, 8.0])
    assert segment_blocked(p, np.array([0.0, 0.0, 1.5]), WORLD)  # through the building
    assert not segment_blocked(p, np.array([20.0, 30.0, 1.5]), WORLD)  # beside it
    assert not segment_blocked(p, np.array([0.0, 0.0, 40.0]), WORLD)  # over its roof
    # The building on the line's extension beyond the station does not block.
    assert not segment_blocked(np.array([30.0, 0.0, 8.0]), np.array([14.0, 0.0, 8.0]), WORLD)
    assert not segment_blocked(p, np.array([0.0, 0.0, 1.5]), NO_WORLD)


def test_ranging_range_limit_blocking_and_nlos_bias():
    par = np.array([0.0, 0.0, 1.5, 100.0, 0.1, 0.001, 0.0])
    e = np.array([0.0, 1.0, 0.0, 0.0])  # no white noise; a unit exponential of 1
    z, R = _zR()
    assert src_ranging.measure(par, e, _truth([60.0, 30.0, 8.0]), NO_WORLD, z, R)
    r = math.dist([60.0, 30.0, 8.0], [0.0, 0.0, 1.5])
    assert z[0] == pytest.approx(r)
    assert R[0, 0] == pytest.approx(0.1**2 + (0.001 * r) ** 2)
    assert not src_ranging.measure(par, e, _truth([99.0, 20.0, 8.0]), NO_WORLD, z, R)  # > 100 m
    behind = _truth([20.0, 0.0, 8.0])  # the building stands between it and the station
    assert src_ranging.measure(par, e, behind, NO_WORLD, z, R)
    assert not src_ranging.measure(par, e, behind, WORLD, z, R)
    par[6] = 3.0  # NLOS modelled: the range arrives, 3 m late
    assert src_ranging.measure(par, e, behind, WORLD, z, R)
    assert z[0] == pytest.approx(math.dist([20.0, 0.0, 8.0], [0.0, 0.0, 1.5]) + 3.0)


def test_beacon_fix_within_50_m_in_the_body_frame():
    par = np.array([0.0, 0.0, 0.0, 50.0, 1e-3, 0.5, 0.0])  # no floor: the bare optics
    e = np.zeros(4)
    z, R = _zR()
    eta = (0.1, -0.05, 0.8)
    x = _truth([20.0, 15.0, 10.0], eta)
    assert src_beacons.measure(par, e, x, NO_WORLD, z, R)
    Rw = np.array(_rot_euler(*eta)).reshape(3, 3)
    w = -np.array([20.0, 15.0, 10.0])
    np.testing.assert_allclose(z[:3], Rw.T @ w, atol=1e-12)
    d = np.linalg.norm(w)
    u = Rw.T @ w / d
    # Noise: bearing x distance across, d^2 / size along the line of sight.
    np.testing.assert_allclose(R[:3, :3] @ u, (1e-3 * d * d / 0.5) ** 2 * u, rtol=1e-9)
    assert np.trace(R[:3, :3]) == pytest.approx(2 * (1e-3 * d) ** 2 + (1e-3 * d * d / 0.5) ** 2)
    assert not src_beacons.measure(par, e, _truth([40.0, 30.0, 10.0]), NO_WORLD, z, R)  # 51 m
    # Behind the building: no fix.
    assert not src_beacons.measure(par, e, _truth([20.0, 0.0, 8.0]), WORLD, z, R)
    e[:3] = (1.0, -1.0, 2.0)
    assert src_beacons.measure(par, e, x, NO_WORLD, z, R)
    dev = z[:3] - Rw.T @ w
    assert dev @ u == pytest.approx(2.0 * 1e-3 * d * d / 0.5)  # the along-sight draw
    assert np.linalg.norm(dev - (dev @ u) * u) == pytest.approx(math.sqrt(2) * 1e-3 * d)


def test_route_legs_and_map_windows():
    s = quadnav.load_scenario("fig9-multimode")
    legs = route_legs(*s.trajectory.knots())
    assert len(legs) == 4  # east, north, south, west
    t0, t1, ax, ay, nx, ny = legs[0]
    assert (ax, ay, nx, ny) == pytest.approx((0.0, 0.0, 0.0, 1.0))  # east: left is north
    assert t0 == pytest.approx(s.trajectory.takeoff_end_s)
    assert t1 - t0 == pytest.approx(20.0 / s.trajectory.speed_mps)
    sm = s.with_overrides(ALL_AIDS)
    keys = {name: stream_key(0, i) for i, name in enumerate(REGISTRY)}
    plan = plan_sources(sm, 220_000, keys, N_FUSED)
    legs_in_bank = [i for i, n in enumerate(plan.names) if n.startswith("map[")]
    assert len(legs_in_bank) == 4
    bank = plan.bank
    for j, leg in zip(legs_in_bank, legs, strict=True):
        rows = bank.noise[bank.row0[j] : bank.row0[j] + 221]  # 1 Hz: sample i at t = i s
        active = np.flatnonzero(rows[:, 1])
        assert active[0] == math.ceil(leg[0]) and active[-1] == math.ceil(leg[1]) - 1
        z, R = _zR()
        assert src_map.measure(bank.par[j], rows[active[0]], _truth([0, 0, 0]), NO_WORLD, z, R)
        assert z[0] == rows[0, 0] and R[0, 0] == pytest.approx(6.0**2 / 3 + 2.0**2)
        assert not src_map.measure(bank.par[j], rows[0], _truth([0, 0, 0]), NO_WORLD, z, R)


def test_matched_map_sees_the_true_offset_within_the_street_only():
    s = quadnav.load_scenario("fig9-multimode").with_overrides({**ALL_AIDS, "map.mode": "matched"})
    keys = {name: stream_key(0, i) for i, name in enumerate(REGISTRY)}
    plan = plan_sources(s, 220_000, keys, N_FUSED)
    j = plan.names.index("map[0]")  # east along y = 0: the offset is y
    par = plan.bank.par[j]
    e = np.array([0.7, 1.0, -1.5, 0.0])  # map offset 0.7 m, active, one unit normal
    z, R = _zR()
    assert src_map.measure(par, e, _truth([10.0, 2.0, 10.0]), NO_WORLD, z, R)
    assert z[0] == pytest.approx(2.0 + 0.7 - 1.5 * 0.5)
    assert R[0, 0] == pytest.approx(0.5**2 + 2.0**2)
    assert not src_map.measure(par, e, _truth([10.0, -6.5, 10.0]), NO_WORLD, z, R)  # off it


def test_magnetometer_field_and_reading():
    m = field_world(48.0, 64.0, 0.0)
    assert np.linalg.norm(m) == pytest.approx(48.0)
    assert m[0] == pytest.approx(0.0) and m[1] > 0 and m[2] < 0  # north and down
    s = quadnav.load_scenario("outage-magnetometer")
    keys = {name: stream_key(0, i) for i, name in enumerate(REGISTRY)}
    bank = plan_sources(s, 1000, keys, N_FUSED).bank
    par = bank.par[0]
    z, R = _zR()
    eta = (0.05, 0.1, 1.2)
    assert src_mag.measure(par, np.zeros(4), _truth([0, 0, 10], eta), NO_WORLD, z, R)
    Rw = np.array(_rot_euler(*eta)).reshape(3, 3)
    np.testing.assert_allclose(z[:3], Rw.T @ s.magnetometer.field() + par[6:9], atol=1e-12)
    np.testing.assert_allclose(np.diag(R[:3, :3]), np.array([0.32, 0.32, 0.41]) ** 2)
    # The hard-iron draw is the preset's std times a unit normal, per run.
    assert 0.0 < np.max(np.abs(par[6:9])) < 5.0


# ---------------------------------------------------------------------------------------------
# The filter side


def _retracted(x, d):
    out = np.empty_like(x)
    R1 = _retract(x, _rot_euler(x[6], x[7], x[8]), _euler_jac(x[7], x[8]), d, out)
    out[6], out[7], out[8] = _rot_angles(R1)
    return out, np.array(R1)


def test_every_aid_jacobian_matches_finite_differences_of_h():
    s = quadnav.load_scenario("fig9-multimode").with_overrides(ALL_AIDS)
    keys = {name: stream_key(0, i) for i, name in enumerate(REGISTRY)}
    plan = plan_sources(s, 1000, keys, N_FUSED)
    bank = plan.bank
    assert set(int(c) for c in bank.code) == {1, 2, 3, 4}  # every aid flies here
    n = N_FUSED + plan.state_std0.shape[0]
    rng = np.random.default_rng(3)
    x = np.zeros(n)
    x[0:3] = (13.0, 4.0, 9.0)
    x[3:6] = (1.0, 0.5, -0.2)
    x[6:9] = (0.2, -0.15, 2.1)
    x[9:15] = rng.standard_normal(6) * 0.01
    x[N_FUSED:] = (0.3, -0.2, 0.5)
    rot = np.array(_rot_euler(x[6], x[7], x[8]))
    for s_i in range(bank.code.shape[0]):
        m = int(bank.dim[s_i])
        code, par, a0 = bank.code[s_i], bank.par[s_i], bank.aid0[s_i]
        H = np.zeros((MAX_DIM, n))
        source_jacobian(code, par, a0, x, rot, H)
        num = np.zeros((m, n))
        eps = 1e-6
        for j in range(n):
            d = np.zeros(n)
            d[j] = eps
            xp, rp = _retracted(x, d)
            xm, rm = _retracted(x, -d)
            hp, hm = np.zeros(MAX_DIM), np.zeros(MAX_DIM)
            source_h(code, par, a0, xp, rp, hp)
            source_h(code, par, a0, xm, rm, hm)
            num[:, j] = (hp[:m] - hm[:m]) / (2 * eps)
        scale = max(1.0, float(np.max(np.abs(num))))
        np.testing.assert_allclose(H[:m], num, atol=1e-6 * scale, err_msg=plan.names[s_i])
        if code in (2, 4):  # beacons and magnetometer see the attitude, heading included
            assert np.max(np.abs(H[:m, 8])) > 0.1


def test_aids_are_off_by_default_and_validated():
    s = quadnav.load_scenario("fig9-multimode")
    assert not (s.ranging.enabled or s.beacons.enabled or s.map.enabled)
    assert not s.magnetometer.enabled
    fused = s.with_overrides({"estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"})
    assert prepare(fused, 0).inputs.sources.code.shape == (0,)
    # each source draws from its own child of the run's SeedSequence, at a fixed index
    names = ("barometer", "ranging", "beacons", "map", "magnetometer")
    assert [STREAM_INDEX[n] for n in names] == list(range(7, 12))
    assert set(names) <= set(STREAMS)
    with pytest.raises(ScenarioError, match="ranging.stations_m.*fused strategies"):
        s.with_overrides({"ranging.stations_m": [[0.0, 0.0, 0.0]]})
    with pytest.raises(ScenarioError, match=r"ranging.stations_m\[1\]"):
        fused.with_overrides({"ranging.stations_m": [[0.0, 0.0, 0.0], [1.0, "a", 0.0]]})
    with pytest.raises(ScenarioError, match="beacons.max_range_m"):
        fused.with_overrides({"beacons.max_range_m": 0.0})
    with pytest.raises(ScenarioError, match="magnetometer.rate_hz"):
        fused.with_overrides({"magnetometer.preset": "lis3mdl", "magnetometer.rate_hz": 100.0})
    with pytest.raises(ScenarioError, match="magnetometer.soft_iron"):
        fused.with_overrides({"magnetometer.soft_iron": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]})
    with pytest.raises(ScenarioError, match="map.half_width_m"):
        fused.with_overrides({"map.half_width_m": -1.0})
    for name in ("outage-ranging", "outage-beacons", "outage-map", "outage-magnetometer"):
        sc = quadnav.load_scenario(name)
        assert quadnav.sim.scenarios.scenario_from_dict(sc.to_dict()) == sc


# ---------------------------------------------------------------------------------------------
# Flights

#: A short flight: take-off and hover to 20 s, then east along y = 0 at 0.4 m/s; GNSS lost for
#: 30 s from t = 25 s. The dead-reckoning time-out is beyond the outage, so that every run flies
#: the route (without it, a run without a position aid fails safe 5 s into the outage).
SHORT = {
    "estimator.strategy": "fused-ekf",
    "imu.preset": "icm42688p",
    "physics.duration_s": 60.0,
    "gps.denial.start_s": 25.0,
    "gps.denial.duration_s": 30.0,
    "fusion.dead_reckoning_timeout_s": 40.0,
    "fusion.position_reset_timeout_s": 40.0,
}

AID_OF = {
    "ranging": {"ranging.stations_m": [[-5.0, -5.0, 1.5], [25.0, -5.0, 1.5], [10.0, 25.0, 1.5]]},
    "beacons": {"beacons.positions_m": [[-5.0, -5.0, 0.0], [25.0, 25.0, 0.0]]},
    "map": {"map.enabled": True, "map.mode": "matched"},
}


def _fly(s, seed):
    pr = prepare(s, seed)
    buf = make_buffers(pr.n_log)
    out = run_prepared(pr, buf, make_workspace(), make_fusion_workspace(), make_clock())
    return pr, buf, out[0]


def outage_errors(s, seed, axis=None):
    """Worst horizontal position error [m] (or of the one ``axis``) and worst |yaw error| [rad]
    in the outage, and the mean position NEES (3 dof) over it."""
    pr, buf, n = _fly(s, seed)
    t = buf.time[:n]
    d = s.gps.denial
    out = (t >= d.start_s) & (t <= d.end_s)
    ep = buf.nav[:n, 0:3] - buf.state[:n, 0:3]
    eyaw = np.angle(np.exp(1j * (buf.nav[:n, 5] - buf.state[:n, 5])))
    nees = np.sum(ep**2 / buf.cov_diag[:n, 0:3], axis=1)
    h = np.hypot(ep[:, 0], ep[:, 1]) if axis is None else np.abs(ep[:, axis])
    return float(np.max(h[out])), float(np.max(np.abs(eyaw[out]))), float(np.mean(nees[out])), pr


def _first_leg_offset(pr) -> float:
    """|the map's offset| [m] on the route's first leg (the leg of SHORT's outage): column 0
    of the leg's noise rows (sources/map_aid.py)."""
    bank = pr.inputs.sources
    return abs(float(bank.noise[bank.row0[0], 0]))


@pytest.mark.parametrize("aid", ["ranging", "beacons"])
def test_position_aids_keep_the_position_valid_through_the_outage(aid):
    """With PX4's 5 s dead-reckoning time-out, the run without a position aid fails safe in the
    outage (mode 2, hold and descend); with ranging or beacons it stays on the route."""
    base = quadnav.load_scenario("fig9-multimode").with_overrides(
        {k: v for k, v in SHORT.items() if not k.startswith("fusion.")}
    )
    modes = []
    for s in (base, base.with_overrides(AID_OF[aid])):
        _, buf, n = _fly(s, 2)
        modes.append(set(buf.mode[:n].tolist()))
    assert 2 in modes[0]
    assert 2 not in modes[1]


@pytest.mark.parametrize("aid", list(AID_OF))
def test_aid_bounds_the_outage_error(aid):
    base = quadnav.load_scenario("fig9-multimode").with_overrides(SHORT)
    s = base.with_overrides(AID_OF[aid])
    axis = 1 if aid == "map" else None  # the map: the error across the (east-west) street
    pos, yaw, nees, pr = outage_errors(s, 1, axis)
    pos0, yaw0, _, _ = outage_errors(base, 1, axis)
    assert np.all(pr.inputs.sources.mon[:, SMON_N_ACCEPTED] >= 0)
    assert pr.inputs.sources.mon[:, SMON_N_ACCEPTED].sum() > 10
    if aid == "map":  # cross-track only: the error across the street (y) is the map's
        assert pos < _first_leg_offset(pr) + 2.0  # own offset on the leg, and a transient
    else:
        assert pos < 1.0 and pos < pos0
    assert nees < 30.0  # 3 dof: far above would mean an overconfident filter


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
@pytest.mark.parametrize("aid", list(AID_OF))
def test_aid_bounds_the_outage_error_over_seeds(kind, aid):
    base = quadnav.load_scenario("fig9-multimode").with_overrides(
        {**SHORT, "estimator.strategy": kind}
    )
    s = base.with_overrides(AID_OF[aid])
    axis = 1 if aid == "map" else None
    res = [outage_errors(s, seed, axis)[:3] for seed in range(4)]
    pos, _, nees = (np.array(v) for v in zip(*res, strict=True))
    if aid == "map":
        # Bounded by the map's own offset (2 m std per leg, one draw per leg), which the
        # filters take as white: seeds 0-3 end 0.7-4.7 m across the street, 0.4-1.5 m more
        # than the first leg's offset (in 30 s the drift without the map, 0.9-3.4 m, is of
        # the same size: the bound shows in the shipped 60 s outage, docs/aids.md).
        off = [_first_leg_offset(outage_errors(s, seed, axis)[3]) for seed in range(4)]
        assert np.max(pos) < 3.0 * s.map.map_sigma_m and np.all(pos < np.array(off) + 2.0)
    else:
        assert np.max(pos) < 0.5
    assert np.mean(nees) < 12.0, nees


def heading_through_the_outage(s, seed):
    """|yaw error| at the end of the outage [rad], the mean yaw variance and the mean yaw NEES
    (1 dof) over it."""
    _, buf, n = _fly(s, seed)
    t = buf.time[:n]
    d = s.gps.denial
    out = (t >= d.start_s) & (t <= d.end_s)
    e = np.angle(np.exp(1j * (buf.nav[:n, 5] - buf.state[:n, 5])))[out]
    var = buf.cov_diag[:n, 5][out]
    return abs(e[-1]), float(np.mean(var)), float(np.mean(e**2 / var))


def _magnetometer_seeds(seeds):
    s = quadnav.load_scenario("outage-magnetometer")  # 60 s outage, the route's two corners
    s0 = s.with_overrides({"magnetometer.preset": "none"})
    ends, ends0 = [], []
    for seed in seeds:
        end, var, nees = heading_through_the_outage(s, seed)
        end0, var0, _ = heading_through_the_outage(s0, seed)
        assert end < math.radians(3.0)
        assert var < var0  # the field is information on the heading
        assert nees < 6.0
        ends.append(end)
        ends0.append(end0)
    assert np.mean(ends) < np.mean(ends0)  # seeds 0-4: 1.07 deg against 1.57 deg


@pytest.mark.slow
def test_magnetometer_bounds_the_heading_error():
    """Seed 0 of the shipped scenario: at the end of the 60 s outage the heading error is 0.7 deg
    with the LIS3MDL, 1.3 deg without (docs/aids.md)."""
    _magnetometer_seeds([0])


@pytest.mark.slow
def test_magnetometer_bounds_the_heading_error_over_seeds():
    _magnetometer_seeds(range(1, 5))
