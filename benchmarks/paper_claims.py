"""The paper's claims (Figs. 7-10) as pass fractions over many seeds, with 95 % intervals.

Each claim is the rule a test in ``tests/`` asserts (``tests/test_simulation.py``,
``tests/test_fig10.py``), judged on every seed of a range the tests do not fly, so that the
fraction says how often the claim holds, not whether the tests' seeds happen to pass. The
Fig. 10 claims compare two scenarios; both are flown on the same seed. Prints the Markdown
table of ``docs/claims.md`` and, per claim, the bound a test over ``n`` seeds can assert.

    python benchmarks/paper_claims.py [--seeds 200] [--seed-start 1000]
        [--json per_seed.json]
    python benchmarks/paper_claims.py --from-json per_seed.json

About 1.7 s per seed (five 220 s flights) once compiled, in one process: 6.5 min for 200.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.stats import binom, binomtest

import quadnav
from quadnav.navigation.modes import MODE_ACCEL, MODE_GPS

#: Seeds the tests fly (shipped seed 0, ``test_fig10.py``'s 0-19, ``test_simulation.py``'s 101
#: and 202): the default range starts above all of them.
TEST_SEEDS = "0-19, 101, 202"

#: Numbers of seeds the tests judge a claim on: one shipped seed, the three seeds of
#: ``test_fig10_ukf_reduces_fluctuation_on_most_seeds``, the 20 of ``test_fig10.py``.
TEST_SIZES = (1, 3, 20)

#: Largest probability [-] that a test fails while the claim holds at the lower end p of its
#: interval: the bound is this quantile of Binomial(n, p). 2 % rather than 1 %: one seed can
#: never be held to 1 % by 200 seeds (200 of 200 give a lower end of 98.1 %), and at 2 % the
#: single-seed tests of Figs. 7-9 are supported; the 20-seed bounds are the same at 1 %.
TEST_QUANTILE = 0.02


@dataclass(frozen=True)
class Claim:
    """One paper claim and the rule that judges it on one seed.

    Attributes
    ----------
    figure : the paper's figure, e.g. ``"Fig. 7"``
    text : the claim in the paper's words (or the project's reading of them)
    rule : the success rule in terms of the metrics (``docs/metrics.md``)
    scenarios : the scenarios flown, on the same seed
    metric : label of the value whose spread is reported
    value : the reported value of one seed, from ``{scenario: metrics}``
    passes : the rule, from ``{scenario: metrics}`` and ``{scenario: SimulationResult}``
    test : the tests that assert the rule
    """

    figure: str
    text: str
    rule: str
    scenarios: tuple[str, ...]
    metric: str
    value: Callable[[dict], float]
    passes: Callable[[dict, dict], bool]
    test: str


#: The two flights of Fig. 10, flown on the same seed.
FIG10 = ("fig10-ukf", "fig10-no-ukf")


def _fig9_modes(r: quadnav.SimulationResult) -> bool:
    """The denial [70 s, 75 s) flown in accelerometer mode and GPS mode for good afterwards, as
    ``test_fig9_multimode_stays_near_the_path_and_resumes_gps`` asserts."""
    kinds = [(e.time_s, int(e.value)) for e in r.events_of("mode_switch")]
    return kinds == [(70.0, MODE_ACCEL), (75.0, MODE_GPS)] and (
        r.mode[r.time > 75.0].max() == MODE_GPS
    )


def _accel_30s(m: dict) -> bool:
    """Both Fig. 10 flights spent their 30 s in accelerometer mode (the tests' precondition)."""
    return all(abs(m[n]["time_in_accelerometer_mode_s"] - 30.0) <= 0.11 for n in FIG10)


def _ratio(m: dict, name: str) -> float:
    """UKF / no-UKF ratio of metric ``name`` on one seed [-]."""
    return m["fig10-ukf"][name] / m["fig10-no-ukf"][name]


CLAIMS = {
    "fig7": Claim(
        "Fig. 7",
        "GPS mode tracks within 1 m",
        "completed, no accelerometer mode, `max_horizontal_tracking_error_m` < 1 m",
        ("fig7-gps",),
        "`max_horizontal_tracking_error_m` [m]",
        lambda m: m["fig7-gps"]["max_horizontal_tracking_error_m"],
        lambda m, r: (
            m["fig7-gps"]["end_reason"] == "completed"
            and m["fig7-gps"]["time_in_accelerometer_mode_s"] == 0.0
            and m["fig7-gps"]["max_horizontal_tracking_error_m"] < 1.0
        ),
        "test_simulation.py::test_fig7_gps_tracks_within_one_metre",
    ),
    "fig8": Claim(
        "Fig. 8",
        "without a fallback the vehicle leaves the path",
        "`max_deviation_denial_m` > 10 m or `end_reason` = crash",
        ("fig8-denied-no-fallback",),
        "`max_deviation_denial_m` [m]",
        lambda m: m["fig8-denied-no-fallback"]["max_deviation_denial_m"],
        lambda m, r: (
            m["fig8-denied-no-fallback"]["time_in_accelerometer_mode_s"] == 0.0
            and (
                m["fig8-denied-no-fallback"]["max_deviation_denial_m"] > 10.0
                or m["fig8-denied-no-fallback"]["end_reason"] == "crash"
            )
        ),
        "test_simulation.py::test_fig8_no_fallback_leaves_the_path",
    ),
    "fig9": Claim(
        "Fig. 9",
        "multimode stays near the path and resumes GPS",
        "completed, `max_deviation_denial_m` < 2 m, accelerometer mode exactly 70-75 s",
        ("fig9-multimode",),
        "`max_deviation_denial_m` [m]",
        lambda m: m["fig9-multimode"]["max_deviation_denial_m"],
        lambda m, r: (
            m["fig9-multimode"]["end_reason"] == "completed"
            and m["fig9-multimode"]["max_deviation_denial_m"] < 2.0
            and abs(m["fig9-multimode"]["time_in_accelerometer_mode_s"] - 5.0) <= 0.11
            and _fig9_modes(r["fig9-multimode"])
        ),
        "test_simulation.py::test_fig9_multimode_stays_near_the_path_and_resumes_gps",
    ),
    "fig10-drift": Claim(
        "Fig. 10",
        "UKF keeps the response closer to the path",
        "`rms_path_distance_accel_m` UKF / no UKF < 1",
        FIG10,
        "ratio [-]",
        lambda m: _ratio(m, "rms_path_distance_accel_m"),
        lambda m, r: _accel_30s(m) and _ratio(m, "rms_path_distance_accel_m") < 1.0,
        "test_fig10.py::test_ukf_beats_no_ukf_on_most_seeds[drift<1]",
    ),
    "fig10-fluct": Claim(
        "Fig. 10",
        "UKF reduces fluctuation",
        "`fluctuation_m` UKF / no UKF < 1",
        FIG10,
        "ratio [-]",
        lambda m: _ratio(m, "fluctuation_m"),
        lambda m, r: _accel_30s(m) and _ratio(m, "fluctuation_m") < 1.0,
        "test_fig10.py::test_ukf_beats_no_ukf_on_most_seeds[fluctuation<1]",
    ),
    "fig10-fluct-20": Claim(
        "Fig. 10",
        "UKF reduces fluctuation by at least 20 %",
        "`fluctuation_m` UKF / no UKF < 0.8",
        FIG10,
        "ratio [-]",
        lambda m: _ratio(m, "fluctuation_m"),
        lambda m, r: _accel_30s(m) and _ratio(m, "fluctuation_m") < 0.8,
        "test_simulation.py::test_fig10_ukf_reduces_fluctuation_on_most_seeds, "
        "test_fig10.py::test_ukf_beats_no_ukf_on_most_seeds[fluctuation<0.8]",
    ),
}


def fly(seeds: range, progress: bool = True) -> dict[str, dict[str, list]]:
    """Fly every claim's scenarios on each seed and judge each claim.

    Parameters
    ----------
    seeds : the seeds; every scenario is flown once per seed, shared by the claims that use it
    progress : print a line per 20 seeds to stderr (elapsed wall time [s])

    Returns
    -------
    ``{claim: {"seed": [...], "passed": [bool, ...], "value": [float, ...]}}``
    """
    names = sorted({n for c in CLAIMS.values() for n in c.scenarios})
    scenarios = {n: quadnav.load_scenario(n) for n in names}
    out = {k: {"seed": [], "passed": [], "value": []} for k in CLAIMS}
    t0 = time.perf_counter()
    for i, seed in enumerate(seeds, 1):
        results = {n: quadnav.simulate(sc, seed=seed) for n, sc in scenarios.items()}
        metrics = {n: r.metrics() for n, r in results.items()}
        for key, claim in CLAIMS.items():
            out[key]["seed"].append(seed)
            out[key]["passed"].append(bool(claim.passes(metrics, results)))
            out[key]["value"].append(float(claim.value(metrics)))
        if progress and (i % 20 == 0 or i == len(seeds)):
            print(f"  {i}/{len(seeds)} seeds, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return out


def wilson(passes: int, n: int) -> tuple[float, float]:
    """Wilson 95 % interval of a pass fraction [-] from ``passes`` of ``n`` seeds."""
    ci = binomtest(passes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def supported_bound(p_low: float, n: int, q: float = TEST_QUANTILE) -> tuple[int, float]:
    """The number of passing seeds a test over ``n`` seeds can assert (``>=``) if the claim
    holds with probability ``p_low`` on a seed.

    Returns
    -------
    k : the ``q`` quantile of Binomial(n, p_low): the test fails with probability at most
        ``q`` when the true fraction is at the interval's lower end (0: no bound is supported)
    p_pass : P(Binomial(n, p_low) >= k) [-], the test's pass probability there
    """
    k = int(binom.ppf(q, n, p_low))
    return k, float(binom.sf(k - 1, n, p_low))


def _pct(x: float, digits: int = 1) -> str:
    return f"{100 * x:.{digits}f} %"


def _bound_cell(p_low: float, n: int) -> str:
    k, p_pass = supported_bound(p_low, n)
    if k == 0:
        return f"none (all {n} pass: P {_pct(p_low**n)})" if n > 1 else "none"
    return f"≥ {k} of {n} (P {_pct(p_pass)})"


def markdown(per_seed: dict[str, dict[str, list]]) -> str:
    """The claims table, then the bounds a test over ``TEST_SIZES`` seeds can assert.

    Parameters
    ----------
    per_seed : what :func:`fly` returns (or its JSON)

    Returns
    -------
    Two Markdown tables separated by a blank line.
    """
    seeds = next(iter(per_seed.values()))["seed"]
    span = f"{seeds[0]}-{seeds[-1]}"
    lines = [
        "| claim | rule (per seed) | scenario | seeds | passes | fraction | 95 % interval "
        "| value | median (10th-90th percentile) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    bounds = [
        "| claim | p at the interval's lower end | "
        + " | ".join(f"test over {n} seed{'s' * (n > 1)}" for n in TEST_SIZES)
        + " |",
        "|---|---|" + "---|" * len(TEST_SIZES),
    ]
    for key, claim in CLAIMS.items():
        passed = np.asarray(per_seed[key]["passed"])
        v = np.array([np.nan if x is None else x for x in per_seed[key]["value"]], dtype=float)
        k, n = int(passed.sum()), passed.size
        lo, hi = wilson(k, n)
        p10, p50, p90 = np.nanpercentile(v, [10, 50, 90])
        lines.append(
            f"| {claim.figure}: {claim.text} | {claim.rule} | "
            f"{' vs '.join(f'`{s}`' for s in claim.scenarios)} | {span} | {k} / {n} | "
            f"{_pct(k / n)} | {100 * lo:.1f}–{100 * hi:.1f} % | {claim.metric} | "
            f"{p50:.3g} ({p10:.3g}-{p90:.3g}) |"
        )
        cells = " | ".join(_bound_cell(lo, m) for m in TEST_SIZES)
        bounds.append(f"| {claim.figure}: {claim.text} | {_pct(lo)} | {cells} |")
    return "\n".join(lines) + "\n\n" + "\n".join(bounds)


def _failures(per_seed: dict[str, dict[str, list]], most: int = 12) -> str:
    """The failing seeds of each claim (at most ``most`` listed), to look at one."""
    out = []
    for key, d in per_seed.items():
        bad = [s for s, p in zip(d["seed"], d["passed"], strict=True) if not p]
        more = f" ... ({len(bad)} in all)" if len(bad) > most else ""
        out.append(f"{key}: fails on {bad[:most]}{more}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Command line: fly (or read ``--from-json``), print the tables (stdout) and the failing
    seeds (stderr)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200, help="number of seeds (default 200)")
    ap.add_argument(
        "--seed-start", type=int, default=1000, help="first seed (default 1000, above the tests')"
    )
    ap.add_argument("--json", help="also write the per-seed values and verdicts to this file")
    ap.add_argument("--from-json", help="print the tables of a --json file instead of flying")
    args = ap.parse_args(argv)
    if args.from_json:
        with open(args.from_json) as f:
            per_seed = json.load(f)
    else:
        seeds = range(args.seed_start, args.seed_start + args.seeds)
        t0 = time.perf_counter()
        per_seed = fly(seeds)
        n_sc = len({n for c in CLAIMS.values() for n in c.scenarios})
        print(
            f"{len(seeds)} seeds x {n_sc} scenarios in {time.perf_counter() - t0:.0f} s",
            file=sys.stderr,
        )
    print(markdown(per_seed))
    print(f"the tests fly seeds {TEST_SEEDS}", file=sys.stderr)
    print(_failures(per_seed), file=sys.stderr)
    if args.json and not args.from_json:
        # JSON has no NaN: a metric that is undefined for a run (no outage) is written as null.
        clean = {
            k: {**d, "value": [None if math.isnan(x) else x for x in d["value"]]}
            for k, d in per_seed.items()
        }
        with open(args.json, "w") as f:
            json.dump(clean, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
