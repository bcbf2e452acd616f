"""Measurement sources' rejections as events, and the paper's UKF fusing the sources.

* the gate's bookkeeping (``note_gate``) and its events (``source_events``): one event when a
  run of rejections begins (value: the test ratio), one when a sample passes again (value: the
  run's length), none in between;
* in flight: a barometer with a tight gate gives alternating ``barometer_rejected`` /
  ``barometer_resumed`` events, counted as ``source_rejections`` in the metrics;
* ``estimator.fuse_sources``: validated; the paper UKF with a BMP388 through a 20 s outage on an
  ICM-42688-P keeps a smaller vertical error than without it, on every seed tried.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import quadnav
from quadnav.navigation.sources import SMON_EVENT, SMON_N_REJECTED, SMON_SIZE, empty_bank
from quadnav.navigation.update import note_gate
from quadnav.sim.results import EVENT_CODES, EVENT_NAMES
from quadnav.sim.stages import EventLog, make_buffers, source_events
from quadnav.validation import ScenarioError


def _one_source_bank():
    b = empty_bank()
    return b._replace(
        code=np.zeros(1, dtype=np.int64), mon=np.zeros((1, SMON_SIZE)), fresh=np.zeros(1, bool)
    )


def test_a_run_of_rejections_is_two_events():
    bank = _one_source_bank()
    buf = make_buffers(1, n_events=16)
    ev = EventLog(
        buf.ev_kind, buf.ev_time, buf.ev_value, np.zeros(3, dtype=np.int64), buf.ev_counts
    )
    ratios = [0.5, 2.0, 3.0, 9.0, 0.4, 0.3, math.nan, 0.2, 7.0]
    verdicts = []
    for i, r in enumerate(ratios):
        verdicts.append(note_gate(bank, 0, r))
        bank.mon[0, 2] = r  # SMON_TEST_RATIO, as source_update sets it
        source_events(float(i), bank, ev)
        assert bank.mon[0, SMON_EVENT] == 0.0  # consumed
    assert verdicts == [not r <= 1.0 for r in ratios]
    assert bank.mon[0, SMON_N_REJECTED] == 5
    n = int(ev.count[0])
    got = [
        (EVENT_NAMES[int(k)], t, v)
        for k, t, v in zip(ev.kind[:n], ev.time[:n], ev.value[:n], strict=True)
    ]
    assert got[0] == ("barometer_rejected", 1.0, 2.0)
    assert got[1] == ("barometer_resumed", 4.0, 3.0)
    assert got[2][:2] == ("barometer_rejected", 6.0) and math.isnan(got[2][2])
    assert got[3] == ("barometer_resumed", 7.0, 1.0)
    assert got[4] == ("barometer_rejected", 8.0, 7.0)
    assert n == 5


def test_source_event_codes_do_not_collide():
    assert len(set(EVENT_CODES.values())) == len(EVENT_CODES)
    assert EVENT_CODES["barometer_rejected"] == 64 and EVENT_CODES["barometer_resumed"] == 65


def test_barometer_rejections_are_events_in_flight():
    # A 1-sigma gate rejects about a third of the samples: many runs of rejections.
    s = quadnav.load_scenario(
        "outage-barometer",
        {"physics.duration_s": 8.0, "gps.denial.start_s": 3.0, "gps.denial.duration_s": 2.0,
         "barometer.gate_sigma": 1.0},
    )  # fmt: skip
    r = quadnav.simulate(s, 0)
    kinds = [e for e in r.events if e.kind.startswith("barometer_")]
    assert len(kinds) >= 4
    for a, b in zip(kinds, kinds[1:], strict=False):  # alternating, in time order
        assert a.kind != b.kind and a.time_s < b.time_s
    assert kinds[0].kind == "barometer_rejected"
    rejected = [e for e in kinds if e.kind == "barometer_rejected"]
    assert all(e.value > 1.0 for e in rejected)
    assert all(e.value >= 1 and e.value == int(e.value) for e in kinds[1::2])
    m = r.metrics()
    assert m["source_rejections"] == len(rejected)
    # a run of n rejections is two events, not n: more rejected samples than runs, and runs
    # of several samples among them
    n_rejected = sum(e.value for e in kinds if e.kind == "barometer_resumed")
    assert n_rejected > len(rejected)
    assert max(e.value for e in kinds[1::2]) >= 3
    # the default gate (5 sigma) rejects nothing on this flight
    quiet = quadnav.simulate(s.with_overrides({"barometer.gate_sigma": 5.0}), 0)
    assert quiet.metrics()["source_rejections"] == 0


# -------------------------------------------------------------------- the paper UKF's sources

PAPER_BARO = {
    "estimator.strategy": "paper-switching",
    "estimator.fuse_sources": True,
    "accelerometer.model": "strapdown",  # accelerometer mode on the IMU part, not the oracle
    "physics.duration_s": 95.0,
}


def test_fuse_sources_is_validated():
    base = quadnav.load_scenario("outage-barometer")
    with pytest.raises(ScenarioError, match="estimator.fuse_sources"):
        base.with_overrides({"estimator.fuse_sources": True})  # the fused EKF
    with pytest.raises(ScenarioError, match="estimator.fuse_sources"):
        base.with_overrides({**PAPER_BARO, "barometer.preset": "none"})
    with pytest.raises(ScenarioError, match="estimator.fuse_sources"):
        base.with_overrides({**PAPER_BARO, "estimator.enabled": False})
    with pytest.raises(ScenarioError, match="barometer.preset"):
        base.with_overrides({**PAPER_BARO, "estimator.fuse_sources": False})
    with pytest.raises(ScenarioError, match="fuse_sources"):
        base.with_overrides({**PAPER_BARO, "estimator.fuse_sources": "yes"})


def _vertical_error_in_outage(s, seed, must_complete=True) -> float:
    """The largest vertical estimate error [m] in the outage; ``inf`` for a run that ends in
    it (without the barometer the paper's UKF can dead-reckon its altitude into the ground)."""
    r = quadnav.simulate(s, seed)
    d = s.gps.denial
    w = (r.time >= d.start_s) & (r.time <= d.end_s)
    if r.end_reason != "completed":
        assert not must_complete, (seed, r.end_reason)
        return math.inf
    return float(np.max(np.abs(r.estimate[w, 2] - r.state[w, 2])))


@pytest.mark.slow
def test_paper_ukf_with_a_barometer_holds_altitude_through_an_outage():
    """outage-barometer's 20 s outage on an ICM-42688-P, flown by the paper's UKF."""
    with_baro = quadnav.load_scenario("outage-barometer", PAPER_BARO)
    without = with_baro.with_overrides(
        {"estimator.fuse_sources": False, "barometer.preset": "none"}
    )
    for seed in range(3):
        a = _vertical_error_in_outage(with_baro, seed)
        b = _vertical_error_in_outage(without, seed, must_complete=False)
        assert a < b, (seed, a, b)
        assert a < 0.5  # the offset is calibrated on the ground; what is left is its drift
