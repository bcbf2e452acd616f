"""Both fused filters, both IMU parts, through a 5 s and a 20 s outage: Monte Carlo NEES of
position, velocity and attitude inside the 95 % chi-square bounds, in GPS flight and through
the outage (issue 7's list of cases).

Forty seeds (0-39) per case, not twenty: an outage's NEES is carried forward from the last
fixes before it, so a phase mean over twenty runs varies like one instant's average of twenty
and one group in twenty falls outside the bounds by chance (docs/consistency.md: seeds 0-19
give 1.97 for the MPU-6000's velocity through the 20 s outage, seeds 20-79 give 2.6-3.6).
"""

import numpy as np
import pytest

import quadnav
from quadnav.navigation.consistency import chi2_bounds

pytestmark = pytest.mark.slow

N_SEEDS = 40
LO, HI = chi2_bounds(3, N_SEEDS)
GROUPS = ("position", "velocity", "attitude")


@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
@pytest.mark.parametrize(
    "imu, outage_s", [("icm42688p", 20.0), ("mpu6000", 5.0), ("mpu6000", 20.0)]
)
def test_fused_nees_inside_the_bounds(kind, imu, outage_s):
    sc = quadnav.load_scenario(
        "fig9-multimode",
        {"physics.duration_s": 75.0 + outage_s, "gps.denial.duration_s": outage_s,
         "estimator.strategy": kind, "imu.preset": imu},
    )  # fmt: skip
    runs = [quadnav.simulate(sc, seed=s) for s in range(N_SEEDS)]
    assert all(r.completed for r in runs)
    n = min(r.time.size for r in runs)
    t = runs[0].time[:n]
    nees = np.nanmean(np.stack([r.nees[:n] for r in runs]), axis=0)
    phases = {
        "GPS flight": (t > sc.trajectory.takeoff_end_s) & (t < sc.gps.denial.start_s - 0.1),
        "outage": (t >= sc.gps.denial.start_s) & (t < sc.gps.denial.end_s),
    }
    for phase, sel in phases.items():
        mean = nees[sel].mean(axis=0)
        for j, g in enumerate(GROUPS):
            assert LO <= mean[j] <= HI, f"{phase}, {g}: average NEES {mean[j]:.2f}"
