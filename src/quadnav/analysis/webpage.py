"""The shell every quadnav HTML page shares, and the one copy of plotly.js beside the pages.

Every writer of a Plotly page (the flight review, ``compare.html``, the replay review, the
campaign page) goes through :func:`write_page`: the style sheet, the JavaScript error trap
(errors and ``console.error`` shown in a red ``#qn-errors`` banner, which the browser tests
read) and, for a page with figures, a ``<script src>`` to :data:`PLOTLY_JS`, written once into
the page's folder (or a folder above it, for ``quadnav reproduce``'s pages in sub-folders)
instead of inlined in every page. The reference is relative, so the pages open offline from
disk, with nothing fetched, wherever their folder is moved. ``quadnav reproduce`` wrote six
7 MB pages with 4.7 MB of plotly.js in each; now one copy serves them all.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

#: File name of the shared plotly.js beside the pages.
PLOTLY_JS = "plotly.min.js"

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:1.2em auto;
  max-width:1500px;padding:0 1em;color:#222}
h1{font-size:1.5em;margin-bottom:.2em}
h2{font-size:1.15em;border-bottom:1px solid #ddd;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em}
td,th{border:1px solid #ddd;padding:2px 8px;text-align:left}
th{background:#f4f4f4} .meta{color:#555}
pre{background:#f7f7f7;padding:.8em;overflow:auto;max-height:30em;font-size:.8em}
#qn-errors{display:none;background:#fdd;border:1px solid #d62728;padding:.5em;margin:.5em 0}
details summary{cursor:pointer;font-weight:600}
"""

_ERROR_TRAP = """<script>
window.qnErrors=[];
function qnShow(m){window.qnErrors.push(m);var d=document.getElementById('qn-errors');
if(d){d.style.display='block';d.textContent+='JavaScript error: '+m+'\\n';}}
window.addEventListener('error',function(e){qnShow(e.message||String(e));});
window.addEventListener('unhandledrejection',function(e){qnShow(String(e.reason));});
(function(){var ce=console.error;console.error=function(){
qnShow(Array.prototype.join.call(arguments,' '));return ce.apply(console,arguments);};})();
</script>"""


def page(title: str, body: str, head: str = "") -> str:
    """A whole HTML document around ``body``: the style sheet, the JavaScript error trap, then
    ``head`` (e.g. a ``<script src>``)."""
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style>{_ERROR_TRAP}{head}</head>"
        f"<body><div id='qn-errors'></div>{body}</body></html>\n"
    )


def plotly_js_text() -> str:
    """The minified plotly.js of the installed Plotly (about 4.7 MB)."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def write_plotly_js(folder: str | Path) -> Path:
    """``folder/plotly.min.js``, written unless the same text is there already (so a folder of
    pages holds one copy however many pages are written into it)."""
    path = Path(folder) / PLOTLY_JS
    text = plotly_js_text()
    if path.is_file() and path.stat().st_size == len(text.encode("utf-8")):
        if path.read_text(encoding="utf-8") == text:
            return path
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def figure_div(fig, div_id: str, config: dict | None = None) -> str:
    """``fig`` as a ``<div>`` and its script, without plotly.js (the page references it).
    ``fig`` is a Plotly figure or a figure's dict (``{"data": [...], "layout": {...}}``,
    :func:`plotly_json`), written without making it a figure."""
    import plotly.io as pio

    config = {"displaylogo": False, "responsive": True, **(config or {})}
    validate = True
    if isinstance(fig, dict):
        try:
            fig, validate = plotly_json(fig), False
        except ImportError:  # Plotly's private helpers moved: the validated way, slower
            import plotly.graph_objects as go

            fig = go.Figure(fig)
    return pio.to_html(
        fig, full_html=False, include_plotlyjs=False, div_id=div_id, config=config,
        validate=validate,
    )  # fmt: skip


#: Keys whose arrays Plotly writes as they are (as its own ``to_json`` does).
_UNTYPED = frozenset(("geojson", "layer", "layers", "range"))


def plotly_json(spec: dict) -> dict:
    """The figure dict ``spec`` as ``go.Figure(spec).to_plotly_json()`` gives it (the tests
    compare the two), without making the figure: Plotly's figure objects validate every
    property, 0.2-0.4 s a figure of the flight review and as much again to load their classes
    the first time. Arrays become typed arrays (base64, as Plotly writes them), a template
    named in ``layout.template`` (by default Plotly's default) the template itself. ``spec``
    is not changed."""
    from _plotly_utils.utils import is_homogeneous_array, to_typed_array_spec

    def typed(obj, key=None):
        if isinstance(obj, dict):
            return {k: typed(v, k) for k, v in obj.items() if v is not None}
        if isinstance(obj, (list, tuple)):
            return [typed(v) for v in obj]
        if key not in _UNTYPED and is_homogeneous_array(obj):
            return to_typed_array_spec(obj)
        return obj

    out = {"data": typed(spec.get("data", [])), "layout": typed(spec.get("layout", {}))}
    template = out["layout"].get("template")
    if not isinstance(template, dict):
        out["layout"]["template"] = _template(template)
    return out


def _template(name: str | None) -> dict:
    """Plotly's template ``name`` (None: its default) as a dict, read from Plotly's own file
    of it (what ``plotly.io.templates[name]`` is built from: the same dict)."""
    import json
    import pkgutil

    import plotly.io as pio

    name = name or pio.templates.default
    try:
        data = pkgutil.get_data("plotly", f"package_data/templates/{name}.json")
    except (OSError, TypeError):
        data = None
    if data is None:  # a template of the user's own (or a combination "a+b")
        return pio.templates[name].to_plotly_json()
    return json.loads(data)


def plotly_head(path: str | Path | None = None, plotly_dir: str | Path | None = None) -> str:
    """What a page's ``<head>`` needs to load plotly.js: with ``path`` (where the page will
    be), a relative ``<script src>`` to :data:`PLOTLY_JS`, written into ``plotly_dir``
    (default: the page's folder; it must be that folder or one above it); without, plotly.js
    inlined (a page that has to stand alone)."""
    if path is None:
        return f"<script>{plotly_js_text()}</script>"
    path = Path(path)
    folder = Path(plotly_dir) if plotly_dir is not None else path.parent
    js = write_plotly_js(folder)
    rel = Path(os.path.relpath(js.resolve(), path.parent.resolve())).as_posix()
    if not all(part == ".." for part in rel.split("/")[:-1]):
        raise ValueError(f"plotly_dir {folder} is not the folder of {path} or one above it")
    return f"<script src='{html.escape(rel)}' charset='utf-8'></script>"


def write_page(
    path: str | Path,
    title: str,
    body: str,
    plotly: bool = True,
    plotly_dir: str | Path | None = None,
) -> Path:
    """Write the page ``body`` to ``path``; with ``plotly``, loading the shared plotly.js
    (:func:`plotly_head`, ``plotly_dir`` as there)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = plotly_head(path, plotly_dir) if plotly else ""
    path.write_text(page(title, body, head), encoding="utf-8")
    return path
