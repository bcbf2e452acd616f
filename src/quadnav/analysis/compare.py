"""Estimation strategies side by side: the paper's switching UKF and the fused GNSS/INS filters.

:func:`compare` flies one scenario with each strategy on the same seeds (so every strategy meets
the same sensor noise, the same sky and the same wind) and reduces each run to the figures of
the comparison table. :func:`estimator_step_cost_us` measures what one estimator period costs
in CPU time: the paper argues that switching is cheaper than continuous fusion, and this is
where that claim is measured rather than assumed.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numba
import numpy as np

from .._jit import jit
from ..navigation.fused import FILTER_KINDS, initial_fused_state, interface_start, interface_step
from ..navigation.paper_ukf import STRATEGIES, make_workspace, nav_ukf_predict, nav_ukf_update
from ..navigation.registry import (
    G_NEW,
    G_POS,
    G_POS_COV,
    G_SATS,
    G_VEL,
    G_VEL_COV,
    GNSS_WIDTH,
    I_FORCE,
    I_RATE,
    I_SAMPLES,
    IMU_WIDTH,
    estimator_names,
    get_estimator,
)
from ..sim.loop import simulate
from ..sim.scenarios import Scenario
from ..sim.tuning import fused_sensor_noise, paper_ukf_sensor_noise
from ..validation import ScenarioError, check_choice
from ..vehicle.dynamics import still_air

#: Columns of the comparison table, in order.
COLUMNS = (
    "strategy",
    "runs",
    "completed",
    "rms_horizontal_tracking_error_m",
    "max_path_deviation_m",
    "position_error_end_of_outage_m",
    "outages",
    "time_in_gps_mode_s",
    "time_in_accelerometer_mode_s",
    "time_in_failsafe_s",
    "gnss_rejections",
)
#: Columns of the per-seed table: what each flight did (deterministic, like the summary).
SEED_COLUMNS = (
    "strategy",
    "seed",
    "end_reason",
    "rms_horizontal_tracking_error_m",
    "max_path_deviation_m",
    "position_error_end_of_outage_m",
    "time_in_failsafe_s",
    "gnss_rejections",
)
#: The one wall-clock figure, kept apart: it depends on the machine and its load, where every
#: other column is the same for the same seeds on any machine.
TIMING_COLUMNS = ("strategy", "estimator_us_per_step")


@jit
def _paper_loop(x, P, u, dt, pos, att, pos_every, vp, aero, uc, ws):
    for k in range(pos.shape[0]):
        nav_ukf_predict(x, P, u, 0.0, dt, vp, aero, uc, ws)
        use_pos = (k + 1) % pos_every == 0
        nav_ukf_update(x, P, pos[k], use_pos, uc.r_pos_gps[:], att[k], True, uc.r_att[:], uc, ws)


@jit
def _fused_loop(dt, imu, gnss, consts, x, P, nav, cov):
    """The fused filters' periods through the estimators' interface (cached: the step is
    this package's, a global here, not an argument)."""
    for k in range(imu.shape[0]):
        interface_step((k + 1) * dt, dt, imu[k], gnss[k], consts, x, P, nav, cov)


def estimator_step_cost_us(
    scenario: Scenario, strategy: str, n_steps: int = 3000, repeats: int = 5, seed: int = 0
) -> float:
    """CPU microseconds of one estimator period of ``strategy``, as the loop runs it.

    A compiled loop of ``n_steps`` periods at a noisy hover, with a GNSS fix every GPS period
    (and, for the paper's UKF, an attitude update every period, as in flight); the best of
    ``repeats`` timings (the least disturbed by other work), after one warm-up run. The
    fused filters (:func:`quadnav.navigation.fused.interface_step`) and a registered estimator
    (:mod:`quadnav.navigation.registry`) are called through the estimators' interface, with
    the same inputs; the paper's UKF, which the interface does not fit (it predicts on the
    commanded inputs and corrects with an attitude sensor), through its own predict and update.
    """
    check_choice("strategy", strategy, estimator_names())
    rng = np.random.default_rng(seed)
    if strategy == "paper-switching":
        run = _paper_run(scenario, n_steps, rng)
    elif strategy in FILTER_KINDS:
        run = _fused_run(scenario, strategy, n_steps, rng)
    else:
        run = _own_run(scenario, strategy, n_steps, rng)
    run()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best / n_steps * 1e6


_HOVER = np.array([0.0, 0.0, 10.0])


def _paper_run(scenario: Scenario, n_steps: int, rng):
    vp, est = scenario.vehicle, scenario.estimator
    pos = _HOVER + rng.normal(0.0, 0.3, (n_steps, 3))
    dt = 1.0 / est.rate_hz
    every = max(1, round(est.rate_hz / scenario.gps.rate_hz))
    att = rng.normal(0.0, 0.01, (n_steps, 3))
    u = np.array([vp.mass_kg * vp.gravity_mps2, 0.0, 0.0, 0.0])
    uc = est.consts(paper_ukf_sensor_noise(scenario))
    args = (vp.consts(), still_air(scenario.drag), uc, make_workspace())
    x0 = np.concatenate([_HOVER, np.zeros(9)])

    def run():
        _paper_loop(x0.copy(), est.initial_covariance(), u, dt, pos, att, every, *args)

    return run


def _interface_inputs(scenario: Scenario, n_steps: int, rng) -> tuple:
    """The hover's periods in the interface's layout (:mod:`quadnav.navigation.registry`):
    the IMU's mean samples and a GNSS fix every GPS period; ``dt``, ``imu``, ``gnss``."""
    fp, g = scenario.fusion, scenario.vehicle.gravity_mps2
    every = max(1, round(fp.rate_hz / scenario.gps.rate_hz))
    imu = np.zeros((n_steps, IMU_WIDTH))
    imu[:, I_FORCE : I_FORCE + 3] = np.array([0.0, 0.0, g]) + rng.normal(0.0, 0.05, (n_steps, 3))
    imu[:, I_RATE : I_RATE + 3] = rng.normal(0.0, 0.02, (n_steps, 3))
    imu[:, I_SAMPLES] = max(1, round(scenario.imu.rate_hz / fp.rate_hz))
    gnss = np.zeros((n_steps, GNSS_WIDTH))
    gnss[every - 1 :: every, G_NEW] = 1.0
    gnss[:, G_POS : G_POS + 3] = _HOVER + rng.normal(0.0, 0.3, (n_steps, 3))
    gnss[:, G_VEL : G_VEL + 3] = rng.normal(0.0, 0.1, (n_steps, 3))
    gnss[:, G_POS_COV : G_POS_COV + 9] = np.diag([0.09, 0.09, 0.25]).ravel()
    gnss[:, G_VEL_COV : G_VEL_COV + 9] = np.diag([0.01, 0.01, 0.01]).ravel()
    gnss[:, G_SATS] = 12
    return 1.0 / fp.rate_hz, imu, gnss


def _fused_run(scenario: Scenario, strategy: str, n_steps: int, rng):
    """A fused filter's periods at the hover, through the interface
    (:func:`quadnav.navigation.fused.interface_step`)."""
    fp, noise = scenario.fusion, fused_sensor_noise(scenario)
    fc, P0 = fp.consts(noise), fp.initial_covariance(noise)
    x0 = initial_fused_state(_HOVER, np.zeros(3), np.zeros(3))
    dt, imu, gnss = _interface_inputs(scenario, n_steps, rng)
    nav, cov = np.zeros(12), np.zeros((12, 12))

    def run():
        c, x, P = interface_start(fc, strategy, x0, P0)  # a fresh monitor each time
        _fused_loop(dt, imu, gnss, c, x, P, nav, cov)

    return run


def _own_run(scenario: Scenario, strategy: str, n_steps: int, rng):
    """A registered estimator's periods at the same hover, its inputs in the interface's
    layout (:mod:`quadnav.navigation.registry`)."""
    from ..sim.loop import own_estimator_start

    est = get_estimator(strategy)
    x0 = np.zeros(12)
    x0[0:3] = _HOVER
    consts, x, P = own_estimator_start(scenario, est, x0)
    dt, imu, gnss = _interface_inputs(scenario, n_steps, rng)
    nav, cov = np.zeros(12), np.zeros((12, 12))

    def run():
        _own_loop(est.step, dt, imu, gnss, consts, x.copy(), P.copy(), nav, cov)

    return run


@numba.njit(cache=False)  # a user's step is a type of its own: not for the shared cache
def _own_loop(step, dt, imu, gnss, consts, x, P, nav, cov):
    for k in range(imu.shape[0]):
        step((k + 1) * dt, dt, imu[k], gnss[k], consts, x, P, nav, cov)


def _mean(values: list[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return float(np.mean(finite)) if finite else math.nan


def compare(
    scenario: Scenario,
    strategies: tuple[str, ...] = STRATEGIES,
    seeds: tuple[int, ...] = (0, 1, 2),
    progress=None,
    on_run=None,
) -> list[dict[str, Any]]:
    """One row per strategy: means over the seeds of each run's metrics (see ``COLUMNS``).

    ``on_run(strategy, seed, result)``, if given, sees each flight's
    :class:`~quadnav.sim.results.SimulationResult` before it is dropped (the HTML comparison
    keeps what it draws from it).

    ``max_path_deviation_m`` is the largest over all seeds (the worst case); the others are
    means. A strategy needs its inputs: the fused ones an ``[imu]`` part, which is set to the
    ICM-42688-P when the scenario has none (and said so in the row's ``note``).
    """
    if not strategies:
        raise ScenarioError("strategies", "name at least one of " + ", ".join(STRATEGIES))
    for s in strategies:
        check_choice("strategies", s, estimator_names())
    rows = []
    for strategy in strategies:
        overrides: dict[str, Any] = {"estimator.strategy": strategy}
        note = ""
        if strategy != "paper-switching" and not scenario.imu.enabled:
            overrides["imu.preset"] = "icm42688p"
            note = "imu.preset = icm42688p (the scenario has no IMU)"
        sc = scenario.with_overrides(overrides)
        # An estimator on the estimators' interface gates its fixes its own way and reports no
        # rejection to the loop: "–", not a count of zero.
        reports_rejections = not get_estimator(strategy).interfaced
        ms, rejections, failsafe, per_seed = [], [], [], []
        for seed in seeds:
            res = simulate(sc, seed=seed)
            m = res.metrics()
            ms.append(m)
            rejections.append(res.count("gnss_rejected") if reports_rejections else math.nan)
            failsafe.append(float(np.count_nonzero(res.mode == 2)) / sc.log.rate_hz)
            per_seed.append(
                {"strategy": strategy, "seed": seed, **{c: m[c] for c in SEED_COLUMNS[2:6]},
                 "time_in_failsafe_s": failsafe[-1], "gnss_rejections": rejections[-1]}
            )  # fmt: skip
            if on_run:
                on_run(strategy, seed, res)
            if progress:
                progress(strategy, seed)
        rows.append(
            {
                "strategy": strategy,
                "runs": len(ms),
                "completed": sum(m["end_reason"] == "completed" for m in ms),
                "rms_horizontal_tracking_error_m": _mean(
                    [m["rms_horizontal_tracking_error_m"] for m in ms]
                ),
                "max_path_deviation_m": max(m["max_path_deviation_m"] for m in ms),
                "position_error_end_of_outage_m": _mean(
                    [m["position_error_end_of_outage_m"] for m in ms]
                ),
                "outages": _mean([float(m["outages"]) for m in ms]),
                "time_in_gps_mode_s": _mean([m["time_in_gps_mode_s"] for m in ms]),
                "time_in_accelerometer_mode_s": _mean(
                    [m["time_in_accelerometer_mode_s"] for m in ms]
                ),
                "time_in_failsafe_s": _mean(failsafe),
                "gnss_rejections": _mean([float(r) for r in rejections]),
                "estimator_us_per_step": estimator_step_cost_us(sc, strategy),
                "end_reasons": sorted({m["end_reason"] for m in ms}),
                "note": note,
                "per_seed": per_seed,
            }
        )
    return rows


def markdown_table(rows: list[dict[str, Any]], columns: tuple[str, ...] = COLUMNS) -> str:
    """The rows as a Markdown table of ``columns``, numbers to three significant figures."""

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "–" if math.isnan(v) else f"{v:.3g}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(cell(r[c]) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def seed_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every flight of a comparison, strategy by strategy (the ``SEED_COLUMNS``)."""
    return [run for r in rows for run in r["per_seed"]]


def markdown_report(name: str, seeds: tuple[int, ...], rows: list[dict[str, Any]]) -> str:
    """``compare.md``: the summary over the seeds, every flight, and apart from both the
    wall-clock cost of an estimator period."""
    return (
        f"# {name}: strategies on seeds {seeds[0]}..{seeds[-1]}\n\n"
        "Means over the seeds (`max_path_deviation_m`: the worst flight). The same seeds give "
        "the same numbers on any machine.\n\n" + markdown_table(rows)
        + "\n## Every flight\n\n" + markdown_table(seed_rows(rows), SEED_COLUMNS)
        + "\n## Cost of one estimator period\n\n"
        "CPU time on this machine (best of five compiled loops of 3,000 periods at a noisy "
        "hover): it depends on the machine and its load, unlike everything above.\n\n"
        + markdown_table(rows, TIMING_COLUMNS)
    )  # fmt: skip
