"""Monte Carlo consistency study: is a filter's covariance as large as its errors?

:func:`consistency_study` flies one scenario on seeds ``S .. S+N-1`` (``S = 0`` by default; for
one or more estimation strategies), aligns the runs on their common log grid and computes, per
time sample, the Monte Carlo average of each NEES group (position, velocity, attitude; 3 degrees
of freedom each) and of the NIS (grouped by the update's degrees of freedom). Each average is
judged against the two-sided chi-square bounds of :func:`quadnav.navigation.consistency.chi2_bounds`
(Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking and Navigation*,
2001, section 5.4.2), and the flight is cut into phases (GPS flight after take-off, each
outage, failsafe) to say where the filter is consistent and where it is not.

:func:`aggregate_runs` is the pure reduction (arrays in, :class:`StrategyConsistency` out; no
simulation), :func:`write_consistency` writes ``consistency.json``, ``consistency.md`` and the
figures. ``docs/consistency.md`` defines every number.

Which log rows carry an NIS
    The log keeps the NIS of the *latest* update until the next one, so a row is counted only
    when it holds a new update: its NIS is finite and differs from the previous row's (value
    or degrees of freedom). Repeated rows of one update are bit-identical copies, while two
    distinct updates give the same float with probability zero. This is right for both
    families: the paper's UKF updates on every estimator step (NaN when nothing was new), the
    fused filters at GNSS epochs with a fix, and when the gate rejects a whole fix the fused
    filter leaves the previous NIS in place, which a GPS-epoch test would count twice.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..navigation.consistency import NEES_GROUPS, chi2_bounds
from ..navigation.modes import MODE_FAILSAFE, MODE_GPS, MODE_NAMES
from ..navigation.paper_ukf import STRATEGIES
from ..navigation.registry import estimator_names
from ..validation import ScenarioError, check_choice, check_int_range
from .style import OUTAGE_ALPHA, OUTAGE_COLOR, OUTAGE_GID, plain

if TYPE_CHECKING:  # pragma: no cover
    from ..sim.scenarios import Scenario

#: Degrees of freedom of each NEES group.
NEES_DOF = 3
#: Mode value of a sample in which a run no longer flies (it ended earlier).
ABSENT = -1


@dataclass
class GroupStats:
    """One group (a NEES group or an NIS dof) over one phase.

    ``mean`` is the time mean of the Monte Carlo average over the phase's samples that have
    one; ``in_bounds`` the fraction of those samples whose average lies inside the bounds for
    the number of runs contributing to it; ``lower``/``upper`` the bounds for the fewest runs
    contributing in the phase (``runs``: the widest per-sample bounds), ``passed`` whether
    ``mean`` lies inside them (None without samples).
    """

    samples: int
    runs: int
    mean: float
    in_bounds: float
    lower: float
    upper: float
    passed: bool | None


@dataclass
class Phase:
    """A stretch of the flight: ``kind`` is ``gps``, ``outage`` or ``failsafe``.

    ``gps`` and ``failsafe`` may be several stretches (``start_s``/``end_s`` span them,
    ``duration_s`` counts only the samples in the phase); each outage is one contiguous
    stretch with mode != GPS. ``mode_agreement`` is the mean
    share of runs whose own mode is the majority mode the phase was cut from.
    """

    name: str
    kind: str
    start_s: float
    end_s: float
    duration_s: float
    samples: int
    mode_agreement: float
    nees: dict[str, GroupStats]
    nis: dict[str, GroupStats]


@dataclass
class StrategyConsistency:
    """The study of one strategy. Arrays are on the common time grid (K samples).

    ``nees_mean`` (K, 3) and ``nees_runs`` (K, 3): MC-average NEES per group and how many runs
    it averages; ``nis_mean[dof]`` / ``nis_runs[dof]`` (K,): the same for the NIS of updates
    with ``dof`` degrees of freedom (NaN / 0 where no run updated); ``mode`` (K,): the majority
    mode; ``end_reasons``: one per seed.
    """

    strategy: str
    seeds: list[int]
    end_reasons: list[str]
    time: np.ndarray
    mode: np.ndarray
    nees_mean: np.ndarray
    nees_runs: np.ndarray
    nis_mean: dict[int, np.ndarray]
    nis_runs: dict[int, np.ndarray]
    phases: list[Phase]
    confidence: float

    @property
    def outages(self) -> list[tuple[float, float]]:
        return [(p.start_s, p.end_s) for p in self.phases if p.kind == "outage"]


@dataclass
class ConsistencyStudy:
    """Monte Carlo consistency of one scenario: one :class:`StrategyConsistency` each."""

    scenario: str
    n_seeds: int
    confidence: float
    takeoff_end_s: float
    strategies: list[StrategyConsistency] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# pure reduction


def new_updates(nis: np.ndarray, dof: np.ndarray) -> np.ndarray:
    """Rows (boolean, along the last axis) that hold a new filter update (module docstring)."""
    nis = np.asarray(nis, dtype=float)
    dof = np.asarray(dof)
    new = np.isfinite(nis) & (dof > 0)
    changed = np.ones_like(new)
    changed[..., 1:] = (nis[..., 1:] != nis[..., :-1]) | (dof[..., 1:] != dof[..., :-1])
    return new & changed


def majority_mode(modes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the mode most runs are in (ties go to the more degraded mode) and the share
    of flying runs in it. ``modes`` (R, K) with :data:`ABSENT` where a run no longer flies."""
    modes = np.asarray(modes)
    counts = np.stack([(modes == m).sum(axis=0) for m in range(len(MODE_NAMES))])  # (M, K)
    m = len(MODE_NAMES) - 1 - np.argmax(counts[::-1], axis=0)
    flying = (modes != ABSENT).sum(axis=0)
    agree = np.where(flying > 0, counts.max(axis=0) / np.maximum(flying, 1), np.nan)
    m = np.where(flying > 0, m, ABSENT)
    return m, agree


def _windows(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[i, j)`` of the contiguous True stretches of ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


class _Bounds:
    """Memoised ``chi2_bounds(dof, n)`` arrays for per-sample run counts."""

    def __init__(self, confidence: float):
        self.confidence = confidence
        self._cache: dict[tuple[int, int], tuple[float, float]] = {}

    def __call__(self, dof: int, n: int) -> tuple[float, float]:
        key = (int(dof), int(n))
        if key not in self._cache:
            self._cache[key] = chi2_bounds(key[0], key[1], self.confidence)
        return self._cache[key]

    def arrays(self, dof: int, runs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(runs.shape, np.nan)
        hi = np.full(runs.shape, np.nan)
        for n in np.unique(runs[runs > 0]):
            lo[runs == n], hi[runs == n] = self(dof, int(n))
        return lo, hi


def _group_stats(
    mean: np.ndarray, runs: np.ndarray, sel: np.ndarray, dof: int, bounds: _Bounds
) -> GroupStats:
    use = sel & (runs > 0) & np.isfinite(mean)
    if not use.any():
        return GroupStats(0, 0, math.nan, math.nan, math.nan, math.nan, None)
    lo, hi = bounds.arrays(dof, runs)
    v = mean[use]
    inside = (v >= lo[use]) & (v <= hi[use])
    n_min = int(runs[use].min())
    lower, upper = bounds(dof, n_min)
    m = float(v.mean())
    return GroupStats(
        samples=int(use.sum()),
        runs=n_min,
        mean=m,
        in_bounds=float(inside.mean()),
        lower=lower,
        upper=upper,
        passed=bool(lower <= m <= upper),
    )


def aggregate_runs(
    time: np.ndarray,
    nees: np.ndarray,
    nis: np.ndarray,
    nis_dof: np.ndarray,
    mode: np.ndarray,
    takeoff_end_s: float,
    *,
    strategy: str = "",
    seeds: Sequence[int] = (),
    end_reasons: Sequence[str] = (),
    confidence: float = 0.95,
    groups: Sequence[str] = NEES_GROUPS,
    dof: int = NEES_DOF,
    merge_outages: bool = False,
    after_s: float | None = None,
) -> StrategyConsistency:
    """Reduce R aligned runs to MC averages, per-phase statistics and verdicts.

    ``time`` (K,); ``nees`` (R, K, G) (NaN where a run has none, e.g. after it ended), one
    column per name in ``groups``, each of ``dof`` degrees of freedom (default: position,
    velocity and attitude, 3 each; :data:`AXIS_GROUPS` with ``dof=1`` for
    :func:`axis_nees`); ``nis`` and ``nis_dof`` (R, K) as logged (stale rows are dropped,
    see :func:`new_updates`); ``mode`` (R, K) with :data:`ABSENT` after a run ended. Phases
    are cut from the majority mode (:func:`majority_mode`): ``gps`` is mode GPS from
    ``takeoff_end_s`` on, each ``outage N`` a contiguous stretch with mode != GPS (numbered
    from 1; with ``merge_outages`` one phase ``outage`` of them all), with ``after_s`` an
    ``after`` phase of the first ``after_s`` seconds of GPS mode after each outage (they stay
    in ``gps`` too), ``failsafe`` every sample in failsafe (inside outages too).
    """
    time = np.asarray(time, dtype=float)
    nees = np.asarray(nees, dtype=float)
    nis = np.asarray(nis, dtype=float)
    nis_dof = np.asarray(nis_dof).astype(np.int64)
    mode = np.asarray(mode).astype(np.int64)
    r, k = mode.shape
    if nees.shape != (r, k, len(groups)) or nis.shape != (r, k) or nis_dof.shape != (r, k):
        raise ValueError("nees (R, K, G), nis (R, K), nis_dof (R, K) must match mode (R, K)")
    if time.shape != (k,):
        raise ValueError(f"time must have {k} samples, has {time.shape}")
    bounds = _Bounds(confidence)

    finite = np.isfinite(nees)
    nees_runs = finite.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        nees_mean = np.where(nees_runs > 0, np.where(finite, nees, 0.0).sum(axis=0), np.nan)
        nees_mean = nees_mean / np.maximum(nees_runs, 1)

    fresh = new_updates(nis, nis_dof)
    nis_mean: dict[int, np.ndarray] = {}
    nis_runs: dict[int, np.ndarray] = {}
    for d in sorted(set(nis_dof[fresh].tolist())):
        sel = fresh & (nis_dof == d)
        cnt = sel.sum(axis=0)
        tot = np.where(sel, nis, 0.0).sum(axis=0)
        nis_runs[d] = cnt
        nis_mean[d] = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)

    maj, agree = majority_mode(mode)
    phase_masks: list[tuple[str, str, np.ndarray]] = []
    gps = (maj == MODE_GPS) & (time >= takeoff_end_s)
    phase_masks.append(("gps", "gps", gps))
    outages = _windows((maj != MODE_GPS) & (maj != ABSENT))
    for i, (a, b) in enumerate(outages, 1):
        m = np.zeros(k, dtype=bool)
        m[a:b] = True
        phase_masks.append((f"outage {i}", "outage", m))
    if merge_outages and outages:
        merged = np.zeros(k, dtype=bool)
        for _, _, m in phase_masks[1:]:
            merged |= m
        phase_masks[1:] = [("outage", "outage", merged)]
    if after_s is not None:
        after = np.zeros(k, dtype=bool)
        for _, b in outages:
            after |= gps & (time >= time[min(b, k - 1)]) & (time < time[min(b, k - 1)] + after_s)
        phase_masks.append(("after", "after", after))
    phase_masks.append(("failsafe", "failsafe", maj == MODE_FAILSAFE))

    dt = float(np.median(np.diff(time))) if k > 1 else 0.0
    phases = []
    for name, kind, sel in phase_masks:
        idx = np.flatnonzero(sel)
        phases.append(
            Phase(
                name=name,
                kind=kind,
                start_s=float(time[idx[0]]) if idx.size else math.nan,
                end_s=float(time[idx[-1]]) if idx.size else math.nan,
                duration_s=idx.size * dt,
                samples=int(idx.size),
                mode_agreement=float(np.nanmean(agree[idx])) if idx.size else math.nan,
                nees={
                    g: _group_stats(nees_mean[:, j], nees_runs[:, j], sel, dof, bounds)
                    for j, g in enumerate(groups)
                },
                nis={
                    f"{d} dof": _group_stats(nis_mean[d], nis_runs[d], sel, d, bounds)
                    for d in nis_mean
                },
            )
        )
    return StrategyConsistency(
        strategy=strategy,
        seeds=[int(s) for s in seeds],
        end_reasons=list(end_reasons),
        time=time,
        mode=maj,
        nees_mean=nees_mean,
        nees_runs=nees_runs,
        nis_mean=nis_mean,
        nis_runs=nis_runs,
        phases=phases,
        confidence=confidence,
    )


# --------------------------------------------------------------------------------------------
# running the study


def strategy_scenario(scenario: Scenario, strategy: str) -> Scenario:
    """``scenario`` flown with ``strategy``; refuses a combination that has no filter to test."""
    check_choice("strategies", strategy, estimator_names())
    if strategy != "paper-switching" and not scenario.imu.enabled:
        raise ScenarioError(
            "imu.preset",
            f"strategy {strategy} fuses an IMU but scenario {scenario.name!r} has "
            "imu.preset = 'none'; set [imu] preset = \"icm42688p\" (or mpu6000, adis16495) "
            "in the file, or pass --set imu.preset=icm42688p",
        )
    if strategy == "paper-switching" and not scenario.estimator.enabled:
        raise ScenarioError(
            "estimator.enabled",
            f"scenario {scenario.name!r} flies without the UKF: there is no covariance to "
            "test; set estimator.enabled = true",
        )
    return scenario.with_overrides({"estimator.strategy": strategy})


def _pad(a: np.ndarray, k: int, fill) -> np.ndarray:
    if a.shape[0] == k:
        return a
    out = np.full((k, *a.shape[1:]), fill, dtype=np.result_type(a.dtype, type(fill)))
    out[: a.shape[0]] = a
    return out


class StackedRuns(NamedTuple):
    """Runs of one scenario on the longest run's time grid (K samples), padded after each
    run's end: ``nees`` (R, K, 3) NaN, ``nis`` (R, K) NaN, ``nis_dof`` (R, K) 0, ``mode``
    (R, K) :data:`ABSENT`; ``rows`` how many of each run's rows are on the grid."""

    time: np.ndarray
    nees: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    mode: np.ndarray
    rows: tuple[int, ...]


def stack_runs(runs: Sequence) -> StackedRuns:
    """The arrays :func:`aggregate_runs` takes, from :class:`~quadnav.SimulationResult`\\ s of
    one scenario (they must share a time grid up to their ends). A run that ended on a
    terminal event (``end_reason`` not ``"completed"``: a crash, a landing) logged its last
    row at the event's time, off the grid: that row is left out."""
    # a run that ended on a terminal event logged its last row at the event (the impact, the
    # touch-down), off the grid and after the filter's last step: leave it out
    keep = [res.time.shape[0] - (getattr(res, "end_reason", "completed") != "completed")
            for res in runs]  # fmt: skip
    longest = int(np.argmax(keep))
    time = runs[longest].time[: keep[longest]]
    k = time.shape[0]
    for res, n in zip(runs, keep, strict=True):
        if not np.allclose(res.time[:n], time[:n], rtol=0.0, atol=1e-9):
            raise RuntimeError("runs of one scenario logged on different time grids")
    both = list(zip(runs, keep, strict=True))
    return StackedRuns(
        time=time,
        nees=np.stack([_pad(res.nees[:n], k, np.nan) for res, n in both]),
        nis=np.stack([_pad(res.nis[:n], k, np.nan) for res, n in both]),
        nis_dof=np.stack([_pad(res.nis_dof[:n].astype(np.int64), k, 0) for res, n in both]),
        mode=np.stack([_pad(res.mode[:n].astype(np.int64), k, ABSENT) for res, n in both]),
        rows=tuple(keep),
    )


#: Per-axis NEES groups of :func:`axis_nees`: position, then velocity, east / north / up.
AXIS_GROUPS = (("pos e", "pos n", "pos u"), ("vel e", "vel n", "vel u"))


def axis_nees(res, k: int | None = None, rows: int | None = None) -> np.ndarray:
    """(K, 6) per-axis NEES ``e_i^2 / P_ii`` of position (x east, y north, z up) and velocity,
    1 degree of freedom each, from a result's estimate, truth and logged covariance diagonal
    (:mod:`quadnav.frames` order), its first ``rows`` rows (default all) NaN-padded to ``k``
    rows (:class:`StackedRuns`). Attitude is left to the 3-dof
    group NEES: the fused filters' attitude error is a rotation vector, whose diagonal is not
    roll / pitch / yaw."""
    idx = [0, 1, 2, 6, 7, 8]
    n = res.time.shape[0] if rows is None else rows
    e = res.estimate[:n, idx] - res.state[:n, idx]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = e * e / res.covariance_diag[:n, idx]
    return _pad(out, k if k is not None else out.shape[0], np.nan)


def consistency_study(
    scenario: Scenario,
    n_seeds: int = 20,
    strategies: Sequence[str] | None = None,
    confidence: float = 0.95,
    progress: Callable[[str, int], None] | None = None,
    seed_start: int = 0,
) -> ConsistencyStudy:
    """Fly ``scenario`` on seeds ``seed_start .. seed_start + n_seeds - 1`` with each strategy
    (default: the scenario's own) and reduce the runs with :func:`aggregate_runs`.

    Runs that end early are kept up to their end (their later samples count as absent, and
    the averages there are over fewer runs, with bounds to match).
    """
    from ..sim.loop import simulate

    if n_seeds < 1:
        raise ScenarioError("seeds", f"must be at least 1, got {n_seeds}")
    strategies = list(strategies) if strategies else [scenario.estimator.strategy]
    if not strategies:
        raise ScenarioError("strategies", "name at least one of " + ", ".join(STRATEGIES))
    if len(set(strategies)) != len(strategies):
        raise ScenarioError("strategies", f"each strategy once, got {', '.join(strategies)}")
    scenarios = {s: strategy_scenario(scenario, s) for s in strategies}  # refuse before flying
    check_int_range("seed_start", seed_start, 0, 2**63 - n_seeds)
    seeds = list(range(seed_start, seed_start + n_seeds))
    study = ConsistencyStudy(
        scenario=scenario.name,
        n_seeds=n_seeds,
        confidence=confidence,
        takeoff_end_s=float(scenario.trajectory.takeoff_end_s),
    )
    for strategy, sc in scenarios.items():
        runs = []
        for seed in seeds:
            runs.append(simulate(sc, seed=seed))
            if progress:
                progress(strategy, seed)
        st = stack_runs(runs)
        study.strategies.append(
            aggregate_runs(
                st.time,
                st.nees,
                st.nis,
                st.nis_dof,
                st.mode,
                study.takeoff_end_s,
                strategy=strategy,
                seeds=seeds,
                end_reasons=[res.end_reason for res in runs],
                confidence=confidence,
            )
        )
    return study


# --------------------------------------------------------------------------------------------
# output


def _num(v: Any) -> Any:
    """JSON-safe scalar: NaN and infinities become null, NumPy scalars plain Python."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return float(f"{v:.7g}") if math.isfinite(v) else None
    return v


def _series(a: np.ndarray) -> list:
    return [_num(v) for v in np.asarray(a).tolist()]


def study_to_json(study: ConsistencyStudy) -> dict[str, Any]:
    """Everything numeric, as plain JSON types (NaN as null)."""

    def clean(obj: Any) -> Any:
        if isinstance(obj, dict):
            return {str(k): clean(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return [clean(v) for v in obj]
        return _num(obj)

    out: dict[str, Any] = {
        "scenario": study.scenario,
        "n_seeds": study.n_seeds,
        "confidence": study.confidence,
        "takeoff_end_s": study.takeoff_end_s,
        "nees_groups": list(NEES_GROUPS),
        "nees_bounds": list(chi2_bounds(NEES_DOF, study.n_seeds, study.confidence)),
        "strategies": {},
    }
    for s in study.strategies:
        nis_dofs = sorted(s.nis_mean)
        out["strategies"][s.strategy] = clean(
            {
                "seeds": s.seeds,
                "end_reasons": s.end_reasons,
                "nis_bounds": {
                    f"{d} dof": list(chi2_bounds(d, study.n_seeds, study.confidence))
                    for d in nis_dofs
                },
                "phases": [asdict(p) for p in s.phases],
                "series": {
                    "time_s": _series(s.time),
                    "mode": _series(s.mode),
                    **{f"nees_{g}": _series(s.nees_mean[:, j]) for j, g in enumerate(NEES_GROUPS)},
                    **{
                        f"nees_{g}_runs": _series(s.nees_runs[:, j])
                        for j, g in enumerate(NEES_GROUPS)
                    },
                    **{f"nis_{d}dof": _series(s.nis_mean[d]) for d in nis_dofs},
                    **{f"nis_{d}dof_runs": _series(s.nis_runs[d]) for d in nis_dofs},
                },
            }
        )
    return out


def _dumps(obj: Any, indent: int = 0) -> str:
    """JSON with nested tables indented and lists of scalars on one line (long series)."""
    pad = "  " * (indent + 1)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{pad}{json.dumps(k)}: {_dumps(v, indent + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(obj, list) and any(isinstance(v, (dict, list)) for v in obj):
        items = [pad + _dumps(v, indent + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + "  " * indent + "]"
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


def _fmt(v: float) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:#.3g}"


def _verdict(g: GroupStats) -> str:
    return "no samples" if g.passed is None else ("pass" if g.passed else "FAIL")


def _span(p: Phase) -> str:
    if not p.samples:
        return "–"
    return f"{p.start_s:.1f}–{p.end_s:.1f} s ({p.duration_s:.3g} s)"


def summary_rows(s: StrategyConsistency) -> list[list[str]]:
    """Rows ``phase, span, group, mean, in-bounds, bounds, verdict`` of one strategy."""
    rows = []
    for p in s.phases:
        if not p.samples:
            rows.append([p.name, "–", "(none)", "–", "–", "–", "no samples"])
            continue
        groups = [(f"NEES {g}", st) for g, st in p.nees.items()]
        groups += [(f"NIS {d}", st) for d, st in p.nis.items() if st.samples]
        for label, g in groups:
            rows.append(
                [
                    p.name,
                    _span(p),
                    label,
                    _fmt(g.mean),
                    "–" if g.passed is None else f"{100 * g.in_bounds:.0f} %",
                    "–" if g.passed is None else f"[{g.lower:.3g}, {g.upper:.3g}]",
                    _verdict(g),
                ]
            )
    return rows


SUMMARY_HEADER = ["phase", "time", "group", "mean", "in bounds", "bounds", "verdict"]


def text_table(rows: list[list[str]], header: list[str] = SUMMARY_HEADER) -> str:
    """Fixed-width text table (for the terminal)."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(header, widths, strict=True)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    return "\n".join(lines) + "\n"


def nees_before(s: StrategyConsistency, p: Phase) -> list[float]:
    """The MC average NEES (position, velocity, attitude) at the last sample before phase
    ``p`` starts (NaN when there is none)."""
    i = int(np.searchsorted(s.time, p.start_s)) - 1 if p.samples else -1
    if i < 0:
        return [math.nan] * len(NEES_GROUPS)
    return [float(v) for v in s.nees_mean[i]]


def outage_start_lines(s: StrategyConsistency) -> list[str]:
    """One line per outage: the NEES it starts from. Through a short outage each run's error
    is mostly the error of its last fixes carried forward, so the phase's time mean is about
    one chi-square draw per run, set before the phase begins (docs/consistency.md)."""
    out = []
    for p in s.phases:
        if p.kind != "outage" or not p.samples:
            continue
        v = nees_before(s, p)
        out.append(
            f"{p.name} starts from the MC average NEES at the last sample before it: "
            + ", ".join(f"{g} {_fmt(x)}" for g, x in zip(NEES_GROUPS, v, strict=True))
            + " (a short outage carries its start's error forward: its mean is about one "
            "draw per seed)."
        )
    return out + ([""] if out else [])


def markdown_report(study: ConsistencyStudy, plots: bool = True) -> str:
    """``consistency.md``: one table per strategy, phase x group (naming the figures when
    ``plots``, as :func:`write_consistency` writes them)."""
    conf = f"{100 * study.confidence:g} %"
    seeds = study.strategies[0].seeds if study.strategies else [0, study.n_seeds - 1]
    lines = [
        f"# Consistency of {study.scenario}: {study.n_seeds} seeds",
        "",
        f"Scenario `{study.scenario}`, N = {study.n_seeds} seeds ({seeds[0]}..{seeds[-1]}), "
        f"two-sided {conf} chi-square bounds on the Monte Carlo average "
        "(Bar-Shalom, Li, Kirubarajan 2001, sec. 5.4.2). NEES groups have 3 degrees of "
        "freedom; NIS is grouped by the update's degrees of freedom. *mean*: time mean of the "
        "MC average over the phase; *in bounds*: share of the phase's samples whose MC "
        "average lies inside the bounds for the runs contributing; *verdict*: pass when the "
        "mean lies inside the bounds. Take-off (before "
        f"t = {study.takeoff_end_s:g} s) belongs to no phase. See docs/consistency.md.",
        "",
    ]
    for s in study.strategies:
        ended = sorted(set(s.end_reasons))
        lines += [f"## {s.strategy}", ""]
        lines.append(
            "Runs: "
            + ", ".join(f"{s.end_reasons.count(e)} {e}" for e in ended)
            + ". Phases: "
            + ", ".join(
                f"{p.name} ({p.start_s:.1f}–{p.end_s:.1f} s, {p.duration_s:.3g} s, "
                f"mode agreement {_fmt(p.mode_agreement)})"
                if p.samples
                else f"{p.name} (none)"
                for p in s.phases
            )
            + "."
        )
        if not any(p.kind == "outage" for p in s.phases):
            lines.append("No outage in this flight.")
        lines += [
            "",
            "| " + " | ".join(SUMMARY_HEADER) + " |",
            "|" + "---|" * len(SUMMARY_HEADER),
        ]
        lines += ["| " + " | ".join(r) + " |" for r in summary_rows(s)]
        lines.append("")
        lines += outage_start_lines(s)
        if plots:
            lines += [f"Figures: `nees_{s.strategy}.png`, `nis_{s.strategy}.png`.", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ figures

# the outage colour of every figure (it was a light orange here, red in the flight figures)
OUTAGE_STYLE = {"color": OUTAGE_COLOR, "alpha": OUTAGE_ALPHA, "lw": 0, "gid": OUTAGE_GID}
# light violet with a purple edge: a failsafe of a few samples still shows as a line
FAILSAFE_STYLE = {"facecolor": "#dcc6f0", "edgecolor": "purple", "alpha": 0.7, "lw": 1.0}
# black, as fig9-formulations' bounds: their red was the outage shading's colour
BOUND_STYLE = {"color": "k", "lw": 1.2, "ls": "--", "zorder": 3}
MEAN_STYLE = {"color": "tab:blue", "lw": 0.6, "alpha": 0.85}


def _shade_phases(ax, s: StrategyConsistency) -> None:
    for i, (a, b) in enumerate(s.outages):
        ax.axvspan(a, b, **OUTAGE_STYLE, label="outage (mode ≠ GPS)" if i == 0 else None)
    dt = float(s.time[1] - s.time[0]) if s.time.size > 1 else 0.0
    for i, (a, b) in enumerate(_windows(s.mode == MODE_FAILSAFE)):
        t0, t1 = s.time[a], s.time[b - 1] + dt
        ax.axvspan(t0, t1, **FAILSAFE_STYLE, label="failsafe" if i == 0 else None)


def _gapped(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The finite samples, with a NaN in every gap longer than 3 typical spacings, so that a
    line joins sparse updates (and a missed one) but does not bridge an outage."""
    ok = np.isfinite(v) & (v > 0)
    t, v = t[ok], v[ok]
    if t.size < 3:
        return t, v
    dt = np.diff(t)
    gap = np.flatnonzero(dt > 3.0 * np.median(dt))
    return np.insert(t, gap + 1, np.nan), np.insert(v, gap + 1, np.nan)


def _bound_lines(ax, t, lo, hi, label: str) -> None:
    ax.plot(t, hi, **BOUND_STYLE, label=label)
    ax.plot(t, lo, **BOUND_STYLE)


def _finish(fig, axes, title: str) -> None:
    axes[-1].set_xlabel("time [s]")
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.suptitle(plain(title))
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=9)


def _ylim(ax, data: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Log axis from the bounds and the data: the top shows the largest value (a divergence
    must be seen), the bottom the 0.5th percentile (one start-up sample does not squash the
    panel)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    d = np.asarray(data, float)
    d = d[np.isfinite(d) & (d > 0)]
    b = np.concatenate([lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
    tops = ([d.max()] if d.size else []) + ([b.max()] if b.size else [])
    bottoms = ([np.percentile(d, 0.5)] if d.size else []) + ([b.min()] if b.size else [])
    if tops:
        ax.set_ylim(max(min(bottoms) / 1.6, 1e-6), max(tops) * 1.6)
    else:  # nothing to draw (an estimator that makes no claim: its NEES is NaN throughout)
        ax.set_ylim(0.1, 10.0)
        ax.text(0.5, 0.5, "no finite value: the estimator reports no covariance here",
                transform=ax.transAxes, ha="center", va="center", color="0.4")  # fmt: skip
    decades = math.log10(ax.get_ylim()[1] / ax.get_ylim()[0])
    subs = (1.0,) if decades >= 3 else (1.0, 2.0, 5.0) if decades >= 1.2 else (1, 2, 3, 4, 6)
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=subs))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def plot_nees(s: StrategyConsistency, scenario: str, takeoff_end_s: float):
    """One panel per NEES group: MC-average NEES vs time (log), the bounds, phases shaded."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8.5), layout="constrained")
    axes = fig.subplots(len(NEES_GROUPS), 1, sharex=True)
    bounds = _Bounds(s.confidence)
    n = len(s.seeds)
    for j, (ax, g) in enumerate(zip(axes, NEES_GROUPS, strict=True)):
        _shade_phases(ax, s)
        lo, hi = bounds.arrays(NEES_DOF, s.nees_runs[:, j])
        mean = np.where(s.nees_mean[:, j] > 0, s.nees_mean[:, j], np.nan)
        ax.plot(s.time, mean, **MEAN_STYLE, label=f"MC average of {n} runs")
        _bound_lines(ax, s.time, lo, hi, f"{100 * s.confidence:g} % chi-square bounds")
        ax.axvline(takeoff_end_s, color="0.5", lw=0.8, ls=":", label="end of take-off")
        ax.set_yscale("log")
        _ylim(ax, mean, lo, hi)
        ax.set_ylabel("average NEES (3 dof)")
        ax.set_title(g, loc="left", fontsize=10)
        ax.grid(True, which="major", alpha=0.3)
    _finish(fig, axes, f"{scenario} - {s.strategy}: NEES over {n} Monte Carlo runs")
    return fig


def plot_nis(s: StrategyConsistency, scenario: str, takeoff_end_s: float):
    """One panel per NIS dof: MC-average NIS of the rows with a new update, the bounds."""
    from matplotlib.figure import Figure

    dofs = sorted(s.nis_mean)
    n = len(s.seeds)
    fig = Figure(figsize=(11, 2.2 + 2.6 * max(len(dofs), 1)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(max(len(dofs), 1), 1, sharex=True))
    bounds = _Bounds(s.confidence)
    if not dofs:
        axes[0].text(0.5, 0.5, "no filter update logged", ha="center", transform=axes[0].transAxes)
        axes[0].set_ylabel("average NIS")
    for ax, d in zip(axes, dofs, strict=False):
        _shade_phases(ax, s)
        runs = s.nis_runs[d]
        lo, hi = bounds.arrays(d, runs)
        ax.plot(*_gapped(s.time, s.nis_mean[d]), **MEAN_STYLE, label="MC average of the updates")
        t_b, lo_b = _gapped(s.time, lo)
        label = f"{100 * s.confidence:g} % chi-square bounds"
        _bound_lines(ax, t_b, lo_b, _gapped(s.time, hi)[1], label)
        ax.axvline(takeoff_end_s, color="0.5", lw=0.8, ls=":", label="end of take-off")
        ax.set_yscale("log")
        _ylim(ax, s.nis_mean[d], lo, hi)
        ax.set_ylabel(f"average NIS ({d} dof)")
        ax.set_title(f"updates with {d} degrees of freedom", loc="left", fontsize=10)
        ax.grid(True, which="major", alpha=0.3)
    _finish(fig, axes, f"{scenario} - {s.strategy}: NIS over {n} Monte Carlo runs")
    return fig


def write_consistency(
    study: ConsistencyStudy, out_dir: str | Path, plots: bool = True
) -> list[Path]:
    """Write ``consistency.json``, ``consistency.md`` and, with ``plots``, ``nees_<strategy>.png``
    and ``nis_<strategy>.png`` into ``out_dir`` (created); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "consistency.json", out / "consistency.md"]
    from ..fileio import jsonable  # strict JSON: a NaN or infinity is written as null

    paths[0].write_text(_dumps(jsonable(study_to_json(study))) + "\n", encoding="utf-8")
    paths[1].write_text(markdown_report(study, plots), encoding="utf-8")
    for s in study.strategies if plots else ():
        for kind, plot in (("nees", plot_nees), ("nis", plot_nis)):
            p = out / f"{kind}_{s.strategy}.png"
            plot(s, study.scenario, study.takeoff_end_s).savefig(p, dpi=110)
            paths.append(p)
    return paths
