"""The pieces of a self-contained HTML report: page, sections, tables, embedded figures.

A page loads plotly's JavaScript from one file written into the store beside the reports
(:func:`plotly_asset`), referenced by a relative path, so that it opens offline from the
store's folder and the library is stored once, not in every report.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence

import plotly
import plotly.graph_objects as go
from plotly.offline import get_plotlyjs

ASSETS = "_assets"
"""Store folder of the reports' shared files (no experiment id starts with ``_``)."""
FIGURE_CONFIG = {"displaylogo": False, "responsive": True}

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px;
       padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.8em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: right; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; }
tr.failed td { background: #fdecea; } .note { color: #555; font-size: 0.9em; }
ul.problems li { margin: 0.2em 0; }
"""


def plotly_asset() -> tuple[str, bytes]:
    """The store key and bytes of plotly's JavaScript (one file per plotly version)."""
    key = f"{ASSETS}/plotly-{plotly.__version__}.min.js"
    return key, get_plotlyjs().encode("utf-8")


def escape(text: object) -> str:
    return html.escape(str(text), quote=True)


def page(title: str, body: str, plotly_src: str) -> str:
    """A whole HTML document: ``body`` under ``title``, plotly loaded from ``plotly_src``."""
    return (
        "<!DOCTYPE html>\n<html lang='en'>\n<head>\n<meta charset='utf-8'>\n"
        f"<title>{escape(title)}</title>\n<style>{_STYLE}</style>\n"
        f"<script src='{escape(plotly_src)}'></script>\n</head>\n<body>\n"
        f"<h1>{escape(title)}</h1>\n{body}\n</body>\n</html>\n"
    )


def section(title: str, *parts: str, anchor: str = "") -> str:
    """An ``<h2>`` section of the given HTML parts (id ``section-<anchor>``)."""
    ident = f" id='section-{escape(anchor)}'" if anchor else ""
    return f"<section{ident}>\n<h2>{escape(title)}</h2>\n" + "\n".join(parts) + "\n</section>"


def paragraph(text: str, css: str = "") -> str:
    cls = f" class='{css}'" if css else ""
    return f"<p{cls}>{escape(text)}</p>"


def bullet_list(items: Sequence[str], css: str = "") -> str:
    cls = f" class='{css}'" if css else ""
    return f"<ul{cls}>" + "".join(f"<li>{escape(item)}</li>" for item in items) + "</ul>"


def table(
    headers: Sequence[str],
    rows: Sequence[Sequence[object]],
    *,
    table_id: str = "",
    text_columns: Sequence[int] = (),
    row_classes: Sequence[str] = (),
) -> str:
    """An HTML table; cells are escaped, except those given as :class:`Raw`."""
    ident = f" id='{escape(table_id)}'" if table_id else ""

    def cell(tag: str, index: int, value: object) -> str:
        cls = " class='text'" if index in text_columns else ""
        content = value.html if isinstance(value, Raw) else escape(value)
        return f"<{tag}{cls}>{content}</{tag}>"

    head = "".join(cell("th", i, h) for i, h in enumerate(headers))
    body = []
    for n, row in enumerate(rows):
        css = row_classes[n] if n < len(row_classes) and row_classes[n] else ""
        cls = f" class='{css}'" if css else ""
        body.append(f"<tr{cls}>" + "".join(cell("td", i, v) for i, v in enumerate(row)) + "</tr>")
    return f"<table{ident}><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


class Raw:
    """A table cell given as HTML (a link), not escaped."""

    def __init__(self, markup: str) -> None:
        self.html = markup


def link(href: str, text: str) -> Raw:
    return Raw(f"<a href='{escape(href)}'>{escape(text)}</a>")


def figure(fig: go.Figure, div_id: str) -> str:
    """A figure as a ``<div>`` and the script that draws it (plotly loaded by the page)."""
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id, config=FIGURE_CONFIG)


def number(value: float, digits: int = 4) -> str:
    """``value`` to ``digits`` significant digits, without an exponent between 1e-4 and
    1e9; empty when it is not finite."""
    if not math.isfinite(value):
        return ""
    if value == 0 or not 1e-4 <= abs(value) < 1e9:
        return f"{value:.{digits}g}"
    decimals = digits - 1 - math.floor(math.log10(abs(value)))
    return f"{round(value, decimals):.{max(decimals, 0)}f}"


def with_uncertainty(value: float, sigma: float) -> str:
    """``value ± sigma``, sigma to two significant digits and the value to the same decimal
    place; the value alone when sigma is not finite, empty when the value is not."""
    if not math.isfinite(value):
        return ""
    if not math.isfinite(sigma) or sigma <= 0:
        return number(value)
    decimals = 1 - math.floor(math.log10(sigma))
    if decimals > 9 or abs(value) >= 1e9:
        return f"{value:.3g} ± {sigma:.2g}"
    value, sigma = round(value, decimals), round(sigma, decimals)
    places = max(decimals, 0)
    return f"{value:.{places}f} ± {sigma:.{places}f}"
