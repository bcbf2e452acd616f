"""What went wrong in a run, as a short list for the top of the flight review.

The review used to print every band's intervals in one line (a fused filter's NIS flag on an
urban route gave some fifty of them). Here each kind of trouble is one row: how many times it
happened, the spells it happened in (occurrences closer than :data:`MERGE_GAP_S` merged into
one spell), and the time it lasted in all. The rows come from the run's bands (outages, modes,
the GNSS threat and the filter's flags, motors on a limit) and its events (the end of the run,
failsafes, RAIM alarms, rejected fixes and sources, covariance repairs and resets).
"""

from __future__ import annotations

import html
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.results import Event, SimulationResult

#: Occurrences closer than this [s] are one spell.
MERGE_GAP_S = 2.0
#: Distance from the path [m] beyond which the vehicle is said to have left it.
PATH_WARN_M = 2.0
#: Most spells a row lists; the rest are counted.
MAX_SPELLS = 6

#: ``span key -> (label, severity)`` of the rows made from intervals, in the order shown.
SPAN_ROWS = {
    "outage": ("GNSS outage (fewer satellites than modes.min_satellites)", "warn"),
    "accel": ("accelerometer mode (dead reckoning)", "info"),
    "failsafe": ("failsafe: position declared invalid", "bad"),
    "threat": ("GNSS threat acting (scenario's [faults])", "warn"),
    "flagged": ("fixes flagged by the filter's NIS test", "warn"),
    "saturation": ("a motor on its speed limit", "warn"),
}
#: ``event kind -> (label, severity)`` of the rows made from point events.
EVENT_ROWS = {
    "failsafe_action": ("failsafe action taken", "bad"),
    "raim_alarm": ("RAIM alarm", "warn"),
    "gnss_rejected": ("GNSS fix rejected by the innovation gate", "warn"),
    "position_reset": ("position reset to a fix", "warn"),
    "covariance_repaired": ("filter covariance repaired", "warn"),
    "update_skipped": ("filter update skipped", "warn"),
}
#: How a run that ended early is named.
END_LABELS = {
    "crash": "crashed",
    "collision": "collision with an obstacle",
    "loss_of_control": "loss of control",
    "diverged": "flew away (diverged)",
    "nonfinite_state": "state became non-finite",
    "estimator_diverged": "estimator diverged",
    "interrupted": "interrupted",
    "landed": "landed (failsafe)",
}


@dataclass(frozen=True)
class Finding:
    """One row of the list: ``count`` occurrences in ``spells`` ``(start_s, end_s, n)``
    (merged; a point event is a spell of no length), lasting ``total_s`` in all (None for
    point events)."""

    label: str
    severity: str  # "bad", "warn" or "info"
    count: int
    spells: tuple[tuple[float, float, int], ...]
    total_s: float | None


def merge_intervals(spans, gap_s: float = MERGE_GAP_S) -> list[tuple[float, float, int]]:
    """``[(start_s, end_s, n), ...]``: ``spans`` ``(start, end)`` sorted, and those that overlap
    or are less than ``gap_s`` apart joined; ``n`` counts the spans in each."""
    out: list[list] = []
    for a, b in sorted((float(a), float(max(a, b))) for a, b in spans):
        if out and a - out[-1][1] < gap_s:
            out[-1][1] = max(out[-1][1], b)
            out[-1][2] += 1
        else:
            out.append([a, b, 1])
    return [(a, b, n) for a, b, n in out]


def _source_spans(events: list[Event], t_end: float) -> dict[str, list[tuple[float, float]]]:
    """``{source: [(rejected_s, resumed_s), ...]}`` of the sources' rejection runs."""
    out: dict[str, list] = {}
    open_at: dict[str, float] = {}
    for e in events:
        if e.kind.endswith("_rejected") and e.kind != "gnss_rejected":
            src = e.kind[: -len("_rejected")]
            open_at.setdefault(src, e.time_s)
        elif e.kind.endswith("_resumed"):
            src = e.kind[: -len("_resumed")]
            if src in open_at:
                out.setdefault(src, []).append((open_at.pop(src), e.time_s))
    for src, a in open_at.items():
        out.setdefault(src, []).append((a, t_end))
    return out


def findings_from(
    events: list[Event],
    spans: dict[str, list[tuple[float, float]]],
    t_end: float,
    end_reason: str = "completed",
) -> list[Finding]:
    """The rows of :func:`findings` from a run's ``events``, its intervals ``spans`` (keys of
    :data:`SPAN_ROWS`; missing keys: none) and its last time ``t_end`` [s]."""
    rows: list[Finding] = []
    if end_reason != "completed":
        t = next((e.time_s for e in events if e.kind == end_reason), t_end)
        label = f"run ended early: {END_LABELS.get(end_reason, end_reason)}"
        sev = "info" if end_reason == "landed" else "bad"
        rows.append(Finding(label, sev, 1, ((t, t, 1),), None))
    for key, (label, sev) in SPAN_ROWS.items():
        got = [s for s in spans.get(key, []) if s[1] >= s[0]]
        if got:
            total = sum(b - a for a, b, _ in merge_intervals(got, 0.0))
            rows.append(Finding(label, sev, len(got), tuple(merge_intervals(got)), total))
    for src, got in sorted(_source_spans(events, t_end).items()):
        total = sum(b - a for a, b, _ in merge_intervals(got, 0.0))
        label = f"{src} samples rejected by the innovation gate"
        rows.append(Finding(label, "warn", len(got), tuple(merge_intervals(got)), total))
    triggers = [e for e in events if e.kind == "failsafe"]
    if triggers:
        from ..sim.failsafe import TRIGGER_NAMES

        names = sorted({TRIGGER_NAMES.get(int(e.value), "?") for e in triggers})
        spells = merge_intervals([(e.time_s, e.time_s) for e in triggers])
        label = f"failsafe triggered ({', '.join(names)})"
        rows.append(Finding(label, "bad", len(triggers), tuple(spells), None))
    for kind, (label, sev) in EVENT_ROWS.items():
        got = [(e.time_s, e.time_s) for e in events if e.kind == kind]
        if got:
            rows.append(Finding(label, sev, len(got), tuple(merge_intervals(got)), None))
    return rows


def findings(res: SimulationResult) -> list[Finding]:
    """What went wrong in ``res``: one :class:`Finding` per kind, the worst first."""
    from .metrics import segments
    from .style import band_intervals, gnss_band_intervals, saturated_samples

    t = res.time
    spans = {**band_intervals(res), **gnss_band_intervals(res)}
    m = res.scenario.motors
    sat = saturated_samples(res.motor_speeds, m.min_speed_radps, m.max_speed_radps)
    spans["saturation"] = [(float(t[a]), float(t[b - 1])) for a, b in segments(sat)]
    rows = findings_from(res.events, spans, float(t[-1]), res.end_reason)
    rows += _path_departures(res)
    if res.events_dropped:  # the list holds the first events: counts from the loop's, exact
        exact = {label: res.count(kind) for kind, (label, _) in EVENT_ROWS.items()}
        rows = [replace(f, count=exact.get(f.label, f.count)) for f in rows]
        label = (
            f"event list truncated: the first {len(res.events)} stored, "
            f"{res.events_dropped} more only counted (counts exact, spells from those stored)"
        )
        rows.append(Finding(label, "warn", res.events_dropped, (), None))
    order = {"bad": 0, "warn": 1, "info": 2}
    return sorted(rows, key=lambda f: order[f.severity])


def _path_departures(res: SimulationResult) -> list[Finding]:
    """The spells farther than :data:`PATH_WARN_M` from the path (a vehicle that left it)."""
    from .metrics import distance_to_polyline, segments

    d = distance_to_polyline(
        np.ascontiguousarray(res.state[:, :3]), res.scenario.trajectory.knots()[1]
    )
    far = d > PATH_WARN_M
    if not far.any():
        return []
    t = res.time
    got = [(float(t[a]), float(t[b - 1])) for a, b in segments(far)]
    i = int(np.nanargmax(d))
    label = f"more than {PATH_WARN_M:g} m from the path (worst {d[i]:.1f} m at {t[i]:.1f} s)"
    total = sum(b - a for a, b in got)
    return [Finding(label, "bad", len(got), tuple(merge_intervals(got)), total)]


def _spells_text(f: Finding) -> str:
    parts = []
    for a, b, n in f.spells[:MAX_SPELLS]:
        when = f"{a:.1f} s" if b - a < 0.05 else f"{a:.1f}-{b:.1f} s"
        parts.append(when + (f" ({n}\u00d7)" if n > 1 else ""))
    more = len(f.spells) - MAX_SPELLS
    return ", ".join(parts) + (f", and {more} more spells" if more > 0 else "")


def findings_html(rows: list[Finding]) -> str:
    """The list as an HTML table (``id="qn-findings"``), or one line when nothing went wrong."""
    if not rows:
        return (
            "<p id='qn-findings' class='ok'>Nothing went wrong: no GNSS outage, alarm, "
            "failsafe, rejected measurement, collision or saturated motor.</p>"
        )
    body = "".join(
        f"<tr class='{f.severity}'><td>{html.escape(f.label)}</td><td>{f.count}</td>"
        f"<td>{len(f.spells)}</td>"
        f"<td>{'' if f.total_s is None else f'{f.total_s:.1f} s'}</td>"
        f"<td>{html.escape(_spells_text(f))}</td></tr>"
        for f in rows
    )
    head = "<tr><th>what</th><th>times</th><th>spells</th><th>lasting</th><th>when</th></tr>"
    note = (
        f"<p class='meta'>Occurrences less than {MERGE_GAP_S:g} s apart are one spell; "
        "every event is in the table at the end of the page.</p>"
    )
    return f"<table id='qn-findings'>{head}{body}</table>{note}"
