"""Closed-loop behaviour on the 1-D plant: the properties the equations predict, measured."""

from __future__ import annotations

import math
import signal as os_signal
import subprocess
import sys
import time

import numpy as np
import pytest

from forcetrack.log import read_csv_log
from forcetrack.run import simulate, simulate_batch
from forcetrack.scenario import load_scenario

from conftest import flat_scenario


def _curved(example_path, **ov):
    return load_scenario(example_path, {"run.duration": 6.0, "sensor.resolution": 0.0, **ov})


def test_flat_surface_holds_F_d():
    for law in ("admittance", "oiac"):
        r = simulate(flat_scenario(controller={"law": law}, sensor={"resolution": 0.0}))
        assert r.metrics["force_error_max"] < 1e-6
        assert r.metrics["contact_loss_fraction"] == 0.0
        assert r.metrics["force_overshoot"] > 0.0  # the approach at 5 mm gap overshoots


def test_consistent_steady_errors_on_moving_surface(example_path):
    """Without compensation the consistent law lags by B_r v; with it the error vanishes."""
    sc = _curved(example_path)
    v_max = sc.surface.amplitude * 2 * math.pi * sc.surface.feed / sc.surface.wavelength
    off = simulate(sc.with_overrides({"controller.compensation": False}))
    on = simulate(sc)
    assert off.metrics["force_error_max"] == pytest.approx(sc.controller.B_r * v_max, rel=0.03)
    assert on.metrics["force_error_max"] < 0.01 * sc.controller.B_r * v_max


@pytest.mark.parametrize("comp,factor", [(False, 1.0), (True, 2.0)])
def test_as_printed_overcompensates(example_path, comp, factor):
    """Eq. 25 as printed: -B_r(Xdot_t - 2 Xdot_d) plus B_r Xdot_d in dF' -> +(1 + c) B_r v."""
    sc = _curved(example_path, **{"controller.variant": "as-printed", "controller.compensation": comp,
                                  "controller.K_r": 0.0})
    tr = simulate(sc, trace=True).trace
    ss = tr.t >= 3.0
    err = tr.F_true[ss] - sc.controller.F_d
    predicted = factor * sc.controller.B_r * tr.Xdot_d[ss]
    assert np.max(np.abs(err - predicted)) < 0.05 * np.max(np.abs(predicted))


def test_model_force_is_blind_to_the_real_stiffness():
    """force_source = model never sees the contact: the real force scales with K_e / K_e_nominal."""
    r = simulate(flat_scenario(controller={"force_source": "model"}, environment={"K_e": 6000.0},
                               sensor={"resolution": 0.0}))
    F = 50.0 * 6000.0 * (5000.0 + 0.6) / 5000.0**2  # K_e (X_t - X_e) with X_t - X_e = F_d / |K*_e|
    assert r.metrics["force_error_max"] == pytest.approx(F - 50.0, rel=1e-3)
    m = simulate(flat_scenario(environment={"K_e": 6000.0}, sensor={"resolution": 0.0})).metrics
    # the measured force corrects it, but for K_r (X_t - X_d) = K_r F_d (1/K_e - 1/K_e_nominal)
    assert m["force_error_max"] == pytest.approx(0.6 * 50.0 * (1 / 5000.0 - 1 / 6000.0), rel=1e-3)


def test_told_offset_costs_only_K_r_times_offset():
    r = simulate(flat_scenario(surface={"reference_offset": 0.003}, controller={"K_r": 1.6},
                               sensor={"resolution": 0.0}))
    assert r.metrics["force_error_max"] == pytest.approx(1.6 * 0.003, rel=0.02)


def test_batch_member_equals_single_run(example_path):
    # (member 2 is an unstable loop: the single run's check before moving is allowed to run it)
    sc = load_scenario(example_path, {"run.duration": 2.0, "sensor.noise_std": 0.0, "safety.allow_unstable": True})
    ov = {"controller.K_r": [0.1, 1.0, 1.75], "environment.K_e": [4000.0, 5000.0, 9000.0],
          "controller.compensation": [True, False, True], "robot.servo_lag": [0.0, 0.004, 0.01]}
    b = simulate_batch(sc, ov, trace=True)
    for i in range(3):
        single = simulate(b.scenario(i), trace=True)
        member = b.member(i).metrics
        assert single.metrics.keys() == member.keys()
        for k, v in single.metrics.items():
            assert (v is None and member[k] is None) or v == pytest.approx(member[k], rel=1e-12, abs=1e-15), k
        assert np.array_equal(single.trace.F_true, b.trace.F_true[:, i])


def test_noise_is_seeded():
    a = simulate(flat_scenario(sensor={"noise_std": 0.5}), trace=True).trace.F
    b = simulate(flat_scenario(sensor={"noise_std": 0.5}), trace=True).trace.F
    c = simulate(flat_scenario(sensor={"noise_std": 0.5}, run={"seed": 1}), trace=True).trace.F
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_batch_refuses_structural_and_bad_values(example_path):
    from forcetrack.errors import ScenarioError

    sc = load_scenario(example_path)
    with pytest.raises(ScenarioError, match="cannot vary"):
        simulate_batch(sc, {"controller.law": ["oiac", "admittance"]})
    with pytest.raises(ScenarioError, match="controller.M_r = -1.0"):
        simulate_batch(sc, {"controller.M_r": [1.0, -1.0]})
    with pytest.raises(ScenarioError, match="same length"):
        simulate_batch(sc, {"controller.M_r": [1.0, 2.0], "controller.K_r": [1.0]})


def test_log_is_written_as_the_run_goes(tmp_path, example_path):
    """A run killed halfway leaves a readable log of what it did."""
    log = tmp_path / "run.csv"
    proc = subprocess.Popen([sys.executable, "-m", "forcetrack.cli", "simulate", str(example_path),
                             "--set", "run.duration=3000", "--log", str(log)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 30
    while time.time() < deadline and (not log.exists() or log.stat().st_size < 200_000):
        time.sleep(0.1)
    proc.send_signal(os_signal.SIGKILL)
    proc.wait()
    text = log.read_text()
    complete = text[: text.rfind("\n") + 1]
    (tmp_path / "cut.csv").write_text(complete)
    data = read_csv_log(tmp_path / "cut.csv")
    assert len(data["t"]) >= 1000
    assert np.allclose(np.diff(data["t"]), 0.002)
    assert np.all(np.isfinite(data["F_true"]))
