"""The scenario schema: the example verbatim, every key honoured, every bad input refused cleanly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import forcetrack
from forcetrack.cli import main
from forcetrack.run import simulate
from forcetrack.scenario import load_scenario, parse_override, schema_rows

ROOT = Path(__file__).resolve().parents[1]


def test_example_loads_verbatim_and_matches_packaged_default(example_path):
    sc = load_scenario(example_path)
    assert sc.name == "paper-curved-case2"
    assert sc.controller.K_r == 0.6 and sc.controller.variant == "consistent"
    assert sc.n_steps == 5000 and sc.steady_state_start == 5.0
    packaged = ROOT / "src" / "forcetrack" / "data" / "scenarios" / "paper-curved-case2.toml"
    assert packaged.read_text() == example_path.read_text()
    assert forcetrack.default_scenario() == sc.model_copy(update={"base_dir": forcetrack.default_scenario().base_dir})


# key -> overrides that change only that key's effect (some keys only act together with another)
HONOURED = {
    "name": {"name": "other"},
    "controller.law": {"controller.law": "admittance"},
    "controller.variant": {"controller.variant": "as-printed"},
    "controller.force_source": {"controller.force_source": "model", "environment.K_e": 6000.0},
    "controller.M_r": {"controller.M_r": 2.0},
    "controller.B_r": {"controller.B_r": 20.0},
    "controller.K_r": {"controller.K_r": 5.0},
    "controller.F_d": {"controller.F_d": 40.0},
    "controller.K_e_nominal": {"controller.K_e_nominal": 4000.0},
    "controller.compensation": {"controller.compensation": False},
    "controller.filter_cutoff": {"controller.filter_cutoff": 20.0},
    "controller.notch_q": {"controller.notch_q": 5.0, "sensor.vibration_amplitude": 1.0,
                           "sensor.vibration_frequency": 83.0},
    "sensor.accuracy": {"sensor.accuracy": 0.025},
    "environment.contact": {"environment.contact": "kelvin-voigt", "environment.B_e": 50.0},
    "environment.K_e": {"environment.K_e": 8000.0},
    "environment.B_e": {"environment.contact": "kelvin-voigt", "environment.B_e": 50.0},
    "environment.exponent": {"environment.contact": "hunt-crossley", "environment.exponent": 1.2},
    "environment.K_e_profile": {"environment.K_e_profile": "sine", "environment.K_e_variation": 500.0},
    "environment.K_e_variation": {"environment.K_e_profile": "steps", "environment.K_e_variation": 500.0},
    "environment.K_e_period": {"environment.K_e_profile": "sine", "environment.K_e_variation": 500.0,
                               "environment.K_e_period": 1.0},
    "surface.profile": {"surface.profile": "complex"},
    "surface.amplitude": {"surface.amplitude": 0.02},
    "surface.wavelength": {"surface.wavelength": 0.1},
    "surface.slope": {"surface.profile": "slope", "surface.reference_profile": "slope", "surface.slope": 0.1},
    "surface.samples": {"surface.profile": "samples", "surface.samples": "SAMPLES"},
    "surface.feed": {"surface.feed": 0.04},
    "surface.reference_profile": {"surface.reference_profile": "flat"},
    "surface.reference_offset": {"surface.reference_offset": 0.001},
    "surface.reference_tilt": {"surface.reference_tilt": 0.01},
    "robot.servo_lag": {"robot.servo_lag": 0.005},
    "robot.delay_steps": {"robot.delay_steps": 2},
    "robot.start_gap": {"robot.start_gap": 0.01},
    "sensor.noise_std": {"sensor.noise_std": 0.5},
    "sensor.bias": {"sensor.bias": 1.0},
    "sensor.resolution": {"sensor.resolution": 0.5},
    "sensor.vibration_amplitude": {"sensor.vibration_amplitude": 1.0, "sensor.vibration_frequency": 10.0},
    "sensor.vibration_frequency": {"sensor.vibration_amplitude": 1.0, "sensor.vibration_frequency": 10.0},
    "run.Ts": {"run.Ts": 0.001},
    "run.duration": {"run.duration": 3.0},
    "run.seed": {"sensor.noise_std": 0.5, "run.seed": 7},
    "run.settling_band": {"run.settling_band": 0.01},
    "run.steady_state_from": {"run.steady_state_from": 0.5},
}
# keys whose partner in HONOURED must be held fixed in the comparison baseline
BASELINE = {
    "environment.contact": {"environment.B_e": 50.0},
    "environment.B_e": {"environment.contact": "kelvin-voigt"},
    "environment.exponent": {"environment.contact": "hunt-crossley"},
    "environment.K_e_variation": {"environment.K_e_profile": "steps"},
    "environment.K_e_period": {"environment.K_e_profile": "sine", "environment.K_e_variation": 500.0},
    "surface.slope": {"surface.profile": "slope", "surface.reference_profile": "slope"},
    "surface.samples": {"surface.profile": "samples", "surface.samples": "SAMPLES_FLAT"},
    "sensor.vibration_amplitude": {"sensor.vibration_frequency": 10.0},
    "controller.notch_q": {"sensor.vibration_amplitude": 1.0, "sensor.vibration_frequency": 83.0},
    "sensor.vibration_frequency": {"sensor.vibration_amplitude": 1.0, "sensor.vibration_frequency": 20.0},
    "run.seed": {"sensor.noise_std": 0.5},
    "controller.force_source": {"environment.K_e": 6000.0},
}


#: keys that only act on the arm plants: covered by tests/test_arm.py (ARM_HONOURED)
ARM_ONLY = ("workpiece.", "tool.", "path.", "robot.plant", "robot.model", "robot.flange_site",
            "robot.ik_damping", "run.physics_dt", "sensor.zero_before_contact", "environment.friction",
            # robot backends: tests/test_robots.py (open_robot passes them on), tests/test_udp_e2e.py
            "robot.ur_command", "robot.lookahead_time", "robot.servo_gain", "robot.watchdog_periods",
            "robot.servo_model",  # tests/test_servo_measured.py
            # the supervisor and the faults act on robots: tests/test_safety.py, each key
            "safety.", "faults.", "sensor.range",
            )


def test_every_schema_key_is_covered_here():
    from forcetrack.laws import law_parameters

    law_keys = {f"controller.{k}" for k in law_parameters()}  # tests/test_law_registry.py
    keys = {r[0] for r in schema_rows() if not r[0].startswith(ARM_ONLY)} - law_keys
    assert keys == set(HONOURED)


def _fingerprint(res):
    tr = res.trace
    return np.concatenate([tr.t, tr.F_true, tr.F, tr.X_t, tr.X_e_told, tr.K_star]), res.metrics, res.scenario.name


@pytest.mark.parametrize("key", sorted(HONOURED))
def test_every_key_is_honoured(key, example_path, tmp_path):
    s = np.linspace(0, 0.2, 41)
    (tmp_path / "bump.csv").write_text("# s, h\n" + "".join(f"{a},{0.005 * np.sin(31 * a)}\n" for a in s))
    (tmp_path / "flat.csv").write_text("".join(f"{a},0.0\n" for a in s))

    def fix(d):
        return {k: (str(tmp_path / "bump.csv") if v == "SAMPLES" else str(tmp_path / "flat.csv")
                    if v == "SAMPLES_FLAT" else v) for k, v in d.items()}

    base = load_scenario(example_path, {"run.duration": 2.0, "safety.allow_unstable": True})  # (a key may destabilise)
    a = simulate(base.with_overrides(fix(BASELINE.get(key, {}))), trace=True)
    b = simulate(base.with_overrides(fix(HONOURED[key])), trace=True)
    fa, fb = _fingerprint(a), _fingerprint(b)
    same_trace = fa[0].shape == fb[0].shape and np.allclose(fa[0], fb[0], equal_nan=True, rtol=0, atol=0)
    assert not (same_trace and fa[1] == fb[1] and fa[2] == fb[2]), f"{key} changed nothing"


def test_override_parsing():
    assert parse_override("controller.law=admittance") == ("controller.law", "admittance")
    assert parse_override("controller.K_r = 1") == ("controller.K_r", 1)
    assert parse_override("controller.compensation=false") == ("controller.compensation", False)
    assert parse_override('surface.samples="a b.csv"') == ("surface.samples", "a b.csv")


def test_int_is_accepted_for_float(example_path):
    assert load_scenario(example_path, {"controller.K_r": 1}).controller.K_r == 1.0


BAD = {
    "malformed": ("[controller\nlaw = 'oiac'\n", "not valid TOML"),
    "unknown section": ("[controler]\nlaw = 'oiac'\n", "unknown key 'controler'"),
    "misspelt key": ("[controller]\nM_R = 1.0\n", "unknown key 'controller.M_R'"),
    "wrong type": ("[controller]\nM_r = 'heavy'\n", "controller.M_r = 'heavy'"),
    "wrong type bool": ("[controller]\ncompensation = 1\n", "controller.compensation = 1"),
    "M_r <= 0": ("[controller]\nM_r = 0.0\n", "controller.M_r = 0.0: must be a number > 0"),
    "Ts <= 0": ("[run]\nTs = -0.002\n", "run.Ts = -0.002: must be a number > 0"),
    "negative stiffness": ("[environment]\nK_e = -5000.0\n", "environment.K_e = -5000.0"),
    "negative K_r": ("[controller]\nK_r = -0.6\n", "controller.K_r = -0.6"),
    "duration <= 0": ("[run]\nduration = 0.0\n", "run.duration = 0.0"),
    "unknown profile": ("[surface]\nprofile = 'wavy'\n", "surface.profile = 'wavy': must be one of"),
    "unknown law": ("[controller]\nlaw = 'pid'\n", "controller.law = 'pid': must be one of 'admittance', 'oiac'"),
    "missing csv": ("[surface]\nprofile = 'samples'\nsamples = 'nothere.csv'\n", "surface.samples = 'nothere.csv': file not found"),
    "filter above Nyquist": ("[controller]\nfilter_cutoff = 400.0\n", "controller.filter_cutoff = 400.0"),
    "nan": ("[controller]\nB_r = nan\n", "controller.B_r = nan"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_and_exit_2(case, tmp_path, capsys):
    text, expected = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code = main(["simulate", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert expected in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("args,expected", [
    (["--set", "controller.M_r=-1"], "controller.M_r = -1"),
    (["--set", "controller.typo=1"], "unknown key 'controller.typo'"),
    (["--set", "nosuch.key=1"], "unknown section 'nosuch'"),
    (["--set", "controller.law"], "not of the form section.key=value"),
])
def test_bad_override(args, expected, example_path, capsys):
    code = main(["simulate", str(example_path), *args])
    err = capsys.readouterr().err
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1


def test_console_script_has_no_traceback(tmp_path):
    """Through the installed command, as a user runs it."""
    path = tmp_path / "bad.toml"
    path.write_text("[run]\nTs = 0\n")
    proc = subprocess.run([sys.executable, "-m", "forcetrack.cli", "simulate", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "forcetrack: scenario error: run.Ts = 0: must be a number > 0 and <= 0.1 (s)"
    proc = subprocess.run([sys.executable, "-m", "forcetrack.cli", "simulate", str(tmp_path / "none.toml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "neither a file nor a built-in scenario" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_docs_schema_table_is_current(capsys):
    """docs/scenarios.md's table is exactly what `forcetrack schema --markdown` prints."""
    assert main(["schema", "--markdown"]) == 0
    table = capsys.readouterr().out.strip()
    page = (ROOT / "docs" / "scenarios.md").read_text()
    assert table in page
    for key, *_ in schema_rows():
        assert f"| `{key}` |" in page, key
