"""The one runtime loop: layers, clocks, and the robot left still on every way out."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import forcetrack as ft
from forcetrack.arm_run import make_backend, simulate_arm
from forcetrack.errors import SafetyStop
from forcetrack.log import read_log
from forcetrack.runtime.clocks import PeriodStats, SimClock, StreamClock, WallClock, period_metrics

SRC = Path(ft.__file__).resolve().parent


def _short(**ov):
    return ft.load_scenario("paper-ur5e-curved", {"path.kind": "horizontal", "run.duration": 1.5, **ov})


def _imports(path: Path) -> set[str]:
    """Module names a file imports (relative imports resolved against the package)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg = ".".join(path.relative_to(SRC.parent).with_suffix("").parts[:-1])
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = pkg.rsplit(".", node.level - 1)[0] if node.level else ""
            mod = (base + "." + node.module if base and node.module else base or node.module or "")
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def test_backends_never_import_a_law_nor_the_scenario():
    for f in (SRC / "backends").glob("*.py"):
        bad = {m for m in _imports(f) if m.startswith(("forcetrack.laws", "forcetrack.scenario", "forcetrack.runtime"))}
        assert not bad, f"{f.name} imports {sorted(bad)}"


def test_laws_import_no_backend_runtime_or_io():
    for f in (SRC / "laws").glob("*.py"):
        bad = {m for m in _imports(f) if m.startswith(("forcetrack.backends", "forcetrack.runtime", "forcetrack.log",
                                                       "forcetrack.plants"))}
        assert not bad, f"{f.name} imports {sorted(bad)}"


def test_the_arm_run_no_longer_imports_the_axis_loop():
    """The circle run.py <-> arm_run.py is gone: the arm goes through runtime/, results live in io/."""
    mods = _imports(SRC / "arm_run.py")
    assert not any(m == "forcetrack.run" or m.startswith("forcetrack.run.") for m in mods), mods
    for f in SRC.rglob("*.py"):  # the result types are io's, imported from there
        if f.name not in ("run.py", "__init__.py"):
            assert "forcetrack.run.Trace" not in _imports(f) and "forcetrack.run.RunResult" not in _imports(f), f


class Recording:
    """Wraps the simulated arm and records what the loop asks of it."""

    def __init__(self, inner, fail_at=None, exc=RuntimeError):
        self.inner, self.Ts, self.kind = inner, inner.Ts, "mujoco"
        self.calls: list[str] = []
        self.n, self.fail_at, self.exc = 0, fail_at, exc

    def start(self):
        self.calls.append("start")
        return self.inner.start()

    def exchange(self, target):
        self.n += 1
        if self.fail_at is not None and self.n == self.fail_at:
            raise self.exc("boom")
        return self.inner.exchange(target)

    def hold(self):
        self.calls.append("hold")
        self.inner.hold()

    def close(self):
        self.calls.append("close")
        self.inner.close()

    def stats(self):
        return {}


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_every_way_out_leaves_the_robot_still(exc):
    sc = _short()
    rec = Recording(make_backend(sc), fail_at=300, exc=exc)
    with pytest.raises(exc):
        simulate_arm(sc, backend=rec)
    assert rec.calls[-2:] == ["hold", "close"]
    # and after a normal end
    rec = Recording(make_backend(sc))
    simulate_arm(sc, backend=rec)
    assert rec.calls == ["start", "hold", "close"]


def test_a_non_finite_command_is_a_safety_stop_with_the_robot_held(tmp_path, monkeypatch):
    sc = _short()
    from forcetrack.laws import oiac

    real = oiac.step
    n = {"k": 0}

    def bad(p, s, F, ref, X_a=None):
        n["k"] += 1
        X, s = real(p, s, F, ref, X_a)
        return (math.nan if n["k"] > 50 else X), s

    monkeypatch.setattr(oiac, "step", bad)
    rec = Recording(make_backend(sc))
    log = tmp_path / "stop.mcap"
    with pytest.raises(SafetyStop, match="not finite") as info:
        simulate_arm(sc, backend=rec, log=log)
    assert rec.calls[-2:] == ["hold", "close"]
    res = info.value.partial
    assert res.safety["stopped"] and "not finite" in res.safety["reason"]
    data = read_log(log)  # the log is complete up to the stop
    assert len(data["t"]) > 100 and np.all(np.isfinite(data["X_t"]))


def test_the_cli_exits_3_on_a_safety_stop(tmp_path, monkeypatch, capsys):
    from forcetrack.cli import main
    from forcetrack.laws import oiac

    monkeypatch.setattr(oiac, "step", lambda p, s, F, ref, X_a=None: (math.nan, s))
    assert main(["run", "--out", str(tmp_path), "--set", "path.kind=horizontal", "--set", "run.duration=1.0"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("forcetrack: safety stop at t = ") and "not finite" in err[-1]
    assert (tmp_path / "paper-ur5e-curved.mcap").is_file()


def test_wall_clock_logs_each_period_and_reports_jitter(tmp_path):
    # (late periods are the supervisor's overruns rule, tested in test_safety.py; on a loaded test
    # machine a few in a row must not stop this test of the log)
    sc = _short(**{"run.duration": 0.6, "safety.overruns_max": 5000})
    log = tmp_path / "rt.mcap"
    r = simulate_arm(sc, clock="wall", log=log)
    for key in ("period_jitter_p99", "overruns", "overrun_fraction", "compute_p99"):
        assert key in r.metrics
    assert r.metrics["period_jitter_p99"] >= 0.0 and r.metrics["overruns"] >= 0
    data = read_log(log)
    starts = data["period_start"]
    assert np.all(np.diff(starts) > 0) and {"compute", "late", "wrench"} <= set(data)
    assert data["wrench"].shape == (len(data["t"]), 6)
    # a wall-clock run is paced: the simulated time is about the wall time (no timing assertion
    # beyond the schedule itself: the period starts keep k Ts from the start on average)
    k = np.arange(len(starts))
    assert np.median(starts - starts[0] - k * sc.run.Ts) < 0.05


def test_sim_clock_runs_have_no_timing_metrics():
    r = simulate_arm(_short(**{"run.duration": 0.5}))
    assert "period_jitter_p99" not in r.metrics and r.metrics["real_time_factor"] > 1.0


def test_clock_primitives():
    import gc
    import os

    w = WallClock(0.001, realtime=False)
    w.start()
    st = PeriodStats()
    for _ in range(20):
        st.add(*w.wait())
    w.close()
    m = period_metrics(st, 0.001)
    assert m["overruns"] == 0 or m["overruns"] <= 20
    assert len(st.start) == 20 and all(x >= 0 for x in st.late)
    assert all(b > a for a, b in zip(st.start, st.start[1:]))  # one period after another (no timing bound)
    assert SimClock(0.002).wait() == (0.0, 0.0, 0.0)
    policy = os.sched_getscheduler(0)
    s = StreamClock(0.002)
    s.start()
    assert s.wait()[0] >= 0.0
    assert s.realtime_note.startswith("paced by the robot's state stream; SCHED_FIFO")
    s.close()  # the process's scheduling and collector as they were
    assert os.sched_getscheduler(0) == policy and gc.isenabled()


class NoTruth(Recording):
    """A robot: no true contact force in its states."""

    def start(self):
        return self.inner.start()._replace(F_true=math.nan)

    def exchange(self, target):
        return self.inner.exchange(target)._replace(F_true=math.nan)


def test_a_robot_without_truth_is_measured_on_its_reading():
    sc = _short(**{"run.duration": 3.0})
    sim = simulate_arm(sc)
    robot = simulate_arm(sc, backend=NoTruth(make_backend(sc)))
    assert robot.metrics["force_error_rms"] is not None and robot.metrics["first_contact_time"] is not None
    # the reading (0.1 N noise, 2.5 % gain error) against the truth: close, not equal
    assert abs(robot.metrics["force_error_rms"] - sim.metrics["force_error_rms"]) < 0.5


def test_a_failing_hold_still_closes(capsys):
    sc = _short(**{"run.duration": 0.5})
    rec = Recording(make_backend(sc))

    def broken():
        rec.calls.append("hold")
        raise OSError("link down")

    rec.hold = broken
    simulate_arm(sc, backend=rec)
    assert rec.calls[-2:] == ["hold", "close"]
    assert "hold() failed: OSError: link down" in capsys.readouterr().err


# --- the axis on the same loop ------------------------------------------------------------------

def _axis(**ov):
    return ft.load_scenario("paper-curved-case2", {"run.duration": 1.0, **ov})


def test_the_axis_batch_runs_on_the_runtime_loop(monkeypatch):
    """simulate_batch is the runtime loop with the axis backend and task: one call for the batch,
    array state over its members."""
    import forcetrack.run as run_mod
    from forcetrack.backends.axis import AxisBackend
    from forcetrack.backends.base import Backend
    from forcetrack.task.axis import AxisTask

    seen = []
    real = run_mod.run_task

    def spy(backend, task, ctl, **kw):
        seen.append((backend, task, ctl.shape))
        return real(backend, task, ctl, **kw)

    monkeypatch.setattr(run_mod, "run_task", spy)
    res = ft.simulate_batch(_axis(), {"controller.K_r": [0.3, 0.6, 1.2]})
    assert len(seen) == 1
    backend, task, shape = seen[0]
    assert isinstance(backend, AxisBackend) and isinstance(backend, Backend) and isinstance(task, AxisTask)
    assert shape == (3,) and res.metrics["force_error_rms"].shape == (3,)
    # each member as a run of its own gives the same metrics, to the bit
    for i, K_r in enumerate((0.3, 0.6, 1.2)):
        one = ft.simulate(_axis(**{"controller.K_r": K_r}))
        assert one.metrics["force_error_rms"] == float(res.metrics["force_error_rms"][i])


def test_run_py_has_no_loop_of_its_own():
    """The circle and the second loop are gone: run.py sets the axis up and calls runtime.loop."""
    tree = ast.parse((SRC / "run.py").read_text(encoding="utf-8"))
    fns = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    loops = [n for n in ast.walk(fns["_execute"]) if isinstance(n, (ast.For, ast.While))]
    assert not loops and "forcetrack.runtime.loop.run_task" in _imports(SRC / "run.py")


def _nan_after(monkeypatch, k_bad):
    from forcetrack.laws import oiac

    real, n = oiac.step, {"k": 0}

    def bad(p, s, F, ref, X_a=None):
        n["k"] += 1
        X, s = real(p, s, F, ref, X_a)
        if n["k"] > k_bad:
            X = np.where(np.arange(np.size(X)) == np.size(X) - 1, np.nan, X).reshape(np.shape(X))
        return X, s

    monkeypatch.setattr(oiac, "step", bad)


def test_a_non_finite_axis_command_stops_that_member_and_the_batch_runs_on(monkeypatch, tmp_path):
    """The axis supervisor acts per member: the member whose law gave NaN is held at its last
    command, its trip recorded, its metrics frozen at the stop; the other member runs as if alone."""
    alone = ft.simulate_batch(_axis(), {"controller.K_r": [0.6]}, trace=True)
    _nan_after(monkeypatch, 100)
    b = ft.simulate_batch(_axis(), {"controller.K_r": [0.6, 1.2]}, trace=True)
    s = b.safety
    assert list(s["stopped"]) == [False, True] and s["rule"][1] == "command_finite"
    assert s["t"][1] == pytest.approx(100 * 0.002) and "X_t = nan m at t = 0.2000 s is not finite" in s["reason"][1]
    X = b.trace.X_t
    assert X.shape[1] == 2 and np.all(np.isfinite(X))  # no NaN ever reached the plant
    rel = X[:, 1] - np.broadcast_to(b.trace.X_e_told.T, X.T.shape).T[:, 1]
    assert np.allclose(rel[100:], rel[99], rtol=0, atol=1e-12)  # member 1 held where it was on the told surface
    for key in ("force_error_rms", "force_true_max", "force_overshoot"):
        assert b.metrics[key][0] == alone.metrics[key][0]  # member 0 untouched, to the bit
    assert np.isnan(b.metrics["force_error_max"][1])  # stopped before its steady window: undefined
    one = b.member(1).safety
    assert one["stopped"] and one["rule"] == "command_finite" and one["action"] == "stop"


def test_the_cli_exits_3_on_an_axis_safety_stop_and_keeps_the_log(monkeypatch, tmp_path, capsys):
    import json

    from forcetrack.cli import main

    _nan_after(monkeypatch, 100)
    log, js = tmp_path / "axis.mcap", tmp_path / "axis.json"
    code = main(["simulate", "paper-curved-case2", "--set", "run.duration=1.0", "--log", str(log),
                 "--json", str(js)])
    assert code == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("forcetrack: safety stop at t = 0.200 s") and "not finite" in err[-1]
    doc = json.loads(js.read_text())
    assert doc["safety"]["stopped"] is True and doc["safety"]["t"] == pytest.approx(0.2)
    assert len(read_log(log)["t"]) == 100  # every period before the stop, written as it ran


# --- the garbage collector out of the periods -------------------------------------------------

def test_gc_pause_holds_automatic_collection_and_restores_it():
    import gc

    from forcetrack.realtime import GcPause

    assert gc.isenabled()
    outer, inner = GcPause(young_every=2, middle_every=4), GcPause()
    outer.start()
    assert not gc.isenabled() and gc.get_freeze_count() > 0
    inner.start()  # a second loop in the same process (the server in a thread)
    before = gc.get_count()[0]
    junk = [[i] for i in range(1000)]  # young objects
    assert gc.get_count()[0] > before  # counted, not collected: automatic collection is off
    outer.slack()
    outer.slack()  # the second call collects the youngest generation
    assert gc.get_count()[0] < 10
    del junk
    outer.stop()
    assert gc.isenabled()  # the first to start restores it
    inner.stop()
    outer.stop()  # safe twice
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_a_wall_clock_run_says_what_it_got_and_leaves_the_process_as_it_found_it():
    import gc
    import os

    policy = os.sched_getscheduler(0)
    res = simulate_arm(_short(**{"run.duration": 0.3}), clock="wall")
    assert res.realtime.startswith("SCHED_FIFO") and res.to_dict()["realtime"] == res.realtime
    assert simulate_arm(_short(**{"run.duration": 0.3})).realtime is None  # the sim clock: none
    assert gc.isenabled() and gc.get_freeze_count() == 0 and os.sched_getscheduler(0) == policy
