"""Stacked panels on one time axis, built as plain Plotly dicts: what the flight review's
timeline (:mod:`quadnav.analysis.timeline`) and the replay's (:mod:`quadnav.playback.report`)
share.

Plotly's figure objects validate every property on every call: the flight review's timeline
(23 panels, about 60 traces and 70 shapes) spent 2 s of a cached ``quadnav run`` in
``make_subplots``, ``add_trace`` and ``update_*axes``. Here the traces, the axes, the titles,
the legends and the shapes are dicts, laid out as ``make_subplots(rows=n, cols=1,
shared_xaxes=True)`` lays them out (same axis names, domains and titles), and the figure is
made, and validated, once (:func:`figure_of`; the page writes the dicts as they are,
:func:`quadnav.analysis.webpage.figure_div`), with the subplot grid that
``fig.get_subplot(row, 1)`` reads.
"""

from __future__ import annotations

import math

import numpy as np

from .style import robust_limits

#: The time axes' hover line, down every panel.
SPIKES = {
    "showspikes": True,
    "spikemode": "across",
    "spikesnap": "cursor",
    "spikethickness": 1,
    "spikecolor": "#555",
    "spikedash": "dot",
}
#: The time panels' legend: beside a panel's top, entries of one group toggle together.
LEGEND = {
    "xanchor": "left",
    "yanchor": "top",
    "yref": "paper",
    "font": {"size": 10},
    "tracegroupgap": 0,
    "groupclick": "togglegroup",
}


def stride(n: int, max_points: int) -> int:
    """Step between drawn samples so that at most ``max_points`` of ``n`` are drawn."""
    return max(1, math.ceil((n - 1) / max_points))  # 12,001 samples of 120 s: every 3rd


def f32(a):
    """As float32 (half the page's size; 1e-7 relative is far below what is drawn); text
    (the event kinds) as it is."""
    a = np.asarray(a)
    return a if a.dtype.kind in "OUS" else a.astype(np.float32)


def rgba(hex_color: str, alpha: float) -> str:
    h = hex_color.lstrip("#")
    r, g, b = (int(h[i : i + 2], 16) for i in (0, 2, 4))
    return f"rgba({r},{g},{b},{alpha})"


def wrap_deg(a_rad: np.ndarray) -> np.ndarray:
    """Angles [rad] as degrees in [-180, 180), NaN at each wrap (no line across the panel)."""
    d = np.degrees(np.mod(np.asarray(a_rad, dtype=float) + math.pi, 2 * math.pi) - math.pi)
    jump = np.zeros(d.shape, dtype=bool)
    jump[1:] = np.abs(np.diff(d)) > 180.0
    return np.where(jump, np.nan, d)


def _tick_text(v: float) -> str:
    """A log axis's tick label written in full ("20", "0.05", "1,000"); beyond those,
    10 to the power."""
    n = round(math.log10(v))
    if math.isclose(v, 10.0**n) and not -2 <= n <= 3:
        return f"10<sup>{n}</sup>".replace("-", "\u2212")
    return f"{v:,.0f}" if v >= 1 else f"{v:.3g}"


def log_ticks(lo: float, hi: float, full_decades: float = 1.5) -> dict:
    """Tick properties of a log axis from ``lo`` to ``hi`` (both > 0): at 1, 2 and 5 of each
    decade when it spans at most ``full_decades``, else at the decades only; every label a
    whole number (Plotly's own labels after 10 read "2" and "5" for 20 and 50)."""
    a, b = math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1
    steps = (1, 2, 5) if math.log10(hi / lo) <= full_decades else (1,)
    # a decade beyond each end, so that a little zoom or pan still has ticks
    vals = [m * 10.0**n for n in range(a, b + 1) for m in steps]
    return {"tickmode": "array", "tickvals": vals, "ticktext": [_tick_text(v) for v in vals]}


def _name(kind: str, i: int) -> str:
    return f"{kind}{i if i > 1 else ''}"


class Panels:
    """Panels ``keys`` stacked on one time axis (a figure under construction, as dicts).

    ``heights`` are relative; a panel of height 1 is ``panel_px`` tall, two panels are
    ``gap_px`` apart and ``extra_px`` go to the margins. A key in ``secondary`` has a second
    y axis on the right. Traces go to a panel with :meth:`trace` (or a subclass's
    :meth:`line`), the values that set its y range in :attr:`values`; :meth:`spec` is
    the figure's dict.
    """

    def __init__(self, keys, titles, heights, panel_px, gap_px, extra_px, secondary=()):
        self.keys = tuple(keys)
        n = len(self.keys)
        self.height = int(panel_px * sum(heights) + gap_px * (n - 1) + extra_px)
        space = gap_px / self.height
        # As make_subplots computes them (the same sums: the same floats), bottom row first.
        hs = [(1.0 - space * (n - 1)) * (h / float(sum(heights))) for h in heights][::-1]
        x_end = 0.94 if secondary else 1.0  # make_subplots' room for a right axis title
        self.layout: dict = {"annotations": [], "shapes": []}
        self.data: list[dict] = []
        self.values: dict[str, list[np.ndarray]] = {k: [] for k in self.keys}
        self._refs: dict[tuple[str, bool], tuple[str, str]] = {}
        self._grid: list = []
        ny = 0
        for r, key in enumerate(self.keys):
            b = n - 1 - r
            y0 = sum(hs[:b]) + b * space
            y1 = min(1.0, y0 + hs[b])
            y0 = max(0.0, y0)
            x, ny = f"x{r + 1 if r else ''}", ny + 1
            y = f"y{ny if ny > 1 else ''}"
            self.layout[_name("xaxis", r + 1)] = {"anchor": y, "domain": [0.0, x_end]}
            self.layout[_name("yaxis", ny)] = {"anchor": x, "domain": [y0, y1]}
            self._refs[key, False] = (x, y)
            if key in secondary:
                ny += 1
                self._refs[key, True] = (x, f"y{ny}")
                self.layout[_name("yaxis", ny)] = {"anchor": x, "overlaying": y, "side": "right"}
            self._grid.append(
                [tuple(self._refs[k] for k in ((key, False), (key, True)) if k in self._refs)]
            )
            self.layout["annotations"].append(
                {
                    "font": {"size": 12},
                    "showarrow": False,
                    "text": titles[r],
                    "x": 0.0,
                    "xanchor": "left",
                    "xref": "paper",
                    "y": y1,
                    "yanchor": "bottom",
                    "yref": "paper",
                }
            )
        bottom = self._refs[self.keys[-1], False][0]
        for r in range(1, n):
            self.layout[_name("xaxis", r)]["matches"] = bottom

    # ------------------------------------------------------------------ axes and traces
    def row(self, key: str) -> int:
        return 1 + self.keys.index(key)

    def refs(self, key: str, secondary: bool = False) -> tuple[str, str]:
        """``("x3", "y4")``: the axes of panel ``key``."""
        return self._refs[key, secondary]

    def axis(self, ref: str) -> dict:
        """The layout dict of axis ``ref`` (``"x3"``, ``"y"``)."""
        return self.layout[ref[0] + "axis" + ref[1:]]

    def yaxis(self, key: str, secondary: bool = False) -> dict:
        return self.axis(self.refs(key, secondary)[1])

    def domain(self, key: str) -> list[float]:
        """``[bottom, top]`` of panel ``key`` in the figure's height (0 to 1)."""
        return self.yaxis(key)["domain"]

    def trace(self, key: str, props: dict, secondary: bool = False) -> dict:
        """A trace of ``props`` (a scatter unless they say) on panel ``key``."""
        x, y = self.refs(key, secondary)
        props = {"type": "scatter", **props, "xaxis": x, "yaxis": y}
        self.data.append(props)
        return props

    def line(self, key: str, x, y, name: str, keep: bool = True, **kw) -> None:
        """A line (or ``mode=...``) of ``y`` against ``x`` on panel ``key`` (``x=None``: the
        keywords say where, e.g. ``x0`` and ``dx``), in the legend of :meth:`legend_of`;
        ``keep``: its values count for the y range."""
        kw.setdefault("mode", "lines")
        kw.setdefault("legend", self.legend_of(key))
        secondary = kw.pop("secondary_y", False)
        xy = {"y": f32(y)} if x is None else {"x": f32(x), "y": f32(y)}
        self.trace(key, {**xy, "name": name, **kw}, secondary)
        if keep:
            self.values[key].append(np.asarray(y, dtype=float))

    def legend_of(self, key: str) -> str:
        """The legend of panel ``key``'s traces: each panel its own."""
        i = self.row(key)
        return "legend" if i == 1 else f"legend{i}"

    def band(self, key: str, x, lo, hi, name: str, fillcolor: str, group: str, **kw) -> None:
        """A filled band between ``lo`` and ``hi`` on panel ``key``, toggled with ``group``
        (one legend entry, on the upper edge, unless ``showlegend=False``); ``line``: the
        upper edge's (default: none); other keywords go to both edges."""
        edge = kw.pop("line", {"width": 0})
        shown = kw.pop("showlegend", True)
        common = {"keep": False, "hoverinfo": "skip", "legendgroup": group, **kw}
        self.line(key, x, lo, name, line={"width": 0}, showlegend=False, **common)
        self.line(
            key,
            x,
            hi,
            name,
            line=edge,
            fill="tonexty",
            fillcolor=fillcolor,
            showlegend=shown,
            **common,
        )

    def limits(self, key: str, log: bool = False, pct=(0.5, 99.5)):
        """:func:`quadnav.analysis.style.robust_limits` of panel ``key``'s kept values
        (``None`` for none)."""
        vals = [v.ravel() for v in self.values[key] if np.size(v)]
        return robust_limits(np.concatenate(vals), log=log, pct=pct) if vals else None

    # ------------------------------------------------------------------ shapes and legends
    def span(self, key: str, x0: float, x1: float, y0: float, y1: float, **kw) -> None:
        """A rectangle from time ``x0`` to ``x1`` [s] on panel ``key``, from ``y0`` to ``y1``
        of its height, under the data."""
        xref, yref = self.refs(key)
        self.layout["shapes"].append(
            dict(
                type="rect",
                x0=x0,
                x1=x1,
                y0=y0,
                y1=y1,
                xref=xref,
                yref=f"{yref} domain",
                line={"width": 0},
                layer="below",
                **kw,
            )
        )

    def is_empty(self, key: str) -> bool:
        """Whether no trace on panel ``key`` has a finite value (nothing drawn)."""
        refs = {self._refs[k] for k in ((key, False), (key, True)) if k in self._refs}
        for t in self.data:
            if (t["xaxis"], t["yaxis"]) in refs and np.size(t.get("y", ())):
                y = np.asarray(t["y"])
                if y.dtype.kind in "OUS" or np.isfinite(y).any():  # (text: event kinds)
                    return False
        return True

    def say_empty(self, key: str, why: str) -> None:
        """Write ``why`` across the empty panel ``key`` and leave its y axis without ticks (a
        log axis with no data has Plotly's default 1 to 10 with stray "2" and "5" labels)."""
        xref, yref = self.refs(key)
        ax = self.yaxis(key)
        for prop in ("tickvals", "ticktext", "tickmode", "dtick"):
            ax.pop(prop, None)
        ax.update(type="linear", range=[0, 1], showticklabels=False, showgrid=False)
        ax.update(zeroline=False)
        self.layout["annotations"].append(
            {
                "text": why,
                "showarrow": False,
                "x": 0.5,
                "y": 0.5,
                "xref": f"{xref} domain",
                "yref": f"{yref} domain",
                "font": {"size": 12, "color": "#444"},
                "bgcolor": "rgba(255,255,255,0.85)",
            }
        )

    def legend_beside(self, name: str, key: str, x: float, bgcolor: str) -> None:
        """Legend ``name`` at ``x`` (of the figure's width), beside the top of panel ``key``."""
        self.layout[name] = {"x": x, "y": self.domain(key)[1], "bgcolor": bgcolor, **LEGEND}

    def spec(self, x_range, x_title: str, margin: dict, title_yshift: int, notes=None, **x_axis):
        """The figure's dict (:func:`figure_of` makes it a Plotly figure): every time axis
        on ``x_range`` with the hover line (and ``x_axis``'s properties), ``x_title`` under
        the bottom one, the titles ``title_yshift`` px above their panels, each with its
        panel's ``notes`` (``{key: text}``) in brackets; ``hovermode="x unified"`` on
        ``plotly_white``."""
        for r in range(1, len(self.keys) + 1):
            ax = self.layout[_name("xaxis", r)]
            ax.update(showticklabels=True, range=list(x_range), **SPIKES, **x_axis)
        self.axis(self.refs(self.keys[-1])[0])["title"] = {"text": x_title}
        for key, a in zip(self.keys, self.layout["annotations"], strict=False):
            a["yshift"] = title_yshift
            if (notes or {}).get(key):
                a["text"] += f" ({notes[key]})"
        self.layout.update(
            height=self.height, template="plotly_white", hovermode="x unified", margin=margin
        )
        return {"data": self.data, "layout": self.layout, "grid": self._grid}


def figure_of(spec: dict):
    """The Plotly figure of a figure's dict (validated once); with the subplot grid of a
    :meth:`Panels.spec`, the one ``fig.get_subplot(row, 1)`` reads, as ``make_subplots``
    leaves it."""
    from .report import _plotly

    go, _ = _plotly()
    fig = {"data": spec["data"], "layout": spec["layout"]}
    if "grid" in spec:
        fig["_grid_ref"] = _grid_ref(spec["grid"])
    return go.Figure(fig)


def _grid_ref(rows):
    """The subplot grid of :meth:`Panels.spec`'s ``grid`` as ``make_subplots`` makes it."""
    from plotly._subplots import SubplotRef

    return [
        [
            tuple(
                SubplotRef("xy", (f"xaxis{x[1:]}", f"yaxis{y[1:]}"), {"xaxis": x, "yaxis": y})
                for x, y in cell
            )
            for cell in row
        ]
        for row in rows
    ]


def column_domains(widths, spacing: float) -> list[list[float]]:
    """``[x0, x1]`` of each column of relative ``widths``, ``spacing`` apart (of the figure's
    width), as ``make_subplots(column_widths=..., horizontal_spacing=...)`` puts them."""
    total = float(sum(widths))
    w = [(1.0 - spacing * (len(widths) - 1)) * (v / total) for v in widths]
    return [[sum(w[:c]) + c * spacing, sum(w[:c]) + c * spacing + w[c]] for c in range(len(w))]


def subplot_titles(titles, domains, y: float = 1.0, size: int = 16) -> list[dict]:
    """Annotations of column titles above ``domains`` (``[x0, x1]`` each), as
    ``make_subplots(subplot_titles=...)`` writes them."""
    return [
        {
            "font": {"size": size},
            "showarrow": False,
            "text": text,
            "x": (d[0] + d[1]) / 2,
            "xanchor": "center",
            "xref": "paper",
            "y": y,
            "yanchor": "bottom",
            "yref": "paper",
        }
        for text, d in zip(titles, domains, strict=True)
    ]
