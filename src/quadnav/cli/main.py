"""Command line: ``quadnav run | reproduce | compare | consistency | scenarios | campaigns |
validate | campaign | campaign-report``.

Also ``python -m quadnav``. The options every command spells the same way (``-o/--out``,
``--seed``/``--seeds``/``--seed-start``, ``--set``, ``--no-plots``/``--no-progress``/``--quiet``)
are in :mod:`quadnav.cli.options`.

Bad input (a broken scenario file, an unknown name, a bad argument, a bad ``--set``) prints one
line ``quadnav: error: ...`` naming the field or option and what is allowed, exits with status
2, writes nothing and shows no traceback. An earlier spelling of an option or a field still
works for one release, with one line ``quadnav: warning: ...`` saying what to write instead.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .. import __version__
from ..navigation.registry import BUILTIN_NAMES
from ..validation import ScenarioError
from .options import (
    DeprecatedAlias,
    add_out,
    add_output_flags,
    add_set,
    apply_sets,
    show_progress,
    warn,
)
from .output import OutputError, OutputFolder, written_summary
from .report import keep_trace, write_compare_report, write_reproduce_index, write_run_report

#: The paper's experiments, in the order ``reproduce`` runs them.
PAPER_EXPERIMENTS = (
    "fig7-gps",
    "fig8-denied-no-fallback",
    "fig9-multimode",
    "fig10-no-ukf",
    "fig10-ukf",
)


#: Time series formats of ``run --timeseries`` and ``reproduce --timeseries`` (as
#: ``SimulationResult.save``; kept here so the parser does not import the simulation). Both
#: default to Parquet, a third of the CSV's size.
TIMESERIES_FORMATS = ("parquet", "csv", "none")

#: Estimation strategies (``estimator.strategy``; kept here so the parser does not import the
#: filters).
STRATEGY_NAMES = ("paper-switching", "fused-ukf", "fused-ekf")

#: Seeds per cell of ``reproduce``'s Table 2 (as ``quadnav.analysis.table2.REPRODUCE_SEEDS``;
#: kept here so that the parser does not import the analysis).
REPRODUCE_TABLE2_SEEDS = 3

#: ``reproduce``'s extra run: Fig. 9 with ``estimator.accelerometer_update = "paper"``.
FIG9_PAPER_UPDATE = "fig9-multimode-paper-update"


class UsageError(Exception):
    """A command-line mistake; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one line in quadnav's format instead of a usage dump."""

    def error(self, message: str):
        # "quadnav: error: argument --seed: ... (see quadnav run --help)": main() prints the
        # one prefix; the command is named where its help is
        raise UsageError(one_line(f"{message} (see {self.prog} --help)"))

    def parse_args(self, args=None, namespace=None):
        """As argparse, but a word no option takes points to the help of the command it was
        given to (argparse's own message names only the top-level ``quadnav``)."""
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            where = f"{self.prog} {ns.command}" if getattr(ns, "command", None) else self.prog
            raise UsageError(
                one_line(f"unrecognized arguments: {' '.join(extras)} (see {where} --help)")
            )
        return ns


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(
            f"must be a non-negative integer below 2**63, got {text!r}"
        )
    return value


def _positive_int(text: str) -> int:
    value = _seed(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _staged(args: argparse.Namespace, command: str) -> OutputFolder:
    """The output folder of a command (see :mod:`quadnav.cli.output`): written into a staging
    folder and put in place of ``--out`` whole, only on success."""
    return OutputFolder(args.out, command, force=getattr(args, "force", False))


def _scenario(args: argparse.Namespace, attr: str = "scenario"):
    """The scenario named on the command line with its ``--set`` changes applied; a bad one is
    refused (one line, exit 2) before any output folder is touched."""
    from ..sim.scenarios import load_scenario

    return apply_sets(load_scenario(getattr(args, attr)), getattr(args, "set", None) or [])


def _warn_inert(args: argparse.Namespace, sc, attr: str = "scenario") -> None:
    """One warning line per rule of :mod:`quadnav.sim.inert` that leaves a field the user set
    (in their file or with ``--set``) without effect in this run."""
    from ..sim.inert import given_fields, inert_warnings

    sets = [field for field, _ in getattr(args, "set", None) or []]
    for line in inert_warnings(sc, given_fields(getattr(args, attr), sets)):
        warn(line)


def _seed_range(args: argparse.Namespace, sc) -> tuple[int, ...]:
    """Seeds ``S .. S + N - 1`` of ``--seeds N --seed-start S`` (S: the scenario's seed)."""
    start = sc.seed if args.seed_start is None else args.seed_start
    if start + args.seeds > 2**63:
        raise UsageError(
            f"--seed-start {start} --seeds {args.seeds}: the last seed must be below 2**63"
        )
    return tuple(range(start, start + args.seeds))


def _ticker(args: argparse.Namespace, total: int) -> Callable[[str, int], None] | None:
    """``[k/total] strategy seed s`` on stderr after each flight; None with ``--no-progress``
    or ``--quiet``."""
    if not show_progress(args):
        return None
    done = [0]

    def tick(strategy: str, seed: int) -> None:
        done[0] += 1
        print(f"[{done[0]}/{total}] {strategy} seed {seed}", file=sys.stderr)

    return tick


def _write_json(path: Path, data: Any) -> None:
    from ..fileio import dumps_json

    path.write_text(dumps_json(data), encoding="utf-8")


def cmd_scenarios(args: argparse.Namespace) -> int:
    from ..sim.scenarios import builtin_scenarios

    items = builtin_scenarios()
    width = max(map(len, items))
    for name, desc in items.items():
        print(f"{name:<{width}}  {desc}")
    return 0


def cmd_campaigns(args: argparse.Namespace) -> int:
    """List the shipped campaigns with their descriptions, as ``scenarios`` does."""
    from ..campaigns.spec import builtin_campaigns

    items = builtin_campaigns()
    width = max(map(len, items), default=0)
    for name, desc in items.items():
        print(f"{name:<{width}}  {desc}")
    return 0


def navigation_summary(sc) -> str:
    """How ``sc`` navigates, in the scenario's own field names (``validate`` prints it).

    Only ``estimator.strategy`` is called a strategy; the paper's mode selector is
    ``modes.selector`` and is named only where it is used (the paper-switching strategy).
    """
    if sc.fused:
        return f"estimator.strategy {sc.estimator.strategy}, imu.preset {sc.imu.preset}"
    ukf = (
        f"UKF on, accelerometer_update {sc.estimator.accelerometer_update}"
        if sc.estimator.enabled
        else "UKF off"
    )
    return f"estimator.strategy paper-switching, modes.selector {sc.modes.selector}, {ukf}"


def cmd_validate(args: argparse.Namespace) -> int:
    from ..sim.budget import check_memory
    from ..sim.tuning import accelerometer_mode_source, noise_figures

    sc = _scenario(args, "file")
    check_memory(sc)  # a file that could not run on this machine is not ok
    _warn_inert(args, sc, "file")
    changed = f" with {len(args.set)} --set" if args.set else ""
    nav = navigation_summary(sc)
    print(f"{args.file}{changed}: ok ({sc.name}, {sc.physics.duration_s:g} s, {nav})")
    if not sc.fused and sc.modes.has_fallback and accelerometer_mode_source(sc) == "oracle":
        print(
            "  note: accelerometer.model = 'paper' is an oracle: eq. (15) evaluated on the true "
            "thrust and attitude plus noise; no real sensor can read that"
        )
    figures = noise_figures(sc)
    if figures:
        print("  filter noise:")
        for f in figures:
            print(f"    {f.describe()}")
    return 0


def _print_metrics(name: str, m: dict[str, Any]) -> None:
    keys = (
        "end_reason",
        "rms_horizontal_tracking_error_m",
        "max_horizontal_tracking_error_m",
        "max_deviation_denial_m",
        "fluctuation_m",
        "rms_path_distance_accel_m",
        "time_in_accelerometer_mode_s",
    )
    parts = []
    for k in keys:
        v = m[k]
        parts.append(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}")
    print(f"{name}: " + ", ".join(parts))


def cmd_run(args: argparse.Namespace) -> int:
    from ..sim.loop import simulate

    sc = _scenario(args)
    if args.log_rate is not None:  # validated like the file's field (it must divide the physics)
        sc = sc.with_overrides({"log.rate_hz": args.log_rate})
    _warn_inert(args, sc)
    if args.ulog:  # without pyulog: one line, exit 2, before anything is flown or written
        from ..logs.ulog import require_pyulog

        require_pyulog("run --ulog")
    with _staged(args, "run") as tmp:
        res = simulate(sc, seed=args.seed, progress=show_progress(args))
        res.save(tmp, plots=not args.no_plots, timeseries=args.timeseries)
        _write_json(tmp / "metrics.json", res.summary())
        report = None if args.no_report else write_run_report(res, tmp / "report.html")
        if args.tlog:
            res.to_tlog(tmp / "flight.tlog")
        if args.ulog:
            res.to_ulog(tmp / "flight.ulg")
    _print_metrics(sc.name, res.metrics())
    series = "" if args.timeseries == "none" else f", timeseries.{args.timeseries}"
    print(
        f"wrote {args.out}/metrics.json{series}, scenario.toml"
        + ("" if args.no_plots else ", flight.png")
        + ("" if report is None else ", report.html, plotly.min.js")
        + (", flight.tlog" if args.tlog else "")
        + (", flight.ulg" if args.ulog else "")
    )
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from ..analysis import table2

    _staged(args, "reproduce").check()  # a bad --out fails before the campaign is loaded
    only = args.only or ("paper", "table2")
    t2_seeds = args.table2_seeds
    camp = None
    if "table2" in only:
        camp = table2.load_table2_campaign()
        if t2_seeds > camp.seeds_per_point:
            raise UsageError(
                f"--table2-seeds {t2_seeds}: the table2 campaign has {camp.seeds_per_point} "
                "seeds per grid point; give at most that many"
            )
    if "paper" not in only:
        with _staged(args, "reproduce") as tmp:
            names = _reproduce_table2(args, tmp, camp, t2_seeds)
            figures = [n for n in names if n.endswith(".png")]
            if not args.no_report and write_reproduce_index(tmp, {}, figures) is not None:
                names.append("index.html")
        print(f"wrote {args.out}/" + ", ".join(names))
        print("\n".join(written_summary(args.out)))
        return 0
    from ..analysis.plots import (
        plot_accel_formulations,
        plot_run,
        plot_side_top,
        plot_ukf_comparison,
    )
    from ..analysis.saved import write_timeseries
    from ..sim.loop import simulate
    from ..sim.scenarios import load_scenario

    scenarios = {n: load_scenario(n) for n in PAPER_EXPERIMENTS}
    # Fig. 9 once more with the paper's literal accelerometer-mode update (eq. 33: the
    # dead-reckoned position fused as a fix), beside the shipped "inertial" formulation.
    scenarios[FIG9_PAPER_UPDATE] = scenarios["fig9-multimode"].with_overrides(
        {
            "name": FIG9_PAPER_UPDATE,
            "description": "Fig. 9 again with the paper's literal accelerometer-mode update "
            "(eq. 33: the dead-reckoned position fused as a fix), for fig9-formulations.png",
            "estimator.accelerometer_update": "paper",
        }
    )
    out = args.out
    results = {}
    with _staged(args, "reproduce") as tmp:
        for i, (name, sc) in enumerate(scenarios.items(), 1):
            label = f"[{i}/{len(scenarios)}] {name}" if show_progress(args) else False
            res = simulate(sc, seed=args.seed, progress=label)
            results[name] = res
            res.save(tmp / name, plots=False, timeseries="none")
            if args.timeseries != "none":
                write_timeseries(res, tmp / name / f"timeseries.{args.timeseries}")
            _write_json(tmp / name / "metrics.json", res.summary())
            if not args.no_report:
                # one plotly.js for the six pages, in the folder above them
                write_run_report(
                    res, tmp / name / "report.html", plotly_dir=tmp, index_href="../index.html"
                )
            _print_metrics(name, res.metrics())
        figs = {}
        if not args.no_plots:
            if show_progress(args):  # about 10 s, more on a busy machine
                print("drawing fig7.png ... fig10.png, fig9-formulations.png ...", file=sys.stderr)
            figs = {
                "fig7.png": plot_run(results["fig7-gps"], "Fig. 7 - GPS mode"),
                "fig8.png": plot_run(
                    results["fig8-denied-no-fallback"],
                    "Fig. 8 - GPS denied 5 s at t = 70 s, no fallback",
                ),
                "fig9.png": plot_side_top(
                    results["fig9-multimode"],
                    "Fig. 9 - multimode: accelerometer mode during the denial",
                ),
                "fig10.png": plot_ukf_comparison(
                    results["fig10-ukf"],
                    results["fig10-no-ukf"],
                    "Fig. 10 - 30 s in accelerometer mode, with and without the UKF",
                ),
                "fig9-formulations.png": plot_accel_formulations(
                    results["fig9-multimode"],
                    results[FIG9_PAPER_UPDATE],
                    "Fig. 9, accelerometer mode: the shipped formulation and the paper's "
                    "literal one",
                ),
            }
        for fname, fig in figs.items():
            fig.savefig(tmp / fname, dpi=110)
        t2_names = _reproduce_table2(args, tmp, camp, t2_seeds) if camp is not None else []
        if "table2.png" in t2_names:
            figs["table2.png"] = None
        summary = {name: r.metrics() for name, r in results.items()}
        _write_json(tmp / "summary.json", summary)
        descriptions = {n: r.scenario.description for n, r in results.items()}
        index = None if args.no_report else write_reproduce_index(tmp, descriptions, list(figs))
    print(
        f"wrote {out}/summary.json"
        + ("" if args.no_plots else ", fig7.png ... fig10.png, fig9-formulations.png")
        + ("" if index is None else ", index.html")
        + (", table2.md, table2.json" if camp is not None else "")
        + (", table2.png" if camp is not None and not args.no_plots else "")
        + " and one folder per experiment ("
        + ", ".join(_experiment_files(args))
        + "):"
    )
    print("\n".join(written_summary(out)))
    return 0


def _experiment_files(args: argparse.Namespace) -> list[str]:
    """What ``reproduce`` writes into each experiment's folder."""
    files = ["metrics.json", "scenario.toml"]
    if args.timeseries != "none":
        files.append(f"timeseries.{args.timeseries}")
    return files + ([] if args.no_report else ["report.html"])


def _reproduce_table2(args: argparse.Namespace, tmp: Path, camp, seeds: int) -> list[str]:
    """Fly the paper's Table 2 (the ``table2`` campaign's first ``seeds`` seeds of each grid
    point) and write table2.md, table2.json and table2.png into ``tmp``; the names written."""
    from ..analysis import table2

    tick = None
    if show_progress(args):

        def tick(done: int, total: int, label: str) -> None:
            if done == 1 or done % 24 == 0 or done == total:
                print(f"[table2 {done}/{total}] {label}", file=sys.stderr, flush=True)

        points = len(camp.points)
        print(
            f"[table2] flying {points * seeds} runs ({points} cells x {seeds} "
            f"seed{'s' if seeds != 1 else ''}; the first "
            "run of each loop variant loads or compiles it) ...",
            file=sys.stderr,
            flush=True,
        )

    rows = table2.fly_table2(seeds, campaign=camp, progress=tick)
    names = table2.write_table2(tmp, rows, seeds, plots=not args.no_plots)
    data = table2.load_table2(tmp / "table2.json")
    for line in table2.console_lines(data):
        print(line)
    return names


def cmd_compare(args: argparse.Namespace) -> int:
    import csv

    from ..analysis.compare import (
        COLUMNS,
        SEED_COLUMNS,
        compare,
        markdown_report,
        markdown_table,
        seed_rows,
    )

    sc = _scenario(args)
    strategies = _strategies(args) or list(STRATEGY_NAMES)
    seeds = _seed_range(args, sc)
    tick = _ticker(args, len(strategies) * len(seeds))
    traces = None if (args.no_report or args.no_plots) else []
    with _staged(args, "compare") as tmp:
        rows = compare(sc, tuple(strategies), seeds, progress=tick, on_run=keep_trace(traces))
        table = markdown_table(rows)
        (tmp / "compare.md").write_text(markdown_report(sc.name, seeds, rows), encoding="utf-8")
        for name, columns, table_rows in (
            ("compare.csv", COLUMNS, rows),
            ("compare-seeds.csv", SEED_COLUMNS, seed_rows(rows)),
        ):
            with (tmp / name).open("w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(columns)
                for r in table_rows:
                    w.writerow([r[c] for c in columns])
        _write_json(tmp / "compare.json", {"scenario": sc.name, "seeds": list(seeds), "rows": rows})
        page = write_compare_report(sc.name, traces, rows, COLUMNS, tmp / "compare.html")
    print(table, end="")
    for r in rows:
        if r["note"]:
            print(f"note: {r['strategy']}: {r['note']}")
    print(
        f"wrote {args.out}/compare.md, compare.csv, compare-seeds.csv, compare.json"
        + (", compare.html, plotly.min.js" if page else "")
    )
    return 0


def _strategy_list(text: str) -> list[str]:
    """One ``--strategies`` word: a strategy name, or several separated by commas."""
    from ..navigation.registry import estimator_names

    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise argparse.ArgumentTypeError("name at least one strategy")
    try:
        known = estimator_names()  # the built-ins and those registered (QUADNAV_PLUGINS)
    except ScenarioError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    for n in names:
        if n not in known:
            raise argparse.ArgumentTypeError(
                f"invalid choice: {n!r} (choose from {', '.join(known)})"
            )
    return names


def _strategies(args: argparse.Namespace) -> list[str] | None:
    """``--strategies A,B`` or ``--strategies A B`` (either spelling on either command) as one
    list, each strategy once; None when not given."""
    if args.strategies is None:
        return None
    names = [n for word in args.strategies for n in word]
    if len(set(names)) != len(names):
        raise UsageError(f"argument --strategies: each strategy once, got {', '.join(names)}")
    return names


def cmd_consistency(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from ..analysis.consistency import (
        consistency_study,
        strategy_scenario,
        summary_rows,
        text_table,
        write_consistency,
    )

    sc = _scenario(args)
    strategies = _strategies(args) or [sc.estimator.strategy]
    for s in strategies:  # refuse before any output or flight
        strategy_scenario(sc, s)
    seeds = _seed_range(args, sc)
    tick = _ticker(args, len(strategies) * len(seeds))
    with _staged(args, "consistency") as tmp:
        study = consistency_study(
            sc, len(seeds), strategies, args.confidence, progress=tick, seed_start=seeds[0]
        )
        paths = write_consistency(study, tmp, plots=not args.no_plots)
    print(f"{sc.name}: {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}), "
          f"{100 * args.confidence:g} % chi-square bounds")  # fmt: skip
    for s in study.strategies:
        ends = ", ".join(f"{s.end_reasons.count(e)} {e}" for e in sorted(set(s.end_reasons)))
        print(f"\n{s.strategy} ({ends})")
        print(text_table(summary_rows(s)), end="")
    print(f"\nwrote {args.out}/" + ", ".join(p.name for p in paths))
    return 0


def _confidence(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text!r}")
    return value


FORCE_HELP = "replace an existing --out folder even if quadnav did not write it"

#: Extra subcommands registered by other modules: ``name -> (configure(parser), run(args))``.
EXTRA_COMMANDS: dict[str, tuple[str, Callable, Callable]] = {}

from .campaign import register as _register_campaigns  # noqa: E402

_register_campaigns(EXTRA_COMMANDS)

from .replay import register as _register_replay  # noqa: E402

_register_replay(EXTRA_COMMANDS)


def _seed_options(p: argparse.ArgumentParser, default_count: int) -> None:
    """``--seeds N --seed-start S``, and the earlier ``--seed N`` (which argparse took as an
    abbreviation of ``--seeds``: a count) kept for one release with a warning."""
    p.add_argument(
        "--seeds",
        type=_positive_int,
        default=default_count,
        metavar="N",
        help=f"how many seeds to fly (a count; default {default_count})",
    )
    p.add_argument(
        "--seed-start",
        type=_seed,
        default=None,
        metavar="S",
        help="first seed: the seeds are S, S+1, ..., S+N-1 (default: the scenario's seed)",
    )
    p.add_argument(
        "--seed",
        dest="seeds",
        type=_positive_int,
        action=DeprecatedAlias,
        instead="--seeds N for a count, --seed-start S for the first seed",
        meaning="read as --seeds, a count, as before",
    )


def _strategies_option(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--strategies",
        type=_strategy_list,
        nargs="+",
        default=None,
        metavar="STRATEGY",
        help=f"any of {', '.join(BUILTIN_NAMES)} or an estimator "
        "registered from outside the package (QUADNAV_PLUGINS), separated by spaces or commas "
        f"(default: {default})",
    )


SCENARIO_HELP = "built-in scenario name (see quadnav scenarios) or path to a .toml file"


def _command(sub, name: str, summary: str, description: str) -> argparse.ArgumentParser:
    """A subcommand with its one-line summary (the command list) and description (its help)."""
    return sub.add_parser(name, help=summary, description=description)


def _add_run(sub) -> None:
    """The options of ``quadnav run``."""
    s = _command(
        sub,
        "run",
        "fly one scenario and write metrics, time series, a plot and a flight review",
        "Fly one scenario and write, into --out: metrics.json, the time series, the resolved "
        "scenario.toml (with the seed actually used: 'quadnav run OUT/scenario.toml' flies the "
        "same flight again, bit for bit), flight.png and the interactive report.html.",
    )
    s.add_argument("scenario", help=SCENARIO_HELP)
    add_out(s, "output folder")
    s.add_argument("--seed", type=_seed, default=None, help="seed (default: the scenario's)")
    add_set(s)
    add_output_flags(s, "flight.png", "the progress line of a long run")
    s.add_argument("--no-report", action="store_true", help="skip report.html")
    s.add_argument(
        "--log-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="log rate [Hz], must divide physics.rate_hz (default: the scenario's log.rate_hz)",
    )
    s.add_argument(
        "--timeseries",
        choices=TIMESERIES_FORMATS,
        default="parquet",
        help="time series file: timeseries.parquet (default; read back with quadnav.load_run), "
        "timeseries.csv (about three times the size), or none",
    )
    s.add_argument(
        "--tlog",
        action="store_true",
        help="also write flight.tlog, a MAVLink telemetry log (needs quadnav[mavlink])",
    )
    s.add_argument(
        "--ulog",
        action="store_true",
        help="also write flight.ulg, a PX4 ULog for Flight Review and PlotJuggler (needs "
        "quadnav[logs])",
    )
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_run)


def _add_reproduce(sub) -> None:
    """The options of ``quadnav reproduce``."""
    s = _command(
        sub,
        "reproduce",
        "run the paper's experiments, write fig7-fig10 and Table 2 measured",
        "Fly the paper's experiments (Figs. 7-10, and Fig. 9 with the paper's literal "
        "accelerometer update) and write, into --out, the figures, summary.json, one folder "
        "per experiment and index.html linking their flight reviews; then fly the paper's "
        "Table 2 (every method, three environments, 50 m to 2 km; docs/table2.md) and write "
        "table2.md, table2.json and table2.png.",
    )
    add_out(s, "output folder")
    s.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="seed of the paper's figures (default: each scenario's; Table 2 flies the "
        "table2 campaign's own seeds)",
    )
    s.add_argument(
        "--only",
        choices=("paper", "table2"),
        action="append",
        default=None,
        help="reproduce only this part, repeatable: 'paper' (Figs. 7-10) or 'table2' (the "
        "paper's Table 2 measured: table2.md, table2.json, table2.png); default: both",
    )
    s.add_argument(
        "--table2-seeds",
        type=_positive_int,
        default=REPRODUCE_TABLE2_SEEDS,
        metavar="N",
        help=f"seeds per Table 2 cell, the first N of the table2 campaign's (default "
        f"{REPRODUCE_TABLE2_SEEDS}; the campaign has 20)",
    )
    s.add_argument("--no-report", action="store_true", help="skip report.html and index.html")
    s.add_argument(
        "--timeseries",
        choices=TIMESERIES_FORMATS,
        default="parquet",
        help="each experiment's full-rate time series: timeseries.parquet (default; about 7 MB "
        "each, read back with quadnav.load_run), timeseries.csv (about 19 MB each), or none",
    )
    add_output_flags(
        s,
        "fig7.png ... fig10.png, fig9-formulations.png and table2.png",
        "the progress line of each run",
    )
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_reproduce)


def _add_compare(sub) -> None:
    """The options of ``quadnav compare``."""
    s = _command(
        sub,
        "compare",
        "fly a scenario with each estimation strategy, same seeds",
        "Fly one scenario with each estimation strategy (estimator.strategy) on the same "
        "seeds -- the same sensor noise, sky and wind -- and write compare.md, compare.csv, "
        "compare-seeds.csv (every flight), compare.json and compare.html into --out.",
    )
    s.add_argument("scenario", help=SCENARIO_HELP)
    add_out(s, "output folder")
    _strategies_option(s, "all three")
    _seed_options(s, 3)
    add_set(s)
    s.add_argument("--no-report", action="store_true", help="skip compare.html")
    add_output_flags(s, "compare.html, the only file of compare with figures")
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_compare)


def _add_consistency(sub) -> None:
    """The options of ``quadnav consistency``."""
    s = _command(
        sub,
        "consistency",
        "Monte Carlo NEES/NIS of the filter against chi-square bounds",
        "Fly one scenario on N seeds with each strategy named and check the filter's "
        "covariance against its errors: Monte Carlo average NEES and NIS against two-sided "
        "chi-square bounds, per flight phase. Writes consistency.md, consistency.json and "
        "NEES/NIS figures into --out (see docs/consistency.md).",
    )
    s.add_argument("scenario", help=SCENARIO_HELP)
    add_out(s, "output folder")
    _strategies_option(s, "the scenario's estimator.strategy")
    _seed_options(s, 20)
    add_set(s)
    s.add_argument(
        "--confidence",
        type=_confidence,
        default=0.95,
        help="two-sided confidence of the bounds (default 0.95)",
    )
    add_output_flags(s, "nees_<strategy>.png and nis_<strategy>.png")
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_consistency)


def _add_listings(sub) -> None:
    """The options of ``quadnav scenarios``, ``quadnav campaigns`` and ``quadnav validate``."""
    s = _command(
        sub,
        "scenarios",
        "list the built-in scenarios",
        "List the built-in scenarios, one a line with its description. Any command that "
        "takes a scenario takes one of these names or a path to a .toml file.",
    )
    s.set_defaults(func=cmd_scenarios)

    s = _command(
        sub,
        "campaigns",
        "list the shipped campaigns",
        "List the shipped campaign files, one a line with its description; 'quadnav campaign "
        "NAME -o DIR' runs one.",
    )
    s.set_defaults(func=cmd_campaigns)

    s = _command(
        sub,
        "validate",
        "check a scenario file without running it",
        "Check a scenario (a file, or a built-in name, with any --set changes) as a run "
        "would, without flying it; print how it navigates and the filter's noise figures.",
    )
    s.add_argument("file", help="path to a .toml scenario (or a built-in name)")
    add_set(s)
    s.set_defaults(func=cmd_validate)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="quadnav",
        description="Quadcopter flight through GNSS denial: fly scenarios, reproduce the "
        "paper, compare estimators, run Monte Carlo campaigns.",
        epilog="Errors are one line 'quadnav: error: ...' with exit status 2. "
        "Run 'quadnav COMMAND --help' for a command's options.",
    )
    p.add_argument("--version", action="version", version=f"quadnav {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    for add in (_add_run, _add_reproduce, _add_compare, _add_consistency, _add_listings):
        add(sub)
    for name, (help_text, configure, run) in EXTRA_COMMANDS.items():
        s = _command(sub, name, help_text, help_text[:1].upper() + help_text[1:] + ".")
        configure(s)  # may set a longer s.description
        s.set_defaults(func=run)
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """quadnav's own deprecation warnings as one ``quadnav: warning:`` line; others as usual."""
    from ..sim.scenarios import DeprecatedFieldWarning

    if issubclass(category, DeprecatedFieldWarning):
        warn(message)
    else:
        _SHOW_WARNING(message, category, filename, lineno, file, line)


_SHOW_WARNING = warnings.showwarning


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` and return its exit status.

    Without ``argv`` (the ``quadnav`` program, ``python -m quadnav``) it runs as the process:
    on Ctrl-C the process ends within half a second, status 130, without the interpreter's
    shutdown (:mod:`quadnav.cli.interrupt`). With ``argv`` (from Python, the tests) it only
    returns the status."""
    from .interrupt import as_process, end_interrupted, new_command

    new_command()
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        if argv is not None:
            return _main(argv)
        with as_process():
            code = _main(argv)
        if code == 130:
            end_interrupted()
        return code


def _main(argv: list[str] | None) -> int:
    args = None
    try:
        args = build_parser().parse_args(argv)
        _check_environment()
        quiet = getattr(args, "quiet", False)
        if quiet:  # no progress, and nothing on standard output (stderr keeps warnings, errors)
            args.no_progress = True
        from ..progress import announce_compiles

        # A first run on a machine compiles for minutes: say so wherever it happens (a loop
        # variant met in the middle of Table 2, a filter of a replay), unless told to be quiet.
        with announce_compiles(enabled=not getattr(args, "no_progress", False)):
            if not quiet:
                return int(args.func(args) or 0)
            with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
                return int(args.func(args) or 0)
    except (ScenarioError, UsageError, OutputError) as err:
        print(f"quadnav: error: {one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from .interrupt import say_interrupted

        say_interrupted()
        return 130
    except MemoryError:
        print(
            "quadnav: error: out of memory; shorten physics.duration_s or lower log.rate_hz",
            file=sys.stderr,
        )
        return 2
    except OSError as err:  # a disk that fills up, a file that vanishes while being read
        print(f"quadnav: error: {one_line(os_error_line(err, args))}", file=sys.stderr)
        return 2


def os_error_line(err: OSError, args: argparse.Namespace | None) -> str:
    """What went wrong and where, for an :class:`OSError` no command turned into a message:
    the file it names, else the command's output folder (a full disk reports no file: the
    write that failed was into ``--out``), so the user knows which path to fix. Exit status
    2, as for any other problem the user can fix before running again."""
    where = err.filename or getattr(err, "filename2", None)
    if where is None and getattr(args, "out", None) is not None:
        where = f"writing --out {str(args.out)!r}"
    return f"{err.strerror or err}" + (f" ({where})" if where else "")


def _check_environment() -> None:
    """The environment variables quadnav reads, checked before any work starts."""
    from ..sim.compiling import jobs

    try:
        jobs()
    except ValueError as err:
        raise UsageError(one_line(err)) from None


#: Characters str.splitlines() breaks at: an echoed key or value holding one would split the
#: error over lines.
LINE_BREAKS = "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"


def one_line(message: object) -> str:
    """``message`` as one line: line breaks in echoed user text are shown escaped."""
    text = str(message)
    return "".join(repr(c)[1:-1] if c in LINE_BREAKS else c for c in text)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
