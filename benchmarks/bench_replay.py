"""Speed of a log replay: reading the log, each strategy over the whole log, the denial sweep.

Run with ``python benchmarks/bench_replay.py [LOG]`` (default: the shipped ArduCopter log,
``tests/data/real-flights/ardupilot-log171.bin``, 243 s). Every figure is the best of
``--repeats`` runs after one untimed run that compiles the filters (or loads them from Numba's
cache): the machine may be shared, and the minimum is the run least disturbed. The compiled
time (``estimator``) is the filter loop alone; ``replay`` adds the preparation (IMU means on the
grid, noise from the log) and the metrics.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import quadnav
from quadnav.logs import read_log
from quadnav.playback import replay
from quadnav.playback.engine import ReplayOptions, prepare, run_strategy
from quadnav.playback.sweep import run_sweep

HERE = Path(__file__).resolve().parent
DEFAULT_LOG = HERE.parent / "tests" / "data" / "real-flights" / "ardupilot-log171.bin"
STRATEGIES = ("fused-ekf", "fused-ukf", "paper-switching")


def best(fn, repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", default=str(DEFAULT_LOG))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sweep", default="10,20,30", help="cut lengths of the sweep [s]")
    ap.add_argument("--starts", type=int, default=25)
    args = ap.parse_args()
    print(
        f"quadnav {quadnav.__version__}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; log {args.log}"
    )
    t_read = best(lambda: read_log(args.log), args.repeats)
    log = read_log(args.log)
    print(f"read_log                     {t_read * 1e3:8.1f} ms  ({log.duration_s:.0f} s of log)")
    pr = prepare(log, ReplayOptions(strategies=STRATEGIES))
    t_prep = best(lambda: prepare(log, ReplayOptions(strategies=STRATEGIES)), args.repeats)
    print(
        f"prepare (inputs, noise)      {t_prep * 1e3:8.1f} ms  "
        f"({pr.inputs.time_s.size} periods, {pr.inputs.fix_time_s.size} fixes)"
    )
    lengths = tuple(float(v) for v in args.sweep.split(","))
    for s in STRATEGIES:
        run_strategy(pr, s)  # compile or load
        est = min(run_strategy(pr, s).seconds for _ in range(args.repeats))
        whole = best(lambda s=s: replay(log, s), args.repeats)
        print(
            f"{s:16s} estimator    {est * 1e3:8.1f} ms   replay (read excluded) "
            f"{whole * 1e3:8.1f} ms"
        )
        sw = min(
            (run_sweep(pr, lengths, args.starts, strategies=(s,)) for _ in range(args.repeats)),
            key=lambda r: r.seconds,
        )
        print(
            f"{'':16s} sweep        {sw.seconds * 1e3:8.1f} ms   {len(sw.rows)} cuts, "
            f"{sw.runs_per_s:,.0f} cuts/s (baseline replay included)"
        )


if __name__ == "__main__":
    main()
