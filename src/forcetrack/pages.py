"""Self-contained HTML pages with interactive plotly figures: the skeleton every page of forcetrack
shares (``forcetrack report``, and the pages ``forcetrack bench`` and ``forcetrack reproduce`` write
next to their Markdown).

A :class:`Page` is a title, then blocks in order: headings, paragraphs, notes, tables, preformatted
text, Markdown (the subset the generated reports use: :func:`markdown_html`) and plotly figures.
:meth:`Page.write` writes one HTML file: the CSS and plotly.js (``plotly.offline.get_plotlyjs()``,
what ``include_plotlyjs=True`` inlines) in its head, once, and each figure as a ``<div>`` with the
id it was given and the script that draws it, so the page opens with no network.

Long time series are drawn decimated (:func:`envelope`): each bucket of consecutive samples by its
smallest and largest value, at their own times, so the peaks on the plot are the data's; the arrays
go to the page as float32 (plotly's base64 typed arrays, 4 bytes a value).
"""

from __future__ import annotations

import html
import math
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .errors import ForcetrackError

__all__ = ["Page", "envelope", "markdown_html", "html_path", "layout", "CSS", "COLORS"]

#: The page's style: readable text width, compact tables, figures full width.
CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0 auto;
       max-width: 1200px; padding: 1em 2em 4em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { margin-top: 1.8em; border-bottom: 1px solid #ddd; }
h3 { margin-top: 1.4em; } .subtitle { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.55em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; } tr:nth-child(even) td { background: #fafafa; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.wide { overflow-x: auto; }
code, pre { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, monospace; font-size: 0.88em; }
code { background: #f4f4f4; padding: 0 0.2em; border-radius: 3px; }
pre { background: #f7f7f7; border: 1px solid #e2e2e2; padding: 0.7em 1em; overflow-x: auto; }
.note { border-left: 4px solid #e0a800; background: #fff8e1; padding: 0.5em 1em; margin: 0.8em 0; }
.note.stop { border-color: #c62828; background: #ffebee; }
.note.ok { border-color: #2e7d32; background: #e8f5e9; }
figure { margin: 1em 0 1.6em; } figcaption { color: #555; font-size: 0.9em; margin-top: 0.3em; }
"""

#: Trace colours, in order (colour-blind safe, as matplotlib's tab10 starts).
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
          "#bcbd22", "#17becf", "#393b79", "#637939")

_SUFFIX = ".html"


def html_path(path: str | Path, what: str) -> Path:
    """``path`` as the page to write; one-line ForcetrackError naming ``what`` (e.g. "-o") unless it
    ends in .html."""
    p = Path(path)
    if p.suffix.lower() != _SUFFIX:
        raise ForcetrackError(f"{what} {str(p)!r}: the page must be an .html file")
    return p


def layout(**kw: Any) -> dict[str, Any]:
    """A figure layout in the pages' style (white, light grid, legend on the right), updated by ``kw``."""
    axis = {"gridcolor": "#e6e6e6", "zerolinecolor": "#bbbbbb", "linecolor": "#999999", "showline": True,
            "ticks": "outside"}
    base: dict[str, Any] = {
        "template": {"layout": {"colorway": list(COLORS), "font": {"size": 12},
                                "paper_bgcolor": "white", "plot_bgcolor": "white",
                                "xaxis": axis, "yaxis": axis, "hovermode": "x unified"}},
        "margin": {"l": 70, "r": 20, "t": 50, "b": 50},
        "legend": {"groupclick": "toggleitem"},
    }
    base.update(kw)
    return base


def envelope(x: Any, y: Any, max_points: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Decimate a series for display: (x, y, k). With more than ``max_points`` samples, the samples
    are cut into buckets of k consecutive ones and each bucket gives its smallest and largest value
    (NaN ignored), both at their own x, in the order they occur: at most ``max_points`` points, and
    every extreme of the data on the plot. Otherwise the series as it is (k = 1). float32 out."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(y)
    if n <= max_points or max_points < 2:
        return x.astype(np.float32), y.astype(np.float32), 1
    k = math.ceil(n / (max_points // 2))
    b = math.ceil(n / k)
    pad = np.full(b * k, np.nan)
    pad[:n] = y
    rows = pad.reshape(b, k)
    finite = np.isfinite(rows)
    i_min = np.argmin(np.where(finite, rows, np.inf), axis=1)
    i_max = np.argmax(np.where(finite, rows, -np.inf), axis=1)
    lo, hi = np.minimum(i_min, i_max), np.maximum(i_min, i_max)
    base = np.arange(b) * k
    idx = np.minimum(np.column_stack((base + lo, base + hi)).ravel(), n - 1)
    return x[idx].astype(np.float32), y[idx].astype(np.float32), k


# --- Markdown (the subset forcetrack's generated reports use) -----------------------------------

_BOLD = re.compile(r"\*\*(.+?)\*\*")
_EM = re.compile(r"(?<![\w*])\*(?=[^\s*])(.+?)(?<=[^\s*])\*(?![\w*])")


def _inline(text: str) -> str:
    """Inline Markdown: `code`, **bold**, *emphasis*; everything else escaped."""
    parts = text.split("`")
    out = []
    for i, part in enumerate(parts):
        if i % 2 and i < len(parts) - 1:
            out.append(f"<code>{html.escape(part)}</code>")
        else:
            s = html.escape(part if i % 2 == 0 else "`" + part, quote=False)
            out.append(_EM.sub(r"<em>\1</em>", _BOLD.sub(r"<strong>\1</strong>", s)))
    return "".join(out)


def _cells(line: str) -> list[str]:
    """The cells of a Markdown table row (a | inside `code` does not split)."""
    cells, cur, code = [], [], False
    for ch in line.strip().removeprefix("|").removesuffix("|"):
        if ch == "`":
            code = not code
        if ch == "|" and not code:
            cells.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    cells.append("".join(cur).strip())
    return cells


_NUMBER = re.compile(r"^[+\-]?(\+-)?[\d.,]+(e[+\-]?\d+)?\s*\*?$|^-$")


def _table_html(header: Sequence[str] | None, rows: Sequence[Sequence[str]], inline: bool) -> str:
    fmt = _inline if inline else (lambda s: html.escape(str(s), quote=False))
    head = "" if header is None else \
        "<thead><tr>" + "".join(f"<th>{fmt(str(c))}</th>" for c in header) + "</tr></thead>"
    body = []
    for r in rows:
        tds = "".join(f'<td class="num">{fmt(str(c))}</td>' if _NUMBER.match(str(c).strip())
                      else f"<td>{fmt(str(c))}</td>" for c in r)
        body.append(f"<tr>{tds}</tr>")
    return f'<div class="wide"><table>{head}<tbody>{"".join(body)}</tbody></table></div>'


def markdown_html(text: str, shift: int = 0) -> str:
    """HTML of Markdown as forcetrack writes it (BENCHMARKS.md, the blocks of REPRODUCTION.md):
    ATX headings (levels moved down by ``shift``), pipe tables, "- " lists, paragraphs (lines joined),
    inline `code`, **bold** and *emphasis*; HTML comment lines (the block markers) are left out."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0

    def kind(s: str) -> str:
        if not s or s.startswith("<!--"):
            return "blank"
        if re.match(r"#{1,6} ", s):
            return "heading"
        if s.startswith("|"):
            return "table"
        if s.startswith("- "):
            return "list"
        return "text"

    while i < len(lines):
        s = lines[i].strip()
        k = kind(s)
        j = i + 1
        if k == "heading":
            hashes, title = s.split(" ", 1)
            level = min(len(hashes) + shift, 6)
            out.append(f"<h{level}>{_inline(title)}</h{level}>")
        elif k == "table":
            while j < len(lines) and kind(lines[j].strip()) == "table":
                j += 1
            rows = [_cells(ln) for ln in lines[i:j]]
            sep = len(rows) > 1 and all(re.fullmatch(r":?-+:?", c) for c in rows[1])
            out.append(_table_html(rows[0], rows[2:] if sep else rows[1:], inline=True))
        elif k == "list":
            while j < len(lines) and kind(lines[j].strip()) == "list":
                j += 1
            out.append("<ul>" + "".join(f"<li>{_inline(ln.strip()[2:])}</li>" for ln in lines[i:j]) + "</ul>")
        elif k == "text":
            while j < len(lines) and kind(lines[j].strip()) == "text":
                j += 1
            out.append(f"<p>{_inline(' '.join(ln.strip() for ln in lines[i:j]))}</p>")
        i = j
    return "\n".join(out)


# --- the page -----------------------------------------------------------------------------------

class Page:
    """An HTML page built block by block (see the module doc); ``write(path)`` writes it."""

    def __init__(self, title: str, subtitle: str = "") -> None:
        self.title = title
        self._blocks: list[str] = [f"<h1>{html.escape(title)}</h1>"]
        if subtitle:
            self._blocks.append(f'<p class="subtitle">{_inline(subtitle)}</p>')
        self.figure_ids: list[str] = []

    def heading(self, text: str, level: int = 2, anchor: str = "") -> None:
        """A heading (level 2-6); ``anchor``: its id."""
        ident = f' id="{html.escape(anchor)}"' if anchor else ""
        self._blocks.append(f"<h{level}{ident}>{_inline(text)}</h{level}>")

    def paragraph(self, text: str) -> None:
        """A paragraph; `code`, **bold** and *emphasis* as in Markdown, the rest escaped."""
        self._blocks.append(f"<p>{_inline(text)}</p>")

    def note(self, text: str, kind: str = "") -> None:
        """A highlighted paragraph: ``kind`` "" (a caveat), "stop" (a safety stop) or "ok"."""
        self._blocks.append(f'<div class="note {html.escape(kind)}">{_inline(text)}</div>')

    def table(self, header: Sequence[str] | None, rows: Sequence[Sequence[Any]], inline: bool = False) -> None:
        """A table (``header`` None: none); cells as text (``inline``: with `code` etc. as in
        :meth:`paragraph`); numbers right-aligned."""
        self._blocks.append(_table_html(None if header is None else [str(h) for h in header],
                                        [[str(c) for c in r] for r in rows], inline))

    def pre(self, text: str) -> None:
        """Preformatted text (e.g. a scenario as TOML)."""
        self._blocks.append(f"<pre>{html.escape(text, quote=False)}</pre>")

    def markdown(self, text: str, shift: int = 0) -> None:
        """Markdown as the generated reports write it (:func:`markdown_html`)."""
        self._blocks.append(markdown_html(text, shift))

    def figure(self, fig: Any, div_id: str, caption: str = "") -> None:
        """A plotly figure drawn into ``<div id=div_id>`` (ids must be unique in the page)."""
        import plotly.io as pio

        if div_id in self.figure_ids or not re.fullmatch(r"[A-Za-z][\w-]*", div_id):
            raise ValueError(f"figure id {div_id!r}: must be unique and a plain name")
        self.figure_ids.append(div_id)
        div = pio.to_html(fig, full_html=False, include_plotlyjs=False, include_mathjax=False, div_id=div_id,
                          validate=False, config={"displaylogo": False, "responsive": True,
                                                  "toImageButtonOptions": {"filename": div_id}})
        cap = f"<figcaption>{_inline(caption)}</figcaption>" if caption else ""
        self._blocks.append(f"<figure>{div}{cap}</figure>")

    def render(self) -> str:
        """The whole page as one string."""
        head = [f"<meta charset=\"utf-8\"><title>{html.escape(self.title)}</title>",
                '<meta name="viewport" content="width=device-width, initial-scale=1">',
                f"<style>{CSS}</style>"]
        if self.figure_ids:
            from plotly.offline import get_plotlyjs

            head.append("<script>window.PlotlyConfig = {MathJaxConfig: 'local'};</script>")
            head.append(f"<script>{get_plotlyjs()}</script>")
        return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n" + "\n".join(head) + "\n</head>\n<body>\n"
                + "\n".join(self._blocks) + "\n</body>\n</html>\n")

    def write(self, path: str | Path, what: str = "page") -> Path:
        """Write the page to ``path`` (its folder made if missing); a path that cannot be written is
        a one-line ForcetrackError naming ``what`` (e.g. "report: -o") and the path."""
        p = Path(path)
        text = self.render()
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise ForcetrackError(f"{what} {str(p)!r}: cannot be written ({exc.strerror or exc}); name a "
                                  "writable .html file") from None
        return p
