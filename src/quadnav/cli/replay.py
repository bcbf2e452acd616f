"""``quadnav replay LOG -o DIR``: a real flight log through quadnav's estimators, open loop.

:func:`register` adds the command to :data:`quadnav.cli.main.EXTRA_COMMANDS`. The log is read
and every option checked before the output folder is touched (one line, exit 2, nothing
written); the folder is staged and put in place whole on success, as every command does.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

from .options import add_out, add_output_flags, show_progress
from .output import OutputFolder

STRATEGIES = ("fused-ekf", "fused-ukf", "paper-switching")
LOG_FORMATS = ("ardupilot", "ulog", "csv", "ansfl")


def _window(text: str) -> tuple[float, float]:
    """``START:DURATION`` [s] of a denial."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        start, dur = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be START:DURATION in seconds on the log's clock, e.g. 120:20, got {text!r}"
        ) from None
    if not (math.isfinite(start) and math.isfinite(dur)) or start < 0 or dur <= 0:
        raise argparse.ArgumentTypeError(
            f"needs START >= 0 and DURATION > 0 (finite), got {text!r}"
        )
    return start, dur


def _lengths(text: str) -> tuple[float, ...]:
    """Comma-separated cut lengths [s] of ``--deny-sweep``."""
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be cut lengths in seconds separated by commas, e.g. 5,10,20,30, got {text!r}"
        ) from None
    if not vals or any(not math.isfinite(v) or v <= 0 or v > 3600 for v in vals):
        raise argparse.ArgumentTypeError(
            f"each length must be a number in (0, 3600] s, got {text!r}"
        )
    return tuple(sorted(set(vals)))


def _range(text: str) -> tuple[float, float]:
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be FIRST:LAST start times in seconds, e.g. 80:200, got {text!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or not 0 <= lo < hi:
        raise argparse.ArgumentTypeError(f"needs 0 <= FIRST < LAST, got {text!r}")
    return lo, hi


def _strategy_list(text: str) -> list[str]:
    """One ``--strategy`` word: a built-in's or a registered estimator's name
    (``QUADNAV_PLUGINS``), or several separated by commas."""
    from ..navigation.registry import estimator_names
    from ..validation import ScenarioError

    names = [s for s in text.split(",") if s]
    try:
        known = estimator_names()
    except ScenarioError as err:  # a plug-in that does not load
        raise argparse.ArgumentTypeError(str(err)) from None
    for s in names:
        if s not in known:
            raise argparse.ArgumentTypeError(
                f"unknown strategy {s!r}; choose from {', '.join(known)}"
            )
    return names


def _three_sigma(sigma) -> str:
    """``3-sigma X m``, or what an estimator that claims no covariance gets."""
    if sigma is None or not math.isfinite(sigma):
        return "no covariance claimed"
    return f"3-sigma {3 * sigma:.1f} m"


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be an integer from 2 to 1000, got {text!r}"
        ) from None
    if not 2 <= v <= 1000:
        raise argparse.ArgumentTypeError(f"must be an integer from 2 to 1000, got {text!r}")
    return v


def _sweep_options(p: argparse.ArgumentParser) -> None:
    """``--deny-sweep``, ``--sweep-starts``, ``--sweep-window``."""
    p.add_argument(
        "--deny-sweep",
        type=_lengths,
        default=None,
        metavar="L1,L2,...",
        help="drift curve: cut GNSS for each length at many start times",
    )
    p.add_argument(
        "--sweep-starts",
        type=_count,
        default=25,
        metavar="N",
        help="start times per length of --deny-sweep (default 25)",
    )
    p.add_argument(
        "--sweep-window",
        type=_range,
        default=None,
        metavar="FIRST:LAST",
        help="first and last start time of the sweep [s] (default: from 30 s after "
        "the replay's start to the last fix minus the longest cut)",
    )


def configure(p: argparse.ArgumentParser) -> None:
    """The options of ``quadnav replay``."""
    p.description = (
        "Replay a real flight log through quadnav's estimators, open loop: the logged IMU "
        "drives each filter, the logged GNSS corrects it except inside the --deny windows, "
        "and the real fixes (or the dataset's reference track) measure its error. Writes "
        "metrics.json, the time series, figures and report.html into --out. Reads ArduPilot "
        "DataFlash .bin, PX4 ULog .ulg and CSV datasets (docs/real-flights.md); needs "
        "quadnav[logs]."
    )
    p.add_argument("log", help="the flight log (.bin, .ulg, or a dataset's IMU .csv)")
    add_out(p, "output folder")
    p.add_argument(
        "--truth",
        metavar="TRACK",
        default=None,
        help="a separate reference-track file (e.g. an RTK ground truth CSV)",
    )
    p.add_argument(
        "--format",
        choices=LOG_FORMATS,
        default=None,
        help="the log's format (default: detected from its content)",
    )
    p.add_argument(
        "--column-map",
        metavar="MAP.toml",
        default=None,
        help="column map of a CSV dataset (docs/real-flights.md)",
    )
    p.add_argument(
        "--strategy",
        type=_strategy_list,
        action="append",
        default=None,
        metavar="STRATEGY",
        help=f"any of {', '.join(STRATEGIES)} or a registered estimator (QUADNAV_PLUGINS, "
        "docs/extending.md); repeatable or comma-separated (default: fused-ekf)",
    )
    p.add_argument(
        "--deny",
        type=_window,
        action="append",
        default=[],
        metavar="START:DURATION",
        help="cut GNSS from the filters for DURATION seconds from START on the log's "
        "clock (repeatable, disjoint)",
    )
    _sweep_options(p)
    p.add_argument(
        "--imu-noise",
        default="log",
        metavar="SOURCE",
        help="'log' (from the log: rest segment and flight; the default) or an IMU "
        "preset (icm42688p, mpu6000, adis16495: its datasheet)",
    )
    p.add_argument(
        "--imu-fallback",
        default="mpu6000",
        metavar="PRESET",
        help="the preset whose figures --imu-noise log falls back to where the log cannot tell "
        "(no still segment): icm42688p, mpu6000 (default), adis16495",
    )
    p.add_argument(
        "--gnss-noise",
        choices=("reported", "dop"),
        default="reported",
        help="fix covariance from the receiver's reported accuracy (default; DOP "
        "where none is logged) or from DOP x UERE",
    )
    p.add_argument(
        "--start",
        type=float,
        default=None,
        metavar="S",
        help="start of the replay [s on the log's clock] (default: the first 3D fix)",
    )
    p.add_argument(
        "--end",
        type=float,
        default=None,
        metavar="S",
        help="end of the replay [s] (default: the log's end; a log that ends in an "
        "impact is better replayed to just before it)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="filter rate (default: the IMU's, at most 100 Hz)",
    )
    p.add_argument(
        "--timeseries",
        choices=("parquet", "csv", "none"),
        default="parquet",
        help="time series format (default parquet)",
    )
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    add_output_flags(p, "the figures", "the progress lines")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --out folder even if quadnav did not write it",
    )


def cmd_replay(args: argparse.Namespace) -> int:
    from ..logs import check_log, read_log
    from ..playback.result import replay

    strategies = [s for group in (args.strategy or [["fused-ekf"]]) for s in group]
    out = OutputFolder(args.out, "replay", force=args.force)
    out.check()  # a bad --out is refused before the log is read
    progress = show_progress(args)
    # a missing, empty or foreign file is its one error line alone, not after "reading"
    check_log(args.log, truth=args.truth, format=args.format, column_map=args.column_map)
    if progress:
        print(f"reading {args.log} ...", file=sys.stderr, flush=True)
    log = read_log(args.log, truth=args.truth, format=args.format, column_map=args.column_map)
    opts = {
        "imu_noise": args.imu_noise,
        "imu_fallback": args.imu_fallback,
        "start_s": args.start,
        "end_s": args.end,
    }
    if args.rate is not None:
        opts["rate_hz"] = args.rate
    from ..playback.inputs import GnssNoise

    opts["gnss"] = GnssNoise(source=args.gnss_noise)
    if progress:
        print(
            f"replaying {', '.join(strategies)} (the first run compiles the filters) ...",
            file=sys.stderr,
            flush=True,
        )
    res = replay(
        log,
        tuple(dict.fromkeys(strategies)),
        deny=args.deny,
        sweep=args.deny_sweep,
        sweep_starts=args.sweep_starts,
        sweep_window=args.sweep_window,
        **opts,
    )
    with out as tmp:
        paths = res.save(
            tmp, plots=not args.no_plots, report=not args.no_report, timeseries=args.timeseries
        )
    print_summary(res)
    print("wrote " + ", ".join(str(Path(args.out) / p.name) for p in paths))
    return 0


def print_summary(res) -> None:
    """A few lines: the log, where the noise came from, each strategy's drift and NIS."""
    m = res.metrics()
    lg, rp = m["log"], m["replay"]
    print(
        f"{lg['path']}: {lg['format']}, {lg['duration_s']:.0f} s, IMU "
        f"{lg['imu'][0]['rate_hz']:.0f} Hz; replayed {rp['start_s']:.1f}-{rp['end_s']:.1f} s "
        f"at {rp['rate_hz']:.0f} Hz against {rp['reference']}"
    )
    if rp["gnss_synthetic"]:
        s = rp["synthetic_fixes"]
        print(
            f"  no receiver in the log: fixes drawn from the reference at {s['rate_hz']:g} Hz, "
            f"sigma {s['std_h_m']:g} m horizontal, {s['std_v_m']:g} m vertical"
        )
    for topic, what in rp.get("simulated_sensors", {}).items():
        print(f"  note: quadnav wrote this log; its {topic} is the {what}")
    noise = m["imu_noise"]
    print(
        "  IMU noise: accel {:.3g} m/s^2/rtHz ({}), gyro {:.3g} rad/s/rtHz ({}); GNSS "
        "covariance: {}".format(
            noise["accel_noise_density"]["value"],
            noise["accel_noise_density"]["source"],
            noise["gyro_noise_density"]["value"],
            noise["gyro_noise_density"]["source"],
            rp["gnss_noise"],
        )
    )
    print(_events_line(m["events"]))
    for strat, sm in m["strategies"].items():
        nis = sm["gnss_nis"]
        parts = [
            f"{d['duration_s']:g} s from {d['start_s']:g}: {d['horizontal_error_m']:.1f} m "
            f"horizontal ({_three_sigma(d['sigma_h_m'])})"
            for d in sm["denials"]
        ]
        if nis.get("fixes"):
            parts.append(
                f"GNSS NIS/dof {nis['mean_nis_per_dof']:.2f} over {nis['fixes']} fixes, "
                f"{100 * nis['inside_95_band']:.0f} % inside the 95 % band"
            )
        if not parts:
            # The paper's switching fuses no GNSS covariance; an estimator on the estimators'
            # interface fuses its own way and hands the loop no NIS.
            why = "it fuses no covariance" if strat == "paper-switching" else "it reports none"
            parts = [f"no denial, no NIS ({why})"]
        line = f"  {strat}: " + "; ".join(parts)
        print(line)
    if "sweep" in m:
        sw = m["sweep"]
        print(
            f"  sweep: {len(sw['starts_s'])} starts x {len(sw['lengths_s'])} lengths, "
            f"{sw['runs_per_s']:.0f} cuts/s"
        )
        for strat, by in sw["summary"].items():
            print(
                f"    {strat}: "
                + ", ".join(
                    f"{L} s median {v['horizontal_median_m']:.1f} m "
                    f"p90 {v['horizontal_p90_m']:.1f} m"
                    for L, v in by.items()
                )
            )


def _events_line(ev: dict) -> str:
    """``  events: ...``: the log's gaps and each fused filter's trouble, counted."""
    kinds: dict[str, list] = {}
    for e in ev["log"]:
        kinds.setdefault(e["kind"], []).append(e)
    parts = []
    for kind, label in (("imu_gap", "IMU gap"), ("gnss_gap", "GNSS gap")):
        got = kinds.get(kind, [])
        if got:
            where = ", ".join(f"{e['value']:.1f} s at {e['time_s']:.1f} s" for e in got[:3])
            more = f" and {len(got) - 3} more" if len(got) > 3 else ""
            parts.append(f"{len(got)} {label}{'s' if len(got) > 1 else ''} ({where}{more})")
    from ..playback.events import _FIX_BITS

    for strat, se in ev["strategies"].items():
        bad = {k: v for k, v in se["counts"].items() if v and k != "mode_switch"}
        if bad:
            # the counts are of filter periods (of fixes for a fix's bits), not of events:
            # "position_invalid 761" read as 761 events where there was one 15 s spell
            parts.append(
                f"{strat}: "
                + ", ".join(
                    f"{k} in {v} {'fixes' if k in _FIX_BITS else 'filter periods'}"
                    for k, v in bad.items()
                )
            )
    return "  events: " + ("; ".join(parts) if parts else "none (no gaps, no filter trouble)")


def register(commands: dict[str, tuple[str, Callable, Callable]]) -> None:
    """Add ``replay`` to a ``quadnav.cli.main.EXTRA_COMMANDS`` mapping."""
    commands["replay"] = (
        "replay a real flight log (ArduPilot, PX4, CSV dataset) through the estimators",
        configure,
        cmd_replay,
    )
