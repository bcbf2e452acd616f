"""The table of docs/threats.md: each GNSS threat flown by the paper's switching and by the
fused EKF and UKF over a few seeds, with the worst deviation from the path, the detection delay and
the events.

    PYTHONPATH=src nice -n 5 python benchmarks/threat_table.py [--seeds 5] [--duration 120]

Every row is a shipped scenario (``threat-*``) or ``threat-spoofing`` with its spoofer
replaced by another threat through overrides, so that all rows fly the same path.
"""

from __future__ import annotations

import argparse
import math
from collections import Counter

import quadnav
from quadnav.sim.scenarios import load_scenario

#: The shipped spoofer at rate 0 (no effect; its start, 40 s, stays the threat's start).
OFF_SPOOF = {"faults.gnss_spoofing.rate_mps": 0.0}
#: name -> (scenario, overrides)
THREATS = {
    "none (spoofer at rate 0)": ("threat-spoofing", OFF_SPOOF),
    "jamming (shipped)": ("threat-jamming", {}),
    "spoofing drag 0.5 m/s, ramp 0.05 m/s² (shipped)": ("threat-spoofing", {}),
    "spoofing drag 0.5 m/s, ramp 0.02 m/s²": (
        "threat-spoofing",
        {"faults.gnss_spoofing.accel_mps2": 0.02},
    ),
    "spoofing drag 0.5 m/s, no ramp": ("threat-spoofing", {"faults.gnss_spoofing.accel_mps2": 0}),
    "jump 50 m east at 40 s": (
        "threat-spoofing",
        {**OFF_SPOOF, "faults.gnss_jump.start_s": 40.0, "faults.gnss_jump.offset_m": [50, 0, 0]},
    ),
    "freeze 40 s + 10 s": (
        "threat-spoofing",
        {**OFF_SPOOF, "faults.gnss_freeze.start_s": 40.0, "faults.gnss_freeze.duration_s": 10.0},
    ),
    "intermittent (shipped)": ("threat-intermittent", {}),
    "latency 0.5 s from 40 s": (
        "threat-spoofing",
        {**OFF_SPOOF, "faults.gnss_latency.start_s": 40.0, "faults.gnss_latency.latency_s": 0.5},
    ),
    "2-D fix 40 s + 20 s": (
        "threat-spoofing",
        {**OFF_SPOOF, "faults.gnss_2d.start_s": 40.0, "faults.gnss_2d.duration_s": 20.0},
    ),
}
STRATEGIES = {
    "paper switching": "paper-switching",
    "fused EKF": "fused-ekf",
    "fused UKF": "fused-ukf",
}
SHOWN = ("gnss_inconsistent", "raim_alarm", "gnss_rejected", "position_invalid", "mode_switch")


def _fmt(values, unit="", digits=1) -> str:
    vals = [v for v in values if not math.isnan(v)]
    if not vals:
        return "not detected"
    lo, hi = min(vals), max(vals)
    miss = len(values) - len(vals)
    body = f"{lo:.{digits}f}{unit}" if lo == hi else f"{lo:.{digits}f}–{hi:.{digits}f}{unit}"
    return body + (f" ({miss} not)" if miss else "")


def row(name: str, strategy: str, seeds: int, duration: float) -> str:
    scenario, over = THREATS[name]
    sc = load_scenario(
        scenario,
        {**over, "physics.duration_s": duration, "estimator.strategy": STRATEGIES[strategy]},
    )
    dev, delay, ends, events = [], [], Counter(), Counter()
    for seed in range(seeds):
        res = quadnav.simulate(sc, seed=seed)
        m = res.metrics()
        dev.append(m["max_path_deviation_m"])
        delay.append(m.get("threat_detection_delay_s", math.nan))
        ends[res.end_reason] += 1
        for e in res.events:
            if e.kind in SHOWN:
                events[e.kind] += 1
    ev = ", ".join(f"{k} ×{v / seeds:.3g}" for k, v in events.items()) or "-"
    end = ", ".join(f"{k} {v}" for k, v in ends.items())
    return f"| {name} | {strategy} | {end} | {max(dev):.2f} | {_fmt(delay, ' s')} | {ev} |"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--only", default=None, help="substring of the threat names to fly")
    args = ap.parse_args()
    print(
        "| threat | strategy | end (runs) | worst path deviation [m] | detection delay | "
        "events per run |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for name in THREATS:
        if args.only and args.only not in name:
            continue
        for strategy in STRATEGIES:
            print(row(name, strategy, args.seeds, args.duration), flush=True)


if __name__ == "__main__":
    main()
