"""The axis supervisor (``safety.batch``, issue 10): the 1-D axis goes through the same rules as an
arm, each member of a batch on its own; a trip ends a single run with exit code 3 and one line,
stops only its member in a batch; each fault of ``[faults]`` keeps the axis tracking or stops it
under the force limit; the studies run the paper's model as published (``STUDY_LIMITS``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import forcetrack as ft
from forcetrack.cli import main
from forcetrack.errors import SafetyStop, ScenarioError
from forcetrack.laws import LAWS
from forcetrack.log import read_log
from forcetrack.safety import STUDY_LIMITS, BatchSupervisor, SafetyLimits

Ts = 0.002
OPEN_COMMAND = {"safety.speed_max": 5.0, "safety.accel_max": 1e4}  # the law's own approach, unclamped


def _axis(**ov):
    return ft.load_scenario("paper-curved-case2", {"run.duration": 1.0, **ov})


def _stop(sc, **kw):
    with pytest.raises(SafetyStop) as info:
        ft.simulate(sc, **kw)
    return info.value.partial, str(info.value)


# --- the rules on the batch supervisor alone ---------------------------------------------------

def _sup(shape=(3,), **kw):
    return BatchSupervisor(SafetyLimits(**{"Ts": Ts, "F_d": 10.0, "force_max": 25.0, "spike_max": 100.0, **kw}),
                           shape)


def test_each_member_trips_on_its_own_and_is_held_or_retreats():
    s = _sup()
    X = np.array([0.001, 0.001, 0.001])
    s.reading(0.0, [10.0, 10.0, 10.0])
    s.check(0.0, [10.0, 10.0, 10.0], X, X)
    F = s.reading(Ts, [10.0, np.nan, 26.0])
    assert list(s.new) == [False, True, False]
    out = s.check(Ts, F, X + 1e-5, X)
    assert list(s.tripped) == [False, True, True] and list(s.new) == [False, True, True]
    assert [s.verdicts()["rule"][i] for i in range(3)] == ["", "sensor_nan", "force_max"]
    assert out[0] == pytest.approx(0.00101) and out[1] == 0.001  # member 1 held (a stop)
    assert out[2] == 0.001  # member 2 retreats from where it was
    for k in range(2, 10):
        out = s.check(k * Ts, s.reading(k * Ts, [10.0, 10.0, 30.0]), out + 1e-5, X)
    assert out[1] == 0.001 and out[2] == pytest.approx(0.001 - 8 * 0.02 * Ts)  # back at retreat_speed
    assert not s.done  # member 0 still runs


def test_command_limits_clamp_and_report_it():
    s = _sup((1,), speed_max=0.25, accel_max=1e4)
    s.reading(0.0, [0.0])
    s.check(0.0, [0.0], np.array([0.0]), np.array([0.0]))
    s.reading(Ts, [0.0])
    out = s.check(Ts, [0.0], np.array([0.01]), np.array([0.0]))  # 5 m/s asked
    assert out[0] == pytest.approx(0.25 * Ts) and s.clamped[0] and s.clamps[0] == 1
    assert s.rate[0] == pytest.approx(0.25)


def test_a_spike_is_rejected_and_three_in_a_row_retreat():
    s = _sup((2,), spike_max=0.0)  # force_max / 2
    s.reading(0.0, [10.0, 10.0])
    assert list(s.reading(Ts, [10.0, 40.0])) == [10.0, 10.0]  # the jump of 30 N > 12.5 N: the last good one
    assert s.spikes_rejected[1] == 1 and not s.tripped.any()
    s.reading(2 * Ts, [10.0, 40.0])
    s.reading(3 * Ts, [10.0, 40.0])
    assert list(s.tripped) == [False, True] and s.verdicts()["rule"][1] == "sensor_spikes"


# --- on the axis runs --------------------------------------------------------------------------

@pytest.mark.parametrize("law", sorted(LAWS))
def test_the_default_axis_scenario_tracks_under_the_supervisor_with_every_law(law):
    res = ft.simulate(_axis(**{"controller.law": law, "run.duration": 3.0}))
    assert res.safety["stopped"] is False
    assert res.metrics["force_true_max"] < 2.0 * 50.0  # the clamp zone (0.8 force_max) holds the impact
    assert res.metrics["force_error_rms"] < 0.5


def test_force_max_retreats_stops_with_exit_3_and_stays_under_1_2_force_max(tmp_path, capsys):
    sc = _axis(**OPEN_COMMAND, **{"safety.force_max": 65.0, "safety.clamp_fraction": 1.0})
    part, msg = _stop(sc, trace=True)
    s = part.safety
    assert s["rule"] == "force_max" and s["action"] == "retreat" and s["limit"] == 65.0 and s["value"] > 65.0
    assert part.metrics["force_true_max"] < 1.2 * 65.0
    X, t = part.trace.X_t, part.trace.t
    k = int(np.searchsorted(t, s["t"]))
    # back along the told normal by retreat_distance (the run ends as the last step is reached)
    back = (X[k] - part.trace.X_e_told[k]) - (X[-1] - part.trace.X_e_told[-1])
    assert back == pytest.approx(0.01 - 0.02 * Ts, abs=1e-9)
    js = tmp_path / "stop.json"
    code = main(["simulate", "paper-curved-case2", "--set", "run.duration=1.0", "--set", "safety.force_max=65",
                 "--set", "safety.clamp_fraction=1", "--set", "safety.speed_max=5", "--set", "safety.accel_max=1e4",
                 "--json", str(js)])
    assert code == 3
    err = capsys.readouterr().err.strip().splitlines()
    stops = [line for line in err if "safety stop" in line]
    assert len(stops) == 1 and stops[0] == err[-1] and "force_max" in err[-1]
    assert "above safety.force_max = 65 N at t = 0.0360 s (retreat)" in err[-1]
    def no_constants(c):
        raise ValueError(f"not JSON: {c}")

    doc = json.loads(js.read_text(), parse_constant=no_constants)  # strict JSON (no Infinity, NaN)
    assert doc["safety"]["stopped"] is True and doc["safety"]["rule"] == "force_max"
    assert doc["safety"]["limits"]["reapproach_speed"] is None  # (an arm's rule: not on the axis)


def test_the_sensor_range_retreats_before_the_force_goes_past_it():
    part, msg = _stop(_axis(**OPEN_COMMAND, **{"sensor.range": 70.0, "safety.clamp_fraction": 1.0}))
    assert part.safety["rule"] == "sensor_saturated" and "sensor's range 70 N" in msg
    assert part.metrics["force_true_max"] < 1.2 * 70.0


def test_a_batch_stops_only_the_members_that_trip():
    b = ft.simulate_batch(_axis(**OPEN_COMMAND, **{"safety.clamp_fraction": 1.0}),
                          {"safety.force_max": [200.0, 65.0]})
    assert list(b.safety["stopped"]) == [False, True] and b.safety["rule"][1] == "force_max"
    assert b.metrics["force_error_rms"][0] < 0.01 and np.isnan(b.metrics["force_error_rms"][1])
    assert b.member(0).safety["stopped"] is False and b.member(1).safety["limits"]["force_max"] == 65.0


def test_contact_lost_counts_only_after_a_members_first_contact():
    """The axis law closes its start gap itself: no force before the first contact is not "lost"."""
    s = _sup((2,), contact_lost_max=0.1)
    X = np.zeros(2)
    for k in range(100):  # member 0 never touches; member 1 touches at k = 10, then loses it
        F = [0.0, 10.0 if 10 <= k < 20 else 0.0]
        s.check(k * Ts, s.reading(k * Ts, F), X, X)
    v = s.verdicts()
    assert list(v["stopped"]) == [False, True] and v["rule"][1] == "contact_lost" and v["value"][1] > 0.1


@pytest.mark.parametrize("fault, rule", [({"faults.sensor_nan_at": 0.5}, "sensor_nan"),
                                         ({"faults.dropout_at": 0.5, "faults.dropout_for": 0.1}, "sensor_stale")])
def test_faults_that_stop_the_axis(fault, rule, tmp_path):
    log = tmp_path / "fault.mcap"
    part, msg = _stop(_axis(**fault), log=log)
    assert part.safety["rule"] == rule and part.safety["action"] == "stop"
    assert part.metrics["force_true_max"] < 1.2 * 125.0
    data = read_log(log)  # readable to the stop
    assert len(data["t"]) > 200 and np.all(np.isfinite(data["X_t"]))


def test_a_spike_on_the_axis_is_rejected_and_the_run_goes_on():
    res = ft.simulate(_axis(**{"faults.sensor_spike_at": 0.5}))
    assert res.safety["stopped"] is False and res.safety["spikes_rejected"] == 1
    assert res.metrics["force_error_max"] < 0.01


def test_ten_percent_packet_loss_keeps_the_axis_tracking():
    res = ft.simulate(_axis(**{"faults.packet_loss": 0.1, "run.duration": 3.0}))
    assert res.safety["stopped"] is False and res.metrics["force_error_max"] <= 2.0


def test_faults_cannot_vary_within_a_batch_and_a_clamp_below_the_set_point_is_refused():
    with pytest.raises(ScenarioError, match="faults.packet_loss cannot vary within a batch"):
        ft.simulate_batch(_axis(), {"faults.packet_loss": [0.0, 0.1]})
    with pytest.raises(ScenarioError, match=r"safety.clamp_fraction = 0.8: times the force limit \(55 N\)"):
        _axis(**{"safety.force_max": 55.0})


def test_studies_run_the_model_as_published():
    """STUDY_LIMITS open the command limits: the paper's start (the law closing the gap at up to
    0.7 m/s here) is not clamped, and the result is the unsupervised model's."""
    res = ft.simulate(_axis(**STUDY_LIMITS))
    assert res.safety["clamps"] == 0 and res.safety["stopped"] is False
    assert res.metrics["force_true_max"] > 1.5 * 50.0  # the published impact at first contact


def test_an_unstable_axis_loop_is_refused_before_moving_and_caught_when_allowed(capsys):
    """The check before moving on the axis: its own servo model (3 periods of delay + 10 ms lag)
    makes the paper's B_r = 40 unstable; refused with the limit (exit 2), or, allowed, kept by the
    supervisor's clamps well under force_max (unsupervised the force reaches 151 N)."""
    unstable = ["--set", "robot.delay_steps=3", "--set", "robot.servo_lag=0.01", "--set", "run.duration=3"]
    assert main(["simulate", "paper-curved-case2", *unstable]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("forcetrack: stability check: controller.B_r = 40 N s/m is below the smallest stable "
                       "55.3 N s/m for this axis (servo: 3 period(s) of delay + a 10 ms lag) and K_e = 5000 N/m; "
                       "set safety.allow_unstable = true to run it anyway (the supervisor then keeps it within its limits)")
    sc = _axis(**{"robot.delay_steps": 3, "robot.servo_lag": 0.01, "run.duration": 3.0,
                  "safety.allow_unstable": True})
    res = ft.simulate(sc)  # held by the clamps: a bounded oscillation below the clamp zone, not the model's growth
    assert res.safety["clamps"] > 0 and res.metrics["force_true_max"] < 0.8 * 125.0
    free = ft.simulate(sc.with_overrides(STUDY_LIMITS))
    assert free.metrics["force_true_max"] > 1.5 * res.metrics["force_true_max"]
