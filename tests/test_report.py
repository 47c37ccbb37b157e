"""`forcetrack report` (docs/report.md) and the HTML pages `forcetrack bench` and `forcetrack reproduce`
write: what the pages say (metrics, safety stop, scenario, tables), bad input in one line, pages that
need no network, and a real headless Chromium (tests/browser.py) loading each page without an error
and drawing every plot. The runs are short: the whole file takes well under a minute."""

from __future__ import annotations

import functools
import json
import re
import time

import numpy as np
import pytest

from browser import Browser, unavailable
from forcetrack.cli import main
from forcetrack.experiments import bench as B
from forcetrack.experiments import section4 as s4
from forcetrack.experiments import section5 as s5
from forcetrack.experiments import update_marked_block
from forcetrack.experiments.study_pages import write_bench_page, write_study_page
from forcetrack.log import read_log, read_log_metadata
from forcetrack.pages import envelope, markdown_html
from forcetrack.report import MAX_POINTS, write_report
from forcetrack.task.polishing import PHASES


def g6(v: float) -> str:
    """A number as the pages print it."""
    return f"{v:.6g}"


def self_contained(text: str) -> None:
    """A page that opens with no network: plotly.js inlined once, no script or style from elsewhere."""
    assert text.startswith("<!DOCTYPE html>")
    assert not re.search(r"<script[^>]+src=", text) and '<script src="http' not in text
    assert not re.search(r"<link[^>]+href=[\"']?https?:", text)
    assert text.count("window.PlotlyConfig") == 1 and text.count("plotly.js v") >= 1


def figure_ids(text: str) -> list[str]:
    return re.findall(r'<div id="([\w-]+)" class="plotly-graph-div"', text)


# -- the logs: short runs, made once --------------------------------------------------------------

@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    """A short arm run (1.5 s: settle, approach, dwell, a little of the path): its MCAP and CSV."""
    out = tmp_path_factory.mktemp("arm")
    assert main(["run", "--out", str(out), "--set", "run.duration=1.5"]) == 0
    return out / "paper-ur5e-curved.mcap", out / "paper-ur5e-curved.csv"


@pytest.fixture(scope="module")
def trip(tmp_path_factory):
    """An arm run the supervisor stops: the force reading turns NaN at 1 s (exit 3)."""
    out = tmp_path_factory.mktemp("trip")
    assert main(["run", "--out", str(out), "--set", "run.duration=1.5", "--set", "faults.sensor_nan_at=1.0"]) == 3
    return out / "paper-ur5e-curved.mcap"


@pytest.fixture(scope="module")
def axis(tmp_path_factory):
    """A 1-D axis run, logged to MCAP and to CSV."""
    out = tmp_path_factory.mktemp("axis")
    for suffix in ("mcap", "csv"):
        assert main(["simulate", "paper-curved-case2", "--set", "run.duration=1.0",
                     "--log", str(out / f"axis.{suffix}")]) == 0
    return out / "axis.mcap", out / "axis.csv"


@pytest.fixture(scope="module")
def arm_report(arm):
    mcap, _ = arm
    assert main(["report", str(mcap)]) == 0  # default: beside the log, .html
    return mcap.with_suffix(".html")


@pytest.fixture(scope="module")
def trip_report(trip):
    return write_report(trip, trip.with_name("trip-report.html"))


# -- the report ---------------------------------------------------------------------------------

def test_report_of_an_arm_mcap(arm, arm_report):
    mcap, _ = arm
    text = arm_report.read_text(encoding="utf-8")
    self_contained(text)
    assert figure_ids(text) == ["report-timeseries"]
    result = read_log_metadata(mcap)["result"]
    for key, value in result["metrics"].items():  # the run's own metrics, each with its value
        assert f"<td>{key}</td>" in text and f'<td class="num">{g6(value)}</td>' in text, key
    assert "Ran to its end under the safety supervisor" in text and "Computed from the log" not in text
    for name in ("settle", "approach", "dwell", "track"):  # the phases, shaded and tabulated
        assert f'"name":"phase: {name}"' in text and f"<td>{name}</td>" in text
    for trace in ("F_true (true contact force)", "F (sensor reading)", "F_d (desired)", "F_true - F_d",
                  "X_t (command)", "X_a (tool, measured)"):
        assert f'"name":"{trace}"' in text, trace
    assert "[controller]" in text and 'law = "oiac"' in text  # the scenario, as TOML
    assert "complete (the run closed its log)" in text and "each curve drawn with every row" in text


def test_report_of_an_axis_mcap_and_csv(axis, tmp_path):
    mcap, csv = axis
    out = tmp_path / "deep" / "axis report.html"
    assert main(["report", str(mcap), "-o", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    self_contained(text)
    assert "1-D axis run" in text and "the scenario's controller.F_d" in text
    # the axis loop's safety record holds one-element lists: shown as their value
    safety = read_log_metadata(mcap)["result"]["safety"]
    assert safety["clamps"] == [safety["clamps"][0]]
    assert f"no stop ({safety['clamps'][0]} clamped commands" in text
    for key, value in read_log_metadata(mcap)["result"]["metrics"].items():
        assert f'<td class="num">{g6(value)}</td>' in text, key
    # the CSV: no metadata, so no scenario, no F_d, no result record: said so, figures from the columns
    text = write_report(csv).read_text(encoding="utf-8")
    assert "This log carries no scenario (a CSV log has no metadata)" in text
    assert "unknown: no F_d column and no scenario" in text and "F_d is unknown, so no force error" in text
    assert "Computed from the log's columns" in text
    F_true = read_log(csv)["F_true"]
    assert f'<td class="num">{g6(F_true.max())}</td>' in text


def test_report_of_the_csv_export_computes_the_track_phase_figures(arm, tmp_path):
    _, csv = arm
    data = read_log(csv)
    assert "q_5" in data and "tcp_quat_3" in data  # the export's expanded array columns
    text = write_report(csv, tmp_path / "csv.html").read_text(encoding="utf-8")
    assert "No result record in this log (a CSV log has no metadata)" in text
    track = data["phase"] == PHASES.index("track")
    e = data["F_true"][track] - data["F_d"][track]
    assert f"over the track phase ({int(track.sum())} rows" in text
    assert f'<td class="num">{g6(np.sqrt(np.mean(e * e)))}</td>' in text
    assert f'<td class="num">{g6(np.max(np.abs(e)))}</td>' in text


def test_report_of_a_killed_runs_mcap(arm, tmp_path):
    """A file cut as a SIGKILL leaves it (no result record, no footer): the rows of its complete chunks."""
    mcap, _ = arm
    cut = tmp_path / "killed.mcap"
    data = mcap.read_bytes()
    cut.write_bytes(data[: int(0.6 * len(data))])
    rows = len(read_log(cut)["t"])
    assert 0 < rows < len(read_log(mcap)["t"]) and "result" not in read_log_metadata(cut)
    text = write_report(cut).read_text(encoding="utf-8")
    self_contained(text)
    assert "cut: no footer (a killed run)" in text and f"{rows} rows" in text
    assert "the run did not end: killed, or cut" in text and "Computed from the log" in text
    assert "[controller]" in text  # the scenario is in the first records, so a cut file keeps it


def test_report_shows_the_safety_stop(trip, trip_report):
    safety = read_log_metadata(trip)["result"]["safety"]
    assert safety["stopped"] is True and safety["rule"] == "sensor_nan"
    text = trip_report.read_text(encoding="utf-8")
    assert "<strong>Safety stop</strong> at t = 1 s, rule <code>sensor_nan</code>" in text
    assert safety["reason"] in text
    assert '"name":"safety stop (sensor_nan)"' in text and "safety stop: sensor_nan" in text  # marked on the plot
    assert '<td>rule</td><td>sensor_nan</td>' in text


@pytest.mark.parametrize("case", ["missing", "not-a-log", "binary", "no-columns", "not-html", "unwritable",
                                  "itself"])
def test_report_bad_input_is_one_line(case, arm, tmp_path, capsys):
    mcap, _ = arm
    args = {"missing": [str(tmp_path / "nope.mcap")], "not-a-log": [str(tmp_path / "x.mcap")],
            "binary": [str(tmp_path / "x.bin")], "no-columns": [str(tmp_path / "x.csv")],
            "not-html": [str(mcap), "-o", str(tmp_path / "r.png")],
            "unwritable": [str(mcap), "-o", str(tmp_path / "file.txt" / "r.html")],
            "itself": [str(tmp_path / "log.html")]}[case]
    (tmp_path / "x.mcap").write_text("not a log\n")
    (tmp_path / "x.bin").write_bytes(b"\x00\xff\xfe")
    (tmp_path / "x.csv").write_text("t,y\n0,1\n")
    (tmp_path / "file.txt").write_text("a file, not a folder\n")
    (tmp_path / "log.html").write_text("t,F_true\n0,1\n")
    capsys.readouterr()
    assert main(["report", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("forcetrack: ") and "Traceback" not in err[0], err
    value = {"missing": "nope.mcap", "not-a-log": "x.mcap", "binary": "x.bin", "no-columns": "x.csv",
             "not-html": "r.png", "unwritable": "r.html", "itself": "log.html"}[case]
    assert value in err[0]
    allowed = {"not-html": ".html file", "no-columns": "needs a 't' column", "unwritable": "writable .html",
               "itself": "is the log itself"}
    if case in allowed:
        assert allowed[case] in err[0]


def test_envelope_keeps_every_extreme_and_the_order():
    t = np.arange(30_000) * 0.002
    y = np.sin(t) + np.where(np.arange(t.size) == 12_345, 5.0, 0.0)
    y[20_000:20_010] = np.nan
    x, ye, k = envelope(t, y, MAX_POINTS)
    assert len(x) <= MAX_POINTS and k > 1 and np.all(np.diff(x) >= 0)
    assert np.isclose(np.nanmax(ye), np.nanmax(y), rtol=1e-6) and x[np.nanargmax(ye)] == np.float32(t[12_345])
    assert np.isclose(np.nanmin(ye), np.nanmin(y), rtol=1e-6)
    x2, y2, k2 = envelope(t[:100], y[:100], MAX_POINTS)  # short: as it is
    assert k2 == 1 and np.array_equal(y2, y[:100].astype(np.float32))


def test_markdown_subset():
    md = ("<!-- x:begin -->\n## Title `code`\n\nA *word* and **more** with K*_e and a|b < c.\n"
          "second line\n\n| a | `b|c` |\n|---|---|\n| 1.5* | x |\n\n- one\n- two\n")
    h = markdown_html(md, shift=1)
    assert "<!--" not in h and "<h3>Title <code>code</code></h3>" in h
    assert "<p>A <em>word</em> and <strong>more</strong> with K*_e and a|b &lt; c. second line</p>" in h
    assert "<th>a</th><th><code>b|c</code></th>" in h and '<td class="num">1.5*</td>' in h
    assert "<ul><li>one</li><li>two</li></ul>" in h


# -- the bench and study pages --------------------------------------------------------------------

@pytest.fixture(scope="module")
def bench_page(tmp_path_factory):
    """`forcetrack bench` on a small benchmark (two laws, three scenarios): the page in the output
    folder, named after the Markdown, which --markdown puts elsewhere."""
    out = tmp_path_factory.mktemp("bench")
    real = B.run_bench
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(B, "run_bench", lambda plant, quick, progress=None, tuned_path=None: real(
            plant, quick=True, laws=["admittance", "oracle"], progress=progress, tuned_path=tuned_path,
            scenarios=["duan-slope", "told-tilt", "polishing-10N"]))
        assert main(["bench", "--out", str(out), "--markdown", str(out / "md" / "B.md"),
                     "--json", str(out / "b.json")]) == 0
    assert not (out / "md" / "B.html").exists()
    return out / "md" / "B.md", out / "B.html", out / "b.json"


def test_bench_page_has_the_markdowns_tables_and_figures(bench_page):
    md, page, js = bench_page
    text = page.read_text(encoding="utf-8")
    self_contained(text)
    assert figure_ids(text) == ["bench-rms", "bench-max", "bench-speed"]
    mdtext = md.read_text(encoding="utf-8")
    for line in mdtext.splitlines():  # every table row of the Markdown is a row of the page
        if line.startswith("| `"):
            first = line.split("|")[1].strip().strip("`")
            assert f"<code>{first}</code>" in text, line
    for r in json.loads(js.read_text())["results"]:  # the RMS table's cells (+ "*": contact lost)
        assert f'<td class="num">{B._fmt(r["metrics"]["force_error_rms"])}' in text
    # the page only reads the Markdown: written again, the same bytes
    before = md.read_bytes()
    data = json.loads(js.read_text())
    res = B.BenchResult("axis", True, data["results"], data["steps_per_second"])
    write_bench_page(res, md, md.with_name("again.html"))
    assert md.read_bytes() == before and md.with_name("again.html").is_file()


@pytest.fixture(scope="module")
def section4_page(tmp_path_factory):
    """`forcetrack reproduce section4` with 1 s runs (its PNGs left out): section4.html in its output
    folder, also when --reproduction names a REPRODUCTION.md elsewhere."""
    out = tmp_path_factory.mktemp("s4")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(s4, "_figures", lambda *a, **k: {})
        mp.setattr(s4, "reproduce_section4", functools.partial(s4.reproduce_section4, duration=1.0))
        assert main(["reproduce", "section4", "--out", str(out / "s4"),
                     "--reproduction", str(out / "R.md")]) == 0
    assert not (out / "section4.html").exists()
    return out / "R.md", out / "s4" / "section4.html"


def test_section4_page(section4_page):
    md, page = section4_page
    text = page.read_text(encoding="utf-8")
    self_contained(text)
    ids = figure_ids(text)
    assert ids == [f"{s}-{k}" for s in s4.SURFACES
                   for k in ("positions", "force_before", "compensation", "force_after", "stiffness")]
    assert "Sect. 4: simulation studies" in text and "<th>reported quantity</th>" in text
    assert "Fig. 5: positions" in text and "Fig. 14: online stiffness" in text


def test_section6_page(tmp_path, monkeypatch):
    monkeypatch.setattr(B, "reproduce_section6", functools.partial(
        B.reproduce_section6, quick=True, laws=["admittance", "oracle"], scenarios=["duan-slope"]))
    assert main(["reproduce", "section6", "--out", str(tmp_path / "s6")]) == 0
    text = (tmp_path / "s6" / "section6.html").read_text(encoding="utf-8")
    self_contained(text)
    assert figure_ids(text) == ["table2", "section6-rms", "section6-max", "section6-speed"]
    assert "Sect. 6: the comparison of Table 2" in text and "the paper's method (curved)" in text


def test_section5_page_from_one_short_run(tmp_path):
    """The Sect. 5 page drawn from a result made of one short run of the study (the study itself
    runs 12 arm runs): Figs. 19 and 22, the servo step, a removal map, the profiles."""
    k0, B40 = s5.K_R_SET[0], s5.B_R_PAPER
    run = s5.simulate_arm(s5.section5_scenario("curved", k0, quick=True, duration=1.2), trace=True)
    rem = {**s5.executed_removal(run), "key": ("curved", k0, B40)}
    rough = s5.roughness_rows("curved", rem)
    runs = {("curved", k0, B40): run, ("complex", k0, B40): run}
    res = s5.Section5Result(tmp_path, {}, None, runs, {}, None, {}, {"curved": rem}, rough, [], [],
                            s5.servo_step_response(run.scenario), quick=True)
    md = update_marked_block(tmp_path / "REPRODUCTION.md", "section5", "## Sect. 5: short\n\n| a | b |\n|---|---|\n| 1 | 2 |")
    text = write_study_page("section5", res, md).read_text(encoding="utf-8")
    self_contained(text)
    assert figure_ids(text) == ["fig19", "fig22-Br40", "servo", "removal-curved",
                                *[f"profile-curved-{r['line']}" for r in rough]]
    assert "<h1>Sect. 5: short</h1>" in text and '<td class="num">2</td>' in text


# -- a real browser ---------------------------------------------------------------------------------

#: Per plot div: [id, main-svg count, drawn traces (lines, bars, heatmaps)], once plotly has drawn.
DRAWN = """[...document.querySelectorAll('.plotly-graph-div')].map(d => [d.id,
    d.querySelectorAll('.main-svg').length,
    d.querySelectorAll('.scatterlayer .trace, .barlayer .trace, .heatmaplayer .hm').length])"""
#: True when every plot div has been drawn.
READY = """document.querySelectorAll('.plotly-graph-div').length > 0 &&
    [...document.querySelectorAll('.plotly-graph-div')].every(d => d._fullLayout && d.querySelector('.main-svg'))"""


@pytest.fixture(scope="module")
def chromium():
    reason = unavailable()
    if reason:
        pytest.skip(reason)
    with Browser(timeout=30.0) as b:
        yield b


def drawn(b: Browser, page) -> list[list]:
    """Load ``page``; every plot drawn and no error reported by the page or the browser."""
    t0 = time.perf_counter()
    b.errors.clear()
    b.load(page)
    assert b.wait_for(READY), f"{page.name}: not every plot was drawn in {b.timeout:g} s"
    plots = b.evaluate(DRAWN)
    assert b.errors == [], b.errors
    for ident, svgs, traces in plots:
        assert svgs > 0 and traces > 0, (page.name, ident, svgs, traces)
    assert time.perf_counter() - t0 < 30.0
    return plots


def test_report_page_in_chromium(chromium, arm_report, trip_report):
    for page in (arm_report, trip_report):
        plots = drawn(chromium, page)
        assert [p[0] for p in plots] == ["report-timeseries"] and plots[0][2] >= 9
    # the phases and the stop are drawn as shapes of the figure
    assert chromium.evaluate("document.querySelectorAll('#report-timeseries .shapelayer path').length") >= 5


def test_bench_and_study_pages_in_chromium(chromium, bench_page, section4_page):
    _, page, _ = bench_page
    assert [p[0] for p in drawn(chromium, page)] == ["bench-rms", "bench-max", "bench-speed"]
    _, page = section4_page
    assert len(drawn(chromium, page)) == 10


def test_the_browser_driver_sees_a_broken_page(chromium, tmp_path):
    """What the tests above rely on: an exception, console.error and a failed load are reported."""
    page = tmp_path / "broken.html"
    page.write_text("<!DOCTYPE html><html><body><img src='missing.png'>"
                    "<script>console.error('boom'); no_such_function();</script></body></html>")
    chromium.errors.clear()
    chromium.load(page)
    chromium.wait_for("document.readyState === 'complete'")
    errors = " | ".join(chromium.errors)
    assert "console.error: boom" in errors and "no_such_function" in errors and "missing.png" in errors, errors
    assert chromium.evaluate(READY) is False
