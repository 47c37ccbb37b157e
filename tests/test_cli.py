"""The command line: every command, its outputs, and its JSON keys."""

from __future__ import annotations

import json

from forcetrack.analysis.metrics import METRIC_KEYS
from forcetrack.cli import main


def test_run_axis_scenario_writes_figure_log_and_json(tmp_path, capsys, example_path):
    js = tmp_path / "run.json"
    assert main(["run", str(example_path), "--out", str(tmp_path / "o"), "--json", str(js),
                 "--set", "run.duration=1.0"]) == 0
    out = capsys.readouterr().out
    assert "force_error_rms" in out
    data = json.loads(js.read_text())
    assert set(METRIC_KEYS) <= set(data["metrics"])
    assert data["config"]["controller"]["K_r"] == 0.6 and data["config"]["run"]["duration"] == 1.0
    png = tmp_path / "o" / "paper-curved-case2.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    from forcetrack.log import read_log

    log = read_log(tmp_path / "o" / "paper-curved-case2.mcap")  # the same log writer as the arm's
    assert len(log["t"]) == 500 and {"X_e", "F_true", "K_star"} <= set(log)


def test_simulate_json_plot_and_set(example_path, tmp_path, capsys):
    js, png = tmp_path / "a.json", tmp_path / "a.png"
    code = main(["simulate", str(example_path), "--set", "controller.law=admittance", "--set",
                 "run.duration=2", "--json", str(js), "--plot", str(png)])
    assert code == 0
    data = json.loads(js.read_text())
    assert data["metrics"]["stiffness_estimate"] is None  # admittance has no estimate
    assert data["config"]["controller"]["law"] == "admittance" and data["scenario"] == "paper-curved-case2"
    assert png.stat().st_size > 10_000
    code = main(["simulate", str(example_path), "--plot", str(tmp_path / "a.jpg")])
    assert code == 2 and "must be a .png" in capsys.readouterr().err


def test_stability_json_keys(example_path, tmp_path):
    js = tmp_path / "s.json"
    assert main(["stability", str(example_path), "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    for key in ("stable", "paper_poles", "closed_loop_poles", "phi_range"):
        assert key in data
    assert data["stable"] is True
    assert len(data["paper_poles"]) == 2
    js2 = tmp_path / "u.json"
    assert main(["stability", str(example_path), "--json", str(js2), "--set", "environment.K_e=2e6"]) == 0
    assert json.loads(js2.read_text())["stable"] is False


def test_reproduce_section4_cli(tmp_path, capsys, monkeypatch):
    """The command's wiring: the named REPRODUCTION.md and the ten figures (1 s runs; the study's
    full runs are tests/test_section4.py's, its default output folder tests/test_cli_outputs.py's)."""
    import functools

    from forcetrack.experiments import section4 as s4

    monkeypatch.setattr(s4, "reproduce_section4", functools.partial(s4.reproduce_section4, duration=1.0))
    repro = tmp_path / "REPRODUCTION.md"
    assert main(["reproduce", "section4", "--out", str(tmp_path / "s4"), "--reproduction", str(repro)]) == 0
    assert "<!-- section4:begin -->" in repro.read_text()
    assert len(list((tmp_path / "s4").glob("fig*.png"))) == 10
    assert main(["reproduce", "section9"]) == 2


def test_schema_lists_every_key(capsys):
    assert main(["schema"]) == 0
    out = capsys.readouterr().out
    assert "controller.K_e_nominal" in out and "run.steady_state_from" in out
