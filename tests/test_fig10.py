"""The paper's Fig. 10 claim over many seeds: the UKF "reduces fluctuation and keeps the
response close to the desired path" in accelerometer mode.

For each seed the same flight is flown with and without the UKF, and the ratio UKF / no UKF
of ``fluctuation_m`` (jitter about the smoothed path) and of ``rms_path_distance_accel_m``
(drift from the desired path) is recorded. The claim, judged per seed, is a ratio below 1 (and
for the fluctuation, the project's 20 % margin, below 0.8). It does not hold on every seed:
over 200 seeds the tests do not fly (1000-1199, ``docs/claims.md``,
``benchmarks/paper_claims.py``, counter-based streams) the drift ratio is below 1 on 82.0 %
(95 % interval 76.1-86.7 %), the fluctuation ratio below 1 on 94.0 % (89.8-96.5 %) and below
0.8 on 85.0 % (79.4-89.3 %). Each test asserts the fraction of seeds 0-19 that a claim holding
at its interval's lower end reaches with probability >= 98 % (the 2 % quantile of
Binomial(20, p)), not the fraction these 20 seeds happen to give (100 % / 95 % / 75 %).
"""

from __future__ import annotations

import numpy as np
import pytest

import quadnav

#: Flies many runs or starts Dask: outside the quick subset (-m 'not slow').
pytestmark = pytest.mark.slow

SEEDS = range(20)

#: claim -> (metric, ratio threshold, fraction of SEEDS that must be below it). Before: 80 %
#: below 1 on both metrics and a median below 1, which a claim at its 200-seed lower end (73.4 %
#: for the drift) meets on 20 seeds with probability 0.35 only. After: the 2 % quantile of
#: Binomial(20, p_low) / 20, p_low the Wilson lower end in docs/claims.md's table (the tests
#: then pass with probability 99.0 %, 98.8 %, 98.8 % there). The old median assertion is left
#: out: the fraction below implies it for the fluctuation, and for the drift it would ask for
#: as much as the fraction does.
CLAIM_BOUNDS = {
    "drift<1": ("rms_path_distance_accel_m", 1.0, 11 / 20),  # 164 / 200 pass, 76.1-86.7 %
    "fluctuation<1": ("fluctuation_m", 1.0, 15 / 20),  # 188 / 200 pass, 89.8-96.5 %
    "fluctuation<0.8": ("fluctuation_m", 0.8, 12 / 20),  # 170 / 200 pass, 79.4-89.3 %
}


@pytest.fixture(scope="module")
def ratios():
    ukf, raw = quadnav.load_scenario("fig10-ukf"), quadnav.load_scenario("fig10-no-ukf")
    out = {"fluctuation_m": [], "rms_path_distance_accel_m": []}
    for seed in SEEDS:
        mu = quadnav.simulate(ukf, seed=seed).metrics()
        mr = quadnav.simulate(raw, seed=seed).metrics()
        assert mu["time_in_accelerometer_mode_s"] == pytest.approx(30.0, abs=0.11)
        for name, values in out.items():
            values.append(mu[name] / mr[name])
    return {name: np.array(v) for name, v in out.items()}


def _report(name: str, r: np.ndarray) -> str:
    return (
        f"{name}: UKF/no-UKF < 1 on {np.mean(r < 1):.0%}, < 0.8 on {np.mean(r < 0.8):.0%} of "
        f"{r.size} seeds; min {r.min():.3f}, median {np.median(r):.3f}, max {r.max():.3f}"
    )


@pytest.mark.parametrize("claim", list(CLAIM_BOUNDS))
def test_ukf_beats_no_ukf_on_most_seeds(ratios, claim):
    metric, threshold, fraction = CLAIM_BOUNDS[claim]
    r = ratios[metric]
    summary = _report(metric, r)
    print(summary)
    assert np.all(np.isfinite(r)), summary
    assert np.mean(r < threshold) >= fraction, summary


def test_drift_metric_definition(paper_results):
    from quadnav.analysis.metrics import distance_to_polyline
    from quadnav.navigation.modes import MODE_ACCEL

    r = paper_results["fig10-no-ukf"]
    sel = (r.mode == MODE_ACCEL) & (r.time >= r.scenario.trajectory.takeoff_end_s)
    xy = r.state[sel, :2]
    knots_xy = r.scenario.trajectory.knots()[1][:, :2]  # the path's horizontal projection
    d = distance_to_polyline(np.ascontiguousarray(xy), knots_xy.copy())
    m = r.metrics()["rms_path_distance_accel_m"]
    assert m == pytest.approx(np.sqrt(np.mean(d**2)))
    assert sel.sum() == pytest.approx(30.0 * r.scenario.log.rate_hz, abs=2)
    assert np.isnan(paper_results["fig7-gps"].metrics()["rms_path_distance_accel_m"])


def test_fluctuation_series_is_what_the_metric_averages(paper_results):
    from quadnav.analysis.metrics import FLUCTUATION_WINDOW_S, fluctuation_series
    from quadnav.navigation.modes import MODE_ACCEL

    r = paper_results["fig10-ukf"]
    window = (r.mode == MODE_ACCEL) & (r.time >= r.scenario.trajectory.takeoff_end_s)
    dev = fluctuation_series(
        r.state[:, :3], window, round(FLUCTUATION_WINDOW_S * r.scenario.log.rate_hz)
    )
    assert np.all(np.isnan(dev[~window]))
    assert np.sqrt(np.nanmean(dev**2)) == pytest.approx(r.metrics()["fluctuation_m"], rel=1e-12)
