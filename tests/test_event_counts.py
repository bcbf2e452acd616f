"""No count silently capped (issue 27, class 2): the loop counts every event of every kind
whatever its buffer keeps; the buffer keeps the first ones; a truncated list says so in the
metrics, in a campaign's rows and in its report."""

import math

import numpy as np
import pyarrow as pa
import pytest

from quadnav.campaigns.report import _truncated
from quadnav.campaigns.runner import run_row
from quadnav.campaigns.spec import METRICS
from quadnav.campaigns.storage import EVENT_TYPE
from quadnav.navigation.fused import make_fusion_workspace
from quadnav.navigation.paper_ukf import make_workspace
from quadnav.sim.loop import make_buffers, make_clock, prepare, run_prepared
from quadnav.sim.results import COUNTED_EVENTS, TRUNCATED_EVENT, SimulationResult
from quadnav.sim.scenarios import load_scenario

#: An accelerometer bias the fused EKF does not expect: its gate rejects fix after fix (about
#: 150 events in the minute); a motor lost at 50 s ends the run with an event (the last slot).
SPOOFED = (
    "urban-delivery",
    {
        "estimator.strategy": "fused-ekf",
        "faults.imu_bias.start_s": 20.0,
        "faults.imu_bias.accel_mps2": [0.5, 0.0, 0.0],
        "faults.motor.start_s": 50.0,
        "physics.duration_s": 60.0,
    },
)


def _fly(name, overrides, seed, n_events):
    sc = load_scenario(name, overrides)
    pr = prepare(sc, seed)
    buf = make_buffers(pr.n_log, n_events=n_events)
    out = run_prepared(pr, buf, make_workspace(), make_fusion_workspace(), make_clock())
    return SimulationResult.from_buffers(sc, seed, buf, *out)


@pytest.fixture(scope="module")
def full_and_cut():
    full = _fly(*SPOOFED, 3, n_events=16384)
    cut = _fly(*SPOOFED, 3, n_events=8)
    return full, cut


def test_every_kind_is_counted_past_the_buffer(full_and_cut):
    full, cut = full_and_cut
    assert full.events_dropped == 0 and len(full.events) > 100  # the case has many events
    np.testing.assert_array_equal(cut.state, full.state)  # the buffer does not change the flight
    expected: dict[str, int] = {}
    for e in full.events:
        expected[e.kind] = expected.get(e.kind, 0) + 1
    assert cut.event_counts == full.event_counts == expected
    # The first ones are kept, and the event that ended the run in the last slot.
    assert full.end_reason != "completed" and cut.end_reason == full.end_reason
    assert cut.events == [*full.events[:7], full.events[-1]]
    assert cut.events_dropped == len(full.events) - 8
    for kind in ("gnss_rejected", "mode_switch", "covariance_repaired", "gnss_inconsistent"):
        assert cut.count(kind) == full.count(kind) == sum(e.kind == kind for e in full.events)


def test_the_metrics_are_exact_and_say_the_list_is_cut(full_and_cut):
    full, cut = full_and_cut
    m_full, m_cut = full.metrics(), cut.metrics()
    for k, v in m_full.items():
        if k == "events_dropped":
            continue
        same = v == m_cut[k] or (isinstance(v, float) and math.isnan(v) and math.isnan(m_cut[k]))
        assert same, f"{k}: {v} with every event stored, {m_cut[k]} with 8 slots"
    assert m_cut["events_dropped"] == cut.events_dropped > 0
    summary = cut.summary()
    assert summary["events_dropped"] == cut.events_dropped
    assert summary["event_counts"] == full.event_counts


def test_a_campaign_row_counts_them_all_and_marks_its_list(full_and_cut):
    full, cut = full_and_cut
    metrics = tuple(
        m for m in ("covariance_repairs", "mode_switches", "events_dropped") if m in METRICS
    )
    row_full, row_cut = run_row(full, metrics, ()), run_row(cut, metrics, ())
    for kind in COUNTED_EVENTS:
        assert row_cut[f"events_{kind}"] == row_full[f"events_{kind}"] == full.count(kind)
    assert row_full["events"][-1]["kind"] != TRUNCATED_EVENT
    marker = row_cut["events"][-1]
    assert marker["kind"] == TRUNCATED_EVENT and marker["value"] == cut.events_dropped
    assert math.isnan(marker["time_s"]) and len(row_cut["events"]) == 9
    # The report finds the marked rows (and only those) in the stored column.
    column = pa.chunked_array([pa.array([row_full["events"], row_cut["events"], []], EVENT_TYPE)])
    assert _truncated(column).tolist() == [False, True, False]


def test_the_flight_review_says_the_list_is_cut(full_and_cut):
    """The review's "what went wrong" list counts from the loop's counts and says the list
    is cut; with every event stored it says nothing of the kind."""
    from quadnav.analysis.findings import EVENT_ROWS, findings

    full, cut = full_and_cut
    label = EVENT_ROWS["gnss_rejected"][0]
    by_label = {f.label: f for f in findings(cut)}
    assert by_label[label].count == full.count("gnss_rejected") > 8
    cut_rows = [f for f in by_label.values() if f.label.startswith("event list truncated")]
    assert len(cut_rows) == 1 and cut_rows[0].count == cut.events_dropped
    assert not any(f.label.startswith("event list truncated") for f in findings(full))
