"""``quadnav campaign FILE --out DIR`` and ``quadnav campaign-report DIR``.

:func:`register` adds both to :data:`quadnav.cli.EXTRA_COMMANDS`. Heavy imports (Dask, pyarrow,
matplotlib) happen only when a campaign command runs.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Callable

__all__ = ["register"]


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return value


def configure_campaign(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Run a Monte Carlo campaign -- a grid of scenario fields times seeds -- on a local "
        "Dask cluster or an existing scheduler, writing one Parquet row per run into --out as "
        "it goes; the same command resumes an interrupted campaign. 'quadnav campaigns' lists "
        "the shipped ones; see docs/campaigns.md."
    )
    p.add_argument("file", help="campaign .toml file (or a shipped campaign's name)")
    p.add_argument("-o", "--out", required=True, help="output folder (an existing one is resumed)")
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="local worker processes (default: cores)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help="address of a running Dask scheduler, tls://host:port (or plain tcp://host:port)",
    )
    tls = p.add_argument_group(
        "TLS, with --scheduler tls:// (default: Dask's distributed.comm.tls.* settings)"
    )
    tls.add_argument(
        "--tls-ca-file",
        metavar="CA",
        default=None,
        help="PEM file of the CA that signed the scheduler's certificate",
    )
    tls.add_argument(
        "--tls-cert",
        metavar="CERT",
        default=None,
        help="this client's PEM certificate, signed by a CA the scheduler trusts",
    )
    tls.add_argument(
        "--tls-key",
        metavar="KEY",
        default=None,
        help="unencrypted PEM private key of --tls-cert (default: in the --tls-cert file)",
    )
    p.add_argument(
        "--batch-size", type=_positive_int, default=None, help="runs per task (default: automatic)"
    )
    p.add_argument("--dry-run", action="store_true", help="validate and show the plan, run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bar and nothing on standard output"
    )


def cmd_campaign(args: argparse.Namespace) -> int:
    from ..campaigns.spec import load_campaign
    from .output import check_out_path

    campaign = load_campaign(args.file)
    if not args.dry_run:
        # the path checks of every command; the folder itself is resumed in place
        check_out_path(args.out)
    security = _security(args)
    plan = (
        f"{campaign.name}: {campaign.n_points} grid points x {campaign.seeds_per_point} seeds "
        f"= {campaign.n_runs} runs"
    )
    if args.dry_run:
        print(plan)
        for point in campaign.points:
            print(f"  point {point.index}: {point.describe()}")
        return 0
    from ..campaigns.engine import CampaignRunError, run_campaign
    from ..interrupts import watch_interrupts
    from .interrupt import interrupt_message, say_interrupted

    # Dask reports a closing cluster at WARNING level; a user needs only errors, and after a
    # Ctrl-C none (the cluster's closing connections report errors while it ends).
    logging.getLogger("distributed").setLevel(logging.ERROR)
    message = (
        f"quadnav: interrupted; finished batches are kept in {args.out}: the same command resumes"
    )
    with interrupt_message(message), _no_abandoned_gathers():
        try:
            with watch_interrupts(on_interrupt=_silence_dask):
                run = run_campaign(
                    campaign,
                    args.out,
                    workers=args.workers,
                    scheduler=args.scheduler,
                    batch_size=args.batch_size,
                    progress=not args.no_progress,
                    security=security,
                )
        except CampaignRunError as err:
            from .main import one_line

            print(f"quadnav: error: campaign failed: {one_line(err)}", file=sys.stderr)
            print(
                "quadnav: finished batches are kept; run the command again to resume",
                file=sys.stderr,
            )
            return 1
        except KeyboardInterrupt:
            say_interrupted()
            return 130
    print(run.summary())
    return 0


class _AbandonedGather(logging.Filter):
    """Drops asyncio's "Task exception was never retrieved" for Dask's ``AllExit``: the client
    raises it inside a gather's wait to end it, and a Ctrl-C that abandons the gather leaves it
    unread, reported with a traceback as the process ends (before :func:`_silence_dask` can
    run, sometimes: the report races the watcher thread)."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        kind = type(exc)
        return not (kind.__name__ == "AllExit" and kind.__module__.startswith("distributed"))


@contextlib.contextmanager
def _no_abandoned_gathers():
    """:class:`_AbandonedGather` on asyncio's log while the block runs and, after a Ctrl-C,
    until the process ends (the abandoned gathers are reported as their last references go)."""
    from ..interrupts import ends_at_once

    log = logging.getLogger("asyncio")
    quiet = _AbandonedGather()
    log.addFilter(quiet)
    yield
    if not ends_at_once():
        log.removeFilter(quiet)


def _silence_dask() -> None:
    """Called the moment Ctrl-C arrives: no more of Dask's log lines on the user's screen (nor
    asyncio's, which reports the client's cancelled waits as never retrieved)."""
    for name in ("distributed", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def _security(args: argparse.Namespace):
    """The TLS settings of the --tls-* flags, checked (None without them)."""
    files = (args.tls_ca_file, args.tls_cert, args.tls_key)
    if all(f is None for f in files):
        return None
    from ..campaigns.spec import CampaignError

    if not (args.scheduler or "").startswith("tls://"):
        raise CampaignError(
            "--tls-ca-file/--tls-cert/--tls-key",
            "only with --scheduler tls://host:port (the local cluster listens on 127.0.0.1 only)",
        )
    from ..campaigns.engine import tls_security

    return tls_security(*files)


def configure_report(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Summarise a campaign folder (finished or not): percentile tables (summary.csv, "
        "summary.md), figures and an interactive report.html, written into --out."
    )
    p.add_argument("dir", help="campaign output folder")
    p.add_argument(
        "-o", "--out", default=None, help="where to write the report (default: DIR/report)"
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing report folder even if quadnav did not write it",
    )
    p.add_argument(
        "--threshold",
        type=_positive_float,
        default=5.0,
        help="escape threshold [m], one the campaign recorded (default: 5)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the .png figures")
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument("-q", "--quiet", action="store_true", help="nothing on standard output")


def cmd_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..campaigns.report import load_results, write_report
    from .output import OutputFolder

    res = load_results(args.dir)  # refuse a folder that is not a campaign before writing
    res.escape_column(args.threshold)
    dest = args.out if args.out is not None else str(Path(args.dir) / "report")
    with OutputFolder(dest, "campaign-report", force=args.force) as tmp:
        paths = write_report(
            args.dir,
            tmp,
            threshold_m=args.threshold,
            results=res,
            plots=not args.no_plots,
            page=not args.no_report,
        )
    print("wrote " + ", ".join(str(Path(dest) / p.name) for p in paths))
    return 0


def register(commands: dict[str, tuple[str, Callable, Callable]]) -> None:
    """Add ``campaign`` and ``campaign-report`` to a ``quadnav.cli.EXTRA_COMMANDS`` mapping."""
    commands["campaign"] = (
        "run a Monte Carlo campaign (grid x seeds) on Dask; resumes an existing --out",
        configure_campaign,
        cmd_campaign,
    )
    commands["campaign-report"] = (
        "percentile tables and figures of a campaign folder",
        configure_report,
        cmd_report,
    )
