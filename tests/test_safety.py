"""The supervisor (issue 10): each rule trips as documented, every robot run goes through it, a
trip ends the run with exit code 3 and one line, the check before moving refuses what must not
start, and each injected fault keeps the run tracking or stops it safely under the force limit."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import forcetrack as ft
from forcetrack.arm_run import simulate_arm
from forcetrack.cli import main
from forcetrack.errors import SafetyStop, ScenarioError
from forcetrack.log import read_log
from forcetrack.runtime.build import fault_config, safety_limits
from forcetrack.safety import RULES, SafetyLimits, Supervisor

Ts = 0.002


def _lim(**kw):
    return SafetyLimits(**{"Ts": Ts, "F_d": 10.0, "force_max": 25.0, **kw})


# --- each rule, on the supervisor alone ------------------------------------------------------

def test_a_nan_reading_stops():
    s = Supervisor(_lim())
    s.reading(0.0, math.nan, [0.0] * 6, False)
    assert s.trip.rule == "sensor_nan" and s.trip.action == "stop"


def test_a_state_that_does_not_advance_stops_after_stale_periods():
    s = Supervisor(_lim(stale_periods=3))
    for k in range(3):
        s.reading(0.1, 1.0, [k, 0, 0, 0, 0, 0], False)
    assert s.trip is None  # the first time counts as new, then two repeats
    s.reading(0.1, 1.0, [9, 0, 0, 0, 0, 0], False)
    assert s.trip.rule == "sensor_stale" and s.trip.value == 3 and s.trip.limit == 3


def test_a_saturated_reading_retreats():
    s = Supervisor(_lim(sensor_range=50.0))
    s.reading(0.0, 49.0, [0.0] * 6, True)
    assert s.trip is None
    s.reading(0.002, 50.0, [1.0] * 6, True)
    assert s.trip.rule == "sensor_saturated" and s.trip.action == "retreat"


def test_a_frozen_wrench_in_contact_retreats_and_not_in_free_air():
    s = Supervisor(_lim(frozen_periods=4))
    w = [0.0, 0.0, -10.0, 0.0, 0.0, 0.0]
    for k in range(10):
        s.reading(k * Ts, 10.0, w, False)  # in free air a constant reading is fine
    assert s.trip is None
    for k in range(10, 15):
        s.reading(k * Ts, 10.0, w, True)
    assert s.trip.rule == "sensor_frozen" and s.trip.action == "retreat"


def test_a_spike_is_rejected_and_three_in_a_row_retreat():
    s = Supervisor(_lim(spike_periods=3))  # spike_max: force_max / 2 = 12.5 N
    assert s.reading(0.0, 10.0, [0] * 6, True) == 10.0
    assert s.reading(Ts, 40.0, [1] * 6, True) == 10.0  # rejected: the law keeps the last good one
    assert s.reading(2 * Ts, 10.5, [2] * 6, True) == 10.5 and s.trip is None
    assert s.counts["spikes_rejected"] == 1
    for k in range(3, 6):
        s.reading(k * Ts, -30.0, [k] * 6, True)
    assert s.trip.rule == "sensor_spikes" and s.trip.action == "retreat"


def test_force_limit_clamp_zone_and_trip():
    s = Supervisor(_lim())
    s.command(0.0, 0.001)
    s.force(Ts, 21.0, True)  # above 0.8 force_max: no further into the part
    assert s.command(Ts, 0.0012) == 0.001 and s.command(2 * Ts, 0.00095) == 0.00095
    assert s.counts["clamps"] == 1 and s.trip is None
    s.force(3 * Ts, 25.5, True)
    assert s.trip.rule == "force_max" and s.trip.value == 25.5 and s.trip.limit == 25.0
    assert s.trip.action == "retreat" and "25.5 N is above safety.force_max = 25 N" in s.trip.message


def test_contact_lost_on_the_path_for_longer_than_allowed():
    s = Supervisor(_lim(contact_lost_max=0.01))
    for k in range(10):
        s.force(k * Ts, 0.1, False)  # not on the path: no matter
    s.force(0.1, 5.0, True)
    for k in range(1, 9):
        s.force(0.1 + k * Ts, 0.2, True)  # below 0.05 F_d = 0.5 N
    assert s.trip.rule == "contact_lost" and s.trip.action == "retreat"


def test_command_speed_and_acceleration_are_clamped_and_a_nan_stops():
    s = Supervisor(_lim(speed_max=0.1, accel_max=1e9))
    s.command(0.0, 0.0)
    assert s.command(Ts, 0.01) == pytest.approx(0.1 * Ts)  # 0.2 mm a period at most
    s = Supervisor(_lim(speed_max=10.0, accel_max=10.0))
    s.command(0.0, 0.0)
    s.command(Ts, 0.0)
    assert s.command(2 * Ts, 0.001) == pytest.approx(10.0 * Ts * Ts)
    s.command(3 * Ts, math.inf)
    assert s.trip.rule == "command_finite" and s.trip.action == "stop"


def test_tcp_speed_and_workspace_stop():
    s = Supervisor(_lim(tcp_speed_max=0.5, box=((-1, -1, 0), (1, 1, 1))))
    s.target(0.0, [0.0, 0.0, 0.5])
    s.target(Ts, [0.0005, 0.0, 0.5])  # 0.25 m/s
    assert s.trip is None
    s.target(2 * Ts, [0.0025, 0.0, 0.5])  # 1 m/s
    assert s.trip.rule == "tcp_speed_max" and s.trip.action == "stop"
    s = Supervisor(_lim(box=((-1, -1, 0), (1, 1, 1))))
    s.target(0.0, [0.0, 0.0, -0.002])
    assert s.trip.rule == "workspace" and s.trip.value == pytest.approx(0.002)


def test_a_non_finite_target_stops():
    s = Supervisor(_lim(box=((-1, -1, 0), (1, 1, 1))))
    s.target(0.0, [0.0, math.nan, 0.5])
    assert s.trip.rule == "command_finite" and s.trip.action == "stop"


def test_late_periods_in_a_row_stop():
    s = Supervisor(_lim(overruns_max=3))
    for late in (0.003, 0.003, 0.0, 0.003, 0.003):
        s.late(0.0, late)
    assert s.trip is None
    s.late(0.0, 0.0041)
    assert s.trip.rule == "overruns" and s.trip.action == "stop"


def test_the_first_trip_is_the_one_kept_and_every_rule_is_documented():
    s = Supervisor(_lim())
    s.reading(0.0, math.nan, [0] * 6, True)
    s.force(0.0, 99.0, True)
    assert s.trip.rule == "sensor_nan"
    page = (ft.__file__.rsplit("/src/", 1)[0] + "/docs/safety.md")
    text = open(page, encoding="utf-8").read()
    for r in RULES:
        assert f"`{r.name}`" in text and r.action in text, r.name


def test_out_of_contact_the_command_comes_back_no_faster_than_the_reapproach_speed():
    s = Supervisor(_lim(reapproach_speed=0.02, speed_max=1.0, accel_max=1e4))
    s.force(0.0, 10.0, True)
    s.command(0.0, 0.001)
    s.force(Ts, 0.0, True)  # contact lost (below 0.05 F_d)
    assert s.command(Ts, 0.002) == pytest.approx(0.001 + 0.02 * Ts)  # into the part: clamped
    assert s.counts["clamps"] == 1 and s.rate == pytest.approx(0.02)
    assert s.command(2 * Ts, 0.0) == 0.0  # away from the part: free
    s.force(3 * Ts, 10.0, True)  # in contact again: the usual bounds only
    assert s.command(3 * Ts, 0.0001) == 0.0001


# --- the scenario's keys reach the supervisor and the faults -------------------------------------

SAFETY_KEYS = {"force_max": 30.0, "force_factor": 3.0, "clamp_fraction": 0.5, "speed_max": 0.1, "accel_max": 5.0,
               "tcp_speed_max": 0.3, "workspace_margin": 0.2, "contact_lost_max": 1.0, "contact_level": 0.1,
               "stale_periods": 20, "frozen_periods": 10, "spike_max": 5.0, "spike_periods": 5, "overruns_max": 9,
               "retreat_speed": 0.01, "retreat_distance": 0.02, "reapproach_speed": 0.05}


@pytest.mark.parametrize("key", sorted(SAFETY_KEYS))
def test_every_safety_key_changes_the_limits(key):
    sc = ft.load_scenario("paper-ur5e-curved")
    a = safety_limits(sc).describe()
    b = safety_limits(sc.with_overrides({f"safety.{key}": SAFETY_KEYS[key]})).describe()
    assert a != b, key


def test_every_schema_safety_and_fault_key_is_covered():
    from forcetrack.scenario import schema_rows

    keys = {r[0] for r in schema_rows() if r[0].startswith(("safety.", "faults."))}
    covered = {f"safety.{k}" for k in SAFETY_KEYS} | {"safety.allow_unstable"} | \
              {f"faults.{k}" for k in FAULTS} | {"faults.spike_factor", "faults.seed", "faults.dropout_for"}
    assert keys == covered


def test_force_max_defaults_to_a_multiple_of_F_d_under_the_sensor_and_the_arm():
    sc = ft.load_scenario("paper-ur5e-curved")
    assert safety_limits(sc).force_max == 25.0  # 2.5 F_d
    assert safety_limits(sc.with_overrides({"sensor.range": 20.0})).force_max == 20.0
    assert safety_limits(sc, capability=15.0).force_max == 15.0
    with pytest.raises(ScenarioError, match="controller.F_d = 60.0: must be below the sensor's range"):
        sc.with_overrides({"sensor.range": 50.0, "controller.F_d": 60.0})
    with pytest.raises(ScenarioError, match="safety.force_max = 5.0: must be above controller.F_d"):
        sc.with_overrides({"safety.force_max": 5.0})


# --- runs ----------------------------------------------------------------------------------------

def _short(**ov):
    return ft.load_scenario("paper-ur5e-curved", {"path.kind": "horizontal", "run.duration": 4.0, **ov})


def _run(sc, **kw):
    try:
        return simulate_arm(sc, **kw), None
    except SafetyStop as exc:
        return exc.partial, exc


def test_a_clean_run_says_so_with_its_limits():
    res = simulate_arm(_short())
    s = res.to_dict()["safety"]
    assert s["stopped"] is False and s["clamps"] == 0 and s["spikes_rejected"] == 0
    assert s["limits"]["force_max"] == 25.0 and s["check"]["stable"] is True
    assert res.metrics["force_true_max"] < 1.2 * 10.0


def test_an_unstable_loop_is_refused_with_its_limit_and_exit_2(capsys):
    with pytest.raises(ScenarioError, match=r"controller.B_r = 40 N s/m is below the smallest stable \d+(\.\d+)? N s/m "
                                            r"for this arm .* and K_e = 8500 N/m"):
        simulate_arm(_short(**{"controller.B_r": 40.0}))
    assert main(["run", "--set", "controller.B_r=40", "--set", "run.duration=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "safety.allow_unstable" in err[0]


def test_an_F_d_beyond_the_arm_is_refused():
    with pytest.raises(ScenarioError, match="controller.F_d = 10000 N: beyond what this arm can press"):
        simulate_arm(_short(**{"controller.F_d": 10000.0}))


def test_the_paper_gains_on_the_freeform_part_are_caught_when_allowed(tmp_path, capsys):
    """The complex part at B_r = 40 oscillates to 34 N unsupervised: allowed, the supervisor
    retreats at force_max and stops; the true force stays under 1.2 force_max; exit 3 and one line."""
    args = ["run", "--workpiece", "complex", "--set", "controller.B_r=40", "--set", "safety.allow_unstable=true",
            "--set", "run.duration=4", "--set", "path.kind=horizontal", "--out", str(tmp_path),
            "--json", str(tmp_path / "r.json")]
    assert main(args) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("forcetrack: safety stop at t = ") and "force_max: the measured force" in err[-1]
    doc = json.loads((tmp_path / "r.json").read_text())
    s = doc["safety"]
    assert s["stopped"] is True and s["rule"] == "force_max" and s["action"] == "retreat"
    assert s["limit"] == 25.0 and s["value"] > 25.0 and 0.0 < s["t"] < 4.0
    assert doc["metrics"]["force_true_max"] < 1.2 * s["limit"]
    log = read_log(tmp_path / "paper-ur5e-complex.mcap")  # readable to the end, the retreat in it
    assert log["phase"][-1] == 4 and np.all(np.isfinite(log["F_true"]))


def test_the_main_job_holds_the_papers_band_on_both_parts():
    for part in ("curved", "complex"):
        res = simulate_arm(ft.load_scenario(f"paper-ur5e-{part}", {"run.duration": 8.0}))
        assert res.metrics["force_error_max"] < 1.3 and not res.safety["stopped"], part


# --- faults ----------------------------------------------------------------------------------------

FAULTS = {"packet_loss": 0.1, "dropout_at": 2.0, "sensor_nan_at": 2.0, "sensor_spike_at": 2.0,
          "sensor_freeze_at": 2.0, "servo_saturation": 0.1}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_each_fault_keeps_tracking_or_stops_safely(fault, tmp_path):
    ov = {f"faults.{fault}": FAULTS[fault]}
    if fault == "dropout_at":
        ov["faults.dropout_for"] = 0.5
    sc = _short(**ov)
    assert fault_config(sc) != fault_config(_short())
    log = tmp_path / "f.mcap"
    try:
        res, stop = _run(sc, log=log)
    except ScenarioError as exc:  # refused before moving
        assert fault == "servo_saturation" and "beyond what this arm can press" in str(exc)
        return
    m = res.metrics
    assert m["force_true_max"] < 1.2 * res.safety["limits"]["force_max"]
    data = read_log(log)
    assert len(data["t"]) > 100
    expected = {"packet_loss": None, "sensor_spike_at": None, "dropout_at": "sensor_stale",
                "sensor_nan_at": "sensor_nan", "sensor_freeze_at": "sensor_frozen"}[fault]
    if expected is None:
        assert stop is None, str(stop)
        assert m["force_error_max"] <= 2.0
        if fault == "sensor_spike_at":
            assert res.safety["spikes_rejected"] == 1
    else:
        assert stop is not None and res.safety["rule"] == expected, res.safety
        assert res.safety["t"] == pytest.approx(2.0, abs=0.15)
