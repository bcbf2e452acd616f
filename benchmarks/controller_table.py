"""The controllers side by side (docs/model.md, "Geometric control"): each shipped scenario of
the table flown with ``control.law = "pid"`` and ``"geometric"`` over the same seeds, with the
runs completed, the horizontal tracking RMS (median and worst) and the worst deviation from the
path.

    PYTHONPATH=src nice -n 5 python benchmarks/controller_table.py [--seeds 10] [--first 0]

Both controllers act on the same estimate (the scenario's strategy), so the difference is the
controller's alone.
"""

from __future__ import annotations

import argparse
import statistics

import quadnav
from quadnav.sim.scenarios import load_scenario

#: label -> (scenario, overrides)
CASES = {
    "fig7-gps (paper UKF)": ("fig7-gps", {}),
    "fig9-multimode (paper UKF, 5 s denial)": ("fig9-multimode", {}),
    "urban-delivery (fused EKF)": ("urban-delivery", {"estimator.strategy": "fused-ekf"}),
    "urban-delivery (paper switching)": ("urban-delivery", {}),
    "threat-jamming (fused EKF)": ("threat-jamming", {"estimator.strategy": "fused-ekf"}),
}
LAWS = ("pid", "geometric")


def row(label: str, law: str, seeds: range) -> str:
    name, over = CASES[label]
    sc = load_scenario(name, {**over, "control.law": law})
    done, rms, dev = 0, [], []
    for seed in seeds:
        res = quadnav.simulate(sc, seed=seed)
        m = res.metrics()
        done += res.end_reason == "completed"
        rms.append(m["rms_horizontal_tracking_error_m"])
        dev.append(m["max_path_deviation_m"])
    n = len(seeds)
    return (
        f"| {label} | {law} | {done}/{n} | {statistics.median(rms):.2f} | {max(rms):.2f} "
        f"| {max(dev):.2f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first", type=int, default=0, help="first seed")
    ap.add_argument("--only", default=None, help="substring of the case labels to fly")
    args = ap.parse_args()
    seeds = range(args.first, args.first + args.seeds)
    print(
        "| scenario (estimator) | controller | completed | tracking RMS, median [m] "
        "| tracking RMS, worst [m] | worst path deviation [m] |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for label in CASES:
        if args.only and args.only not in label:
            continue
        for law in LAWS:
            print(row(label, law, seeds), flush=True)


if __name__ == "__main__":
    main()
