"""The arm's servo measured by a step test, UR's servoJ model in the simulated arm, and the
stability analysis of an arm scenario with the measured servo against simulations."""

from __future__ import annotations

import pytest

import forcetrack as ft
import numpy as np

from forcetrack.analysis import servo as servo_mod
from forcetrack.analysis.servo import arm_stability_report, measured_servo, servo_step_response

UR = {"robot.servo_model": "ur", "robot.lookahead_time": 0.03, "robot.servo_gain": 2000.0}


def test_the_ur_servo_model_is_in_the_arms_command_path():
    pd = servo_step_response(ft.load_scenario("paper-ur5e-curved", {"robot.servo_model": "pd"}), duration=0.6)
    ur = servo_step_response(ft.load_scenario("paper-ur5e-curved", UR), duration=0.6)
    slow = servo_step_response(ft.load_scenario("paper-ur5e-curved", {**UR, "robot.lookahead_time": 0.1}),
                               duration=0.6)
    assert pd.t63 < 0.03 < ur.t63 < slow.t63  # servoJ's look-ahead slows the response
    assert abs(ur.gain - 1.0) < 0.02 and abs(pd.gain - 1.0) < 0.02  # no steady error in free air


def test_measured_servo_enters_the_analysis():
    rep = arm_stability_report(ft.load_scenario("paper-ur5e-complex", {"controller.B_r": 40.0,
                                                                       "robot.servo_model": "pd"}))
    m = rep["servo_measured"]
    assert 2 <= m["delay_steps"] <= 6 and 0.005 < m["servo_lag"] < 0.03 and m["fit_rms"] < 0.05
    assert rep["stable"] is False and rep["B_r_min"] > 40.0  # the paper's B_r = 40 on the freeform part
    assert "measured by a 1 mm step" in rep["note"]
    ur = arm_stability_report(ft.load_scenario("paper-ur5e-complex", {"controller.B_r": 40.0}))  # the default: servoJ
    assert ur["servo_measured"]["delay_steps"] > m["delay_steps"] and ur["B_r_min"] > 2 * rep["B_r_min"]


@pytest.mark.parametrize("B_r, stable", [(40.0, False), (400.0, True)])
def test_ur_servo_verdict_agrees_with_the_arm_simulation(B_r, stable):
    sc = ft.load_scenario("paper-ur5e-curved", {**UR, "controller.B_r": B_r, "path.kind": "horizontal",
                                                "run.duration": 8.0})
    assert arm_stability_report(sc)["stable"] is stable
    if not stable:  # refused before moving; run anyway with the limits opened, to see what it does
        from forcetrack.errors import ScenarioError
        from forcetrack.experiments.section5 import PAPER_GAINS_SAFETY

        with pytest.raises(ScenarioError, match="below the smallest stable"):
            ft.simulate(sc)
        sc = sc.with_overrides({**PAPER_GAINS_SAFETY, **UR})  # (Sect. 5's limits; this servo, not its PD)
    m = ft.simulate(sc).metrics
    if stable:
        assert m["contact_loss_fraction"] == 0.0 and m["force_error_max"] < 2.0
    else:
        assert m["contact_loss_fraction"] > 0.1 or m["force_error_max"] > 10.0


def test_the_cli_analyses_an_arm_with_its_measured_servo(capsys):
    from forcetrack.cli import main

    assert main(["stability", "paper-ur5e-complex"]) == 0
    out = capsys.readouterr().out
    assert "servo_measured" in out and "measured by a 1 mm step" in out


def test_the_step_test_reads_neither_the_law_the_sensor_nor_the_seed(monkeypatch):
    """measured_servo keeps one step test for scenarios that differ in the law, the supervisor,
    the sensor and the seed only: the step test must then be the same to the bit (a new key it
    reads would break this), and a change of the arm or the servo must measure again."""
    base = ft.load_scenario("paper-ur5e-curved")
    a = servo_step_response(base, duration=0.6)
    b = servo_step_response(base.with_overrides({
        "run.seed": 987654321, "controller.B_r": 300.0, "controller.K_r": 3.0, "controller.F_d": 15.0,
        "controller.law": "admittance", "sensor.noise_std": 0.8, "sensor.bias": 0.3,
        "sensor.resolution": 0.05, "safety.force_max": 60.0}), duration=0.6)
    assert np.array_equal(a.y, b.y) and (a.sag, a.touched, a.gain) == (b.sag, b.touched, b.gain)
    assert a.touched == 0.0  # free air: the model's contact force, not the noisy reading
    calls = []
    real = servo_mod.servo_step_response
    monkeypatch.setattr(servo_mod, "servo_step_response", lambda sc, **kw: calls.append(1) or real(sc, **kw))
    monkeypatch.setattr(servo_mod, "_SERVO_CACHE", {})
    first = measured_servo(base)
    again = measured_servo(base.with_overrides({"run.seed": 5, "controller.B_r": 450.0, "sensor.noise_std": 0.2}))
    assert len(calls) == 1 and again is first
    other = measured_servo(base.with_overrides({"robot.lookahead_time": 0.05}))
    assert len(calls) == 2 and other[0].t63 != first[0].t63
