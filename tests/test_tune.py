"""forcetrack tune: gains that minimise the force error under the loop's stability margins.

The result is checked against the library's own independent paths: the best gains re-run with
``forcetrack simulate --set`` give the reported error exactly, and ``stability_report`` gives them
the reported margins; a stricter margin moves the optimum to a more damped B_r; the seed decides
everything. Runs are short (run.duration 1-2 s) and budgets small.
"""

from __future__ import annotations

import json
import math

import pytest

import forcetrack as ft
from forcetrack.cli import main
from forcetrack.errors import ForcetrackError
from forcetrack.tuning import default_range, parse_keys, parse_range, tune

SHORT = {"run.duration": 2.0}


def _case2(**over):
    return ft.load_scenario("paper-curved-case2", {**SHORT, **over})


def test_tuned_gains_beat_the_scenarios_own_meet_the_margins_and_reproduce(tmp_path, capsys):
    js, out = tmp_path / "tune.json", tmp_path / "o"
    code = main(["tune", "paper-curved-case2", "--set", "run.duration=2", "--keys", "controller.B_r",
                 "--min-phase-margin", "30", "--trials", "16", "--json", str(js), "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    doc = json.loads(js.read_text())
    assert doc["command"] == "tune" and doc["scenarios"] == ["paper-curved-case2"]
    assert doc["trials_evaluated"] == 16 == len(doc["trials"])
    best = doc["best"]
    B = best["values"]["controller.B_r"]
    assert f"{B:.6g}" in printed and f"{doc['feasible']} feasible" in printed

    # the scenario's own gains, run on their own: the baseline trial's error, and the best is no worse
    own = ft.simulate(_case2()).metrics["force_error_rms"]
    assert doc["baseline"]["values"] == {"controller.B_r": 40.0}
    assert doc["baseline"]["force_error_rms"] == pytest.approx(own, rel=1e-12)
    assert best["force_error_rms"] <= own
    # the best is the least error among the feasible trials, and infeasible trials did better: the
    # margin is what held the optimum back
    feas = [t for t in doc["trials"] if t["feasible"]]
    assert best["force_error_rms"] == min(t["force_error_rms"] for t in feas)
    assert any(not t["feasible"] and t["force_error_rms"] < best["force_error_rms"] for t in doc["trials"])

    # the margins, from the full stability report of the tuned scenario
    rep = ft.stability_report(_case2(**{"controller.B_r": B}))
    assert rep["stable"] and rep["phase_margin_deg"] >= 30.0 and rep["gain_margin_db"] >= 6.0
    assert best["phase_margin_deg"] == pytest.approx(rep["phase_margin_deg"], rel=1e-9)
    assert best["gain_margin_db"] == pytest.approx(rep["gain_margin_db"], rel=1e-9)

    # forcetrack simulate with the printed value reproduces the reported error
    sj = tmp_path / "sim.json"
    assert main(["simulate", "paper-curved-case2", "--set", "run.duration=2", "--set", f"controller.B_r={B:.6g}",
                 "--json", str(sj)]) == 0
    assert json.loads(sj.read_text())["metrics"]["force_error_rms"] == pytest.approx(best["force_error_rms"],
                                                                                      rel=1e-12)
    assert f"forcetrack simulate paper-curved-case2 --set run.duration=2 --set controller.B_r={B:.6g}" in printed

    png, page = out / "tune.png", out / "tune.html"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert 'id="pm"' in page.read_text(encoding="utf-8")


def test_every_trials_feasibility_follows_its_margins():
    lagged = _case2(**{"name": "lagged", "robot.servo_lag": 0.004, "robot.delay_steps": 1,
                       "sensor.noise_std": 0.05, "run.duration": 1.0})
    r = tune([_case2(**{"run.duration": 1.0}), lagged], ["controller.B_r", "controller.K_r"],
             {"controller.B_r": (5.0, 400.0)}, objective="max", min_phase_margin=40.0, min_gain_margin_db=6.0,
             trials=8, seed=3)
    assert len(r.trials) == 8 and r.baseline is not None and r.baseline.index == 0
    assert any(not t.stable for t in r.trials)  # the lagged loop is unstable at low B_r
    for t in r.trials:
        ms = list(t.margins.values())
        ok = all(m["stable"] and m["phase_margin_deg"] >= 40.0 and m["gain_margin_db"] >= 6.0 for m in ms)
        assert t.feasible == ok, t.why
        assert t.phase_margin_deg == min(m["phase_margin_deg"] for m in ms)
        assert t.objective == max(t.errors.values())  # objective "max": the worst scenario
        assert 5.0 <= t.values["controller.B_r"] <= 400.0 and 0.06 <= t.values["controller.K_r"] <= 6.0
    # the scenarios' own gains: short of both margins with the lag, so infeasible, and said why
    assert not r.baseline.feasible and r.baseline.stable
    assert "lagged: phase margin 13.85 deg < 40 deg" in r.baseline.why and "lagged: gain margin" in r.baseline.why
    # with sensor noise too, a trial's error is that of the scenario run alone (the same realisation)
    assert r.baseline.errors["lagged"] == pytest.approx(ft.simulate(lagged).metrics["force_error_rms"], rel=1e-12)


def test_a_stricter_phase_margin_moves_the_optimum_to_more_damping():
    sc = _case2()
    loose = tune([sc], "controller.B_r", min_phase_margin=30.0, trials=16)
    strict = tune([sc], "controller.B_r", min_phase_margin=60.0, trials=16)
    Bl, Bs = loose.best.values["controller.B_r"], strict.best.values["controller.B_r"]
    assert Bs > 1.3 * Bl
    assert strict.best.phase_margin_deg >= 60.0 > loose.best.phase_margin_deg >= 30.0
    assert strict.best.objective > loose.best.objective  # on this part, damping costs error


def test_the_seed_decides_everything():
    sc = _case2(**{"run.duration": 1.0, "sensor.noise_std": 0.05})
    a, b = (tune([sc], ["controller.B_r", "controller.K_r"], trials=6, seed=7).to_dict() for _ in range(2))
    c = tune([sc], ["controller.B_r", "controller.K_r"], trials=6, seed=8).to_dict()
    a.pop("wall_time"), b.pop("wall_time")
    assert a == b
    assert [t["values"] for t in c["trials"]][1:] != [t["values"] for t in a["trials"]][1:]
    assert [len(tune([sc], "controller.B_r", trials=n).trials) for n in (1, 2, 5)] == [1, 2, 5]


def test_no_feasible_trial_exits_1_and_shows_the_nearest(tmp_path, capsys):
    js = tmp_path / "t.json"
    code = main(["tune", "paper-curved-case2", "--set", "run.duration=1", "--min-phase-margin", "120",
                 "--trials", "4", "--json", str(js), "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    assert code == 1
    assert "0 feasible" in cap.out and "nearest to feasible" in cap.out
    assert cap.err.strip().splitlines()[-1].startswith("forcetrack: tune: no trial of 4 meets phase margin >= 120")
    doc = json.loads(js.read_text())
    assert doc["best"] is None and doc["feasible"] == 0
    assert "phase margin" in doc["best_infeasible"]["why"] and (tmp_path / "o" / "tune.png").is_file()


@pytest.mark.parametrize("args, says", [
    (["--keys", "controller.foo"], "--keys controller.foo: not a [controller] key"),
    (["--keys", "K_r"], "--keys K_r: tune varies [controller] gains only"),
    (["--keys", "controller.compensation"], "controller.compensation: not numeric (true or false)"),
    (["--keys", "controller.law"], "controller.law: not numeric"),
    (["--keys", "controller.F_d"], "controller.F_d: the desired force"),
    (["--keys", "controller.jung_sigma"], "not a key of law 'oiac'"),
    (["--keys", "controller.B_r,controller.B_r"], "controller.B_r: given twice"),
    (["--range", "controller.B_r=10"], "must be KEY=LO:HI"),
    (["--range", "controller.B_r=a:400"], "LO and HI must be numbers"),
    (["--range", "controller.B_r=400:10"], "LO = 400 must be below HI = 10"),
    (["--range", "controller.B_r=0:10:log"], "a log scale needs LO > 0"),
    (["--range", "controller.B_r=-1:10"], "controller.B_r = -1.0: must be a number >= 0"),
    (["--range", "controller.K_r=1:2"], "--range controller.K_r: not one of --keys"),
    (["--range", "controller.B_r=1:2", "--range", "controller.B_r=1:3"], "given twice"),
    (["--keys", "controller.filter_cutoff"], "no default range around a value <= 0"),
    (["--trials", "0"], "trials = 0: must be a whole number >= 1"),
    (["--min-phase-margin", "180"], "must be >= 0 and < 180 deg"),
    (["--min-gain-margin-db", "nan"], "must be a finite number >= 0 dB"),
])
def test_bad_input_is_one_line_exit_2(args, says, tmp_path, capsys):
    code = main(["tune", "paper-curved-case2", *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and says in err[0], err
    assert not (tmp_path / "o").exists()


def test_an_arm_scenario_is_tuned_with_its_measured_servo(tmp_path, capsys):
    """On the arm each candidate is a MuJoCo run (the same seed for all) and its margins are the
    check before moving's: the loop with the servo its step test measures. The best reruns to the
    same error with forcetrack simulate, and its margins are arm_stability_report's."""
    from forcetrack.analysis.servo import arm_stability_report

    js = tmp_path / "tune.json"
    code = main(["tune", "paper-ur5e-curved", "--set", "run.duration=1.5", "--keys", "controller.B_r",
                 "--range", "controller.B_r=100:2000", "--min-phase-margin", "30", "--trials", "4",
                 "--json", str(js), "--out", str(tmp_path / "o")])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(js.read_text())
    best = doc["best"]
    B = best["values"]["controller.B_r"]
    sc = ft.load_scenario("paper-ur5e-curved", {"run.duration": 1.5, "controller.B_r": B})
    assert ft.simulate(sc).metrics["force_error_rms"] == best["force_error_rms"]
    rep = arm_stability_report(sc)
    assert rep["phase_margin_deg"] == pytest.approx(best["phase_margin_deg"], rel=1e-9)
    assert rep["phase_margin_deg"] >= 30.0 and rep["gain_margin_db"] >= 6.0
    low = [t for t in doc["trials"] if t["phase_margin_deg"] is not None and t["phase_margin_deg"] < 30.0]
    assert low and all(not t["feasible"] and "phase margin" in t["why"] for t in low)


def test_laws_without_analysis_are_refused(tmp_path, capsys):
    csv = tmp_path / "surface.csv"
    csv.write_text("0,0\n0.5,0.001\n1,0\n")
    code = main(["tune", "paper-curved-case2", "--set", "controller.law=lee-buss", "--set", "surface.profile=samples",
                 "--set", "surface.reference_profile=samples", "--set", f"surface.samples={csv}",
                 "--set", "run.duration=0.5", "--trials", "2", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "no candidate's loop can be analysed" in err[-1] and "lee-buss" in err[-1]


def test_ranges_and_keys_parse():
    assert parse_keys("controller.B_r, controller.K_r") == ["controller.B_r", "controller.K_r"]
    assert parse_range("controller.B_r=10:400") == ("controller.B_r", 10.0, 400.0, None)
    assert parse_range("controller.filter_cutoff=0:50:lin") == ("controller.filter_cutoff", 0.0, 50.0, False)
    assert default_range("controller.B_r", [40.0]) == (4.0, 400.0)
    assert default_range("controller.K_r", [0.6, 1.0]) == (0.06, 10.0)
    lo, hi = default_range("controller.rls_lambda", [0.995])  # within the schema's [0.9, 1]
    assert (lo, hi) == (0.9, 1.0)
    with pytest.raises(ForcetrackError, match="LO = 3 must be below HI = 3"):
        parse_range("controller.B_r=3:3")
    with pytest.raises(ForcetrackError, match="finite"):
        parse_range("controller.B_r=1:inf")
    r = tune([_case2(**{"run.duration": 0.5})], "controller.B_r", {"controller.B_r": (0.0, 100.0)}, trials=3)
    assert not r.ranges[0].log and all(0.0 <= t.values["controller.B_r"] <= 100.0 for t in r.trials)
    assert all(math.isclose(v, float(f"{v:.6g}")) for t in r.trials for v in t.values.values())
