"""Command line: ``quadnav run | reproduce | compare | consistency | scenarios | validate |
campaign ...``.

Also ``python -m quadnav``.

Bad input (a broken scenario file, an unknown name, a bad argument) prints one line naming the
field and what is allowed, exits with status 2, writes nothing and shows no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .. import __version__
from ..validation import ScenarioError
from .output import OutputError, OutputFolder
from .report import keep_trace, write_compare_report, write_reproduce_index, write_run_report

#: The paper's experiments, in the order ``reproduce`` runs them.
PAPER_EXPERIMENTS = (
    "fig7-gps",
    "fig8-denied-no-fallback",
    "fig9-multimode",
    "fig10-no-ukf",
    "fig10-ukf",
)


#: Time series formats of ``run --timeseries`` (as ``SimulationResult.save``; kept here so the
#: parser does not import the simulation).
TIMESERIES_FORMATS = ("csv", "parquet", "none")

#: ``reproduce``'s extra run: Fig. 9 with ``estimator.accelerometer_update = "paper"``.
FIG9_PAPER_UPDATE = "fig9-multimode-paper-update"


class UsageError(Exception):
    """A command-line mistake; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise UsageError(one_line(f"{self.prog}: {message} (see --help)"))


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return value


def _staged(args: argparse.Namespace, command: str) -> OutputFolder:
    """The output folder of a command (see :mod:`quadnav.cli.output`): written into a staging
    folder and put in place of ``--out`` whole, only on success."""
    return OutputFolder(args.out, command, force=getattr(args, "force", False))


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


def cmd_validate(args: argparse.Namespace) -> int:
    from ..sim.budget import check_memory
    from ..sim.scenarios import load_scenario
    from ..sim.tuning import accelerometer_mode_source, noise_figures

    sc = load_scenario(args.file)
    check_memory(sc)  # a file that could not run on this machine is not ok
    if sc.fused:
        nav = f"estimator {sc.estimator.strategy} on the {sc.imu.preset} IMU"
    elif sc.estimator.enabled:
        nav = (
            f"estimator paper-switching (modes {sc.modes.strategy}, UKF on, "
            f"accelerometer mode {sc.estimator.accelerometer_update})"
        )
    else:
        nav = f"estimator paper-switching (modes {sc.modes.strategy}, UKF off)"
    print(f"{args.file}: ok ({sc.name}, {sc.physics.duration_s:g} s, {nav})")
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
    from ..sim.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    if args.log_rate is not None:  # validated like the file's field (it must divide the physics)
        sc = sc.with_overrides({"log.rate_hz": args.log_rate})
    with _staged(args, "run") as tmp:
        res = simulate(sc, seed=args.seed, progress=True)
        res.save(tmp, plots=not args.no_plots, timeseries=args.timeseries)
        _write_json(tmp / "metrics.json", res.summary())
        report = None if args.no_report else write_run_report(res, tmp / "report.html")
        if args.tlog:
            res.to_tlog(tmp / "flight.tlog")
    _print_metrics(sc.name, res.metrics())
    series = "" if args.timeseries == "none" else f", timeseries.{args.timeseries}"
    print(
        f"wrote {args.out}/metrics.json{series}, scenario.toml"
        + ("" if args.no_plots else ", flight.png")
        + ("" if report is None else ", report.html")
        + (", flight.tlog" if args.tlog else "")
    )
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from ..analysis.plots import (
        plot_accel_formulations,
        plot_run,
        plot_side_top,
        plot_ukf_comparison,
    )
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
            res = simulate(sc, seed=args.seed, progress=f"[{i}/{len(scenarios)}] {name}")
            results[name] = res
            res.save(tmp / name, plots=False)
            _write_json(tmp / name / "metrics.json", res.summary())
            if not args.no_report:
                write_run_report(res, tmp / name / "report.html")
            _print_metrics(name, res.metrics())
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
                "Fig. 9, accelerometer mode: the shipped formulation and the paper's literal one",
            ),
        }
        for fname, fig in figs.items():
            fig.savefig(tmp / fname, dpi=110)
        summary = {name: r.metrics() for name, r in results.items()}
        _write_json(tmp / "summary.json", summary)
        descriptions = {n: r.scenario.description for n, r in results.items()}
        index = None if args.no_report else write_reproduce_index(tmp, descriptions, list(figs))
    print(
        f"wrote {out}/summary.json, fig7.png ... fig10.png, fig9-formulations.png"
        + ("" if index is None else ", index.html")
        + " and one folder per experiment"
    )
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    import csv

    from ..analysis.compare import COLUMNS, compare, markdown_table
    from ..sim.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    seeds = tuple(range(sc.seed, sc.seed + args.seeds))
    total = len(args.strategies) * len(seeds)
    done = [0]

    def tick(strategy: str, seed: int) -> None:
        done[0] += 1
        print(f"[{done[0]}/{total}] {strategy} seed {seed}", file=sys.stderr)

    traces = None if args.no_report else []
    with _staged(args, "compare") as tmp:
        rows = compare(sc, tuple(args.strategies), seeds, progress=tick, on_run=keep_trace(traces))
        table = markdown_table(rows)
        (tmp / "compare.md").write_text(
            f"# {sc.name}: strategies on seeds {seeds[0]}..{seeds[-1]}\n\n" + table,
            encoding="utf-8",
        )
        with (tmp / "compare.csv").open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for r in rows:
                w.writerow([r[c] for c in COLUMNS])
        _write_json(tmp / "compare.json", {"scenario": sc.name, "seeds": list(seeds), "rows": rows})
        page = write_compare_report(sc.name, traces, rows, COLUMNS, tmp / "compare.html")
    print(table, end="")
    for r in rows:
        if r["note"]:
            print(f"note: {r['strategy']}: {r['note']}")
    print(
        f"wrote {args.out}/compare.md, compare.csv, compare.json"
        + (", compare.html" if page else "")
    )
    return 0


def _positive_int(text: str) -> int:
    value = _seed(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _strategy_list(text: str) -> list[str]:
    from ..navigation.paper_ukf import STRATEGIES

    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise argparse.ArgumentTypeError("name at least one strategy")
    for n in names:
        if n not in STRATEGIES:
            raise argparse.ArgumentTypeError(
                f"unknown strategy {n!r}; choose from {', '.join(STRATEGIES)}"
            )
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"each strategy once, got {text!r}")
    return names


def _override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with VALUE a TOML value (a bare word is taken as a string)."""
    import tomllib

    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key or not raw:
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE, got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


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
    from ..sim.scenarios import load_scenario

    sc = load_scenario(args.scenario, dict(args.set) if args.set else None)
    strategies = args.strategies or [sc.estimator.strategy]
    for s in strategies:  # refuse before any output or flight
        strategy_scenario(sc, s)
    total = len(strategies) * args.seeds
    done = [0]

    def tick(strategy: str, seed: int) -> None:
        done[0] += 1
        print(f"[{done[0]}/{total}] {strategy} seed {seed}", file=sys.stderr)

    with _staged(args, "consistency") as tmp:
        study = consistency_study(sc, args.seeds, strategies, args.confidence, progress=tick)
        paths = write_consistency(study, tmp)
    print(f"{sc.name}: {args.seeds} seeds (0..{args.seeds - 1}), "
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


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="quadnav", description="Quadcopter flight through GNSS denial.")
    p.add_argument("--version", action="version", version=f"quadnav {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("run", help="fly one scenario and write metrics, time series and a plot")
    s.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--seed", type=_seed, default=None, help="seed (default: the scenario's)")
    s.add_argument("--no-plots", action="store_true", help="skip flight.png")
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
        default="csv",
        help="time series file: timeseries.csv (default), timeseries.parquet, or none",
    )
    s.add_argument(
        "--tlog",
        action="store_true",
        help="also write flight.tlog, a MAVLink telemetry log (needs quadnav[mavlink])",
    )
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_run)
    s = sub.add_parser("reproduce", help="run the paper's five experiments, write fig7-fig10")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--seed", type=_seed, default=None, help="seed (default: each scenario's)")
    s.add_argument("--no-report", action="store_true", help="skip report.html and index.html")
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_reproduce)
    s = sub.add_parser("compare", help="fly a scenario with each estimation strategy, same seeds")
    s.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    s.add_argument(
        "--strategies",
        nargs="+",
        default=["paper-switching", "fused-ukf", "fused-ekf"],
        choices=["paper-switching", "fused-ukf", "fused-ekf"],
        metavar="STRATEGY",
        help="any of paper-switching, fused-ukf, fused-ekf (default: all)",
    )
    s.add_argument(
        "--seeds",
        type=_positive_int,
        default=3,
        help="number of seeds, from the scenario's seed on (default 3)",
    )
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--no-report", action="store_true", help="skip compare.html")
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_compare)
    s = sub.add_parser(
        "consistency", help="Monte Carlo NEES/NIS of the filter against chi-square bounds"
    )
    s.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    s.add_argument(
        "--seeds", type=_positive_int, default=20, help="number of seeds, 0..N-1 (default 20)"
    )
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument(
        "--strategies",
        type=_strategy_list,
        default=None,
        metavar="A,B,...",
        help="comma-separated, any of paper-switching, fused-ukf, fused-ekf "
        "(default: the scenario's)",
    )
    s.add_argument(
        "--set",
        type=_override,
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario field, e.g. --set imu.preset=icm42688p (repeatable)",
    )
    s.add_argument(
        "--confidence",
        type=_confidence,
        default=0.95,
        help="two-sided confidence of the bounds (default 0.95)",
    )
    s.add_argument("--force", action="store_true", help=FORCE_HELP)
    s.set_defaults(func=cmd_consistency)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=cmd_scenarios)
    s = sub.add_parser("validate", help="check a scenario file without running it")
    s.add_argument("file", help="path to a .toml scenario (or a built-in name)")
    s.set_defaults(func=cmd_validate)
    for name, (help_text, configure, run) in EXTRA_COMMANDS.items():
        s = sub.add_parser(name, help=help_text)
        configure(s)
        s.set_defaults(func=run)
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except (ScenarioError, UsageError, OutputError) as err:
        print(f"quadnav: error: {one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadnav: interrupted; no output folder was changed", file=sys.stderr)
        return 130
    except MemoryError:
        print(
            "quadnav: error: out of memory; shorten physics.duration_s or lower log.rate_hz",
            file=sys.stderr,
        )
        return 2
    except OSError as err:  # a disk that fills up, a file that vanishes while being read
        where = f" ({err.filename})" if getattr(err, "filename", None) else ""
        print(f"quadnav: error: {one_line(f'{err.strerror or err}{where}')}", file=sys.stderr)
        return 1


#: Characters str.splitlines() breaks at: an echoed key or value holding one would split the
#: error over lines.
_LINE_BREAKS = "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"


def one_line(message: object) -> str:
    """``message`` as one line: line breaks in echoed user text are shown escaped."""
    text = str(message)
    return "".join(repr(c)[1:-1] if c in _LINE_BREAKS else c for c in text)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
