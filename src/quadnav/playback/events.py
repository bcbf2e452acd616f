"""What happened during a replay, as events: the log's own dropouts and each filter's trouble.

A replay runs across the log's gaps (the IMU is interpolated over them, :mod:`.inputs`) and
never stops for a filter's trouble; both are reported here instead, in the form the simulated
flights use (:class:`quadnav.sim.results.Event`: time [s, log clock], kind, value):

* ``imu_gap`` -- the IMU stream stops for more than five sample periods; value: the gap [s].
* ``gnss_gap`` -- no usable fix for more than five fix periods outside the user's denials
  (receiver dropout, too few satellites, no 3-D fix); value: the gap [s].
* ``gnss_denied`` -- a ``deny`` window starts; value: its length [s].
* per strategy, at the first period of each run of its status bit
  (:data:`quadnav.navigation.fused.STATUS_BITS`): ``position_invalid`` (dead-reckoning
  time-out), ``pos_reset``, ``repaired`` (covariance repaired), ``update_skipped``,
  ``bad_input``; at each fix that starts a run of rejections, ``fix_rejected`` (value: the
  number of fixes in that run) and ``gnss_inconsistent`` (consistency alarm). The paper's
  navigation and a registered estimator (no status bits) report their mode switches,
  ``mode_switch`` (value: the new mode, 0 GPS, 1 accelerometer or dead reckoning).

Counts are exact (:func:`status_counts`); the event list keeps at most :data:`MAX_EVENTS`
per strategy and says how many it left out.
"""

from __future__ import annotations

import numpy as np

from ..logs.flightlog import find_gaps, mask_runs
from ..navigation.fused import FILTER_KINDS, STATUS_BITS
from ..sim.results import Event

#: Events kept per strategy (the counts stay exact beyond it).
MAX_EVENTS = 1000
#: A stream that pauses for more than this many of its median periods has a gap.
GAP_PERIODS = 5.0

#: Status bits reported once per period at the start of each run, per fused strategy.
_PERIOD_BITS = ("position_invalid", "pos_reset", "repaired", "update_skipped", "bad_input")
#: Status bits reported per fix at the start of each run of rejected fixes.
_FIX_BITS = {
    "fix_rejected": ("pos_rejected", "vel_rejected"),
    "gnss_inconsistent": ("gnss_inconsistent",),
}


def _run_starts(flag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices where runs of ``True`` (non-zero) start, and each run's length."""
    runs = np.array(mask_runs(np.asarray(flag) != 0), dtype=np.int64).reshape(-1, 2)
    return runs[:, 0], runs[:, 1] - runs[:, 0]


def log_events(pr) -> list[Event]:
    """The log's own events inside the replay window: IMU gaps, GNSS gaps outside the
    denials, and the denials' starts."""
    inp, opts = pr.inputs, pr.opts
    t0, t1 = inp.t0_s, float(inp.time_s[-1])
    ev = [Event(a, "imu_gap", b - a) for a, b in pr.log.gaps if t0 <= a <= t1]
    usable = inp.fix_usable & ~pr.fix_denied
    ft = inp.fix_time_s[usable]
    ev += [Event(a, "gnss_gap", b - a) for a, b in find_gaps(ft, GAP_PERIODS) if t0 <= a <= t1
           and not any(s <= b and a <= s + w for s, w in opts.deny)]  # fmt: skip
    ev += [Event(float(s), "gnss_denied", float(w)) for s, w in opts.deny]
    return sorted(ev, key=lambda e: e.time_s)


def status_counts(track) -> dict[str, int]:
    """Exact number of periods (fixes, for the per-fix bits) each status bit was set."""
    st = np.asarray(track.status, dtype=np.int64)
    fst = np.asarray(track.fix_status, dtype=np.int64)
    out = {name: int(np.count_nonzero(st & bit)) for name, bit in STATUS_BITS.items()
           if name in _PERIOD_BITS}  # fmt: skip
    for name, bits in _FIX_BITS.items():
        mask = sum(STATUS_BITS[b] for b in bits)
        out[name] = int(np.count_nonzero(fst & mask))
    return out


def strategy_events(pr, track) -> list[Event]:
    """A strategy's events (module docstring), in time order."""
    t, ft = pr.inputs.time_s, pr.inputs.fix_time_s
    ev: list[Event] = []
    if track.strategy not in FILTER_KINDS:  # no status bits: the paper's, a registered one
        mode = np.asarray(track.mode)
        for k in np.nonzero(np.diff(mode) != 0)[0] + 1:
            ev.append(Event(float(t[k]), "mode_switch", float(mode[k])))
        return ev
    st = np.asarray(track.status, dtype=np.int64)
    for name in _PERIOD_BITS:
        starts, lengths = _run_starts(st & STATUS_BITS[name])
        dt = pr.inputs.dt_s
        ev += [
            Event(float(t[k]), name, float(n * dt)) for k, n in zip(starts, lengths, strict=True)
        ]
    fst = np.asarray(track.fix_status, dtype=np.int64)
    for name, bits in _FIX_BITS.items():
        starts, lengths = _run_starts(fst & sum(STATUS_BITS[b] for b in bits))
        ev += [Event(float(ft[j]), name, float(n)) for j, n in zip(starts, lengths, strict=True)]
    return sorted(ev, key=lambda e: e.time_s)


def events_summary(pr, tracks: dict) -> dict:
    """JSON-able: the log's events, and per strategy its counts, its first
    :data:`MAX_EVENTS` events and how many were left out."""
    out: dict = {"log": [_as_dict(e) for e in log_events(pr)], "strategies": {}}
    for name, tr in tracks.items():
        ev = strategy_events(pr, tr)
        out["strategies"][name] = {
            "counts": status_counts(tr) if name in FILTER_KINDS else {
                "mode_switch": len(ev)},
            "events": [_as_dict(e) for e in ev[:MAX_EVENTS]],
            "events_dropped": max(len(ev) - MAX_EVENTS, 0),
        }  # fmt: skip
    return out


def _as_dict(e: Event) -> dict:
    return {"time_s": e.time_s, "kind": e.kind, "value": e.value}
