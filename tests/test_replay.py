"""The replay backend: a logged run played back as the robot (backends/replay.py, docs/replay.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forcetrack.arm_run import simulate_arm
from forcetrack.backends.base import Backend, BackendError, PoseTarget
from forcetrack.backends.base import StreamEnded
from forcetrack.backends.replay import ReplayBackend, ReplayFinished
from forcetrack.runtime.replay import Comparison, compare, logged_scenario, replay_run
from forcetrack.errors import ForcetrackError, SafetyStop
from forcetrack.log import mcap_to_csv, open_log, read_log
from forcetrack.scenario import load_builtin_scenario

OVERRIDES = {"path.kind": "horizontal", "run.duration": 2.0}  # sensor noise left on
ROWS = 1000  # 2 s at 500 Hz
#: metrics that come from the law's state or the wall clock, not from the recorded forces
#: not the replay's: the law's own estimate, the wall clock, and the tool's angle off the real part's
#: normal (the simulated arm knows its part; a replayed log has none)
LAW_METRICS = {"stiffness_estimate", "real_time_factor", "normal_error_max"}


@pytest.fixture(scope="module")
def sc():
    return load_builtin_scenario("paper-ur5e-curved", OVERRIDES)


@pytest.fixture(scope="module")
def recorded(sc, tmp_path_factory):
    """One recorded run: its MCAP log and its RunResult (with the trace)."""
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    res = simulate_arm(sc, log=path, trace=True)
    return path, res


def _play(sc, backend):
    """simulate_arm on a replay: the end of the log ends the run normally."""
    res = simulate_arm(sc, backend=backend, trace=True)
    assert backend.finished and not res.safety["stopped"]
    return res


def _same_metrics(a, b):
    def drop(m):
        return {k: v for k, v in m.items() if k not in LAW_METRICS}
    return drop(a) == drop(b)


def test_replay_gives_the_recorded_commands_bit_for_bit(sc, recorded):
    path, rec = recorded
    b = ReplayBackend(path)
    assert isinstance(b, Backend) and b.kind == "replay"
    assert b.Ts == sc.run.Ts == 0.002  # the median step of t, rounded to 1 ns
    res = _play(sc, b)
    assert len(res.trace.t) == len(rec.trace.t) == ROWS
    for col in ("t", "phase", "tau", "X_t", "X_a", "F", "F_ctrl", "F_true", "dF", "K_star", "X_e"):
        assert np.array_equal(res.trace.columns[col], rec.trace.columns[col], equal_nan=True), col
    for col in ("q", "tcp_pos", "tcp_quat", "wrench"):
        assert np.array_equal(res.trace.columns[col], rec.trace.columns[col]), col
    assert _same_metrics(res.metrics, rec.metrics)
    assert res.metrics["stiffness_estimate"] == rec.metrics["stiffness_estimate"]  # the same law state
    st = b.stats()
    assert st["rows"] == st["rows_played"] == st["commands"] == ROWS and st["finished"]
    assert st["log_complete"] is True
    cmd = b.commands()
    assert cmd["pos"].shape == (ROWS, 3) and cmd["quat"].shape == (ROWS, 4)
    assert np.array_equal(cmd["t"], rec.trace.t) and np.isfinite(cmd["pos"]).all()
    cmp = compare(path, res)
    assert cmp.ok and cmp.max_abs == 0.0 and cmp.n == ROWS and cmp.first is None
    assert compare(path, res, "F").ok


def test_replay_run_ends_normally_with_the_logged_scenario(sc, recorded, tmp_path):
    path, rec = recorded
    assert logged_scenario(path).to_dict() == sc.to_dict()
    out = tmp_path / "replayed.mcap"
    res = replay_run(path, trace=True, log=out)  # the scenario from the log's metadata
    assert not res.safety["stopped"]
    assert np.array_equal(res.trace.X_t, rec.trace.X_t)
    assert compare(path, out).ok  # the replay's own log, row by row
    with pytest.raises(ForcetrackError, match=r"run.Ts = 0.001 .* every 0.002 s"):
        replay_run(path, sc.with_overrides({"run.Ts": 0.001, "run.physics_dt": 0.001}))


def test_another_gain_commands_otherwise_on_the_same_forces(sc, recorded):
    path, rec = recorded
    same = ReplayBackend(path)
    _play(sc, same)
    b = ReplayBackend(path)
    res = _play(sc.with_overrides({"controller.B_r": 80.0}), b)
    assert len(res.trace.t) == ROWS and b.stats()["rows_played"] == ROWS
    cmp = compare(path, res)
    assert not cmp.ok and cmp.max_abs > 1e-5
    assert rec.trace.phase[cmp.first] == 2.0  # the law acts from the dwell on
    assert compare(path, res, phases=("settle", "approach")).ok  # before it, the same ramp
    assert "DIFFERS" in cmp.summary() and "X_t vs run.mcap" in cmp.summary()
    with pytest.raises(AssertionError, match="DIFFERS"):
        cmp.assert_ok()
    # the robot did not react: the forces, and so the force metrics, are the recorded ones
    assert np.array_equal(res.trace.F_true, rec.trace.F_true)
    assert np.array_equal(res.trace.F_ctrl, rec.trace.F_ctrl)
    assert _same_metrics(res.metrics, rec.metrics)
    a, c = same.commands()["pos"], b.commands()["pos"]
    assert not np.array_equal(a, c)
    assert np.array_equal(a[rec.trace.phase < 2], c[rec.trace.phase < 2])


def test_csv_export_replays_the_same(sc, recorded, tmp_path):
    path, rec = recorded
    csv = mcap_to_csv(path, tmp_path / "run.csv")
    b = ReplayBackend(csv)
    assert b.Ts == 0.002 and b.log_complete is None
    res = _play(sc, b)
    assert np.array_equal(res.trace.X_t, rec.trace.X_t)  # repr precision: exact
    assert np.array_equal(res.trace.F, rec.trace.F)
    assert compare(csv, res).ok and compare(path, csv).ok
    assert ReplayBackend(csv, Ts=0.004).Ts == 0.004


def test_a_csv_written_during_the_run_is_refused_in_one_line(sc, tmp_path):
    live = tmp_path / "live.csv"
    simulate_arm(sc.with_overrides({"run.duration": 0.1}), log=live)  # arrays cut to their first value
    with pytest.raises(ForcetrackError) as err:
        ReplayBackend(live)
    msg = str(err.value)
    assert "\n" not in msg and str(live) in msg
    assert "tcp_pos (one value, not 3)" in msg and "wrench (one value, not 6)" in msg and "mcap_to_csv" in msg


def test_a_log_without_the_wrench_is_refused_in_one_line(recorded, tmp_path):
    path, _ = recorded
    data = read_log(path)
    cols = [c for c in data if c != "wrench"]
    old = tmp_path / "old.mcap"
    with open_log(old, cols, units={c: "" for c in cols}) as w:
        for i in range(5):
            w.append({c: data[c][i] for c in cols})
    with pytest.raises(ForcetrackError) as err:
        ReplayBackend(old)
    msg = str(err.value)
    assert "\n" not in msg and str(old) in msg and "lacks wrench " in msg
    # a CSV export without its wrench and q columns: both named
    csv = tmp_path / "old.csv"
    mcap_to_csv(path, csv)
    lines = csv.read_text().splitlines()
    head = lines[0].split(",")
    keep = [i for i, c in enumerate(head) if not c.startswith(("wrench_", "q_"))]
    csv.write_text("\n".join(",".join(r.split(",")[i] for i in keep) for r in lines[:10]) + "\n")
    with pytest.raises(ForcetrackError, match=r"lacks q, wrench \(wrench_0 \.\.\. wrench_5\)") as err:
        ReplayBackend(csv)
    assert "\n" not in str(err.value)
    with pytest.raises(ForcetrackError, match="no such file"):
        ReplayBackend(tmp_path / "none.mcap")


def test_a_cut_mcap_replays_its_complete_part(sc, recorded, tmp_path):
    path, rec = recorded
    blob = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: len(blob) // 2])  # as a killed run leaves it: no summary, no footer
    b = ReplayBackend(cut)
    n = b.n_rows
    assert 0 < n < ROWS and b.log_complete is False
    res = _play(sc, b)
    assert len(res.trace.t) == n and b.stats()["rows_played"] == n
    assert np.array_equal(res.trace.X_t, rec.trace.X_t[:n])
    assert compare(cut, res).ok
    partial = compare(path, res)  # against the whole recording: the same rows, fewer of them
    assert not partial.ok and partial.max_abs == 0.0 and partial.n == n
    assert not replay_run(cut, sc).safety["stopped"]


def test_backend_contract(recorded):
    path, rec = recorded
    b = ReplayBackend(path, Ts=0.002)
    with pytest.raises(BackendError, match="before start"):
        b.exchange(None)
    s0 = b.start()
    assert s0.t == 0.0 and s0.seq == 0 and s0.tcp_quat.shape == (4,) and s0.wrench.shape == (6,)
    assert np.array_equal(s0.q, rec.trace.q[0]) and s0.F_true == rec.trace.F_true[0]
    assert b.true_surface_offset() == rec.trace.X_e[0]
    tgt = PoseTarget(np.array([0.1, 0.2, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]))
    s1 = b.exchange(tgt)
    s2 = b.exchange(None)  # a hold: recorded as NaN
    assert (s1.seq, s2.seq) == (1, 2) and s2.t == rec.trace.t[2]
    cmd = b.commands()
    assert np.array_equal(cmd["pos"][0], [0.1, 0.2, 0.3]) and np.isnan(cmd["pos"][1]).all()
    assert list(cmd["t"]) == list(rec.trace.t[:2])
    with pytest.raises(ValueError):
        s1.q[0] = 0.0  # the log's arrays are read-only
    for _ in range(ROWS - 3):
        b.exchange(tgt)
    with pytest.raises(ReplayFinished, match="no state after t = 1.9980 s"):
        b.exchange(tgt)
    with pytest.raises(ReplayFinished):  # every time after the end
        b.exchange(tgt)
    assert isinstance(ReplayFinished("x"), StreamEnded) and isinstance(ReplayFinished("x"), SafetyStop)
    b.hold(), b.hold(), b.close(), b.close()
    # the target given with the last row is recorded; the ones after the end are not
    assert b.stats() == {"rows": ROWS, "rows_played": ROWS, "commands": ROWS, "finished": True,
                         "holds": 2, "log_complete": True}
    with pytest.raises(BackendError, match="after close"):
        b.exchange(None)
    assert b.start().t == 0.0 and b.stats()["rows_played"] == 1 and b.stats()["commands"] == 0
    with pytest.raises(ForcetrackError, match="Ts"):
        ReplayBackend(path, Ts=-1.0)


def test_compare_counts_rows_and_nans(recorded):
    path, rec = recorded
    half = {k: v[: ROWS // 2] for k, v in rec.trace.columns.items()}
    c = compare(path, half)
    assert isinstance(c, Comparison) and not c.ok and c.max_abs == 0.0
    assert "log 1000, run 500 rows" in c.summary()
    assert compare(path, rec, "K_star").ok  # NaN on both sides is equal
    bad = dict(rec.trace.columns, X_t=np.where(np.arange(ROWS) == 7, math.nan, rec.trace.X_t))
    c = compare(path, bad)
    assert c.first == 7 and c.max_abs == math.inf and not c
    with pytest.raises(ForcetrackError, match="no column 'nope'"):
        compare(path, rec, "nope")
    with pytest.raises(ForcetrackError, match="phases"):
        compare(path, rec, phases=("polish",))
