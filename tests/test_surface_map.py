"""The surface learned from the contact along a path (``sensing.surface_map``), saved as a height map
and told to the next pass (``workpiece.learn_surface``, ``workpiece.reference = 'map'``; docs/surface.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import forcetrack as ft
from forcetrack.cli import main
from forcetrack.errors import ScenarioError
from forcetrack.experiments import bench as B
from forcetrack.plants.parts import Part, load_height_map
from forcetrack.sensing.surface_map import DWELL_MIN, SurfaceMap

R = 0.0254  # m, the pad's radius (2 inch)
K = 9000.0  # N/m, the true stiffness of these tests' parts


def _f(x):
    """A surface along x (m): its height and slope, steep enough (up to 0.16 m/m) to matter."""
    return 0.004 * math.sin(40.0 * x), 0.16 * math.cos(40.0 * x)


def _press(m, x, F, lag=0.0, mu=0.3, v=1.0, rng=None, noise=0.0):
    """One period of a pad pressed with the normal force F (N) at x (m) on the part of :func:`_f`
    (about its y = 0 line, the part at the origin): its centre, the force with friction along the
    motion (direction v = +-1, 0: at rest, which pushes along the tool), and a kept normal off the
    true one by ``lag`` rad along the path (an estimate that lags)."""
    h, g = _f(x)
    n = np.array([-g, 0.0, 1.0]) / math.hypot(g, 1.0)
    t = np.array([1.0, 0.0, g]) / math.hypot(g, 1.0)
    c = np.array([x, 0.0, h])
    C = c + (R - F / K) * n
    f = F * n - mu * F * v * t
    if rng is not None:
        f = f + noise * rng.standard_normal(3)
    a = math.atan2(-g, 1.0) + lag  # the kept normal's angle in the x-z plane, off the true one
    kept = np.array([math.sin(a), 0.0, math.cos(a)])
    up = kept  # the tool stands on the kept normal
    tcp = C - R * up
    F_axial = float(np.dot(f, up))
    return m.add(tcp, up, kept, F_axial, f)


def _part():
    return Part("flat", 0.2, 0.15, (0.0, 0.0, 0.0), 0.0)


def _learn(lag=math.radians(6.0), noise=0.0, dwell=True):
    """A dwell at x = -0.07 (the force rising 5 -> 15 N and back), then a pass to x = 0.07 at 25 mm/s
    (500 Hz) with a force varying 10 +- 1 N, the kept normal lagging by ``lag``."""
    rng = np.random.default_rng(3)
    m = SurfaceMap(_part(), 0.002, 5000.0, R, 5.0)
    if dwell:
        for k in range(250):
            _press(m, -0.07, 10.0 - 5.0 * math.cos(2 * math.pi * k / 250), lag, v=0.0, rng=rng, noise=noise)
    for k in range(int(0.14 / 0.025 / 0.002)):
        x = -0.07 + 0.025 * 0.002 * k
        _press(m, x, 10.0 + math.sin(2 * math.pi * 3.0 * k * 0.002), lag, rng=rng, noise=noise)
    return m


def test_the_map_rebuilds_the_surface_under_a_lagging_estimate_at_the_dwells_stiffness():
    """The kept normal 6 deg off, the nominal stiffness 5000 N/m for a true 9000, the force varying
    by 1 N: the heights along the path within 10 um of the surface (with the kept normal and the
    nominal stiffness as they are, 0.9 mm off), the slopes within 0.002."""
    m = _learn()
    K_id, src = m.stiffness()
    assert src == "identified" and abs(K_id - K) < 0.01 * K, (K_id, src)
    hm = m.heights()
    xs, ys = m.grid()
    j = int(np.argmin(np.abs(ys)))
    on = (xs > -0.066) & (xs < 0.066)
    true = np.array([_f(x)[0] for x in xs[on]])
    assert np.max(np.abs(hm[j, on] - true)) < 1e-5, np.max(np.abs(hm[j, on] - true))
    inner = (xs > -0.064) & (xs < 0.064)  # (the nodes at the path's ends: one-sided differences)
    slope = np.gradient(hm[j], xs)[inner]
    assert np.max(np.abs(slope - np.array([_f(x)[1] for x in xs[inner]]))) < 2e-3
    # across the path the map carries the line's plane: flat across here, so each column is one height
    assert np.allclose(hm[:, on], hm[j, on][None, :], atol=1e-9)
    # told the nominal stiffness instead, the heights are off by about F (1/5000 - 1/9000) = 0.89 mm
    m.set_stiffness(5000.0)
    assert m.stiffness() == (5000.0, "set")
    off = m.heights()[j, on] - true
    assert 0.8e-3 < np.median(off) < 1.0e-3


def test_sensor_noise_averages_out_and_the_scatter_is_reported():
    m = _learn(noise=0.1)
    hm = m.heights()
    xs, ys = m.grid()
    j = int(np.argmin(np.abs(ys)))
    on = (xs > -0.066) & (xs < 0.066)
    assert np.max(np.abs(hm[j, on] - np.array([_f(x)[0] for x in xs[on]]))) < 3e-5
    s = m.summary()
    assert s["points"] == m.points and s["nodes_visited"] == int(m.visited.sum()) and s["K_e_source"] == "identified"
    assert 0.0 < s["sigma_median"] < 1e-4


def test_no_dwell_no_stiffness_identified_the_nominal_one_says_why():
    m = _learn(dwell=False)
    K_used, src = m.stiffness()
    assert K_used == 5000.0 and src.startswith("nominal (") and "rest" in src


def test_points_too_light_or_not_finite_are_not_kept_and_an_empty_map_says_so():
    m = SurfaceMap(_part(), 0.002, 5000.0, R, 5.0)
    up = (0.0, 0.0, 1.0)
    assert not m.add((0, 0, 0), up, up, 4.9, (0, 0, 4.9))  # below F_min
    assert not m.add((0, 0, 0), up, up, math.nan, (0, 0, 1.0))
    assert not m.add((0, 0, 0), up, up, 10.0, (0, math.inf, 10.0))
    assert not m.add((0, 0, 0), up, (1.0, 0.0, 0.0), 10.0, (0, 0, 10.0))  # a normal not out of the part
    assert m.points == 0
    with pytest.raises(ValueError, match="no surface learned"):
        m.heights()
    with pytest.raises(ValueError, match="cell"):
        SurfaceMap(_part(), 0.0, 5000.0, R, 5.0)
    with pytest.raises(ValueError, match="K_e"):
        m.set_stiffness(-1.0)


def test_the_fill_extends_the_plane_of_the_nearest_visited_node():
    """Points on a tilted plane along one line: every node of the map on that plane."""
    m = SurfaceMap(_part(), 0.005, 5000.0, R, 1.0)
    gx, gy = 0.05, -0.03
    n = np.array([-gx, -gy, 1.0]) / math.sqrt(1 + gx * gx + gy * gy)
    for k in range(2000):
        x = -0.06 + 0.12 * k / 1999
        c = np.array([x, 0.0, gx * x])
        F = 10.0
        C = c + (R - F / 5000.0) * n
        m.add(C - R * n, n, n, F, F * n)
    hm = m.heights()
    xs, ys = m.grid()
    X, Y = np.meshgrid(xs, ys)
    inside = (np.abs(X) < 0.055)
    assert np.max(np.abs((hm - (gx * X + gy * Y))[inside])) < 2e-6


def test_save_writes_what_the_height_map_keys_read(tmp_path):
    m = _learn()
    p = m.save(tmp_path / "deep" / "surface.csv")
    text = p.read_text()
    assert text.startswith("# forcetrack: the surface learned") and "workpiece.reference_map" in text
    hm = load_height_map(p)
    assert hm.shape == (m.ny, m.nx) and np.allclose(hm, m.heights(), atol=1e-12)
    q = m.save(tmp_path / "surface.npy")
    assert np.array_equal(load_height_map(q), m.heights())
    told = Part("complex", 0.2, 0.15, (0.0, 0.0, 0.0), 0.0, height_map=hm)
    assert abs(told.surface(0.01, 0.0)[0] - _f(0.01)[0]) < 2e-5


def _arm(extra=None, duration=3.0):
    return ft.load_scenario("paper-ur5e-complex", {"path.kind": "horizontal", "run.duration": duration,
                                                   "workpiece.freeform_seed": 1, **(extra or {})})


def _physics(m):
    return {k: v for k, v in m.items() if k not in ("real_time_factor", "wall_time")}


def test_learning_does_not_change_the_run():
    a = ft.simulate(_arm({"workpiece.reference": "estimated"}))
    b = ft.simulate(_arm({"workpiece.reference": "estimated", "workpiece.learn_surface": True}))
    assert _physics(a.metrics) == _physics(b.metrics) and a.surface is None and b.surface is not None and b.surface.points > 500
    c = ft.simulate(_arm({"workpiece.reference": "flat", "workpiece.learn_surface": True}))
    d = ft.simulate(_arm({"workpiece.reference": "flat"}))
    assert _physics(c.metrics) == _physics(d.metrics) and c.surface.points > 500  # without an estimator too (the told normal)
    assert b.to_dict()["surface"]["points"] == b.surface.points
    assert (b.surface.nx, b.surface.ny) == (101, 76)  # workpiece.map_cell: 2 mm over 0.2 x 0.15 m
    e = ft.simulate(_arm({"workpiece.learn_surface": True, "workpiece.map_cell": 0.005, "run.duration": 1.5}))
    assert (e.surface.nx, e.surface.ny) == (41, 31) and e.surface.cell == 0.005


def test_a_second_pass_told_the_learned_surface_tracks_as_told_the_part(tmp_path):
    """freeform-1 (held out), oiac-plus: the first pass on the estimated normal learns the surface;
    the second, told it, tracks better than the first and much better than told flat; the map along
    the path is within 0.1 mm of the part (measured: 7 um scatter, 10 um mean)."""
    tuned = B.load_tuned("ur5e").get("oiac-plus", {})
    cat = {b.name: b for b in B.CATALOG}
    first = B.arm_scenario(cat["freeform-1-estimated"], "oiac-plus", tuned, 12.0)
    r1, stop1 = B.arm_run(first.with_overrides({"workpiece.learn_surface": True}))
    assert stop1 is None and r1.surface.stiffness()[1] == "identified"
    assert abs(r1.surface.stiffness()[0] - 9000.0) < 500.0
    path = r1.surface.save(tmp_path / "learned.csv")
    from forcetrack.runtime.build import make_part

    real = make_part(first)
    hm = load_height_map(path)
    xs, ys = r1.surface.grid()
    j = int(np.argmin(np.abs(ys)))
    on = (xs > -0.07) & (xs < 0.07)
    err = hm[j, on] - np.array([real.surface(x, ys[j])[0] for x in xs[on]])
    assert np.max(np.abs(err)) < 1e-4, np.max(np.abs(err))
    second = B.arm_scenario(cat["freeform-1-learned"], "oiac-plus", tuned, 12.0).with_overrides(
        {"workpiece.reference": "map", "workpiece.reference_map": str(path)})
    r2, stop2 = B.arm_run(second)
    flat, _ = B.arm_run(B.arm_scenario(cat["freeform-1-told-flat"], "oiac-plus", tuned, 12.0))
    e1, e2, ef = (r.metrics["force_error_rms"] for r in (r1, r2, flat))
    assert stop2 is None and e2 < 0.8 * e1 and e2 < 0.4 * ef, (e1, e2, ef)
    assert r2.metrics["normal_error_max"] < 0.5 * r1.metrics["normal_error_max"]


def test_the_learning_pass_runs_past_the_paths_start_and_the_next_pass_tracks_as_the_oracle(monkeypatch):
    """freeform-2 (held out): learned over the row's own path, the map is extrapolated where the next
    pass, standing on the normal, first touches (the first pass's pad touched 4.6 mm ahead of its
    centre); learned over a path B.LEARN_LEAD longer at each end (the bench's _LearnedMaps), the
    next pass is within issue 13's 1.2x the oracle's RMS and 2x its max."""
    tuned = B.load_tuned("ur5e")
    cat = {b.name: b for b in B.CATALOG}
    margins = []
    run = B.arm_run

    def spy(sc):
        margins.append(sc.path.margin)
        return run(sc)

    monkeypatch.setattr(B, "arm_run", spy)
    with B._LearnedMaps(tuned, 12.0) as maps:
        lead = maps.path("freeform-2-estimated")
        row = cat["freeform-2-learned"]
        base = B.arm_scenario(row, "oiac-plus", tuned["oiac-plus"], 12.0)
        assert margins == [pytest.approx(base.path.margin - B.LEARN_LEAD)]
        r0, _ = run(B.arm_scenario(cat["freeform-2-estimated"], "oiac-plus", tuned["oiac-plus"], 12.0)
                    .with_overrides({"workpiece.learn_surface": True}))
        own = maps.path("freeform-2-estimated").replace(".csv", "-own.csv")
        r0.surface.save(own)
        told = {p: run(base.with_overrides({"workpiece.reference": "map", "workpiece.reference_map": p}))[0].metrics
                for p in (lead, own)}
    oracle = run(B.arm_scenario(row, "oracle", tuned["oracle"], 12.0))[0].metrics
    assert told[lead]["force_error_rms"] < 0.6 * told[own]["force_error_rms"], told
    assert told[lead]["force_error_rms"] <= 1.2 * oracle["force_error_rms"], (told[lead], oracle)
    assert told[lead]["force_error_max"] <= 2.0 * oracle["force_error_max"], (told[lead], oracle)


def test_reference_map_needs_its_file_and_says_so_in_one_line(tmp_path):
    with pytest.raises(ScenarioError, match=r"workpiece.reference = 'map': needs workpiece.reference_map"):
        _arm({"workpiece.reference": "map"})
    with pytest.raises(ScenarioError, match=r"workpiece.reference_map = .*file not found"):
        _arm({"workpiece.reference": "map", "workpiece.reference_map": str(tmp_path / "none.csv")})
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2\n3,4\n")
    sc = _arm({"workpiece.reference": "map", "workpiece.reference_map": str(bad)})
    with pytest.raises(ScenarioError, match=r"workpiece.reference_map = .*at least 3 x 3"):
        ft.simulate(sc)
    with pytest.raises(ScenarioError, match="workpiece.map_cell"):
        _arm({"workpiece.map_cell": 0.0})


def test_cli_run_writes_the_learned_surface_and_the_next_run_is_told_it(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "--workpiece", "complex", "--set", "path.kind=horizontal", "--set", "run.duration=4",
            "--set", "workpiece.reference=estimated", "--set", "workpiece.learn_surface=true", "--out", str(out)]
    assert main(args) == 0
    learned = out / "paper-ur5e-complex-surface.csv"
    assert learned.is_file() and f"wrote {learned}" in capsys.readouterr().err
    assert main(["run", "--workpiece", "complex", "--set", "path.kind=horizontal", "--set", "run.duration=4",
                 "--set", "workpiece.reference=map", "--set", f"workpiece.reference_map={learned}",
                 "--out", str(tmp_path / "second")]) == 0
    assert "force_error_rms" in capsys.readouterr().out
    assert main(["run", "--set", "workpiece.reference=map"]) == 2
    assert "needs workpiece.reference_map" in capsys.readouterr().err


def test_bench_rows_told_a_learned_surface_learn_it_from_their_rows():
    cat = {b.name: b for b in B.CATALOG}
    learned = [b for b in B.CATALOG if b.learn_from]
    assert {b.name for b in learned} == {"curved-told-flat-learned", "freeform-1-learned", "freeform-2-learned"}
    for b in learned:
        src = cat[b.learn_from]
        assert b.arm_base == src.arm_base and not b.axis and b.told_wrong
        assert src.arm.get("workpiece.freeform_seed") == b.arm.get("workpiece.freeform_seed")
    res = B.run_bench("ur5e", quick=True, laws=["oracle", "admittance"], scenarios=["freeform-1-learned"])
    assert {(r["scenario"], r["law"]) for r in res.results} == {("freeform-1-learned", "oracle"),
                                                               ("freeform-1-learned", "admittance")}
    assert all(math.isfinite(r["metrics"]["force_error_rms"]) for r in res.results)


def test_dwell_min_is_what_identification_needs():
    m = SurfaceMap(_part(), 0.002, 5000.0, R, 5.0)
    for k in range(DWELL_MIN - 1):
        _press(m, 0.0, 6.0 + 0.1 * k, v=0.0)
    assert m.stiffness()[1].startswith("nominal (fewer than")


# -- reference = 'estimated': the told surface moved to the approach's contact point -------------
def _task_run(extra):
    """(task, metrics) of a short run of the curved part told flat, with the pieces the CLI uses."""
    from forcetrack.backends.mujoco_arm import MujocoArm
    from dataclasses import replace

    from forcetrack.runtime.build import control_spec, make_task, mujoco_config, safety_limits
    from forcetrack.runtime.loop import run_task

    sc = ft.load_scenario("paper-ur5e-curved", {"path.kind": "horizontal", "run.duration": 3.0,
                                                "controller.law": "admittance", **extra})
    task = make_task(sc)
    ctl = replace(control_spec(sc), safety=safety_limits(sc, task))
    out = run_task(MujocoArm(mujoco_config(sc, task)), task, ctl)
    return task, {**out.metrics, "clamps": out.safety["clamps"]}


def test_rebase_moves_the_told_surface_and_the_same_command_is_the_same_pose():
    from forcetrack.runtime.build import make_task

    task = make_task(ft.load_scenario("paper-ur5e-curved", {"workpiece.reference": "estimated"}))
    assert task.rebase_K == ft.load_scenario("paper-ur5e-curved").controller.K_e_nominal
    p, n = task.frame(0.0)
    before = task.target(p, n, 0.004)
    X_s = task.rebase(0.006, 3.0)  # the tool 6 mm past the told surface, 3 N read
    assert X_s == pytest.approx(0.006 - 3.0 / task.rebase_K, abs=1e-15) and task.contact_shift == X_s
    p2, n2 = task.frame(0.0)
    assert n2 == n and np.allclose(np.subtract(p2, p), -X_s * np.asarray(n), atol=1e-15)
    after = task.target(p2, n2, 0.004 - X_s)  # the same command, counted from the moved surface
    assert np.allclose(after.pos, before.pos, atol=1e-15) and np.array_equal(after.quat, before.quat)
    told = make_task(ft.load_scenario("paper-ur5e-curved", {"workpiece.reference": "flat"}))
    assert told.rebase_K is None and told.rebase(0.006, 3.0) == 0.0 and told.frame(0.0) == told.frame(0.0)


def test_estimated_starts_from_the_contact_point_wherever_the_plane_was_told():
    """Told flat, the curved part's start lies below the plane: the contact is found there; told 5 mm
    higher, 5 mm further; the force as without the move (the laws act on the force) and no clamp at
    the move (the supervisor's bounds count from the moved surface)."""
    t0, m0 = _task_run({"workpiece.reference": "estimated"})
    t5, m5 = _task_run({"workpiece.reference": "estimated", "workpiece.reference_offset": 0.005})
    assert 0.004 < t0.contact_shift < 0.012  # the curved part's start below the told plane, m
    assert t5.contact_shift - t0.contact_shift == pytest.approx(0.005, abs=2e-4)
    f5, mf5 = _task_run({"workpiece.reference": "flat", "workpiece.estimate_normal": True,
                         "workpiece.reference_offset": 0.005})
    assert f5.contact_shift == 0.0
    assert m5["force_error_rms"] == pytest.approx(mf5["force_error_rms"], rel=0.02)
    assert m5["force_error_max"] == pytest.approx(mf5["force_error_max"], rel=0.02)
    assert m0["clamps"] == m5["clamps"] == mf5["clamps"]


# -- on other backends: the estimator and the map see only the robot's state --------------------
_EST = {"workpiece.reference": "estimated", "workpiece.learn_surface": True}


def test_a_replayed_run_estimates_and_learns_as_the_recorded_one(tmp_path):
    """The replay backend (a logged run played back as the robot: no MuJoCo behind it): the tool's
    targets, which the estimated normal turns, and the learned surface are the recorded run's."""
    from forcetrack.arm_run import simulate_arm
    from forcetrack.backends.replay import ReplayBackend

    sc = _arm(_EST)
    log = tmp_path / "run.mcap"
    rec = simulate_arm(sc, log=log, trace=True)
    res = simulate_arm(sc, backend=ReplayBackend(log), trace=True)
    assert rec.surface.points > 500 and res.surface.points == rec.surface.points
    assert np.array_equal(res.trace.X_t, rec.trace.X_t)
    assert np.array_equal(res.surface.heights(), rec.surface.heights())
    assert res.surface.stiffness() == rec.surface.stiffness()


def test_a_ur_through_ur_rtde_estimates_and_learns():
    """A UR (URBackend over ur_rtde's API; here the stand-in around the simulated arm): the wrench from
    getActualTCPForce, zeroed before contact, the poses through servoL. The estimate turns the tool
    and the map learns the part as in-process, to within the reading's own differences."""
    from forcetrack.arm_run import make_backend, simulate_arm
    from forcetrack.backends.ur_rtde import URBackend, URConfig
    from forcetrack.backends.ur_standin import URStandIn

    sc = _arm(_EST)
    sim = simulate_arm(sc)
    s = URStandIn(make_backend(sc))
    cfg = URConfig(host="standin", frequency=1.0 / sc.run.Ts)
    ur = simulate_arm(sc, backend=URBackend(cfg, s.control_interface(cfg.host, cfg.frequency),
                                            s.receive_interface(cfg.host, cfg.frequency)))
    assert not ur.safety["stopped"] and ur.surface.points > 500
    seen = sim.surface.visited & ur.surface.visited
    assert seen.sum() > 0.8 * sim.surface.visited.sum()
    dh = np.abs(sim.surface.heights()[seen] - ur.surface.heights()[seen])
    assert np.max(dh) < 2e-5, np.max(dh)  # m (measured: 5 um)
    assert ur.metrics["force_error_rms"] == pytest.approx(sim.metrics["force_error_rms"], rel=0.2)
