"""The UR5e in MuJoCo: contact as set, force held on a flat part, the loop end to end, every arm key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import forcetrack as ft
from forcetrack.cli import main
from forcetrack.errors import ScenarioError
from forcetrack.runtime.arm_axis import ArmPlant
from forcetrack.scenario import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
QUIET = {"tool": {"vibration_1x": 0.0, "vibration_2x": 0.0}}


def _arm(**sections):
    data = {"robot": {"plant": "ur5e"}, "controller": {"F_d": 10.0, "B_r": 400.0}, **QUIET}  # stable gains (the check)
    for k, v in sections.items():
        data[k] = {**data.get(k, {}), **v}
    return scenario_from_dict(data)


@pytest.mark.parametrize("kind", ["curved", "complex"])
@pytest.mark.parametrize("K", [5000.0, 9000.0])
def test_push_test_contact_stiffness_holds_as_set(kind, K):
    """Force against actual penetration, quasi-static, within 10 % of the setting on both parts."""
    sc = _arm(workpiece={"kind": kind}, environment={"contact": "kelvin-voigt", "K_e": K, "B_e": 30.0})
    pl = ArmPlant(sc)
    pl.reset()
    points = []
    for X in (0.001, 0.002, 0.003):
        for _ in range(1000):
            o = pl.step(X)
        points.append((o.X_a - o.X_e, o.F_true))
    d, F = np.array(points).T
    assert np.all(d > 0) and np.all(F > 0)
    slope = np.polyfit(d, F, 1)[0]  # the stiffness, independent of any offset in the penetration
    assert slope == pytest.approx(K, rel=0.10)
    assert np.all(np.abs(F / d - K) < 0.10 * K)


def test_flat_part_holds_F_d_without_noise():
    sc = _arm(workpiece={"kind": "curved", "radius": 50.0}, path={"kind": "horizontal"},
              environment={"contact": "kelvin-voigt", "K_e": 5000.0, "B_e": 30.0},
              sensor={"resolution": 0.0}, run={"duration": 12.0})
    r = ft.simulate(sc, trace=True)
    tr = r.trace
    track = tr.phase == 3
    assert track.sum() > 1000
    steady = track & (tr.t > tr.t[track][0] + 1.0)
    assert np.max(np.abs(tr.F_true[steady] - 10.0)) < 0.2
    assert r.metrics["contact_loss_fraction"] == 0.0


def test_loop_phases_and_trace():
    sc = _arm(path={"kind": "horizontal"}, run={"duration": 30.0})
    r = ft.simulate(sc, trace=True)
    tr = r.trace
    phases = [int(p) for p in tr.phase]
    assert sorted(set(phases)) == [0, 1, 2, 3, 4]
    assert phases == sorted(phases)  # settle -> approach -> dwell -> track -> retreat
    approach = tr.phase == 1
    v = np.diff(tr.X_t[approach]) / sc.run.Ts
    assert np.all(v <= 0.02 + 1e-9)  # the guarded approach at <= 20 mm/s
    assert tr.F_true[-1] == 0.0  # retreated
    assert tr.q.shape == (len(tr.t), 6) and tr.tcp_pos.shape == (len(tr.t), 3)
    # the TCP went along the path: x spans the horizontal centerline in the part frame
    part = ArmPlant(sc).part
    x_local = np.array([part.to_local(p)[0] for p in tr.tcp_pos[tr.phase == 3]])
    assert x_local.min() < -0.07 and x_local.max() > 0.07
    assert r.metrics["real_time_factor"] > 0 and r.wall_time > 0 and "wall_time" not in r.metrics


@pytest.mark.parametrize("keep_actuators", [True, False])
def test_user_mjcf_arm_runs_end_to_end(tmp_path, keep_actuators):
    """A user's MJCF arm: the UR5e written to a file, tool attached at a named site; with its own
    position actuators (used as they are) or without (servos added, kp 1000 N m/rad: softer, so the
    admittance needs more damping)."""
    from forcetrack.plants.ur5e import ur5e_spec

    spec = ur5e_spec()
    if not keep_actuators:
        for a in list(spec.actuators):
            spec.delete(a)
    spec.site("flange").name = "ee_site"
    (tmp_path / "arm.xml").write_text(spec.to_xml())
    B_r = 130.0 if keep_actuators else 400.0
    (tmp_path / "s.toml").write_text(
        '[robot]\nplant = "mjcf"\nmodel = "arm.xml"\nflange_site = "ee_site"\n'
        f'[controller]\nF_d = 10.0\nB_r = {B_r}\n[path]\nkind = "horizontal"\n[run]\nduration = 6.0\n')
    sc = load_scenario(tmp_path / "s.toml")
    pl = ArmPlant(sc)
    assert pl.arm.n == 6 and len(pl.arm.actuator_ids) == 6
    if not keep_actuators:
        # servos of 1000 N m/rad cannot hold the arm up: it falls 14 mm into the part within 0.1 s of
        # the start, whatever is commanded; the check sees that its step response is no servo's and
        # refuses the run before anything moves (docs/safety.md: what the supervisor cannot catch)
        with pytest.raises(ScenarioError, match="not a lag after a delay"):
            ft.simulate(sc)
        assert main(["simulate", str(tmp_path / "s.toml")]) == 2
        return
    r = ft.simulate(sc)
    assert r.metrics["first_contact_time"] is not None
    assert r.metrics["contact_loss_fraction"] == 0.0
    assert r.metrics["force_error_max"] < 3.0
    (tmp_path / "bad.toml").write_text('[robot]\nplant = "mjcf"\nmodel = "arm.xml"\nflange_site = "nope"\n')
    assert main(["simulate", str(tmp_path / "bad.toml")]) == 2


@pytest.mark.parametrize("name", ["paper-ur5e-curved", "paper-ur5e-complex"])
def test_short_examples(name):
    """The paper's experiments, shortened: contact made and held (at the examples' damping, stable
    under the arm's servo through UR's servoJ; the paper's B_r = 40 is not: see REPRODUCTION.md)."""
    ov = {"path.kind": "horizontal", "run.duration": 4.0}
    sc = load_scenario(ROOT / "examples" / f"{name}.toml", ov)
    r = ft.simulate(sc)
    assert r.metrics["contact_loss_fraction"] == 0.0
    assert r.metrics["force_error_rms"] < 1.0


def test_paper_gains_on_the_freeform_part_lose_contact():
    """Measured, and predicted by the stability analysis with the arm's servo lag (REPRODUCTION.md)."""
    from forcetrack.experiments.section5 import PAPER_GAINS_SAFETY

    ov = {"path.kind": "horizontal", "run.duration": 4.0, "controller.B_r": 40.0}
    sc = load_scenario(ROOT / "examples" / "paper-ur5e-complex.toml", ov)
    with pytest.raises(ScenarioError, match="below the smallest stable"):  # refused before moving
        ft.simulate(sc)
    # run as the paper printed it, with the supervisor's limits opened (as Sect. 5's study does)
    assert ft.simulate(sc.with_overrides(PAPER_GAINS_SAFETY)).metrics["contact_loss_fraction"] > 0.2


ARM_HONOURED = {
    "workpiece.kind": {"workpiece.kind": "complex", "controller.B_r": 400.0},
    "workpiece.radius": {"workpiece.radius": 0.2},
    "workpiece.length": {"workpiece.length": 0.25},
    "workpiece.yaw": {"workpiece.yaw": 0.3},
    "workpiece.position": {"workpiece.position": [-0.45, -0.13, 0.20]},
    "workpiece.reference": {"workpiece.reference": "flat"},
    "workpiece.reference_offset": {"workpiece.reference_offset": 0.001},
    "workpiece.estimate_normal": {"workpiece.estimate_normal": True},
    "tool.mass": {"tool.mass": 0.8},
    "tool.rpm": {"tool.rpm": 7000.0, "tool.vibration_1x": 0.4},
    "tool.vibration_1x": {"tool.vibration_1x": 0.4},
    "path.kind": {"path.kind": "vertical"},
    "path.speed": {"path.speed": 0.05},
    "path.approach_speed": {"path.approach_speed": 0.01},
    "path.dwell": {"path.dwell": 0.2},
    "robot.ik_damping": {"robot.ik_damping": 0.2},
    "robot.delay_steps": {"robot.delay_steps": 2},
    "environment.friction": {"environment.friction": 0.8},
    "sensor.zero_before_contact": {"sensor.zero_before_contact": True, "sensor.bias": 0.5},
    "run.physics_dt": {"run.physics_dt": 0.0005},
    "controller.notch_q": {"controller.notch_q": 5.0, "tool.vibration_1x": 0.4},
}


@pytest.fixture(scope="module")
def arm_baseline():
    base = {"path.kind": "horizontal", "run.duration": 1.6, "sensor.resolution": 0.0}
    sc = ft.default_scenario("paper-ur5e-curved.toml").with_overrides(
        {**base, "tool.vibration_1x": 0.0, "tool.vibration_2x": 0.0, "sensor.noise_std": 0.0,
         "sensor.zero_before_contact": False, "sensor.accuracy": 0.0})
    return sc, ft.simulate(sc, trace=True)


@pytest.mark.parametrize("key", sorted(ARM_HONOURED))
def test_every_arm_key_is_honoured(key, arm_baseline):
    sc, a = arm_baseline
    ov = dict(ARM_HONOURED[key])
    if key == "controller.notch_q" or key == "tool.rpm":
        sc = sc.with_overrides({"tool.vibration_1x": 0.4})
        a = ft.simulate(sc, trace=True)
        ov.pop("tool.vibration_1x", None)
    if key == "sensor.zero_before_contact":
        sc = sc.with_overrides({"sensor.bias": 0.5})
        a = ft.simulate(sc, trace=True)
        ov.pop("sensor.bias")
    if key == "workpiece.kind":
        sc = sc.with_overrides({"controller.B_r": 400.0})  # stable on both parts
        a = ft.simulate(sc, trace=True)
    b = ft.simulate(sc.with_overrides(ov), trace=True)
    fa = np.concatenate([a.trace.F_true, a.trace.X_t, a.trace.F_ctrl, a.trace.tcp_pos.ravel()])
    fb = np.concatenate([b.trace.F_true, b.trace.X_t, b.trace.F_ctrl, b.trace.tcp_pos.ravel()])
    assert fa.shape != fb.shape or not np.array_equal(fa, fb), f"{key} changed nothing"


def test_arm_keys_are_all_covered():
    from forcetrack.scenario import schema_rows

    arm_keys = {r[0] for r in schema_rows() if r[0].startswith(("workpiece.", "tool.", "path."))}
    covered = set(ARM_HONOURED) | {"workpiece.material", "workpiece.width", "workpiece.amplitude",
                                   "workpiece.height_map", "tool.pad_diameter", "tool.length",
                                   "tool.vibration_2x", "path.accel", "path.step_over", "path.margin",
                                   "path.retreat",
                                   # tests/test_normal_error.py (the numbered freeform parts),
                                   # tests/test_surface_estimator.py (the estimator's settings) and
                                   # tests/test_surface_map.py (the surface learned, told the next pass)
                                   "workpiece.freeform_seed", "workpiece.estimate_force_min",
                                   "workpiece.estimate_noise_max", "workpiece.estimate_baseline",
                                   "workpiece.estimate_rate_max", "workpiece.estimate_tau",
                                   "workpiece.learn_surface", "workpiece.map_cell", "workpiece.reference_map"}
    assert arm_keys <= covered, arm_keys - covered


def test_height_map_part(tmp_path):
    """A freeform part from a height-map file (NPY) runs and its surface is the file's."""
    x = np.linspace(-0.1, 0.1, 41)
    y = np.linspace(-0.075, 0.075, 31)
    h = 0.004 * np.outer(np.cos(np.pi * y / 0.15), np.cos(np.pi * x / 0.2))
    np.save(tmp_path / "part.npy", h)
    (tmp_path / "s.toml").write_text(
        '[robot]\nplant = "ur5e"\n[controller]\nF_d = 10.0\nB_r = 400.0\n'
        '[workpiece]\nkind = "complex"\nheight_map = "part.npy"\n[path]\nkind = "horizontal"\n'
        '[run]\nduration = 3.0\n')
    sc = load_scenario(tmp_path / "s.toml")
    part = ArmPlant(sc).part
    assert part.surface(0.0, 0.0)[0] == pytest.approx(0.004, rel=1e-6)
    assert part.surface(0.1, 0.0)[0] == pytest.approx(0.0, abs=1e-9)
    r = ft.simulate(sc)
    assert r.metrics["contact_loss_fraction"] == 0.0


def test_cli_run_arm_writes_figure_log_and_csv(tmp_path, capsys):
    js = tmp_path / "r.json"
    code = main(["run", "--out", str(tmp_path), "--json", str(js), "--set", "path.kind=horizontal",
                 "--set", "run.duration=2.0"])
    assert code == 0
    import json

    data = json.loads(js.read_text())
    assert {"real_time_factor", "force_error_rms"} <= set(data["metrics"]) and "wall_time" not in data["metrics"]
    assert data["scenario"] == "paper-ur5e-curved" and data["config"]["robot"]["plant"] == "ur5e"
    assert data["command"] == "run" and data["wall_time"] > 0
    for suffix in (".png", ".mcap", ".csv"):
        assert (tmp_path / f"paper-ur5e-curved{suffix}").stat().st_size > 1000
    assert main(["plot", str(tmp_path / "paper-ur5e-curved.mcap"), "--out", str(tmp_path / "re.png")]) == 0
    assert (tmp_path / "re.png").stat().st_size > 10_000


def test_cli_view_without_display_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["run", "--view", "--out", str(tmp_path), "--set", "run.duration=0.5"]) == 0
    assert "needs a display" in capsys.readouterr().err


@pytest.mark.render
def test_cli_render(tmp_path, capsys):
    png = tmp_path / "r.png"
    assert main(["run", "--render", str(png), "--out", str(tmp_path), "--set", "path.kind=horizontal",
                 "--set", "run.duration=8.0"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    from matplotlib.image import imread

    img = imread(png)
    assert img.shape[:2] == (480, 640) and img[..., :3].std() > 0.01  # a picture, not a blank


def test_cli_uncertainty(capsys):
    assert main(["uncertainty"]) == 0
    assert "2.804" in capsys.readouterr().out


def test_arm_log_survives_a_killed_run(tmp_path):
    """`forcetrack run` killed halfway leaves a readable MCAP log of what it did."""
    import signal
    import subprocess
    import sys
    import time

    from forcetrack.log import read_log

    proc = subprocess.Popen([sys.executable, "-m", "forcetrack.cli", "run", "--out", str(tmp_path),
                             "--set", "path.kind=raster", "--set", "run.duration=600"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = tmp_path / "paper-ur5e-curved.mcap"
    deadline = time.time() + 60
    while time.time() < deadline and (not log.exists() or log.stat().st_size < 300_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    data = read_log(log)
    assert len(data["t"]) >= 500
    assert np.allclose(np.diff(data["t"]), 0.002)
    assert data["q"].shape[1] == 6 and np.all(np.isfinite(data["F_true"]))


@pytest.mark.parametrize("law", sorted(ft.laws.LAWS))
def test_every_law_runs_on_the_arm(law):
    """Every law of the benchmark, by name in controller.law, on the UR5e (the curved part, the
    benchmark's tuned parameters): it makes contact and tracks with finite metrics."""
    from forcetrack.experiments import bench as B

    bs = next(b for b in B.CATALOG if b.name == "paper-curved")
    from forcetrack.errors import SafetyStop

    try:
        r = ft.simulate(B.arm_scenario(bs, law, B.load_tuned("ur5e").get(law, {}), 2.0))
    except SafetyStop as exc:  # a law the supervisor stops (dahi through UR's servoJ, BENCHMARKS-ur5e.md)
        part = exc.partial
        assert law == "dahi", str(exc)  # the only one today: a new one is news
        assert part.metrics["first_contact_time"] is not None
        # (it bounced off and rushed back: the reapproach clamp holds the impact, docs/safety.md)
        assert part.metrics["force_true_max"] < 1.2 * part.safety["limits"]["force_max"]
        assert part.safety["action"] == "retreat"
        return
    assert r.metrics["first_contact_time"] is not None
    assert np.isfinite(r.metrics["force_error_rms"]) and r.metrics["real_time_factor"] > 0
