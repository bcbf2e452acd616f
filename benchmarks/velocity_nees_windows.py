"""Per-axis velocity NEES in time windows, and the touch-downs, of a scenario's runs: where in
a flight a filter's velocity stops describing its error (docs/consistency.md,
``threat-jamming``).

    PYTHONPATH=src python benchmarks/velocity_nees_windows.py [--scenario threat-jamming]
        [--strategy fused-ekf] [--seeds 20] [--seed-start 100] [--window 5]

Prints, per window of ``--window`` seconds, the Monte Carlo mean of the velocity error [mm/s]
(east, north, up), its RMS, the mean logged standard deviation, and the MC-average per-axis
NEES ``e^2 / sigma^2`` (1 dof each, from the logged covariance diagonal: 1 for a consistent
filter); then, per run, its first touch-down after take-off (true height back at 0) and the
vertical NEES before and after it. On ``threat-jamming`` this is what located the vertical
overconfidence: about 1 in every window until the failsafe's descents touch down, 8-82 after.
"""

from __future__ import annotations

import argparse

import numpy as np

import quadnav
from quadnav.analysis.consistency import strategy_scenario
from quadnav.frames import VEL

#: True height [m] below which a logged row counts as on the ground: the log samples every
#: 10 ms, and a vehicle that bounced straight off (as one did while the IMU missed the
#: touch-down) can be a few millimetres up at the next row.
GROUND_M = 0.02


def touch_down(r: quadnav.SimulationResult) -> int | None:
    """Log row of the first ground contact after the vehicle rose above 0.5 m, or None."""
    z = r.state[:, 2]
    up = np.flatnonzero(z > 0.5)
    if not up.size:
        return None
    on = np.flatnonzero(z[up[0] :] <= GROUND_M)
    return int(up[0] + on[0]) if on.size else None


def windows(runs, width_s: float) -> None:
    """The per-window table over the runs (each run's samples up to its end)."""
    n = max(r.time.size for r in runs)
    err = np.full((len(runs), n, 3), np.nan)  # [m/s]
    var = np.full((len(runs), n, 3), np.nan)  # [m^2/s^2]
    for i, r in enumerate(runs):
        err[i, : r.time.size] = r.estimate[:, VEL] - r.state[:, VEL]
        var[i, : r.time.size] = r.covariance_diag[:, VEL]
    t = max(runs, key=lambda r: r.time.size).time
    print("| window [s] | mean error e/n/u [mm/s] | RMS [mm/s] | sigma [mm/s] | NEES e/n/u |")
    print("|---|---|---|---|---|")
    for a in np.arange(0.0, t[-1], width_s):
        m = (t >= a) & (t < a + width_s)
        mean = 1e3 * np.nanmean(err[:, m], axis=(0, 1))
        rms = 1e3 * np.sqrt(np.nanmean(err[:, m] ** 2, axis=(0, 1)))
        sd = 1e3 * np.sqrt(np.nanmean(var[:, m], axis=(0, 1)))
        nees = np.nanmean(err[:, m] ** 2 / var[:, m], axis=(0, 1))
        cells = [" / ".join(f"{v:.{d}f}" for v in x) for x, d in ((mean, 1), (rms, 1), (sd, 1),
                                                                  (nees, 2))]  # fmt: skip
        print(f"| {a:g}-{a + width_s:g} | " + " | ".join(cells) + " |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="threat-jamming")
    p.add_argument("--strategy", default="fused-ekf")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--seed-start", type=int, default=100)
    p.add_argument("--window", type=float, default=5.0, help="window width [s]")
    a = p.parse_args(argv)
    sc = strategy_scenario(quadnav.load_scenario(a.scenario), a.strategy)
    seeds = range(a.seed_start, a.seed_start + a.seeds)
    runs = [quadnav.simulate(sc, seed=s) for s in seeds]
    windows(runs, a.window)
    print("\n| seed | end | touch-down [s] | vertical velocity NEES before / after |")
    print("|---|---|---|---|")
    for s, r in zip(seeds, runs, strict=True):
        k = touch_down(r)
        nz = (r.estimate[:, 8] - r.state[:, 8]) ** 2 / r.covariance_diag[:, 8]
        take = r.time > sc.trajectory.takeoff_end_s
        if k is None:
            print(f"| {s} | {r.end_reason} | - | {np.nanmean(nz[take]):.2f} / - |")
            continue
        before, after = take & (np.arange(r.time.size) < k), np.arange(r.time.size) >= k
        print(f"| {s} | {r.end_reason} | {r.time[k]:.1f} | "
              f"{np.nanmean(nz[before]):.2f} / {np.nanmean(nz[after]):.2f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
