"""The command line's side of the HTML flight review (:mod:`quadnav.analysis.report`).

Kept apart from :mod:`quadnav.cli.main` so that each command only calls one function here.
Without Plotly the commands still write everything else and say once, on stderr, how to get
the report.
"""

from __future__ import annotations

import sys
from pathlib import Path

MISSING = (
    "quadnav: warning: report.html skipped: Plotly is not installed (pip install 'quadnav[report]')"
)


def write_run_report(
    res, path: Path, title: str | None = None, plotly_dir: Path | None = None
) -> Path | None:
    """Write ``report.html`` of one run to ``path``, with the folder's one ``plotly.min.js``
    in ``plotly_dir`` (default: beside it); None (and a one-line note) without Plotly."""
    from ..analysis.report import ReportUnavailable, write_report

    try:
        return write_report(res, path, title, plotly_dir=plotly_dir)
    except ReportUnavailable:
        print(MISSING, file=sys.stderr)
        return None


def write_reproduce_index(
    out: Path, experiments: dict[str, str], figures: list[str]
) -> Path | None:
    """``index.html`` in ``out`` linking each experiment's ``NAME/report.html`` (``experiments``
    maps the folder name to a one-line description) and showing ``figures`` (PNG names)."""
    import html

    from ..analysis.report import report_available, write_index

    if not report_available():
        return None
    entries = [
        (name, f"{name}/report.html", f"- {desc}")
        for name, desc in experiments.items()
        if (out / name / "report.html").exists()
    ]
    figs = "".join(
        f"<h2>{html.escape(f)}</h2><img src='{html.escape(f)}' style='max-width:100%'>"
        for f in figures
    )
    return write_index(entries, out / "index.html", "quadnav: the paper's experiments", figs)


def keep_trace(traces: list | None):
    """An ``on_run`` callback for :func:`quadnav.analysis.compare.compare` that appends each
    run's :class:`~quadnav.analysis.compare_report.RunTrace` to ``traces`` (None: no callback,
    also without Plotly)."""
    from ..analysis.report import report_available

    if traces is None or not report_available():
        return None
    from ..analysis.compare_report import RunTrace

    return lambda strategy, seed, res: traces.append(RunTrace.of(strategy, seed, res))


def write_compare_report(name: str, traces, rows, columns, path: Path) -> Path | None:
    """Write ``compare.html``; None with ``traces`` None (``--no-report``) or without Plotly."""
    from ..analysis.report import report_available

    if traces is None:
        return None
    if not report_available():
        print(MISSING.replace("report.html", "compare.html"), file=sys.stderr)
        return None
    from ..analysis.compare_report import write_compare_html

    return write_compare_html(name, traces, rows, columns, path)
