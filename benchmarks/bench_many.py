"""``quadnav.simulate_many`` against a loop of ``quadnav.simulate``: the same seeds, CPU time
per run, in one process (issue 25, item 3).

Usage::

    PYTHONPATH=src python benchmarks/bench_many.py [--scenario urban-delivery] [--runs 20]
        [--repeats 5]

Four ways to get each seed's metrics, interleaved repeat by repeat (the machine's speed drifts)
and the best of ``--repeats`` kept:

1. ``[quadnav.simulate(sc, s).metrics() for s in seeds]``;
2. ``quadnav.simulate_many(sc, seeds)`` and the metrics of each result;
3. ``quadnav.simulate_many(sc, seeds, reduce=metrics)``: each result reduced in place;
4. the same with ``lean=True`` (the campaign workers' way).
"""

from __future__ import annotations

import argparse
import time

import quadnav


def _metrics(r):
    return r.metrics()


WAYS = {
    "simulate, one by one": lambda sc, seeds: [quadnav.simulate(sc, s).metrics() for s in seeds],
    "simulate_many": lambda sc, seeds: [r.metrics() for r in quadnav.simulate_many(sc, seeds)],
    "simulate_many, reduce": lambda sc, seeds: quadnav.simulate_many(sc, seeds, _metrics),
    "simulate_many, reduce, lean": lambda sc, seeds: quadnav.simulate_many(
        sc, seeds, _metrics, lean=True
    ),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="urban-delivery")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    sc = quadnav.load_scenario(args.scenario)
    seeds = list(range(args.runs))
    quadnav.simulate_many(sc, seeds[:1], _metrics, lean=True)  # load both log kinds' loops
    quadnav.simulate(sc, 0)
    best = dict.fromkeys(WAYS, float("inf"))
    for _ in range(args.repeats):
        for name, way in WAYS.items():
            t0 = time.process_time()
            way(sc, seeds)
            best[name] = min(best[name], time.process_time() - t0)
    base = best["simulate, one by one"]
    print(f"{args.scenario}, {args.runs} seeds, CPU time per run (best of {args.repeats}):")
    for name, t in best.items():
        print(f"  {name:30s} {1e3 * t / args.runs:7.1f} ms  ({base / t:.2f} x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
