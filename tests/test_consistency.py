"""Filters that pass their own test: Monte Carlo NEES against 95 % chi-square bounds.

Each check flies 20 seeds of a short ``fig9-multimode`` (80 s: take-off, GPS flight, the 5 s
outage at 70 s, 5 s after it) or a 20 s outage variant, averages the logged NEES over the seeds
at every log sample, and asserts that its mean over a phase lies inside the bounds for the
average of 20 chi-square(3) values, [2.02, 4.16]. A consistent filter passes; one whose
covariance is too small or too large fails, whatever the seed.
"""

import numpy as np
import pytest

import quadnav
from quadnav.navigation.consistency import NEES_GROUPS, TRUTH_INDEX, chi2_bounds, nees3, nees_groups

N_SEEDS = 20
LO, HI = chi2_bounds(3, N_SEEDS)
LO1, HI1 = chi2_bounds(1, N_SEEDS)  # per axis: the average of 20 chi-square(1) values
GROUPS = ("position", "velocity", "attitude")


def _mc_nees(overrides: dict, duration_s: float = 80.0, outage_s: float = 5.0):
    sc = quadnav.load_scenario(
        "fig9-multimode",
        {"physics.duration_s": duration_s, "gps.denial.duration_s": outage_s, **overrides},
    )
    runs = [quadnav.simulate(sc, seed=s) for s in range(N_SEEDS)]
    assert all(r.completed for r in runs)
    n = min(r.time.size for r in runs)
    t = runs[0].time[:n]
    nees = np.nanmean(np.stack([r.nees[:n] for r in runs]), axis=0)  # (n, 3)
    gps = (t > sc.trajectory.takeoff_end_s) & (t < sc.gps.denial.start_s - 0.1)
    outage = (t >= sc.gps.denial.start_s) & (t < sc.gps.denial.end_s)
    return nees[gps].mean(axis=0), nees[outage].mean(axis=0), nees[outage][-1]


def test_chi2_bounds_known_values():
    lo, hi = chi2_bounds(3, 1)
    assert lo == pytest.approx(0.2158, abs=1e-4) and hi == pytest.approx(9.3484, abs=1e-4)
    lo, hi = chi2_bounds(3, 20)
    assert lo == pytest.approx(40.48 / 20, abs=1e-3) and hi == pytest.approx(83.30 / 20, abs=1e-3)
    assert chi2_bounds(3, 100)[1] < chi2_bounds(3, 20)[1]  # more runs, tighter
    with pytest.raises(ValueError):
        chi2_bounds(0, 5)


@pytest.mark.parametrize(
    "dof, n_runs, confidence", [(3, 1, 0.95), (3, 20, 0.95), (6, 50, 0.99), (1, 7, 0.5)]
)
def test_chi2_bounds_are_scipy_stats_quantiles_to_the_bit(dof, n_runs, confidence):
    from scipy.stats import chi2

    k, tail = n_runs * dof, 0.5 * (1.0 - confidence)
    assert chi2_bounds(dof, n_runs, confidence) == (
        float(chi2.ppf(tail, k) / n_runs),
        float(chi2.ppf(1.0 - tail, k) / n_runs),
    )


def test_nees3_is_the_quadratic_form_of_the_block():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(15, 15))
    P = A @ A.T + 15 * np.eye(15)
    x = rng.normal(size=15)
    truth = rng.normal(size=12)
    e = x[6:9] - truth[3:6]
    e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
    expected = e @ np.linalg.solve(P[6:9, 6:9], e)
    assert nees3(x, P, 6, truth, 3, True) == pytest.approx(expected, rel=1e-12)
    P[6, 6] = -1.0
    assert np.isnan(nees3(x, P, 6, truth, 3, True))


def test_nees_groups_are_position_velocity_attitude():
    """The loop's one call gives each group's NEES, only the attitude's yaw wrapped."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(15, 15))
    P = A @ A.T + 15 * np.eye(15)
    x, truth = rng.normal(size=15) * 4.0, rng.normal(size=12) * 4.0
    starts = (0, 3, 6)  # a fused filter's layout: position, velocity, attitude
    out = np.empty(3)
    nees_groups(x, P, starts, truth, out)
    for g, (i_est, i_true) in enumerate(zip(starts, TRUTH_INDEX, strict=True)):
        e = x[i_est : i_est + 3] - truth[i_true : i_true + 3]
        if NEES_GROUPS[g] == "attitude":
            e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
        block = P[i_est : i_est + 3, i_est : i_est + 3]
        assert out[g] == pytest.approx(e @ np.linalg.solve(block, e), rel=1e-12)


@pytest.mark.slow
def test_paper_ukf_consistent_in_gps_flight_and_through_an_outage():
    # A real IMU feeds accelerometer mode through the "inertial" formulation (the default),
    # with the attitude sensor the filter's R describes (the paper's "gyro": white noise).
    gps, outage, end = _mc_nees(
        {
            "imu.preset": "icm42688p",
            "accelerometer.model": "strapdown",
            "estimator.attitude_source": "oracle",
        }
    )
    for j, g in enumerate(GROUPS):
        assert LO <= gps[j] <= HI, f"GPS flight, {g}: average NEES {gps[j]:.2f}"
    for j, g in enumerate(GROUPS):
        assert LO <= outage[j] <= HI, f"outage, {g}: average NEES {outage[j]:.2f}"


@pytest.mark.slow
def test_paper_ukf_on_an_ahrs_attitude_is_overconfident_as_documented():
    # With its attitude from the AHRS (the default on a real IMU), the tilt the AHRS carries
    # is the accelerometer's turn-on bias, constant over a flight; the UKF fuses it as white
    # noise (docs/consistency.md: measured on these 20 seeds, attitude NEES 46 in GPS flight).
    # A bias state would move it into band. The GPS-mode model flies the thrust along that
    # tilt; since its vertical share is in the process noise too (tilt_bias_vertical_share),
    # position and velocity are inside the bounds (they read 28 and 59 with the horizontal
    # share alone).
    gps, _, _ = _mc_nees({"imu.preset": "icm42688p", "accelerometer.model": "strapdown"})
    assert gps[2] > 3 * HI, f"attitude NEES {gps[2]:.2f}"
    for j, g in enumerate(GROUPS[:2]):
        assert LO <= gps[j] <= HI, f"GPS flight, {g}: average NEES {gps[j]:.2f}"


@pytest.mark.slow
def test_paper_ukf_vertical_velocity_in_band_per_axis():
    # fig9-multimode as shipped (the oracle attitude and accelerometer) with a 20 s outage.
    # The 3-dof velocity NEES hid the vertical axis under the horizontal ones. Per axis, with
    # one velocity process noise for all three axes, the vertical read 0.27 in GPS flight on
    # these seeds (a white noise on a channel with no true process noise makes the variance
    # 4x the error, whatever its size: paper_ukf.PROCESS_NOISE_VEL_UP), and through the outage
    # 2.55 (7.4 at its end): the oracle's mean vertical error, -g sigma^2, grew a velocity
    # error of -20 mm/s (paper_ukf.oracle_vertical_scale). Now 0.98 and 1.50, horizontal 0.9-1.0.
    sc = quadnav.load_scenario(
        "fig9-multimode", {"physics.duration_s": 100.0, "gps.denial.duration_s": 20.0}
    )
    runs = [quadnav.simulate(sc, seed=s) for s in range(N_SEEDS)]
    assert all(r.completed for r in runs)
    n = min(r.time.size for r in runs)
    t = runs[0].time[:n]
    err = np.stack([r.estimate[:n, 6:9] - r.state[:n, 6:9] for r in runs])  # (runs, n, 3)
    axes = np.nanmean(err**2 / np.stack([r.covariance_diag[:n, 6:9] for r in runs]), axis=0)
    gps = (t > sc.trajectory.takeoff_end_s) & (t < sc.gps.denial.start_s - 0.1)
    outage = (t >= sc.gps.denial.start_s) & (t < sc.gps.denial.end_s)
    for j, axis in enumerate("enu"):
        nees = axes[gps, j].mean()
        assert LO1 <= nees <= HI1, f"GPS flight, velocity {axis}: per-axis NEES {nees:.2f}"
    nees = axes[outage, 2].mean()
    assert LO1 <= nees <= HI1, f"outage, velocity up: per-axis NEES {nees:.2f}"
    last = err[:, np.flatnonzero(outage)[-1], 2]  # each run's at the end of the outage
    se = last.std(ddof=1) / np.sqrt(N_SEEDS)
    assert abs(last.mean()) < 3 * se, f"vertical velocity error {last.mean():.4f} m/s"


@pytest.mark.slow
def test_paper_literal_accelerometer_update_is_overconfident_as_documented():
    # The paper fuses the dead-reckoned position as an independent 1 m fix: the covariance
    # collapses while the error grows. docs/consistency.md gives the size: position NEES of
    # the order of 100-1000 by the end of a 5 s outage with an ICM-42688-P.
    _, outage, end = _mc_nees(
        {
            "imu.preset": "icm42688p",
            "accelerometer.model": "strapdown",
            "estimator.accelerometer_update": "paper",
        }
    )
    assert outage[0] > 20 * HI and end[0] > 100 * HI
    assert outage[1] > 5 * HI


_FUSED_CACHE: dict = {}


def _fused_nees(kind: str):
    """GPS-flight and outage averages of one fused filter with an ICM-42688-P (cached: the
    two tests below share the 20 runs)."""
    if kind not in _FUSED_CACHE:
        _FUSED_CACHE[kind] = _mc_nees({"estimator.strategy": kind, "imu.preset": "icm42688p"})
    return _FUSED_CACHE[kind]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
def test_fused_attitude_is_no_longer_overconfident(kind):
    # Before the error moved onto the group the attitude NEES was 7.5 (EKF) and 20.9 (UKF) in
    # GPS flight and 6.4 / 14.6 in the outage (docs/consistency.md). Position and velocity in
    # GPS flight and position through the outage are inside the bounds; the attitude is not
    # above the upper bound anywhere.
    gps, outage, _ = _fused_nees(kind)
    for j, g in enumerate(GROUPS[:2]):
        assert LO <= gps[j] <= HI, f"GPS flight, {g}: average NEES {gps[j]:.2f}"
    assert LO <= outage[0] <= HI, f"outage, position: average NEES {outage[0]:.2f}"
    assert gps[2] <= HI, f"GPS flight, attitude: average NEES {gps[2]:.2f}"
    assert outage[2] <= HI, f"outage, attitude: average NEES {outage[2]:.2f}"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
def test_fused_attitude_inside_the_bounds(kind):
    # The filters start at the truth plus an error drawn from their prior
    # (fusion.initial_error = "drawn"). Started at the truth ("none"), the attitude NEES sat
    # at 1.9-2.2 in GPS flight and 1.4-1.6 through the outage, below the lower bound: the
    # prior's 0.05 rad stayed along what flight cannot resolve while the error there was nil.
    gps, outage, _ = _fused_nees(kind)
    assert LO <= gps[2] <= HI, f"GPS flight, attitude: average NEES {gps[2]:.2f}"
    assert LO <= outage[2] <= HI, f"outage, attitude: average NEES {outage[2]:.2f}"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
def test_fused_velocity_inside_the_bounds_through_the_outage(kind):
    # Issue 7: the fused filters' vertical velocity carried a systematic +7 mm/s in GPS flight
    # (sigma 5-7 mm/s), so the ICM-42688-P's outage velocity NEES sat near or above the upper
    # bound (4.0 / 4.7 / 3.3 for seeds 0-19 / 20-39 / 40-59). The cause was the second-order
    # tilt term of the velocity-error dynamics, -g tr_h(P_R) / 2 on the vertical axis, which the
    # predictions now carry (docs/consistency.md). Velocity through the outage and in GPS
    # flight is inside the bounds.
    gps, outage, _ = _fused_nees(kind)
    assert LO <= outage[1] <= HI, f"outage, velocity: average NEES {outage[1]:.2f}"
    assert LO <= gps[1] <= HI, f"GPS flight, velocity: average NEES {gps[1]:.2f}"


@pytest.mark.slow
def test_fused_vertical_velocity_error_is_not_systematic():
    # The same 20 seeds that gave +7.5 mm/s (seed-to-seed spread of the time means 3 mm/s,
    # more than three standard errors and half a sigma) before the fix of issue 7.
    sc = quadnav.load_scenario(
        "fig9-multimode",
        {"physics.duration_s": 70.0, "gps.denial.duration_s": 0.0,
         "estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"},
    )  # fmt: skip
    runs = [quadnav.simulate(sc, seed=s) for s in range(N_SEEDS)]
    t = runs[0].time
    flight = (t > sc.trajectory.takeoff_end_s) & (t < 70.0)
    err = np.stack([r.estimate[flight, 8] - r.state[flight, 8] for r in runs])
    per_seed = err.mean(axis=1)
    sigma = np.sqrt(np.stack([r.covariance_diag[flight, 8] for r in runs]).mean())
    se = per_seed.std(ddof=1) / np.sqrt(N_SEEDS)
    assert abs(per_seed.mean()) < 3 * se, f"mean vertical velocity error {per_seed.mean():.4f}"
    assert abs(per_seed.mean()) < 0.25 * sigma


def _outage_position_nees(duration_s: float, seeds: range):
    """Per seed, the fused EKF's (ICM-42688-P) position NEES: its mean over the 5 s outage of
    fig9-multimode (70-75 s) and its value at the last log sample before the outage."""
    sc = quadnav.load_scenario(
        "fig9-multimode",
        {"physics.duration_s": duration_s, "gps.denial.duration_s": 5.0,
         "estimator.strategy": "fused-ekf", "imu.preset": "icm42688p"},
    )  # fmt: skip
    out, before = [], []
    for s in seeds:
        r = quadnav.simulate(sc, seed=s)
        assert r.completed
        o = (r.time >= sc.gps.denial.start_s) & (r.time < sc.gps.denial.end_s)
        out.append(r.nees[o, 0].mean())
        before.append(r.nees[np.flatnonzero(o)[0] - 1, 0])
    return np.array(out), np.array(before)


@pytest.mark.slow
def test_fused_outage_position_nees_is_set_by_the_last_fixes():
    # docs/consistency.md, "The position through the outage". With the noise streams before
    # they were counter-based, `quadnav consistency fig9-multimode` (220 s) on seeds 0-19 gave
    # an outage position NEES of 1.73, below the lower bound, and 1.74 at the last sample
    # before the outage: through 5 s the error is mostly the error of the last fixes carried
    # forward, so a seed's outage mean is about one chi-square draw, made in GPS flight, and
    # those seeds drew low (P = 0.4 % for one group). Whatever the draw, the outage mean of a
    # seed follows its NEES at the last fix.
    out, before = _outage_position_nees(220.0, range(N_SEEDS))
    assert np.corrcoef(out, before)[0, 1] > 0.6, (out.mean(), before.mean())
    # More seeds (the 80 s flight of the tests, whose noise draws differ from the 220 s
    # flight's): seeds 0-199 pooled lie inside the bounds for 200 runs, and a seed's outage
    # mean follows its NEES at the last fix (correlation 0.94 over seeds 100-499).
    out, before = _outage_position_nees(80.0, range(200))
    lo, hi = chi2_bounds(3, 200)
    assert lo <= out.mean() <= hi, f"seeds 0-199: outage position NEES {out.mean():.2f}"
    assert np.corrcoef(out, before)[0, 1] > 0.8


def test_runs_that_end_on_a_terminal_event_stack_on_the_common_grid():
    """A run that crashes logs its last row at the crash time, off the 100 Hz grid; the study
    leaves that row out instead of refusing the runs (a crash is an event, not an error:
    ``quadnav consistency failsafe-ardupilot --strategies paper-switching`` used to stop on
    it)."""
    from types import SimpleNamespace

    from quadnav.analysis.consistency import stack_runs

    def run(t, end="completed"):
        n = len(t)
        return SimpleNamespace(time=np.array(t), nees=np.ones((n, 3)), nis=np.ones(n),
                               nis_dof=np.full(n, 3), mode=np.zeros(n, dtype=np.int8),
                               end_reason=end)  # fmt: skip

    full = run([0.0, 0.01, 0.02, 0.03, 0.04])
    crashed = run([0.0, 0.01, 0.02, 0.025], "crash")
    st = stack_runs([full, crashed])
    assert st.rows == (5, 3) and st.time.size == 5
    assert np.isnan(st.nees[1, 3:]).all() and (st.mode[1, 3:] == -1).all()
    # the longest run's own touch-down row is not part of the grid either
    landed = run([0.0, 0.01, 0.02, 0.03, 0.04, 0.041], "landed")
    assert stack_runs([full, landed]).time.size == 5
    with pytest.raises(RuntimeError, match="different time grids"):
        stack_runs([full, run([0.0, 0.015, 0.02])])
