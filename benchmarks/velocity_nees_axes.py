"""Per-axis velocity consistency, ``e^2 / sigma^2`` of vx, vy, vz, for the side notes of
``docs/claims.md`` ("Side notes"): the paper UKF's vertical velocity and the fused
filters' along-track velocity through a 5 s outage of ``fig9-multimode``.

    python benchmarks/velocity_nees_axes.py [--seeds 40] [--seed-start 1000]

A consistent filter gives 1 on every axis; below 1 its variance is too large (pessimistic) by
the inverse factor. Each seed contributes its time mean over a phase; the table gives the mean
over the seeds and its standard error from the seed-to-seed spread (the samples of one flight
are correlated, so they are not counted as independent). On the fig9 path the shipped outage
(70-75 s) starts at the corner (20, 0) where the route turns from +x to +y: through it y is
along-track and x cross-track; the 40-45 s outage is on the straight first leg, along x. Uses
the logged covariance diagonal (as ``docs/consistency.md`` does).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import quadnav
from quadnav.frames import VEL

#: Overrides of a 5 s outage mid-way along the first leg (20-70 s, +x at 0.4 m/s): there x is
#: along-track throughout, where the shipped outage (70-75 s) starts at the corner.
STRAIGHT = {"gps.denial.start_s": 40.0}
ICM = {"imu.preset": "icm42688p"}
EKF, UKF = {"estimator.strategy": "fused-ekf"}, {"estimator.strategy": "fused-ukf"}

#: name -> (scenario, overrides): the shipped fig9 (paper UKF, oracle accelerometer), the paper
#: UKF in strapdown on a real IMU, its process noise on velocity halved (a diagnosis, not a
#: proposal), and the fused filters on the ICM-42688-P at both outage places.
CASES = {
    "paper UKF, shipped fig9": ("fig9-multimode", {}),
    "paper UKF, ICM-42688-P strapdown": (
        "fig9-multimode",
        {**ICM, "accelerometer.model": "strapdown"},
    ),
    "paper UKF, process_noise_vel 0.001": ("fig9-multimode", {"estimator.process_noise_vel": 1e-3}),
    "fused-ekf, ICM-42688-P": ("fig9-multimode", {**EKF, **ICM}),
    "fused-ukf, ICM-42688-P": ("fig9-multimode", {**UKF, **ICM}),
    "fused-ekf, ICM-42688-P, outage 40-45 s": ("fig9-multimode", {**EKF, **ICM, **STRAIGHT}),
    "fused-ukf, ICM-42688-P, outage 40-45 s": ("fig9-multimode", {**UKF, **ICM, **STRAIGHT}),
}


def phases(sc: quadnav.Scenario) -> dict[str, tuple[tuple[float, float], ...]]:
    """Time spans [s] of each phase: GPS flight after take-off, leaving out the outage and the
    10 s after it (the filter re-converging), and the outage itself."""
    t0, t1 = sc.gps.denial.start_s, sc.gps.denial.end_s
    gps = ((sc.trajectory.takeoff_end_s, t0), (t1 + 10.0, sc.physics.duration_s + 1.0))
    return {"GPS flight": gps, f"outage {t0:g}-{t1:g} s": ((t0, t1),)}


def axis_ratios(r: quadnav.SimulationResult) -> dict[str, np.ndarray]:
    """Time mean of ``e^2 / sigma^2`` per velocity axis (3,) [-] and of the logged 3-dof
    velocity NEES (1,) [-], per phase of :func:`phases`, for one flight."""
    e = r.estimate[:, VEL] - r.state[:, VEL]
    var = r.covariance_diag[:, VEL]
    out = {}
    for name, spans in phases(r.scenario).items():
        sel = np.zeros(r.time.size, bool)
        for t0, t1 in spans:
            sel |= (r.time >= t0) & (r.time < t1)
        out[name] = np.r_[np.mean(e[sel] ** 2 / var[sel], axis=0), np.mean(r.nees[sel, 1])]
    return out


def main(argv: list[str] | None = None) -> int:
    """Fly each case on the seeds and print one Markdown row per case and phase."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--seed-start", type=int, default=1000)
    ap.add_argument("--only", nargs="*", type=int, help="fly only these CASES (0-based indices)")
    args = ap.parse_args(argv)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    print(f"seeds {seeds[0]}-{seeds[-1]}; mean ± standard error over the seeds")
    print("| case | phase | vx | vy | vz | velocity NEES (3 dof) |")
    print("|---|---|---|---|---|---|")
    for i, (case, (name, overrides)) in enumerate(CASES.items()):
        if args.only and i not in args.only:
            continue
        sc = quadnav.load_scenario(name, overrides)
        t0 = time.perf_counter()
        per = [axis_ratios(quadnav.simulate(sc, seed=s)) for s in seeds]
        for phase in per[0]:
            a = np.array([p[phase] for p in per])
            m, se = a.mean(0), a.std(0, ddof=1) / np.sqrt(len(a))
            cells = " | ".join(f"{x:.2f} ± {s:.2f}" for x, s in zip(m, se, strict=True))
            print(f"| {case} | {phase} | {cells} |")
        print(f"  ({case}: {time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
