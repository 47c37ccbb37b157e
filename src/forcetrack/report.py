"""One self-contained HTML page of a run's log (``forcetrack report LOG``): docs/report.md.

:func:`write_report` reads a run log, MCAP or CSV, of an arm run (``io.results.ARM_COLUMNS``, with
its ``phase`` column) or of the 1-D axis (``TRACE_COLUMNS``), and writes a page (``pages.Page``:
plotly.js inlined, no network needed) with:

- a summary: the file, its format, whether it is complete (an MCAP file without its footer is a
  killed run's), the rows and the time span;
- the verdict of the safety supervisor, from the log's ``result`` metadata record (written when the
  run ended, normally or by a safety stop): a stop with its rule, time, value, limit and reason;
- one interactive figure, three rows on one time axis: the normal force (true and measured) against
  F_d, the force error F - F_d, and the positions along the normal (X_e, X_e_told, X_d, X_t, X_a,
  whichever the log has, in mm); the phases of an arm run shaded, a safety stop marked;
- the metrics of the ``result`` record, or, where there is none (a killed run, a CSV log), the force
  error figures computed from the log's columns, labelled so;
- the scenario (MCAP: the ``run`` record's ``scenario``, shown as TOML), or a note that there is none;
- the columns with their units and ranges, and how the curves were decimated.

Curves of more than :data:`MAX_POINTS` samples are drawn as their min/max envelope
(``pages.envelope``): a 60 s run at 500 Hz (30,000 rows) gives a page of about 5.3 MB, plotly.js
(4.8 MB) included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import ForcetrackError
from .pages import Page, envelope, html_path, layout
from .scenario import toml_value

__all__ = ["write_report", "build_report", "read_run_log", "RunLog", "toml_text", "log_force_figures",
           "MAX_POINTS"]

#: The most points a curve is drawn with (more samples: their min/max envelope, ``pages.envelope``).
MAX_POINTS = 4000

#: Forces drawn (column, label, colour, line width px, shown at first).
FORCES = (("F_true", "F_true (true contact force)", "#d62728", 1.6, True),
          ("F", "F (sensor reading)", "#9467bd", 1.0, True),
          ("F_ctrl", "F_ctrl (force given to the law)", "#2ca02c", 1.0, "legendonly"))
#: Positions along the normal drawn (column, label, colour, dash), in mm.
POSITIONS = (("X_e", "X_e (real surface)", "#000000", "solid"),
             ("X_e_told", "X_e_told (told surface)", "#7f7f7f", "dot"),
             ("X_d", "X_d (desired)", "#7f7f7f", "dash"),
             ("X_t", "X_t (command)", "#1f77b4", "solid"),
             ("X_a", "X_a (tool, measured)", "#ff7f0e", "dot"))
#: Shading of the phases of an arm run (index into ``task.polishing.PHASES``).
PHASE_COLORS = {"settle": "#9e9e9e", "approach": "#42a5f5", "dwell": "#66bb6a", "track": "#ffca28",
                "retreat": "#ab47bc"}
#: The safety record's fields shown first, in order.
SAFETY_FIELDS = ("stopped", "rule", "t", "value", "limit", "unit", "action", "reason", "clamps",
                 "spikes_rejected")


@dataclass
class RunLog:
    """What the report reads from a log. ``columns``: the 1-D columns (arrays, one row per period);
    ``fmt``: "MCAP" or "CSV"; ``complete``: an MCAP file ends in its footer (None for CSV);
    ``kind``: "arm" (a ``phase`` column) or "axis"; ``meta``: the MCAP metadata records ({} for CSV);
    ``result``: the ``result`` record or None; ``scenario``: the run's scenario (dict) or None;
    ``F_d`` (N): the ``F_d`` column or the scenario's controller.F_d, else None."""

    path: Path
    fmt: str
    complete: bool | None
    kind: str
    columns: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] | None = None
    scenario: dict[str, Any] | None = None
    F_d: np.ndarray | float | None = None

    @property
    def name(self) -> str:
        """The scenario's name, else the file's stem."""
        name = (self.scenario or {}).get("name")
        return str(name) if name else self.path.stem

    @property
    def units(self) -> dict[str, str]:
        """Column -> unit: the log's units record, else forcetrack's own (``io.results``)."""
        from .io.results import ARM_UNITS, TRACE_UNITS

        known = {**TRACE_UNITS, **(ARM_UNITS if self.kind == "arm" else {})}
        return {**known, **self.meta.get("units", {})}


def read_run_log(path: str | Path) -> RunLog:
    """Read a run log for the report; a file that is not a forcetrack log, or one without a time
    column or any force or position column, or without rows, is a one-line ForcetrackError."""
    from .log import MCAP_MAGIC, read_log, read_log_metadata

    p = Path(path)
    data = read_log(p)
    with p.open("rb") as fh:
        is_mcap = fh.read(8) == MCAP_MAGIC
        fh.seek(max(fh.seek(0, 2) - 8, 0))
        ends = fh.read(8) == MCAP_MAGIC
    cols = {k: np.asarray(v, dtype=float) for k, v in data.items() if np.ndim(v) == 1}
    drawn = [c for c, *_ in FORCES + POSITIONS if c in cols]
    if "t" not in cols or not drawn:
        allowed = ", ".join(c for c, *_ in FORCES + POSITIONS)
        raise ForcetrackError(f"report: LOG {str(p)!r}: not a run log forcetrack can draw (needs a 't' column and "
                              f"one of {allowed}; it has {', '.join(cols) or 'none'})")
    if len(cols["t"]) == 0:
        raise ForcetrackError(f"report: LOG {str(p)!r}: holds no rows (a run killed before it logged "
                              "one?)")
    meta = read_log_metadata(p) if is_mcap else {}
    scenario = meta.get("run", {}).get("scenario")
    scenario = scenario if isinstance(scenario, dict) else None
    if "F_d" in cols:
        F_d: np.ndarray | float | None = cols["F_d"]
    else:
        value = ((scenario or {}).get("controller") or {}).get("F_d")
        F_d = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    return RunLog(p, "MCAP" if is_mcap else "CSV", ends if is_mcap else None,
                  "arm" if "phase" in cols else "axis", cols, meta, meta.get("result"), scenario, F_d)


def write_report(log_path: str | Path, out_path: str | Path | None = None) -> Path:
    """Write the HTML report of the run log ``log_path`` (MCAP or CSV) to ``out_path`` (an .html
    file; default: the log's path with .html); returns it. Bad input (a missing file, not a log,
    ``out_path`` not .html or not writable) is a one-line ForcetrackError."""
    p = Path(log_path)
    if not p.is_file():
        raise ForcetrackError(f"report: LOG {str(p)!r}: no such file")
    out = html_path(out_path if out_path is not None else p.with_suffix(".html"), "report: -o")
    if out.resolve() == p.resolve():
        raise ForcetrackError(f"report: -o {str(out)!r} is the log itself; name another .html file")
    return build_report(read_run_log(p)).write(out, "report: -o")


# --- the page ---------------------------------------------------------------------------------

def _fmt(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "NaN" if math.isnan(v) else f"{float(v):.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _one(v: Any) -> Any:
    """A field of the axis loop's safety record is a one-element list (one batch member)."""
    return v[0] if isinstance(v, list) and len(v) == 1 else v


def _phase_spans(log: RunLog) -> list[tuple[str, float, float]]:
    """(phase, first t, last t) of each run of equal ``phase`` values of an arm log."""
    from .task.polishing import PHASES

    if log.kind != "arm":
        return []
    t, ph = log.columns["t"], log.columns["phase"]
    edges = np.flatnonzero(np.diff(ph) != 0) + 1
    starts, ends = np.r_[0, edges], np.r_[edges, len(ph)]
    out = []
    for a, b in zip(starts, ends):
        i = int(ph[a]) if np.isfinite(ph[a]) else -1
        name = PHASES[i] if 0 <= i < len(PHASES) else f"phase {_fmt(ph[a])}"
        t_end = float(t[b]) if b < len(t) else float(t[b - 1])
        out.append((name, float(t[a]), t_end))
    return out


def _stop(log: RunLog) -> dict[str, Any] | None:
    """The safety record, its per-member lists unwrapped; None without a result record."""
    if log.result is None:
        return None
    safety = log.result.get("safety") or {}
    return {k: _one(v) for k, v in safety.items()}


def _series(fig: Any, row: int, t: np.ndarray, y: np.ndarray, name: str, **line: Any) -> int:
    """Add one decimated curve to ``row`` (and its legend); returns the bucket size used."""
    import plotly.graph_objects as go

    visible = line.pop("visible", True)
    x, yy, k = envelope(t, y, MAX_POINTS)
    fig.add_trace(go.Scatter(x=x, y=yy, name=name, mode="lines", line=line, visible=visible,
                             legend="legend" if row == 1 else f"legend{row}"), row=row, col=1)
    return k


#: The rows of the report's figure: y-axis title, hover format.
ROWS = {"force": ("normal force (N)", ".4g"), "error": ("F - F_d (N)", ".4g"),
        "position": ("position along the normal<br>(mm, + into the part)", ".4g")}


def _timeseries(log: RunLog, safety: dict[str, Any] | None) -> tuple[Any, int]:
    """The figure (force, error, position on one time axis, a legend beside each row) and the
    largest bucket size used."""
    from plotly.subplots import make_subplots

    c, t = log.columns, log.columns["t"]
    forces = [f for f in FORCES if f[0] in c]
    positions = [p for p in POSITIONS if p[0] in c]
    rows: list[str] = []
    if forces:
        rows.append("force")
        if log.F_d is not None:
            rows.append("error")
    if positions:
        rows.append("position")
    fig = make_subplots(rows=len(rows), cols=1, shared_xaxes=True, vertical_spacing=0.05)
    k_max = 1
    F_d = None if log.F_d is None else np.broadcast_to(np.asarray(log.F_d, dtype=float), t.shape)
    for r, what in enumerate(rows, start=1):
        if what == "force":
            if F_d is not None:
                k_max = max(k_max, _series(fig, r, t, F_d, "F_d (desired)", color="black", width=1.2, dash="dash"))
            for col, label, color, width, visible in forces:
                k_max = max(k_max, _series(fig, r, t, c[col], label, color=color, width=width, visible=visible))
        elif what == "error":
            for col, label, color, width, visible in forces:
                k_max = max(k_max, _series(fig, r, t, c[col] - F_d, f"{col} - F_d", color=color, width=width,
                                           visible=visible))
        else:
            for col, label, color, dash in positions:
                k_max = max(k_max, _series(fig, r, t, c[col] * 1e3, label, color=color, width=1.2, dash=dash))
        title, hover = ROWS[what]
        fig.update_yaxes(title_text=title, hoverformat=hover, row=r, col=1)
    fig.update_xaxes(hoverformat=".4f")
    fig.update_xaxes(title_text="t (s)", row=len(rows), col=1)
    legends = {}
    for r in range(1, len(rows) + 1):
        top = fig.layout[f"yaxis{'' if r == 1 else r}"].domain[1]
        legends["legend" if r == 1 else f"legend{r}"] = {"x": 1.01, "xanchor": "left", "y": top, "yanchor": "top",
                                                        "font": {"size": 11}}
    shapes, notes = [], []
    span = float(t[-1] - t[0]) or 1.0
    seen: set[str] = set()
    for name, a, b in _phase_spans(log):
        color = PHASE_COLORS.get(name, "#bdbdbd")
        shapes.append({"type": "rect", "xref": "x", "yref": "paper", "x0": a, "x1": b, "y0": 0, "y1": 1,
                       "fillcolor": color, "opacity": 0.13, "line": {"width": 0}, "layer": "below",
                       "name": f"phase: {name}", "legendgroup": f"phase-{name}",
                       "showlegend": name not in seen})
        seen.add(name)
        if (b - a) / span > 0.06:
            notes.append({"x": 0.5 * (a + b), "y": 1.0, "xref": "x", "yref": "paper", "yanchor": "bottom",
                          "text": name, "showarrow": False, "font": {"size": 10, "color": "#555"}})
    if safety and safety.get("stopped"):
        ts = safety.get("t")
        if isinstance(ts, (int, float)) and math.isfinite(ts):
            shapes.append({"type": "line", "xref": "x", "yref": "paper", "x0": ts, "x1": ts, "y0": 0, "y1": 1,
                           "line": {"color": "#c62828", "width": 2, "dash": "dash"},
                           "name": f"safety stop ({safety.get('rule')})", "showlegend": True})
            notes.append({"x": ts, "y": 1.0, "xref": "x", "yref": "paper", "yanchor": "bottom", "xanchor": "right",
                          "text": f"safety stop: {safety.get('rule')} ", "showarrow": False,
                          "font": {"size": 11, "color": "#c62828"}})
    fig.update_layout(**layout(height=270 * len(rows) + 90, shapes=shapes, annotations=notes,
                               margin={"l": 80, "r": 20, "t": 40, "b": 50}, **legends))
    return fig, k_max


def log_force_figures(log: RunLog) -> tuple[str, list[tuple[str, float | None, str]]]:
    """Force error figures computed from the log's columns (where it has no result record): where
    (the track phase of an arm run, else from the first contact to the end), and (name, value, unit)
    rows: rms and max abs(F_true - F_d), the same of the reading F, the mean true force, the share
    of those rows without contact (F_true <= 0), the largest true force and the first contact time
    over the whole log."""
    from .task.polishing import PHASES

    c, t = log.columns, log.columns["t"]
    F_true = c.get("F_true")
    touch = np.flatnonzero(F_true > 0) if F_true is not None else np.array([], dtype=int)
    if log.kind == "arm" and np.any(c["phase"] == PHASES.index("track")):
        mask = c["phase"] == PHASES.index("track")
        where = "over the track phase"
    elif touch.size:
        mask = np.arange(len(t)) >= touch[0]
        where = "from the first contact to the end"
    else:
        mask = np.ones(len(t), dtype=bool)
        where = "over the whole log"
    where += f" ({int(mask.sum())} rows, t = {_fmt(t[mask][0])} to {_fmt(t[mask][-1])} s)"
    rows: list[tuple[str, float | None, str]] = []

    def stat(v: np.ndarray, fn: Any) -> float | None:
        v = v[np.isfinite(v)]
        return float(fn(v)) if v.size else None

    if log.F_d is not None:
        F_d = np.broadcast_to(np.asarray(log.F_d, dtype=float), t.shape)[mask]
        for col, what in (("F_true", "true force"), ("F", "reading")):
            if col in c:
                e = c[col][mask] - F_d
                rows.append((f"rms abs({col} - F_d), {what}", stat(e, lambda v: np.sqrt(np.mean(v * v))), "N"))
                rows.append((f"max abs({col} - F_d), {what}", stat(e, lambda v: np.max(np.abs(v))), "N"))
    if F_true is not None:
        rows.append(("mean F_true", stat(F_true[mask], np.mean), "N"))
        rows.append(("rows without contact (F_true <= 0)", float(np.mean(F_true[mask] <= 0)), "fraction"))
        rows.append(("max F_true, whole log", stat(F_true, np.max), "N"))
        rows.append(("first contact (F_true > 0), whole log", float(t[touch[0]]) if touch.size else None, "s"))
    return where, rows


def toml_text(d: Mapping[str, Any], prefix: str = "") -> str:
    """A nested dict (a scenario) as TOML: keys, then one [table] per nested dict. A None (unset)
    key is shown as a comment."""
    lines = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            continue
        lines.append(f"# {k}: not set" if v is None else f"{k} = {toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, Mapping):
            lines += ["", f"[{prefix}{k}]", toml_text(v, f"{prefix}{k}.")]
    return "\n".join(lines).strip("\n")


def _kv_rows(d: Mapping[str, Any], prefix: str = "") -> list[list[str]]:
    rows = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            rows += _kv_rows(v, f"{prefix}{k}.")
        else:
            rows.append([f"{prefix}{k}", _fmt(_one(v))])
    return rows


def build_report(log: RunLog) -> Page:
    """The report page of a log read by :func:`read_run_log` (see the module doc)."""
    from . import __version__
    from .cli import METRIC_UNITS

    c, t = log.columns, log.columns["t"]
    n = len(t)
    state = ("complete (the run closed its log)" if log.complete else
             "cut: no footer (a killed run); the rows of its complete chunks") if log.fmt == "MCAP" else \
        "CSV (no metadata: no scenario, no result record)"
    plant = "arm run (ARM_COLUMNS, with phases)" if log.kind == "arm" else "1-D axis run (TRACE_COLUMNS)"
    page = Page(f"forcetrack run report: {log.name}",
                f"`{log.path}`: {log.fmt} log, {plant}; {n} rows, t = {_fmt(t[0])} to {_fmt(t[-1])} s")
    dt = float(np.median(np.diff(t))) if n > 1 else math.nan
    created = log.meta.get("forcetrack", {}).get("created")
    summary = [["log file", str(log.path)], ["format", log.fmt], ["state", state], ["plant", plant],
               ["rows", str(n)], ["time span (s)", f"{_fmt(t[0])} to {_fmt(t[-1])}"],
               ["period, median (s)", _fmt(dt)]]
    if log.F_d is not None:
        F_d = np.asarray(log.F_d, dtype=float)
        fin = F_d[np.isfinite(F_d)] if F_d.ndim else F_d.reshape(1)
        where = "the F_d column" if F_d.ndim else "the scenario's controller.F_d"
        spread = _fmt(float(fin.min())) if fin.size and fin.min() == fin.max() else \
            (f"{_fmt(float(fin.min()))} to {_fmt(float(fin.max()))}" if fin.size else "NaN")
        summary.append(["F_d (N)", f"{spread} ({where})"])
    else:
        summary.append(["F_d (N)", "unknown: no F_d column and no scenario (the force error is not drawn)"])
    if created:
        summary.append(["log written", str(created)])
    summary.append(["page made by", f"forcetrack {__version__} (forcetrack report)"])
    page.table(None, summary)

    safety = _stop(log)
    if safety is None:
        why = ("a CSV log has no metadata" if log.fmt == "CSV" else
               "the run did not end: killed, or cut" if not log.complete else "the log was closed without one")
        page.note(f"No result record in this log ({why}): the safety verdict and the run's own metrics are "
                  "unknown; the figures below are computed from the log's columns.")
    elif safety.get("stopped"):
        unit = safety.get("unit") or ""
        what = [f"{k} {_fmt(safety[k])} {unit}".rstrip() for k in ("value", "limit") if safety.get(k) is not None]
        what.append(f"action {safety.get('action') or '-'}")
        page.note(f"**Safety stop** at t = {_fmt(safety.get('t'))} s, rule `{safety.get('rule')}` "
                  f"({', '.join(what)}): {safety.get('reason')}", kind="stop")
    else:
        page.note(f"Ran to its end under the safety supervisor: no stop ({_fmt(safety.get('clamps'))} clamped "
                  f"commands, {_fmt(safety.get('spikes_rejected'))} force spikes rejected).", kind="ok")

    page.heading("Force and position", anchor="timeseries")
    fig, k = _timeseries(log, safety)
    how = (f"drawn as its min/max envelope: buckets of {k} consecutive rows, each by its smallest and largest "
           "value at their own times (every peak kept)" if k > 1 else "drawn with every row")
    page.figure(fig, "report-timeseries",
                f"One time axis (zoom one row, all follow; double-click to reset; click a legend entry to hide "
                f"it). {n} rows, each curve {how}." + (" Shaded: the task's phases." if log.kind == "arm" else "")
                + (" Dashed red: the safety stop." if safety and safety.get("stopped") else ""))
    spans = _phase_spans(log)
    if spans:
        page.heading("Phases", 3)
        page.table(["phase", "from (s)", "to (s)", "duration (s)"],
                   [[name, _fmt(a), _fmt(b), _fmt(b - a)] for name, a, b in spans])

    page.heading("Metrics", anchor="metrics")
    if log.result is not None and isinstance(log.result.get("metrics"), Mapping):
        page.paragraph("The run's own metrics, from the log's result record (docs/json.md: on the true contact "
                       "force; on an arm over the path).")
        rows = [[k, _fmt(_one(v)), METRIC_UNITS.get(k, "")] for k, v in log.result["metrics"].items()]
        if "wall_time" in log.result:
            rows.append(["wall_time", _fmt(log.result["wall_time"]), "s"])
        page.table(["metric", "value", "unit"], rows)
    else:
        where, rows = log_force_figures(log)
        page.note(f"**Computed from the log's columns**, not the run's metrics (there is no result record): "
                  f"{where}." + ("" if log.F_d is not None else " F_d is unknown, so no force error."))
        page.table(["figure", "value", "unit"], [[name, _fmt(v), unit] for name, v, unit in rows])

    page.heading("Safety supervisor", anchor="safety")
    if safety is None:
        page.paragraph("Unknown: no result record (see above).")
    else:
        page.table(["field", "value"], [[k, _fmt(safety[k])] for k in SAFETY_FIELDS if k in safety])
        if isinstance(safety.get("limits"), Mapping):
            page.heading("Limits", 3)
            page.table(["limit", "value"], _kv_rows(safety["limits"]))
        if isinstance(safety.get("check"), Mapping):
            page.heading("The check before moving", 3)
            page.table(["field", "value"], _kv_rows(safety["check"]))

    page.heading("Scenario", anchor="scenario")
    if log.scenario is not None:
        page.paragraph("As the run was given it (the log's `run` record), in TOML: saved as a .toml file, "
                       "it is a scenario `forcetrack run` and `forcetrack simulate` take back.")
        page.pre(toml_text(log.scenario))
    else:
        page.note("This log carries no scenario (" + ("a CSV log has no metadata" if log.fmt == "CSV" else
                  "its run record has none") + ").")

    page.heading("Columns", anchor="columns")
    units = log.units
    col_rows = []
    for name, v in c.items():
        fin = v[np.isfinite(v)]
        col_rows.append([name, units.get(name, ""), _fmt(float(fin.min())) if fin.size else "-",
                         _fmt(float(fin.max())) if fin.size else "-", str(int(v.size - fin.size))])
    page.table(["column", "unit", "min", "max", "non-finite"], col_rows)
    page.paragraph(f"Curves of more than {MAX_POINTS} rows are decimated for display only (min/max envelope, "
                   "float32); the tables are computed from every row at full precision.")
    return page
