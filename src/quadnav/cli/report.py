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
    res,
    path: Path,
    title: str | None = None,
    plotly_dir: Path | None = None,
    index_href: str | None = None,
) -> Path | None:
    """Write ``report.html`` of one run to ``path``, with the folder's one ``plotly.min.js``
    in ``plotly_dir`` (default: beside it) and, with ``index_href``, a link back to the
    index; None (and a one-line note) without Plotly."""
    from ..analysis.report import ReportUnavailable, write_report

    try:
        return write_report(res, path, title, plotly_dir=plotly_dir, index_href=index_href)
    except ReportUnavailable:
        print(MISSING, file=sys.stderr)
        return None


#: The files ``quadnav reproduce`` writes at the top of its folder for a reader, in the order
#: its ``index.html`` lists them, with what each holds. Any other file it finds there (but the
#: page itself, the plotly.js the reports load and hidden files) is listed after them.
READER_FILES = {
    "summary.json": "every experiment's metrics (JSON)",
    "fig7.png": "Fig. 7: GPS mode throughout",
    "fig8.png": "Fig. 8: 5 s GPS denial, no fallback",
    "fig9.png": "Fig. 9: multimode, accelerometer mode during the denial",
    "fig10.png": "Fig. 10: 30 s in accelerometer mode, with and without the UKF",
    "fig9-formulations.png": "Fig. 9's accelerometer mode: the shipped formulation and the "
    "paper's literal one",
    "table2.md": "Table 2 measured, with each method's claims judged (Markdown)",
    "table2.json": "Table 2 measured: every cell and claim (JSON)",
    "table2.png": "Table 2 measured (figure)",
}
#: Files of an experiment's folder the index links beside its report, in this order.
EXPERIMENT_FILES = ("metrics.json", "scenario.toml", "timeseries.parquet", "timeseries.csv")


def _links(out: Path, names) -> str:
    """``<a>`` to each of ``names`` (paths relative to ``out``) that exists, comma-separated."""
    import html

    return ", ".join(
        f"<a href='{html.escape(n)}'>{html.escape(n.rsplit('/', 1)[-1])}</a>"
        for n in names
        if (out / n).is_file()
    )


def write_reproduce_index(
    out: Path, experiments: dict[str, str], figures: list[str]
) -> Path | None:
    """``index.html`` in ``out`` linking each experiment's ``NAME/report.html`` (``experiments``
    maps the folder name to a one-line description) and the other files of its folder, then
    every file written at the top of ``out`` that a reader opens (:data:`READER_FILES`: the
    summary, the figures, Table 2; only those there), then showing ``figures`` (PNG names)."""
    import html

    from ..analysis.report import report_available, write_index
    from ..analysis.webpage import PLOTLY_JS

    if not report_available():
        return None
    entries = [
        (name, f"{name}/report.html", f"- {desc}")
        for name, desc in experiments.items()
        if (out / name / "report.html").exists()
    ]
    data = "".join(
        f"<li>{html.escape(name)}/: {links}</li>"
        for name in experiments
        if (links := _links(out, [f"{name}/{f}" for f in EXPERIMENT_FILES]))
    )
    skip = {"index.html", PLOTLY_JS, *READER_FILES}
    others = sorted(
        p.name for p in out.iterdir() if p.is_file() and p.name not in skip and p.name[0] != "."
    )
    files = "".join(
        f"<li><a href='{html.escape(n)}'>{html.escape(n)}</a>"
        + (f" - {html.escape(READER_FILES[n])}" if n in READER_FILES else "")
        + "</li>"
        for n in [*READER_FILES, *others]
        if (out / n).is_file()
    )
    figs = "".join(
        f"<h2>{html.escape(f)}</h2><img src='{html.escape(f)}' style='max-width:100%'>"
        for f in figures
        if (out / f).is_file()
    )
    extra = (
        (f"<h2>Files</h2><ul>{files}</ul>" if files else "")
        + (f"<h2>Each experiment's data</h2><ul>{data}</ul>" if data else "")
        + figs
    )
    return write_index(entries, out / "index.html", "quadnav: the paper's experiments", extra)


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
