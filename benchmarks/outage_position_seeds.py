"""The fused filters' outage position NEES of fig9-multimode over many seeds, per seed and in
groups of 20: its mean over the 5 s outage (70-75 s), its value at the last log sample before the
outage, and its per-axis e^2/sigma^2 (docs/consistency.md, "The position through the outage").

Run: ``PYTHONPATH=src python benchmarks/outage_position_seeds.py KIND DURATION_S FIRST LAST``,
e.g. ``fused-ekf 220 0 100`` (seeds FIRST..LAST-1, ICM-42688-P; about 0.5 s per 220 s flight).
"""

import sys
import time

import numpy as np

import quadnav
from quadnav.navigation.consistency import chi2_bounds

kind, dur, s0, s1 = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
sc = quadnav.load_scenario(
    "fig9-multimode",
    {"physics.duration_s": dur, "gps.denial.duration_s": 5.0,
     "estimator.strategy": kind, "imu.preset": "icm42688p"},
)  # fmt: skip
rows = []
t0 = time.time()
for s in range(s0, s1):
    r = quadnav.simulate(sc, seed=s)
    t = r.time
    o = (t >= 70) & (t < 75)
    gps = (t > 20) & (t < 69.9)
    i = np.flatnonzero(o)[0] - 1
    e = r.estimate[:, :3] - r.state[:, :3]
    v = r.covariance_diag[:, :3]
    rows.append(
        np.r_[
            r.nees[o, 0].mean(),
            r.nees[i, 0],
            r.nees[gps, 0].mean(),
            (e[o] ** 2 / v[o]).mean(0),
            (e[gps] ** 2 / v[gps]).mean(0),
        ]
    )
a = np.array(rows)
m, se = a.mean(0), a.std(0, ddof=1) / np.sqrt(len(a))
lo, hi = chi2_bounds(3, len(a))
print(f"{kind}, {dur:g} s, seeds {s0}-{s1 - 1} ({time.time() - t0:.0f} s)")
print(f"  outage position NEES {m[0]:.2f} ± {se[0]:.2f} (bounds for the pool [{lo:.2f}, {hi:.2f}])")
print(f"  at the last sample before the outage {m[1]:.2f} ± {se[1]:.2f}; GPS flight {m[2]:.2f}")
c = np.corrcoef(a[:, 0], a[:, 1])[0, 1]
print(f"  per seed: correlation of the outage mean with the value before it {c:.2f}")
print("  e2/s2 per axis, outage", m[3:6].round(2), "GPS flight", m[6:9].round(2))
if len(a) >= 20:
    g = a[: len(a) // 20 * 20, 0].reshape(-1, 20).mean(1)
    lo20, hi20 = chi2_bounds(3, 20)
    print(
        "  groups of 20:",
        g.round(2),
        f"outside [{lo20:.2f}, {hi20:.2f}]:",
        int(((g < lo20) | (g > hi20)).sum()),
    )
