"""The surface normal estimated from the contact (``sensing.surface``), and the arm standing the
tool on it (``workpiece.estimate_normal``; docs/surface.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import forcetrack as ft
from forcetrack.sensing.surface import EstimatorSettings, NormalEstimator

TS = 0.002
UP = (0.0, 0.0, 1.0)


def _angle(a, b):
    return math.degrees(math.acos(max(-1.0, min(1.0, float(np.dot(a, b))))))


def _slide(n_true, t_true, *, F=10.0, mu=0.3, noise=0.1, periods=1500, seed=0, settings=None):
    """A pad sliding at 25 mm/s along t_true on a plane of normal n_true, pressed with F (N), with
    Coulomb friction mu against the motion and sensor noise (N) on every axis: the estimator's
    normal after ``periods`` periods, the raw force direction's angle off the normal, the estimator."""
    rng = np.random.default_rng(seed)
    n_true, t_true = np.asarray(n_true, float), np.asarray(t_true, float)
    est = NormalEstimator(settings or EstimatorSettings(F_min=5.0, K_e=5000.0, Ts=TS), UP)
    v, s = 0.025, 0.0
    tcp = np.zeros(3)
    for _ in range(periods):
        f = F * n_true - mu * F * t_true + noise * rng.standard_normal(3)
        axial = float(np.dot(f, est.n))  # what the sensor reads along the tool (on the estimate)
        est.update(tcp - (F / 5000.0) * n_true, f, axial, tuple(t_true), UP, s)
        tcp = tcp + v * TS * t_true
        s += v * TS
    raw = _angle(f / np.linalg.norm(f), n_true)
    return est, raw


def test_the_normal_along_the_feed_comes_from_the_path_and_across_it_from_the_force():
    """Friction tilts the force 17 deg along the feed (atan 0.3); the estimate takes the slope
    along the feed from the path's chord and the tilt across it from the force, and lands within a
    degree of the plane's normal, tilted both ways."""
    a, b = math.radians(10.0), math.radians(6.0)
    n = np.array([-math.sin(a), -math.sin(b), math.cos(a) * math.cos(b)])
    n /= np.linalg.norm(n)
    t = np.array([math.cos(a), 0.0, math.sin(a)])
    t -= np.dot(t, n) * n
    t /= np.linalg.norm(t)
    est, raw = _slide(n, t, periods=2500)
    assert raw > 15.0  # the force alone is far off the normal
    assert est.valid and _angle(est.n, n) < 1.0, (_angle(est.n, n), est.why)
    assert math.degrees(est.sigma) < 3.0


def test_a_light_contact_is_refused_and_the_estimate_turns_back_to_the_told_normal_at_its_rate():
    n = np.array([math.sin(0.2), 0.0, math.cos(0.2)])
    t = np.array([math.cos(0.2), 0.0, -math.sin(0.2)])
    est, _ = _slide(n, t, periods=2500)
    assert est.valid and _angle(est.n, UP) > 10.0
    before = _angle(est.n, UP)
    step = math.degrees(est.s.rate_max * TS)
    for k in range(10):  # 1 N: below F_min = 5 N
        out = est.update((0.0, 0.0, 0.0), (1.0 * n[0], 0.0, 1.0 * n[2]), 1.0, tuple(t), UP, 1.0)
        assert out == est.n and not est.valid and "too light" in est.why
        assert _angle(est.n, UP) == pytest.approx(before - (k + 1) * step, abs=1e-6)


def test_a_noisy_contact_is_refused_and_never_turns_the_tool_on_noise():
    """5 N of noise on every axis at 10 N: the measured normals scatter by tens of degrees; the
    estimator says so and stays with the told normal."""
    n = np.array([0.0, 0.0, 1.0])
    t = np.array([1.0, 0.0, 0.0])
    est, _ = _slide(n, t, noise=5.0, periods=1500, settings=EstimatorSettings(F_min=5.0, K_e=5000.0, Ts=TS))
    assert not est.valid and "too noisy" in est.why and math.degrees(est.sigma) > 15.0
    assert _angle(est.n, UP) < 1.0 and est.refusals > 1000


def _freeform(**over):
    from forcetrack.experiments import bench as B

    bs = next(b for b in B.CATALOG if b.name == "freeform-1-told-flat")
    return B.arm_scenario(bs, "oiac-plus", B.load_tuned("ur5e").get("oiac-plus", {}), 6.0).with_overrides(over)


def test_on_a_freeform_part_told_flat_the_tool_stands_on_the_normal_and_the_force_follows():
    """Held out (workpiece.freeform_seed = 1), told flat, the paper's noise and vibration: standing
    the tool on the estimated normal cuts its angle off the real normal and the force error; with
    an estimator that never has a normal (F_min above any force) the run is the told-flat one."""
    r_flat = ft.simulate(_freeform())
    r_est = ft.simulate(_freeform(**{"workpiece.estimate_normal": True}))
    r_never = ft.simulate(_freeform(**{"workpiece.estimate_normal": True, "workpiece.estimate_force_min": 2.0}))
    flat, est, never = r_flat.metrics, r_est.metrics, r_never.metrics
    # the run says what the estimate did (the JSON's "estimate"): updated, or refused and why
    assert r_flat.estimate is None and "estimate" not in r_flat.to_dict()
    e = r_est.to_dict()["estimate"]
    assert e["normal"]["updates"] > 1000 and e["contact_shift"] is None  # told flat: no move at the touch
    n = r_never.estimate["normal"]
    assert n["updates"] == 0 and n["refusals"] > 1000 and n["last_refusal"].startswith("contact too light")
    assert est["normal_error_max"] < 0.8 * flat["normal_error_max"]
    assert est["force_error_rms"] < 0.6 * flat["force_error_rms"]
    for key in ("force_error_rms", "force_error_max", "normal_error_max"):
        assert never[key] == flat[key], key
    same = ft.simulate(_freeform(**{"workpiece.reference": "estimated"})).metrics
    # 'estimated': the flat start, the estimator on, the told surface moved to the contact (the same
    # TCP targets: the force the same but for round-off)
    assert same["force_error_rms"] == pytest.approx(est["force_error_rms"], rel=1e-6)


def test_the_scenarios_keys_set_the_estimator_and_the_pad():
    from forcetrack.runtime.build import make_task

    sc = ft.load_scenario("paper-ur5e-complex", {
        "workpiece.reference": "flat", "workpiece.estimate_normal": True, "workpiece.estimate_force_min": 0.4,
        "workpiece.estimate_noise_max": 9.0, "workpiece.estimate_baseline": 0.006,
        "workpiece.estimate_rate_max": 7.0, "workpiece.estimate_tau": 0.2, "tool.pad_diameter": 0.06})
    task = make_task(sc)
    s = task.estimator.s
    assert s.F_min == pytest.approx(0.4 * sc.controller.F_d) and s.baseline == 0.006 and s.tau == 0.2
    assert s.sigma_max == pytest.approx(math.radians(9.0)) and s.rate_max == pytest.approx(math.radians(7.0))
    assert s.K_e == sc.controller.K_e_nominal and s.Ts == sc.run.Ts and task.pad_radius == 0.03
    assert make_task(sc.with_overrides({"workpiece.estimate_normal": False})).estimator is None
    assert make_task(sc.with_overrides({"workpiece.estimate_normal": False,
                                        "workpiece.reference": "estimated"})).estimator is not None
    assert make_task(sc.with_overrides({"controller.law": "oracle"})).estimator is None  # told the truth


def test_the_cli_says_the_estimators_refusals_in_one_line(tmp_path, capsys):
    import json

    from forcetrack.cli import main

    args = ["run", "--workpiece", "complex", "--set", "path.kind=horizontal", "--set", "run.duration=3",
            "--set", "workpiece.reference=estimated", "--out", str(tmp_path), "--json", str(tmp_path / "r.json")]
    assert main([*args, "--set", "workpiece.estimate_force_min=2.0"]) == 0
    err = capsys.readouterr().err
    line = [ln for ln in err.splitlines() if ln.startswith("surface estimate: refused")]
    assert len(line) == 1 and "the told normal held there (last: contact too light" in line[0], err
    est = json.loads((tmp_path / "r.json").read_text())["estimate"]
    assert est["normal"]["refusals"] > 0 and 0.0 < est["contact_shift"] < 0.02
    assert f"refused {est['normal']['refusals']} period(s)" in line[0]
    assert main(args) == 0  # estimating: the line says as many refusals as the JSON, none: no line
    err = capsys.readouterr().err
    est = json.loads((tmp_path / "r.json").read_text())["estimate"]["normal"]
    assert est["updates"] > 0
    said = [ln for ln in err.splitlines() if ln.startswith("surface estimate")]
    assert said == ([] if est["refusals"] == 0 else [
        f"surface estimate: refused {est['refusals']} period(s) in contact, the told normal held there "
        f"(last: {est['last_refusal']})"])
