"""The consistency tables of docs/consistency.md, flown again: ``python
benchmarks/consistency_tables.py > tables.md``.

Every shipped scenario with every strategy it can fly (the paper's UKF always; the fused EKF
and UKF where the scenario has an IMU), over ``--seeds`` seeds from ``--seed-start`` (default
20 seeds from 100: seeds the tests do not use). Per phase (GNSS flight after take-off, every
outage together, the ``--after`` seconds of GNSS after each outage, failsafe) the Monte Carlo
average of

* the NEES of position, velocity and attitude (3 dof each, the full 3x3 blocks:
  :func:`quadnav.navigation.consistency.nees_groups`);
* the per-axis NEES of position and velocity, east / north / up (1 dof each, from the logged
  covariance diagonal: :func:`quadnav.analysis.consistency.axis_nees`);
* the NIS per degree of freedom of the GNSS updates;

averaged over the phase, against the two-sided 95 % chi-square band of the average over the
runs (:func:`quadnav.navigation.consistency.chi2_bounds`); a cell outside its band is marked
``✗``. Also the RAIM alarms and GNSS-inconsistency onsets per flight (no threat is flown in the
consistency scenarios but the threat ones, where alarms are the point). The reduction is the
one ``quadnav consistency`` runs (:func:`quadnav.analysis.consistency.aggregate_runs`).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from quadnav import load_scenario, simulate
from quadnav.analysis.consistency import (
    AXIS_GROUPS,
    aggregate_runs,
    axis_nees,
    stack_runs,
    strategy_scenario,
)
from quadnav.cli.options import parse_set
from quadnav.sim.scenarios import builtin_scenarios
from quadnav.validation import ScenarioError

#: Strategies in table order.
STRATEGIES = ("paper-switching", "fused-ekf", "fused-ukf", "eskf")


def strategies_for(sc) -> list[str]:
    """The strategies a scenario can fly: the fused filters need its IMU."""
    return [s for s in STRATEGIES if s == "paper-switching" or sc.imu.enabled]


def _cell(g) -> str:
    if g is None or not g.samples:
        return "–"
    mark = "" if g.passed else " ✗"
    return f"{g.mean:.2f}{mark}"


def _events(runs, kind: str) -> float:
    return float(np.mean([sum(e.kind == kind for e in r.events) for r in runs]))


def fly(sc, strategy: str, seeds) -> tuple:
    """The runs of one strategy and their two reductions: the 3-dof groups with the NIS, and
    the per-axis position and velocity NEES."""
    s = strategy_scenario(sc, strategy)
    runs = [simulate(s, seed=seed) for seed in seeds]
    st = stack_runs(runs)
    kw = dict(strategy=strategy, seeds=seeds, merge_outages=True, after_s=ARGS.after)
    take = float(sc.trajectory.takeoff_end_s)
    groups = aggregate_runs(st.time, st.nees, st.nis, st.nis_dof, st.mode, take, **kw)
    axes = np.stack([axis_nees(r, st.time.size, n) for r, n in zip(runs, st.rows, strict=True)])
    per_axis = [
        aggregate_runs(st.time, axes[:, :, i : i + 3], st.nis, st.nis_dof, st.mode, take,
                       groups=AXIS_GROUPS[i // 3], dof=1, **kw)
        for i in (0, 3)
    ]  # fmt: skip
    return runs, groups, per_axis


def table(sc, seeds) -> None:
    print(f"\n### {sc.name}\n")
    extra = "".join(f" --set {a}" for a in ARGS.set)
    if ARGS.strategies:
        extra += " --strategies " + " ".join(ARGS.strategies)
    print(
        f"`python benchmarks/consistency_tables.py --scenarios {sc.name} --seeds {len(seeds)} "
        f"--seed-start {seeds[0]}{extra}`\n"
    )
    print(
        "| strategy | phase | NEES pos / vel / att (3 dof) | pos e / n / u (1 dof) | "
        "vel e / n / u (1 dof) | NIS per dof | bands (3 dof; 1 dof) | RAIM / inconsistent "
        "per flight | end (runs) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for strategy in ARGS.strategies or strategies_for(sc):
        t0 = time.perf_counter()
        try:
            runs, groups, (pos_ax, vel_ax) = fly(sc, strategy, seeds)
        except ScenarioError as e:  # no filter to test (the paper's run without its UKF)
            print(f"| {strategy} | – | {e.message} | | | | | | |")
            continue
        ends: dict[str, int] = {}
        for r in runs:
            ends[r.end_reason] = ends.get(r.end_reason, 0) + 1
        done = ", ".join(f"{k} {v}" for k, v in sorted(ends.items()))
        alarms = f"{_events(runs, 'raim_alarm'):.2f} / {_events(runs, 'gnss_inconsistent'):.2f}"
        for ph, pa, va in zip(groups.phases, pos_ax.phases, vel_ax.phases, strict=True):
            if not ph.samples:
                continue
            n3 = " / ".join(_cell(ph.nees[g]) for g in ("position", "velocity", "attitude"))
            p1 = " / ".join(_cell(pa.nees[g]) for g in pa.nees)
            v1 = " / ".join(_cell(va.nees[g]) for g in va.nees)
            nis = (
                ", ".join(f"{_cell_per_dof(g, d)} ({d})" for d, g in ph.nis.items() if g.samples)
                or "–"
            )
            g3 = ph.nees["position"]
            g1 = next(iter(pa.nees.values()))
            bands = f"[{g3.lower:.2f}, {g3.upper:.2f}]; [{g1.lower:.2f}, {g1.upper:.2f}]"
            print(f"| {strategy} | {ph.name} | {n3} | {p1} | {v1} | {nis} | {bands} | "
                  f"{alarms} | {done} |")  # fmt: skip
        print(f"  {sc.name} {strategy}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)


def _cell_per_dof(g, dof_label: str) -> str:
    """NIS mean per degree of freedom, marked when the mean is outside its band."""
    d = int(dof_label.split()[0])
    mark = "" if g.passed else " ✗"
    return f"{g.mean / d:.2f}{mark}"


def main(argv=None) -> int:
    global ARGS
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", nargs="*", help="default: every shipped scenario")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--seed-start", type=int, default=100)
    p.add_argument("--after", type=float, default=10.0, help="seconds after each outage")
    p.add_argument("--strategies", nargs="*", choices=STRATEGIES, help="default: all it flies")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a scenario override, as quadnav run --set (repeatable)")  # fmt: skip
    ARGS = p.parse_args(argv)
    overrides = dict(parse_set(a) for a in ARGS.set)
    names = ARGS.scenarios or sorted(builtin_scenarios())
    seeds = list(range(ARGS.seed_start, ARGS.seed_start + ARGS.seeds))
    for name in names:
        table(load_scenario(name, overrides), seeds)
    return 0


ARGS = argparse.Namespace(after=10.0, strategies=None, set=[])

if __name__ == "__main__":
    raise SystemExit(main())
