"""``forcetrack sweep`` (issue 12): the grids and random draws, an axis sweep's Parquet and CSV whose
every row is the run alone (per-member seeds, to the last bit), resume after a kill, an arm sweep on
worker processes, Ray equal to local, and every bad input refused in one line (exit 2)."""

from __future__ import annotations

import csv
import itertools
import json
import shlex
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

import forcetrack as ft
from forcetrack.cli import main
from forcetrack.errors import SafetyStop
from forcetrack.sweep import (AXIS_METRICS, ARM_METRICS, SAFETY_COLUMNS, SweepError, member_seed, parse_grid,
                              plan_sweep, run_sweep)

AXIS = "paper-curved-case2"
SHORT = {"run.duration": 0.5}


def _axis(**ov):
    return ft.load_scenario(AXIS, {**SHORT, **ov})


def _table(path):
    return pq.read_table(path).to_pydict()


def _one(sc):
    """A scenario's metrics and verdict run alone (a stop: what it measured up to there)."""
    try:
        r = ft.simulate(sc)
    except SafetyStop as exc:
        r = exc.partial
    return r.metrics, r.safety


# --- the members -------------------------------------------------------------------------------

def test_grid_ranges_and_lists_parse_into_their_points():
    a = parse_grid("controller.B_r=20:160:8")
    assert a.key == "controller.B_r" and np.array_equal(a.grid_values(), np.linspace(20, 160, 8))
    assert list(parse_grid("sensor.noise_std=0,0.05,0.1").grid_values()) == [0.0, 0.05, 0.1]
    assert list(parse_grid("controller.B_r=160:20:3").grid_values()) == [160.0, 90.0, 20.0]  # a > b: descending
    assert list(parse_grid("controller.B_r=40:40:1").grid_values()) == [40.0]
    d = parse_grid("robot.delay_steps=0:4:5")
    assert d.integer and d.grid_values().dtype.kind == "i" and list(d.grid_values()) == [0, 1, 2, 3, 4]
    assert list(parse_grid("run.seed=3,1").grid_values()) == [3, 1]


def test_several_grids_give_their_cartesian_product_last_key_fastest():
    plan = plan_sweep(_axis(), ["controller.B_r=20:60:3", "sensor.noise_std=0,0.1"])
    assert plan.n == 6
    v = plan.values(np.arange(6))
    expect = list(itertools.product([20.0, 40.0, 60.0], [0.0, 0.1]))
    assert list(zip(v["controller.B_r"], v["sensor.noise_std"])) == expect
    assert list(v["run.seed"]) == [member_seed(0, m) for m in range(6)] == list(range(6))
    assert list(plan_sweep(_axis(), ["controller.B_r=20:60:3"], seed=2).values(np.arange(2))["run.seed"]) == \
        [2 * 2 ** 32, 2 * 2 ** 32 + 1]
    common = plan_sweep(_axis(**{"run.seed": 9}), ["controller.B_r=20:60:3"], common_noise=True)
    assert list(common.values(np.arange(3))["run.seed"]) == [9, 9, 9]


def test_random_draws_stay_in_their_ranges_and_repeat_from_the_seed():
    grids = ["controller.B_r=20:160", "sensor.noise_std=0,0.05,0.1", "robot.delay_steps=0:3:4"]
    a = plan_sweep(_axis(), grids, random=500, seed=7).values(np.arange(500))
    b = plan_sweep(_axis(), grids, random=500, seed=7).values(np.arange(500))
    c = plan_sweep(_axis(), grids, random=500, seed=8).values(np.arange(500))
    assert all(np.array_equal(a[k], b[k]) for k in a) and not np.array_equal(a["controller.B_r"], c["controller.B_r"])
    assert a["controller.B_r"].min() >= 20 and a["controller.B_r"].max() <= 160
    assert set(a["sensor.noise_std"]) == {0.0, 0.05, 0.1} and set(a["robot.delay_steps"]) == {0, 1, 2, 3}
    assert a["robot.delay_steps"].dtype.kind == "i"
    part = plan_sweep(_axis(), grids, random=500, seed=7).values(np.arange(100, 110))  # any member on its own
    assert np.array_equal(part["controller.B_r"], a["controller.B_r"][100:110])


# --- the per-member seeds of simulate_batch ---------------------------------------------------------

def test_a_batch_member_is_not_its_run_alone_without_seeds_and_is_with_them():
    """The finding behind the sweep's seeds: a batch draws every member's noise from one generator,
    so member i's noise is not the run alone's; with seeds=..., member i is its run alone, to the bit."""
    sc = _axis(**{"sensor.noise_std": 0.05})
    B, N, A, seeds = [20.0, 40.0, 80.0], [0.05, 0.0, 0.1], [0.025, 0.0, 0.01], [7, 3, 2 ** 32 + 5]
    old = ft.simulate_batch(sc, {"controller.B_r": B})
    alone = ft.simulate(sc.with_overrides({"controller.B_r": 20.0}))
    assert old.member(0).metrics["force_error_rms"] != alone.metrics["force_error_rms"]
    b = ft.simulate_batch(sc, {"controller.B_r": B, "sensor.noise_std": N, "sensor.accuracy": A}, seeds=seeds)
    for i in range(3):
        assert b.scenario(i).run.seed == seeds[i]
        m, _ = _one(b.scenario(i))
        assert b.member(i).metrics == m
    with pytest.raises(ft.ScenarioError, match="seeds must be 3 whole numbers"):
        ft.simulate_batch(sc, {"controller.B_r": B}, seeds=[1, 2])
    with pytest.raises(ft.ScenarioError, match="give one"):
        ft.simulate_batch(sc, {"controller.B_r": B}, seeds=[1, 2, 3], common_noise=True)


def test_a_member_the_supervisor_stops_in_a_batch_is_the_stopped_run_alone():
    sc = _axis(**{"run.duration": 1.0, "sensor.noise_std": 0.05, "safety.speed_max": 5.0, "safety.accel_max": 1e4,
                  "safety.clamp_fraction": 1.0})
    b = ft.simulate_batch(sc, {"safety.force_max": [200.0, 65.0]}, seeds=[1, 2])
    assert list(b.safety["stopped"]) == [False, True]
    m, v = _one(b.scenario(1))
    assert b.member(1).metrics == m and v["rule"] == "force_max" and v["t"] == b.member(1).safety["t"]


# --- an axis sweep ------------------------------------------------------------------------------

GRID = ["controller.B_r=30:150:5", "sensor.noise_std=0,0.05,0.1", "controller.K_r=0.6,1.2,2.0"]  # 45 members


@pytest.fixture(scope="module")
def axis_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("axis") / "sw"
    plan = plan_sweep(_axis(), GRID, source=AXIS, sets=["run.duration=0.5"])
    res = run_sweep(plan, out, chunk=10)
    return plan, res, out


def test_an_axis_sweep_writes_parquet_and_csv_with_a_row_a_member(axis_sweep):
    plan, res, out = axis_sweep
    assert res.members == res.done == 45 and res.skipped == 0
    cols = ["member", "controller.B_r", "sensor.noise_std", "controller.K_r", "run.seed", *AXIS_METRICS,
            *SAFETY_COLUMNS]
    t = _table(out / "results.parquet")
    assert list(t) == cols and t["member"] == list(range(45)) and t["run.seed"] == list(range(45))
    assert len(list((out / "parts").glob("part-*.parquet"))) == 5  # 45 members in chunks of 10
    with (out / "results.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == cols and len(rows) == 45
    for r, m in zip(rows, t["member"]):
        assert int(r["member"]) == m
        assert float(r["force_error_rms"]) == t["force_error_rms"][m]  # the CSV's floats round-trip
    v = plan.values(np.arange(45))
    assert t["controller.B_r"] == list(v["controller.B_r"]) and t["controller.K_r"] == list(v["controller.K_r"])
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["command"] == "sweep" and doc["definition"]["scenario"]["run"]["duration"] == 0.5
    assert doc["definition"]["members"] == 45 and doc["columns"] == cols
    best = min(range(45), key=lambda i: t["force_error_rms"][i])
    assert res.best["member"] == best


def test_every_axis_row_is_its_run_alone_to_the_last_bit(axis_sweep):
    plan, _, out = axis_sweep
    t = _table(out / "results.parquet")
    for i in range(45):
        sc = _axis(**{k: t[k][i] for k in ["controller.B_r", "sensor.noise_std", "controller.K_r", "run.seed"]})
        m, v = _one(sc)
        assert {k: t[k][i] for k in AXIS_METRICS} == {k: m[k] for k in AXIS_METRICS}, i
        assert t["stopped"][i] is bool(v["stopped"]) and t["clamps"][i] == v["clamps"]


def test_random_rows_rerun_with_forcetrack_simulate_give_the_same_metrics(axis_sweep, tmp_path, capsys):
    plan, _, out = axis_sweep
    t = _table(out / "results.parquet")
    for i in np.random.default_rng(1).choice(45, 3, replace=False):
        row = {k: t[k][int(i)] for k in t}
        cmd = shlex.split(plan.reproduce(row))
        assert cmd[:2] == ["forcetrack", "simulate"] and f"run.seed={row['run.seed']}" in cmd
        js = tmp_path / f"m{i}.json"
        assert main(cmd[1:] + ["--json", str(js)]) == 0
        got = json.loads(js.read_text())["metrics"]
        assert {k: got[k] for k in AXIS_METRICS} == {k: row[k] for k in AXIS_METRICS}


def test_structural_keys_run_one_batch_per_group_and_each_row_is_its_run_alone(tmp_path):
    grids = ["robot.delay_steps=0,1", "run.duration=0.3,0.4", "controller.B_r=40,80", "sensor.noise_std=0.05"]
    plan = plan_sweep(_axis(), grids)
    res = run_sweep(plan, tmp_path / "sw", chunk=3)
    t = _table(tmp_path / "sw" / "results.parquet")
    assert res.done == 8 and t["member"] == list(range(8))
    assert len(list((tmp_path / "sw" / "parts").glob("*.parquet"))) == 4  # four groups of two
    for i in range(8):
        m, _ = _one(_axis(**{k: t[k][i] for k in ["robot.delay_steps", "run.duration", "controller.B_r",
                                                   "sensor.noise_std", "run.seed"]}))
        assert {k: t[k][i] for k in AXIS_METRICS} == {k: m[k] for k in AXIS_METRICS}


def test_common_noise_gives_every_member_the_scenarios_seed(tmp_path):
    sc = _axis(**{"sensor.noise_std": 0.05, "run.seed": 4})
    run_sweep(plan_sweep(sc, ["controller.B_r=40,80"], common_noise=True), tmp_path / "sw")
    t = _table(tmp_path / "sw" / "results.parquet")
    assert t["run.seed"] == [4, 4]
    m, _ = _one(sc.with_overrides({"controller.B_r": 80.0}))
    assert t["force_error_rms"][1] == m["force_error_rms"]


def test_a_killed_sweep_resumes_skipping_what_is_done_and_ends_as_one_that_was_not(tmp_path, axis_sweep):
    plan = plan_sweep(_axis(), GRID, source=AXIS, sets=["run.duration=0.5"])
    out = tmp_path / "sw"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(plan, out, chunk=10, _stop_after=2)  # as a kill after two tasks
    assert len(list((out / "parts").glob("part-*.parquet"))) == 2 and not (out / "results.parquet").exists()
    with (out / "results.csv").open("a") as fh:  # what a kill can leave: a cut CSV line, a part half written
        fh.write("20,30.0,0.0")
    (out / "parts" / "part-00003.parquet.tmp").write_bytes(b"PAR1 cut")
    res = run_sweep(plan_sweep(_axis(), GRID, source=AXIS, sets=["run.duration=0.5"]), out, chunk=7)
    assert res.skipped == 20 and res.done == 25 and res.members == 45
    assert pq.read_table(out / "results.parquet").equals(pq.read_table(axis_sweep[2] / "results.parquet"))
    with (out / "results.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(int(r["member"]) for r in rows) == list(range(45))
    again = run_sweep(plan_sweep(_axis(), GRID), out)
    assert again.done == 0 and again.skipped == 45


def test_the_cli_sweeps_prints_the_summary_and_refuses_other_arguments_in_the_same_folder(tmp_path, capsys):
    out = str(tmp_path / "sw")
    args = ["sweep", AXIS, "--set", "run.duration=0.3", "--grid", "controller.B_r=40:80:3", "--out", out]
    assert main(args) == 0
    cap = capsys.readouterr()
    assert "3 members: 3 run now, 0 skipped" in cap.out and "best member by force_error_rms" in cap.out
    assert "forcetrack simulate paper-curved-case2 --set run.duration=0.3 --set controller.B_r=" in cap.out
    assert f"wrote {out}/results.parquet" in cap.err and f"wrote {out}/results.csv" in cap.err
    assert main(args) == 0 and "0 run now, 3 skipped" in capsys.readouterr().out
    assert main(args[:-2] + ["--grid", "sensor.noise_std=0,0.1", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds another sweep" in err and "grid" in err


# --- an arm sweep on worker processes, and Ray ---------------------------------------------------

ARM = "paper-ur5e-curved"
ARM_GRID = ["controller.B_r=400,500"]


@pytest.fixture(scope="module")
def arm_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("arm") / "sw"
    res = run_sweep(plan_sweep(ft.load_scenario(ARM, {"run.duration": 0.6}), ARM_GRID), out, jobs=2)
    return res, out


def test_an_arm_sweep_on_two_workers_is_each_run_alone(arm_sweep):
    res, out = arm_sweep
    t = _table(out / "results.parquet")
    assert res.done == 2 and list(t) == ["member", "controller.B_r", "run.seed", *ARM_METRICS, *SAFETY_COLUMNS]
    assert t["controller.B_r"] == [400.0, 500.0] and t["refused"] == ["", ""]
    m, _ = _one(ft.load_scenario(ARM, {"run.duration": 0.6, "controller.B_r": 500.0, "run.seed": 1}))
    assert {k: t[k][1] for k in AXIS_METRICS} == {k: m[k] for k in AXIS_METRICS}  # real_time_factor aside
    assert t["force_true_max"][0] > 5.0 and t["real_time_factor"][0] > 0


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    ray = pytest.importorskip("ray", reason="ray is not installed: pip install 'forcetrack[cluster]'")
    import tempfile

    import shutil

    tmp = tempfile.mkdtemp(prefix="ft-ray-t")  # short: Ray's socket paths must fit 107 bytes
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning", _temp_dir=tmp)
    yield ray
    ray.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)


def test_ray_gives_the_axis_sweep_of_local_to_the_last_bit(local_ray, axis_sweep, tmp_path):
    out = tmp_path / "ray"
    res = run_sweep(plan_sweep(_axis(), GRID, source=AXIS, sets=["run.duration=0.5"]), out, engine="ray", chunk=10)
    assert res.done == 45
    assert pq.read_table(out / "results.parquet").equals(pq.read_table(axis_sweep[2] / "results.parquet"))


def test_ray_gives_the_arm_sweep_of_local_to_the_last_bit(local_ray, arm_sweep, tmp_path):
    out = tmp_path / "ray"
    run_sweep(plan_sweep(ft.load_scenario(ARM, {"run.duration": 0.6}), ARM_GRID), out, engine="ray")
    a, b = _table(out / "results.parquet"), _table(arm_sweep[1] / "results.parquet")
    assert {k: v for k, v in a.items() if k != "real_time_factor"} == \
        {k: v for k, v in b.items() if k != "real_time_factor"}


# --- bad input: one line, exit 2 -----------------------------------------------------------------

@pytest.mark.parametrize("args, says", [
    (["--grid", "controller.B_rr=1:2:3"], "controller.B_rr: unknown key"),
    (["--grid", "control.B_r=1:2:3"], "not a scenario key"),
    (["--grid", "controller.law=oiac,admittance"], "not a numeric key"),
    (["--grid", "controller.compensation=true,false"], "not a numeric key (true or false)"),
    (["--grid", "controller.B_r=20:160:0"], "n = 0 must be a whole number >= 1"),
    (["--grid", "controller.B_r=20:160:x"], "n = 'x' must be a whole number"),
    (["--grid", "controller.B_r=20:160:1"], "n = 1 is one point"),
    (["--grid", "controller.B_r=20:20:3"], "a = b gives 3 copies"),
    (["--grid", "controller.B_r=20:160"], "a grid needs a:b:n"),
    (["--grid", "controller.B_r=abc:160:3"], "'abc' is not a finite number"),
    (["--grid", "controller.B_r="], "controller.B_r=: empty"),
    (["--grid", "controller.B_r=20,,40"], "an empty value in the list"),
    (["--grid", "controller.B_r"], "not of the form KEY=a:b:n"),
    ([], "no --grid"),
    (["--random", "5"], "no --grid"),
    (["--grid", "controller.B_r=20:160", "--random", "0"], "--random 0: must be a whole number >= 1"),
    (["--grid", "controller.B_r=-10:160:3"], "controller.B_r = -10.0: must be a number >= 0"),
    (["--grid", "controller.B_r=20,40", "--grid", "controller.B_r=1,2"], "given twice"),
    (["--grid", "robot.delay_steps=0:3:3"], "not whole at every point"),
    (["--grid", "robot.delay_steps=0.5,1"], "is a whole number"),
    (["--grid", "controller.B_r=20:160:1000001"], "1000001 members on the axis: more than 1,000,000 needs --yes"),
    (["--grid", "controller.B_r=20:40:3", "--address", "h:6379"], "give --engine ray with it"),
    (["--grid", "controller.B_r=20:40:3", "--jobs", "0"], "--jobs 0"),
    (["--grid", "controller.B_r=20:40:3", "--chunk", "0"], "--chunk 0"),
    (["--grid", "controller.B_r=20:40:3", "--seed", "-1"], "--seed -1"),
    (["--grid", "run.seed=1,2", "--common-noise"], "give one"),
    (["--grid", "workpiece.radius=0.2,0.3"], "applies to the arm plants"),
])
def test_bad_input_is_one_line_and_exit_2(args, says, tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", AXIS, *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("forcetrack: ") and says in err, err
    assert not out.exists()  # refused before anything is written


def test_more_than_10000_arm_members_need_yes(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", ARM, "--grid", "controller.B_r=400:600:10001", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "10001 members on the arm: more than 10,000 needs --yes" in err
    plan = plan_sweep(ft.load_scenario(ARM), ["controller.B_r=400:600:10001"], yes=True)
    assert plan.n == 10001


def test_a_folder_of_other_files_and_ray_missing_are_refused_in_one_line(tmp_path, capsys, monkeypatch):
    out = tmp_path / "full"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["sweep", AXIS, "--grid", "controller.B_r=20:40:3", "--out", str(out)]) == 2
    assert "is not empty and holds no sweep.json" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ray", None)  # as where ray is not installed
    new = tmp_path / "new"
    assert main(["sweep", AXIS, "--grid", "controller.B_r=20:40:3", "--engine", "ray", "--out", str(new)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'forcetrack[cluster]'" in err and not new.exists()


def test_a_combination_the_scenario_refuses_is_a_refused_row_not_a_silent_run(tmp_path):
    """Each key's values pass on their own, and the box's corners; a member the cross-checks refuse
    (here F_d at or above a non-zero sensor.range, which is off at 0) is recorded as refused, with the
    reason, and the others run."""
    sc = _axis(**{"controller.F_d": 30.0})
    res = run_sweep(plan_sweep(sc, ["controller.F_d=30,50", "sensor.range=0,40,100"]), tmp_path / "sw")
    t = _table(tmp_path / "sw" / "results.parquet")
    assert res.refused == 1 and t["refused"][:4] == [""] * 4 and "sensor.range = 40 N" in t["refused"][4]
    assert t["force_error_rms"][4] is None and t["force_error_rms"][5] is not None
    with pytest.raises(ft.ScenarioError, match="sensor.range"):  # a corner that fails: refused before running
        plan_sweep(sc, ["controller.F_d=30,50", "sensor.range=0,40"])


def test_the_cross_checked_keys_are_every_numeric_key_the_scenarios_cross_checks_read():
    """A task validates only the combinations of CROSS_CHECKED (each key's bounds are checked on its
    extremes first): a new cross-check on another key must add it there, or this fails."""
    import ast
    import inspect
    import textwrap

    from forcetrack.scenario import Scenario, _SECTIONS
    from forcetrack.sweep import CROSS_CHECKED, _key_kind

    src = textwrap.dedent(inspect.getsource(Scenario._cross_checks))
    attrs = {n.attr for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Attribute)}
    read = set()
    for sec, model in _SECTIONS.items():
        for name in model.model_fields:
            try:
                _key_kind(f"{sec}.{name}")
            except SweepError:
                continue
            if name in attrs and sec in attrs:
                read.add(f"{sec}.{name}")
    assert read == CROSS_CHECKED


def test_a_member_the_axis_check_refuses_alone_reruns_with_allow_unstable_to_the_bit(tmp_path):
    """A sweep does not run the axis's check before moving (a batch maps both sides of the border):
    the row of an unstable loop is what `forcetrack simulate` gives with safety.allow_unstable."""
    sc = _axis(**{"robot.delay_steps": 3, "robot.servo_lag": 0.01, "sensor.noise_std": 0.05})
    run_sweep(plan_sweep(sc, ["controller.B_r=40,80"]), tmp_path / "sw")
    t = _table(tmp_path / "sw" / "results.parquet")
    with pytest.raises(ft.ScenarioError, match="stability check"):
        ft.simulate(sc.with_overrides({"controller.B_r": 40.0, "run.seed": 0}))
    m, _ = _one(sc.with_overrides({"controller.B_r": 40.0, "run.seed": 0, "safety.allow_unstable": True}))
    assert {k: t[k][0] for k in AXIS_METRICS} == {k: m[k] for k in AXIS_METRICS}


@pytest.mark.slow
def test_a_sweep_killed_with_sigkill_keeps_its_finished_parts_and_resumes(tmp_path, axis_sweep):
    import signal
    import subprocess
    import time

    out = tmp_path / "sw"
    grids = [x for g in GRID for x in ("--grid", g)]
    cmd = [sys.executable, "-m", "forcetrack", "sweep", AXIS, "--set", "run.duration=0.5", *grids,
           "--chunk", "3", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(list((out / "parts").glob("part-*.parquet"))) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    parts = sorted((out / "parts").glob("part-*.parquet"))
    assert 3 <= len(parts) < 15 and all(pq.read_table(p).num_rows == 3 for p in parts)  # each complete
    assert main(cmd[3:]) == 0
    assert pq.read_table(out / "results.parquet").equals(pq.read_table(axis_sweep[2] / "results.parquet"))
