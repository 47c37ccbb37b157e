"""The HTML pages of the benchmark and the studies, written next to their Markdown (``pages.Page``:
self-contained, plotly.js inlined).

- :func:`write_bench_page`: ``BENCHMARKS.html`` beside the benchmark's Markdown (same basename):
  the force error of every law on every scenario as grouped bars (RMS and max, log scale), the
  speed of each law, then the Markdown's tables and text as they are.
- :func:`write_study_page`: ``STUDY.html`` (``section4.html``, ``section5.html``, ``section6.html``)
  beside the REPRODUCTION.md the study wrote its block into: the study's key figures, interactive
  (Sect. 4: Figs. 5-14 from its runs; Sect. 5: Figs. 19 and 22, the servo step, the removal maps,
  the profiles of Figs. 17-18 and 20-21; Sect. 6: Table 2 rebuilt, and the benchmark's bars), then
  the study's block of that Markdown file as it is.

The tables are the Markdown's own (rendered by ``pages.markdown_html``), so the page and the
Markdown cannot disagree. Time series of more than :data:`MAX_POINTS` samples are drawn as their
min/max envelope (``pages.envelope``); removal maps of more than :data:`MAX_CELLS` cells are drawn
averaged over blocks of cells.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from ..pages import COLORS, Page, envelope, layout
from . import marker_lines

__all__ = ["write_bench_page", "write_study_page", "bench_figures", "study_figures", "marked_block",
           "MAX_POINTS", "MAX_CELLS"]

#: The most points a curve of a study page is drawn with (more: its min/max envelope).
MAX_POINTS = 1500
#: The most cells a removal map is drawn with (more: block means).
MAX_CELLS = 40_000

#: A figure for a page: (div id, plotly figure, caption).
Figure = tuple[str, Any, str]


def _title_and_body(text: str) -> tuple[str, str]:
    """The first heading of Markdown text and the text without it."""
    lines = text.strip("\n").splitlines()
    for i, line in enumerate(lines):
        if line.startswith("#"):
            return line.lstrip("#").strip(), "\n".join(lines[:i] + lines[i + 1:])
    return "", text


def marked_block(text: str, name: str) -> str:
    """The lines strictly between the markers of block ``name`` of a REPRODUCTION.md ("" if absent)."""
    begin, end = marker_lines(name)
    lines = text.splitlines()
    starts = [i for i, ln in enumerate(lines) if ln.strip() == begin]
    ends = [i for i, ln in enumerate(lines) if ln.strip() == end]
    if not starts or not ends or ends[0] < starts[0]:
        return ""
    return "\n".join(lines[starts[0] + 1:ends[0]])


# --- the benchmark ----------------------------------------------------------------------------------

def _bars(res: Any, key: str, title: str, ytitle: str) -> Any:
    """Grouped bars of metric ``key`` (x: scenario, one bar per law); hatched: contact lost (or, on
    the arm, a run the supervisor stopped)."""
    import plotly.graph_objects as go

    laws = list(dict.fromkeys(r["law"] for r in res.results))
    scen = list(dict.fromkeys(r["scenario"] for r in res.results))
    fig = go.Figure()
    for j, law in enumerate(laws):
        ys, pattern, text = [], [], []
        for s in scen:
            r = res.row(s, law) or {"metrics": {}}
            m = r["metrics"]
            v = m.get(key)
            lost = (m.get("contact_loss_fraction") or 0) > 0
            stop = r.get("safety_stop")
            ys.append(v if v is not None and math.isfinite(v) and v > 0 else None)
            pattern.append("x" if lost else ("/" if stop else ""))
            text.append(f"contact lost {100 * (m.get('contact_loss_fraction') or 0):.0f} %"
                        + (f"; stopped: {stop.get('rule')}" if stop else "")
                        + (f"; mean of {r['repeats']} noise realisations" if r.get("repeats") else ""))
        fig.add_trace(go.Bar(x=scen, y=ys, name=law, marker={"color": COLORS[j % len(COLORS)],
                                                             "pattern": {"shape": pattern}},
                             customdata=text, hovertemplate=f"{law}<br>%{{x}}: %{{y:.4g}} N<br>%{{customdata}}"
                                                            "<extra></extra>"))
    fig.update_layout(**layout(title={"text": title, "font": {"size": 14}}, barmode="group", height=520,
                               hovermode="closest", xaxis={"tickangle": -35},
                               yaxis={"type": "log", "exponentformat": "power", "title": {"text": ytitle}}))
    return fig


def bench_figures(res: Any, prefix: str = "bench") -> list[Figure]:
    """The benchmark's figures: the steady RMS and max force error per law per scenario, and each
    law's speed."""
    import plotly.graph_objects as go

    figs: list[Figure] = [
        (f"{prefix}-rms", _bars(res, "force_error_rms", "Steady RMS force error (lower is better)",
                                "force_error_rms (N, log)"),
         "Each scenario's bars: one law each, in the table's order. Hatched x: contact lost; hatched /: "
         "stopped by the supervisor (arm). Missing bar: not measured or zero. Hover for the values."),
        (f"{prefix}-max", _bars(res, "force_error_max", "Max steady force error", "force_error_max (N, log)"),
         "The largest abs(F_true - F_d) over the steady-state window, same layout."),
    ]
    if res.steps_per_second:
        laws = list(res.steps_per_second)
        fig = go.Figure(go.Bar(x=laws, y=[res.steps_per_second[k] for k in laws],
                               marker={"color": [COLORS[j % len(COLORS)] for j in range(len(laws))]},
                               hovertemplate="%{x}: %{y:,.0f} scenario-steps/s<extra></extra>"))
        fig.update_layout(**layout(title={"text": "Speed", "font": {"size": 14}}, height=380,
                                   hovermode="closest", yaxis={"title": {"text": "scenario-steps per second"}}))
        figs.append((f"{prefix}-speed", fig, "Simulated scenario-steps per second of wall time, per law."))
    return figs


def write_bench_page(res: Any, markdown: str | Path, path: str | Path | None = None) -> Path:
    """Write the benchmark's page (``BenchResult`` ``res``) beside its Markdown file ``markdown``
    (as :func:`bench.write_benchmarks_md` wrote it): ``path``, default the Markdown's path with
    .html. Returns the page's path."""
    md = Path(markdown)
    title, body = _title_and_body(md.read_text(encoding="utf-8"))
    page = Page(title or "Benchmarks", f"The page of `{md.name}`: its figures, interactive, then its tables "
                                       "and text as they are. Self-contained: opens without a network.")
    page.heading("Figures")
    for div, fig, caption in bench_figures(res):
        page.figure(fig, div, caption)
    page.heading(f"The report ({md.name})")
    page.markdown(body, shift=1)
    return page.write(path if path is not None else md.with_suffix(".html"), "bench page")


# --- time-series figures -------------------------------------------------------------------------

def _curve(fig: Any, row: int, x: Any, y: Any, name: str, shown: set[str], **line: Any) -> None:
    """One decimated line in ``row``; curves of one name share a legend entry across rows."""
    import plotly.graph_objects as go

    xs, ys, _ = envelope(x, y, MAX_POINTS)
    fig.add_trace(go.Scatter(x=xs, y=ys, name=name, mode="lines", line=line, legendgroup=name,
                             showlegend=name not in shown), row=row, col=1)
    shown.add(name)


def _panels(title: str, panel_titles: Sequence[str], ytitle: str, xtitle: str = "t (s)",
            height: int = 330) -> Any:
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=len(panel_titles), cols=1, shared_xaxes=True, vertical_spacing=0.1,
                        subplot_titles=list(panel_titles))
    fig.update_yaxes(title_text=ytitle, hoverformat=".5g")
    fig.update_xaxes(hoverformat=".4f")
    fig.update_xaxes(title_text=xtitle, row=len(panel_titles), col=1)
    fig.update_layout(**layout(title={"text": title, "font": {"size": 14}}, height=height * len(panel_titles) + 80,
                               margin={"l": 80, "r": 20, "t": 80, "b": 50}))
    return fig


def _section4_figures(res: Any) -> Iterator[Figure]:
    """Figs. 5-14 of Sect. 4 from the study's runs (the consistent variant, the measured force)."""
    from . import section4 as s4

    kinds = ("positions", "force_before", "compensation", "force_after", "stiffness")
    for j, surface in enumerate(s4.SURFACES):
        b = res.batches[(surface, s4.DEFAULT_VARIANT, s4.DEFAULT_FORCE_SOURCE)]
        mem = res.members[surface]
        cols = b.trace.columns
        t = s4._time(b)
        c = b.base.controller
        pred = s4._prediction(b, mem)
        tag = f"{surface} surface, oiac {s4.DEFAULT_VARIANT}, {s4.DEFAULT_FORCE_SOURCE} force"

        def members(case: str, comp: bool) -> list[tuple[int, float]]:
            return [(i, k) for i, (cs, k, cp) in enumerate(mem) if cs == case and cp == comp]

        for kind in kinds:
            fig_no = s4.PAPER_FIGURES[kind][j]
            shown: set[str] = set()
            if kind == "positions":
                fig = _panels(f"Fig. {fig_no}: positions, {tag}", ["Case I", "Case II"], "mm")
                for r, case in enumerate(("I", "II"), start=1):
                    _curve(fig, r, t, cols["X_e"][:, 0] * 1e3, "X_e (surface)", shown, color="black", width=1.4)
                    _curve(fig, r, t, cols["X_d"][:, 0] * 1e3, "X_d (desired)", shown, color="#7f7f7f", dash="dash",
                           width=1.0)
                    for n, (comp, dash) in enumerate(((True, "solid"), (False, "dash"))):
                        for q, (i, k) in enumerate(members(case, comp)):
                            _curve(fig, r, t, cols["X_t"][:, i] * 1e3,
                                   f"X_t, K_r = {k:g} N/m" + ("" if comp else " (before)"), shown,
                                   color=COLORS[q + 3 * (r - 1)], dash=dash, width=1.2 if comp else 0.8)
                caption = ("X_e, X_d and the command X_t of each K_r, after (solid) and before (dashed) "
                           "compensation; zoom in: the K_r differ by micrometres.")
            elif kind in ("force_before", "force_after"):
                comp = kind == "force_after"
                which = "after" if comp else "before"
                fig = _panels(f"Fig. {fig_no}: contact force {which} compensation, {tag}", ["Case I", "Case II"], "N")
                for r, case in enumerate(("I", "II"), start=1):
                    ms = members(case, comp)
                    for q, (i, k) in enumerate(ms):
                        _curve(fig, r, t, cols["F_true"][:, i], f"K_r = {k:g} N/m", shown,
                               color=COLORS[q + 3 * (r - 1)], width=1.2)
                    _curve(fig, r, t, pred[:, ms[-1][0]], "expected (quasi-static)" if comp else
                           "expected: -B_r dX_e/dt (quasi-static)", shown, color="black", dash="dot", width=1.2)
                    _curve(fig, r, t[[0, -1]], [c.F_d, c.F_d], "F_d", shown, color="#7f7f7f", dash="dash", width=1.0)
                caption = ("The true contact force F_true of each K_r, beside the quasi-static expectation "
                           "(`section4.quasi_static_force`) and F_d.")
            elif kind == "compensation":
                fig = _panels(f"Fig. {fig_no}: modified force error dF' = F_d - F + B_r dX_d/dt (Eq. 24), {tag}",
                              ["Case I", "Case II"], "N")
                for r, case in enumerate(("I", "II"), start=1):
                    for q, (i, k) in enumerate(members(case, True)):
                        _curve(fig, r, t, cols["dF"][:, i], f"dF', K_r = {k:g} N/m", shown,
                               color=COLORS[q + 3 * (r - 1)], width=1.2)
                    _curve(fig, r, t, c.B_r * cols["Xdot_d"][:, 0], "B_r dX_d/dt (compensation force)", shown,
                           color="black", dash="dot", width=1.2)
                caption = "dF' with the compensation of each K_r, beside the compensation force B_r dX_d/dt."
            else:
                fig = _panels(f"Fig. {fig_no}: online stiffness abs(K*_e) (Eq. 22), {tag}", ["Case I", "Case II"],
                              "N/m")
                for r, case in enumerate(("I", "II"), start=1):
                    for q, (i, k) in enumerate(members(case, True)):
                        _curve(fig, r, t, np.abs(cols["K_star"][:, i]), f"abs(K*_e), K_r = {k:g} N/m", shown,
                               color=COLORS[q + 3 * (r - 1)], width=1.4)
                    for v, k in s4._paper_stiffness(surface, case):
                        label = f"paper: {v:g} N/m" + (f" (K_r = {k:g})" if k is not None else " (K_r set not stated)")
                        _curve(fig, r, t[[0, -1]], [v, v], label, shown, color="#555555", dash="dot", width=1.0)
                caption = ("abs(K*_e) that Eq. 22 returns for each K_r (flat at about K_e_nominal), and the values "
                           "the paper reports (dotted).")
            yield f"{surface}-{kind}", fig, f"Like the paper's Fig. {fig_no}. " + caption


def _position_force(run: Any, band: float, title: str) -> Any:
    """Position along the normal and force of one arm run, the track phase shaded, the paper's band."""
    from ..arm_run import PHASES

    c = run.trace.columns
    t = c["t"]
    F_d = run.scenario.controller.F_d
    fig = _panels(title, ["position along the normal (mm, + into the part, 0 = told surface)", "polishing force"],
                  "", height=300)
    fig.update_yaxes(title_text="mm", row=1, col=1)
    fig.update_yaxes(title_text="N", row=2, col=1)
    shown: set[str] = set()
    for col, label, color, dash in (("X_t", "X_t (command)", COLORS[0], "solid"),
                                    ("X_a", "X_a (actual)", COLORS[1], "solid"),
                                    ("X_e", "X_e (surface)", "black", "dash")):
        _curve(fig, 1, t, c[col] * 1e3, label, shown, color=color, dash=dash, width=1.0)
    _curve(fig, 2, t, c["F"], "sensor reading (zeroed)", shown, color="#999999", width=0.6)
    _curve(fig, 2, t, c["F_true"], "true contact force", shown, color=COLORS[0], width=1.0)
    _curve(fig, 2, t[[0, -1]], [F_d, F_d], f"F_d = {F_d:g} N", shown, color="black", width=1.0)
    tr = np.flatnonzero(c["phase"] == PHASES.index("track"))
    shapes = [{"type": "rect", "xref": "x2", "yref": "y2", "x0": float(t[0]), "x1": float(t[-1]),
               "y0": F_d - band, "y1": F_d + band, "fillcolor": "#2ca02c", "opacity": 0.15, "line": {"width": 0},
               "layer": "below", "name": f"paper's ±{band:g} N", "showlegend": True}]
    if tr.size:
        shapes.append({"type": "rect", "xref": "x", "yref": "paper", "x0": float(t[tr[0]]), "x1": float(t[tr[-1]]),
                       "y0": 0, "y1": 1, "fillcolor": "#ff7f0e", "opacity": 0.06, "line": {"width": 0},
                       "layer": "below", "name": "track phase", "showlegend": True})
    fig.update_layout(shapes=shapes)
    return fig


def _heatmap(rem: Mapping[str, Any]) -> tuple[Any, int]:
    """A removal map (um over mm), averaged over blocks of f x f cells down to at most MAX_CELLS:
    (figure, f)."""
    import plotly.graph_objects as go

    h, gx, gy = np.asarray(rem["h"], float), np.asarray(rem["gx"], float), np.asarray(rem["gy"], float)
    f = max(1, math.ceil(math.sqrt(h.size / MAX_CELLS)))
    ny, nx = (h.shape[0] // f) * f, (h.shape[1] // f) * f
    hb = h[:ny, :nx].reshape(ny // f, f, nx // f, f).mean(axis=(1, 3))
    xb, yb = gx[:nx].reshape(-1, f).mean(axis=1), gy[:ny].reshape(-1, f).mean(axis=1)
    part, K_r, B_r = rem["key"]
    fig = go.Figure(go.Heatmap(x=(xb * 1e3).astype(np.float32), y=(yb * 1e3).astype(np.float32),
                               z=(hb * 1e6).astype(np.float32), colorscale="Viridis",
                               colorbar={"title": {"text": "µm"}},
                               hovertemplate="x %{x:.1f} mm, y %{y:.1f} mm: %{z:.4g} µm<extra></extra>"))
    cell = (gx[1] - gx[0]) * f * 1e3 if gx.size > 1 else 0.0
    fig.update_layout(**layout(title={"text": f"Preston removal, {part} ({rem['material']}), K_r {K_r:g}, B_r {B_r:g}"
                                              f" ({cell:g} mm cells)", "font": {"size": 14}},
                               height=460, hovermode="closest", xaxis={"title": {"text": "x (mm)"}},
                               yaxis={"title": {"text": "y (mm)"}, "scaleanchor": "x"}))
    return fig, f


def _section5_figures(res: Any) -> Iterator[Figure]:
    """Figs. 19 and 22, the servo step, the removal maps and the profiles of Sect. 5."""
    import plotly.graph_objects as go

    from . import section5 as s5

    k0, B40 = s5.K_R_SET[0], s5.B_R_PAPER
    band = s5.PAPER_SECTION5["force_band"]
    yield ("fig19", _position_force(res.runs[("curved", k0, B40)], band["curved"],
                                    f"Like Fig. 19: curved part (aluminium, 5000 rpm), K_r = {k0:g} N/m, B_r = {B40:g} N s/m"),
           "Position along the normal and polishing force of the curved part; green: the paper's band.")
    for B in [B40] + ([res.chosen_B_r] if res.chosen_B_r is not None else []):
        yield (f"fig22-Br{B:g}", _position_force(res.runs[("complex", k0, B)], band["complex"],
                                                 f"Like Fig. 22: complex part (nickel, 7000 rpm), K_r = {k0:g} N/m, "
                                                 f"B_r = {B:g} N s/m"),
               f"The freeform part at B_r = {B:g} N s/m" + (" (the paper's)." if B == B40 else " (the working damping)."))
    sv = res.servo
    fig = go.Figure([go.Scatter(x=(sv.t * 1e3).astype(np.float32), y=sv.y.astype(np.float32), mode="markers",
                                marker={"size": 4}, name="X_a (arm, MuJoCo)"),
                     go.Scatter(x=(sv.t * 1e3).astype(np.float32), y=sv.model().astype(np.float32), mode="lines",
                                name=f"fit: {sv.delay_steps} period(s) delay + {1e3 * sv.tau:.1f} ms lag")])
    fig.update_layout(**layout(title={"text": f"1 mm step of the normal command in free air: t63 = {1e3 * sv.t63:.1f} ms",
                                      "font": {"size": 14}}, height=420,
                               xaxis={"title": {"text": "time after the step (ms)"}, "range": [0, 120]},
                               yaxis={"title": {"text": "X_a / step"}}))
    yield "servo", fig, "The arm's servo along the normal (`servo_step_response`) and its first-order-plus-delay fit."
    for label, rem in res.removal.items():
        fig, f = _heatmap(rem)
        yield (f"removal-{label}", fig, "Removal depth along the executed path (`executed_removal`)"
               + (f", drawn as means over {f} x {f} cells." if f > 1 else "."))
    for row in res.roughness:
        fig = _panels(f"{row['case']}, {row['line']} centre line: synthetic before (paper's range); after = model, "
                      f"executed path x {row['n_saturation']:.0f}", ["before polishing", "after polishing"], "µm",
                      xtitle="position along the line (mm)", height=260)
        shown: set[str] = set()
        x = np.asarray(row["x"], float) * 1e3
        _curve(fig, 1, x, np.asarray(row["before"], float) * 1e6, "before", shown, color=COLORS[3], width=0.8)
        _curve(fig, 2, x, np.asarray(row["after_sat"], float) * 1e6, "after (saturated)", shown, color=COLORS[0],
               width=0.8)
        yield (f"profile-{row['case']}-{row['line']}", fig,
               "The profiles along 15 mm of the centre line (like Figs. 17-18, 20-21).")


def _table2_figure(res: Any) -> Any:
    """Table 2: the paper's force errors as printed (each on other work) beside those rebuilt here."""
    import plotly.graph_objects as go

    from . import bench as B

    rows = [r for r in res.results if r["scenario"] == B.TABLE2_SCENARIO]
    fig = go.Figure([
        go.Bar(x=[m for m, *_ in B.PAPER_TABLE2], y=[e for *_, e in B.PAPER_TABLE2], name="paper's Table 2, as printed "
               "(each on different work)", marker={"color": "#9e9e9e"},
               hovertemplate="%{x}: ±%{y:.4g} N<extra></extra>"),
        go.Bar(x=[f"{r['law']}" for r in rows], y=[r["metrics"]["force_error_max"] for r in rows],
               name=f"rebuilt here: max abs(F - F_d) on {B.TABLE2_SCENARIO} (same work)", marker={"color": COLORS[0]},
               hovertemplate="%{x}: ±%{y:.4g} N<extra></extra>"),
        go.Bar(x=[f"{r['law']}" for r in rows], y=[r["metrics"]["force_error_rms"] for r in rows],
               name="rebuilt here: rms", marker={"color": COLORS[1]},
               hovertemplate="%{x}: rms %{y:.4g} N<extra></extra>")])
    fig.update_layout(**layout(title={"text": "Table 2: force error (N)", "font": {"size": 14}}, barmode="group",
                               height=480, hovermode="closest", xaxis={"tickangle": -30},
                               yaxis={"title": {"text": "force error (N)"}}))
    return fig


def _section6_figures(res: Any) -> Iterator[Figure]:
    yield ("table2", _table2_figure(res),
           "Grey: the numbers the paper's Table 2 copies from other papers, each measured on other robots, parts "
           "and forces. Blue and orange: every law implemented here on the same simulated work.")
    yield from bench_figures(res, prefix="section6")


#: The figures of each study's page.
STUDY_FIGURES = {"section4": _section4_figures, "section5": _section5_figures, "section6": _section6_figures}


def study_figures(study: str, result: Any) -> list[Figure]:
    """The interactive figures of a study's page, from what its ``reproduce_STUDY`` returned."""
    return list(STUDY_FIGURES[study](result))


def write_study_page(study: str, result: Any, reproduction: str | Path, path: str | Path | None = None) -> Path:
    """Write the page of ``study`` ("section4", "section5" or "section6"; ``result``: what its
    ``reproduce_STUDY`` returned) beside the Markdown file ``reproduction`` it wrote its block into:
    ``path``, default ``STUDY.html`` in that file's folder. Returns the page's path."""
    md = Path(reproduction)
    title, body = _title_and_body(marked_block(md.read_text(encoding="utf-8"), study))
    page = Page(title or f"forcetrack reproduce {study}",
                f"The `{study}` block of `{md.name}` with its key figures, interactive. Self-contained: opens "
                "without a network.")
    page.heading("Figures")
    for div, fig, caption in study_figures(study, result):
        page.figure(fig, div, caption)
    page.heading(f"The {study} block of {md.name}")
    page.markdown(body)
    return page.write(path if path is not None else md.parent / f"{study}.html", f"{study} page")
