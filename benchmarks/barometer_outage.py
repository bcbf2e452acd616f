"""The barometer table of docs/sensors-and-world.md ("What it buys"), flown again:
``python benchmarks/barometer_outage.py``.

``outage-barometer`` (Fig. 9's flight with a 20 s GNSS outage from t = 70 s, ICM-42688-P) on
seeds 0-4, with each fused filter, with the BMP388 and without a barometer: the worst vertical
error inside the outage (mean and largest over the seeds) and the error when it ends (mean).
"""

from __future__ import annotations

import argparse

import numpy as np

from quadnav import load_scenario, simulate


def vertical_errors(res, start: float, end: float) -> tuple[float, float]:
    """Worst |z error| inside ``[start, end)`` and |z error| at its last row [m]."""
    sl = (res.time >= start) & (res.time < end)
    dz = np.abs(res.estimate[sl, 2] - res.state[sl, 2])
    return float(dz.max()), float(dz[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    args = p.parse_args(argv)
    base = load_scenario("outage-barometer")
    d = base.gps.denial
    print("| filter | barometer | worst vertical error in the outage (mean / max over seeds) "
          "| at the end of the outage (mean) |")  # fmt: skip
    print("|---|---|---|---|")
    for strategy in ("fused-ekf", "fused-ukf"):
        for preset in ("bmp388", "none"):
            s = load_scenario(
                "outage-barometer",
                {"estimator.strategy": strategy, "barometer.preset": preset},
            )
            runs = [simulate(s, seed) for seed in range(args.seeds)]
            worst, last = zip(*(vertical_errors(r, d.start_s, d.end_s) for r in runs), strict=True)
            name = "BMP388" if preset == "bmp388" else "none"
            print(f"| {strategy} | {name} | {np.mean(worst):.3f} m / {np.max(worst):.3f} m "
                  f"| {np.mean(last):.3f} m |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
