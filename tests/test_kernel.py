"""The numba kernel of axis batches (``kernels.axis_jit``, issue 12 item 4) against the numpy path,
the reference: every metric and every supervisor verdict equal to 1e-12 (relative, NaN where NaN)
over batches that vary the law and its variant, the noise (one stream, per-member seeds, common
noise), the plant (servo lag, delay, contact models, K_e profiles, surfaces), the sensor (vibration,
resolution, gain error), the filters, and members tripping each supervisor rule; and what the
kernel refuses, and how ``simulate_batch(kernel=...)`` chooses."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba", reason="numba is not installed: pip install 'forcetrack[fast]'")

import forcetrack as ft  # noqa: E402
import forcetrack.kernels as kernels  # noqa: E402
from forcetrack.errors import SafetyStop, ScenarioError  # noqa: E402
from forcetrack.kernels import KernelUnsupported  # noqa: E402
from forcetrack.kernels import axis_jit  # noqa: E402

RTOL = 1e-12
OPEN = {"safety.speed_max": 5.0, "safety.accel_max": 1e4, "safety.clamp_fraction": 1.0}  # the law's own approach
NOISY = {"sensor.noise_std": 0.5, "sensor.vibration_amplitude": 1.0, "sensor.vibration_frequency": 40.0,
         "robot.servo_lag": 0.01}


def _axis(**ov):
    return ft.load_scenario("paper-curved-case2", {"run.duration": 0.6, **ov})


def _run(sc, ov, kernel, **kw):
    try:
        return ft.simulate_batch(sc, ov, kernel=kernel, **kw), None
    except SafetyStop as exc:  # the batch's own stop: its partial result
        return exc.partial, str(exc)


def _close(x, y, what):
    x, y = np.asarray(x), np.asarray(y)
    assert x.shape == y.shape, what
    if x.dtype == object or y.dtype == object or x.dtype.kind in "USb" or y.dtype.kind in "USb":
        assert (x == y).all(), f"{what}: {x} != {y}"
    else:
        np.testing.assert_allclose(y, x, rtol=RTOL, atol=0.0, equal_nan=True, err_msg=what)


def _same(sc, ov=None, **kw):
    """Run the batch on numpy and on the kernel; assert every output equal; return numpy's."""
    a, stop_a = _run(sc, ov, "numpy", **kw)
    b, stop_b = _run(sc, ov, "numba", **kw)
    assert stop_a == stop_b
    assert list(a.metrics) == list(b.metrics)
    for key in a.metrics:
        _close(a.metrics[key], b.metrics[key], key)
    assert a.safety.keys() == b.safety.keys()
    for key, v in a.safety.items():
        if key == "limits":
            assert v.keys() == b.safety["limits"].keys()
            for lk, lv in v.items():
                if lv is None or isinstance(lv, (list, tuple)):
                    assert lv == b.safety["limits"][lk], lk
                else:
                    _close(lv, b.safety["limits"][lk], f"limits.{lk}")
        else:
            _close(v, b.safety[key], f"safety.{key}")
    assert a.t_end == b.t_end and a.size == b.size
    assert (a.seeds is None) == (b.seeds is None) and (a.seeds is None or (a.seeds == b.seeds).all())
    for i in range(a.size):  # each member's verdict as a RunResult gives it (rule, reason, limits)
        assert a.member(i).safety == b.member(i).safety
    return a


def _rules(res):
    return {r for r in res.safety["rule"] if r}


# --- the laws, their variants and force sources --------------------------------------------------

@pytest.mark.parametrize("law, extra", [
    ("oiac", {}),
    ("oiac", {"controller.variant": "as-printed"}),
    ("oiac", {"controller.force_source": "model"}),
    ("oiac", {"controller.variant": "as-printed", "controller.force_source": "model", "controller.compensation": False}),
    ("oiac-plus", {"surface.reference_offset": 0.002}),
    ("oiac-plus", {"controller.oiacp_tau_i": 0.0, "controller.oiacp_lag": 0.01, "robot.servo_lag": 0.01}),
    ("admittance", {}),
    ("oracle", {"surface.reference_offset": 0.002}),
])
def test_every_law_and_variant_with_noise(law, extra):
    res = _same(_axis(**{"controller.law": law, **NOISY, **extra}), {"controller.B_r": [40.0, 80.0, 160.0],
                                                                       "controller.K_r": [0.0, 0.6, 5.0]})
    assert np.all(np.isfinite(res.metrics["force_error_rms"]))
    assert res.safety["clamps"].sum() > 0  # the start is clamped: the anti-windup path runs too


def test_noise_streams_one_generator_per_member_seeds_and_common_noise():
    sc = _axis(**NOISY, **{"sensor.accuracy": 0.025})
    ov = {"controller.B_r": [40.0, 60.0, 80.0, 100.0]}
    one = _same(sc, ov)
    own = _same(sc, ov, seeds=[3, 1, 4, 1])
    common = _same(sc, ov, common_noise=True)
    # the three streams differ (so each is checked on its own numbers)
    assert len({float(r.metrics["force_error_rms"][0]) for r in (one, own, common)}) == 3
    copies = _same(sc, members=5)  # N noise realisations of one scenario
    assert len(set(copies.metrics["force_error_rms"].tolist())) == 5


def test_a_batch_of_one():
    _same(_axis(**NOISY), members=1)
    _same(_axis(**NOISY, **{"sensor.accuracy": 0.02}), {"controller.B_r": [60.0]}, seeds=[9])


def test_per_member_seeds_repeat_a_member_exactly():
    sc = _axis(**{"sensor.noise_std": 0.8})
    res = _same(sc, {"controller.B_r": [40.0, 40.0, 40.0]}, seeds=[5, 5, 6])
    m = res.metrics["force_error_rms"]
    assert m[0] == m[1] != m[2]


@pytest.mark.parametrize("extra, ov", [
    ({"robot.delay_steps": 2, "controller.filter_cutoff": 30.0}, {"robot.servo_lag": [0.0, 0.005, 0.02]}),
    ({"sensor.vibration_amplitude": 2.0, "sensor.noise_std": 0.3, "controller.notch_q": 2.0},
     {"sensor.vibration_frequency": [0.0, 50.0, 80.0], "sensor.resolution": [0.0, 0.002, 0.05]}),
    ({"controller.filter_cutoff": 25.0, "controller.notch_q": 3.0, "sensor.vibration_amplitude": 1.0,
      "sensor.vibration_frequency": 30.0, "robot.delay_steps": 1}, {"sensor.bias": [0.0, 0.5, -1.0]}),
])
def test_servo_delay_vibration_resolution_and_filters(extra, ov):
    _same(_axis(**extra), ov)


@pytest.mark.parametrize("extra, ov", [
    ({"environment.contact": "kelvin-voigt", "environment.B_e": 20.0, "environment.K_e_profile": "sine",
      "environment.K_e_variation": 1000.0}, {"environment.K_e_period": [0.2, 0.5]}),
    ({"environment.contact": "hunt-crossley", "environment.exponent": 2.0, "environment.K_e": 5e5,
      "environment.K_e_profile": "steps", "environment.K_e_variation": 1e5}, {"controller.B_r": [40.0, 90.0]}),
    ({"environment.contact": "hunt-crossley", "environment.B_e": 5.0}, {"environment.exponent": [1.0, 1.5, 1.3]}),
    ({"surface.profile": "complex", "surface.reference_profile": "flat", "controller.law": "oiac-plus",
      "sensor.noise_std": 0.2}, {"surface.feed": [0.01, 0.02, 0.05]}),
    ({"surface.profile": "slope", "surface.slope": 0.05, "surface.reference_profile": "slope",
      "surface.reference_tilt": 0.01}, {"controller.F_d": [10.0, 30.0, 50.0], "robot.start_gap": [0.001, 0.005, 0.01]}),
    ({"surface.profile": "flat", "surface.reference_profile": "flat"}, {"environment.K_e": [2000.0, 5000.0, 2e4]}),
])
def test_contacts_stiffness_profiles_and_surfaces(extra, ov):
    _same(_axis(**extra), ov)


def test_a_sampled_surface(tmp_path):
    s = np.linspace(0.0, 0.05, 40)
    path = tmp_path / "part.csv"
    np.savetxt(path, np.column_stack([s, 0.004 * np.sin(2 * np.pi * s / 0.03)]), delimiter=",",
               header="s [m], height [m]")
    _same(_axis(**{"surface.profile": "samples", "surface.reference_profile": "curved", "surface.samples": str(path),
                   "sensor.noise_std": 0.2}), {"surface.feed": [0.02, 0.08]})


# --- members that trip each rule of the supervisor -------------------------------------------------

def test_force_max_trips_some_members_the_others_run_on():
    res = _same(_axis(**OPEN), {"safety.force_max": [200.0, 65.0, 80.0, 70.0]})
    assert list(res.safety["stopped"]) == [False, True, False, True] and _rules(res) == {"force_max"}
    assert res.t_end == pytest.approx(0.6)


@pytest.mark.parametrize("distance", [0.01, 0.0005])
def test_every_member_tripped_ends_the_run_early(distance):
    res = _same(_axis(**OPEN, **{"safety.retreat_distance": distance}), {"safety.force_max": [60.0, 65.0, 70.0]})
    assert res.safety["stopped"].all() and res.t_end < 0.6


def test_the_early_end_within_a_block_and_across_blocks():
    """The kernel runs a block again up to the period every member has stopped: with blocks of a few
    periods the end falls inside one, at its edge or blocks later."""
    sc = _axis(**OPEN, **{"safety.retreat_distance": 0.001})
    ov = {"safety.force_max": np.array([60.0, 65.0, 70.0])}
    ref = _same(sc, ov)
    for block in (1, 7, 16, 50):
        m, _, stop, v, t_end = axis_jit.run_axis_batch(sc, ov, (3,), block=block)
        assert t_end == ref.t_end and stop is None
        for key in ref.metrics:
            _close(ref.metrics[key], m[key], f"{key} (block {block})")
        _close(ref.safety["t"], v["t"], "t")


def test_sensor_range_spikes_and_contact_lost():
    sat = _same(_axis(**OPEN), {"sensor.range": [70.0, 0.0, 300.0]})
    assert list(sat.safety["rule"]) == ["sensor_saturated", "", ""]
    spikes = _same(_axis(**{"sensor.noise_std": 3.0, "safety.spike_max": 8.0, "safety.spike_periods": 1}), members=4)
    assert "sensor_spikes" in _rules(spikes) and spikes.safety["spikes_rejected"].sum() > 0
    rejected = _same(_axis(**{"sensor.noise_std": 2.0, "safety.spike_max": 6.0, "safety.spike_periods": 3}), members=4)
    assert rejected.safety["spikes_rejected"].sum() > 0
    lost = _same(_axis(**{"environment.K_e_profile": "steps", "environment.K_e_variation": -4999.0,
                          "run.duration": 1.5}), {"safety.contact_lost_max": [0.02, 0.3, 10.0]})
    # K_e drops to 1 N/m over the middle third: contact is lost; back at t = 1 s the force jumps
    assert list(lost.safety["rule"]) == ["contact_lost", "contact_lost", "sensor_spikes"]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow in the diverging member
def test_command_finite_at_the_first_period_and_clamps_with_a_tripped_member():
    res = _same(_axis(**{"environment.K_e_profile": "steps", "environment.K_e_variation": -4999.0,
                         "run.duration": 1.5}),
                {"controller.M_r": [1.0, 1e-308, 1.0], "safety.contact_lost_max": [10.0, 10.0, 0.02]})
    assert list(res.safety["rule"]) == ["sensor_spikes", "command_finite", "contact_lost"]
    assert res.safety["t"][1] == 0.0
    assert res.safety["clamps"][0] > 0


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_command_the_supervisor_cannot_hold_stops_the_batch(monkeypatch):
    """A non-finite told surface makes the held command non-finite: the whole batch stops (the
    numpy loop's check of the target), on both paths alike."""
    from forcetrack.task.axis import AxisTask

    real = AxisTask.reference

    def broken(self, t):
        r = real(self, t)
        return r._replace(X_e=np.nan) if t > 0.1 else r

    monkeypatch.setattr(AxisTask, "reference", broken)
    a, stop_a = _run(_axis(), {"controller.B_r": [40.0, 60.0]}, "numpy")
    b, stop_b = _run(_axis(), {"controller.B_r": [40.0, 60.0]}, "numba")
    assert stop_a is not None and stop_a == stop_b and a.t_end == b.t_end
    assert a.safety["reason"] == b.safety["reason"]
    for key in a.metrics:
        _close(a.metrics[key], b.metrics[key], key)


# --- the choice of kernel, and what it refuses -----------------------------------------------------

def test_unsupported_batches_raise_or_fall_back():
    rls = _axis(**{"controller.law": "rls"})
    with pytest.raises(KernelUnsupported, match="has no kernel"):
        axis_jit.check_supported(rls, {})
    with pytest.raises(ScenarioError, match=r"kernel = 'numba': controller.law = 'rls' has no kernel"):
        ft.simulate_batch(rls, members=2, kernel="numba")
    auto = ft.simulate_batch(rls, members=2, kernel="auto")
    ref = ft.simulate_batch(rls, members=2)
    assert np.array_equal(auto.metrics["force_error_rms"], ref.metrics["force_error_rms"])
    with pytest.raises(ScenarioError, match="trace"):
        ft.simulate_batch(_axis(), members=2, trace=True, kernel="numba")
    assert ft.simulate_batch(_axis(), members=2, trace=True, kernel="auto").trace is not None
    with pytest.raises(ScenarioError, match=r"faults"):
        ft.simulate_batch(_axis(**{"faults.sensor_nan_at": 0.3}), members=2, kernel="numba")
    with pytest.raises(ScenarioError, match="kernel = 'fast'; allowed: numpy, numba, auto"):
        ft.simulate_batch(_axis(), members=2, kernel="fast")


def test_a_replaced_law_step_is_not_compiled(monkeypatch):
    from forcetrack.laws import admittance

    monkeypatch.setattr(admittance, "step", lambda p, s, F, ref, X_a=None: (s.X_t, s))
    with pytest.raises(KernelUnsupported, match="replaced"):
        axis_jit.check_supported(_axis(**{"controller.law": "admittance"}), {})


def test_without_numba_numba_is_refused_with_the_install_line_and_auto_runs_numpy(monkeypatch):
    monkeypatch.setattr(kernels, "numba_available", lambda: False)
    with pytest.raises(ScenarioError, match=r"numba is not installed: pip install 'forcetrack\[fast\]'"):
        ft.simulate_batch(_axis(), members=2, kernel="numba")
    assert ft.simulate_batch(_axis(), members=2, kernel="auto").size == 2


def test_auto_uses_the_kernel_and_progress_is_reported():
    seen = []
    res = ft.simulate_batch(_axis(), {"controller.K_r": [0.3, 0.6]}, kernel="auto", progress=seen.append)
    ref = ft.simulate_batch(_axis(), {"controller.K_r": [0.3, 0.6]})
    assert np.array_equal(res.metrics["force_error_rms"], ref.metrics["force_error_rms"])
    assert seen and seen == sorted(seen) and seen[-1] == pytest.approx(1.0)
    assert res.member(1).safety == ref.member(1).safety


def test_the_time_blocks_stay_within_the_memory_budget(monkeypatch):
    """The per-member time blocks take at most BLOCK_BYTES (staged and member-major), and never
    less than MIN_BLOCK periods: memory grows with block x members, not with the run's length;
    the result does not depend on the block length."""
    sc = _axis(**NOISY)
    n, steps = 6, sc.n_steps
    ref = _same(sc, members=n)
    kern = axis_jit.compile_kernel()
    seen = []

    def spy(k0, k1, *args):
        cols = args[8:17]  # r_xe ... p_z, member-major: (members or 1, periods)
        seen.append((k1 - k0, max(c.shape[1] for c in cols), sum(c.nbytes for c in cols if c.shape[0] > 1)))
        return kern(k0, k1, *args)

    monkeypatch.setattr(axis_jit, "_KERNEL", spy)
    budget = 2 * axis_jit.MIN_BLOCK * 16 * n  # 2 MIN_BLOCK periods of the noise (n floats), staged + member-major
    monkeypatch.setattr(axis_jit, "BLOCK_BYTES", budget)
    m, _, _, _, _ = axis_jit.run_axis_batch(sc, {}, (n,))
    for key in ref.metrics:
        _close(ref.metrics[key], m[key], key)
    assert sum(p for p, _, _ in seen) == steps and len(seen) == -(-steps // (2 * axis_jit.MIN_BLOCK))
    assert all(w <= 2 * axis_jit.MIN_BLOCK and 2 * b <= budget for _, w, b in seen)
    monkeypatch.setattr(axis_jit, "BLOCK_BYTES", 1)  # below one MIN_BLOCK: MIN_BLOCK periods a block
    seen.clear()
    m, _, _, _, _ = axis_jit.run_axis_batch(sc, {}, (n,))
    assert max(w for _, w, _ in seen) == axis_jit.MIN_BLOCK
    _close(ref.metrics["force_error_rms"], m["force_error_rms"], "force_error_rms")


# --- forcetrack sweep --kernel ------------------------------------------------------------------

def test_a_sweep_on_the_kernel_is_the_numpy_sweep_to_the_bit_and_each_row_its_run_alone(tmp_path):
    """forcetrack sweep --kernel numba writes the same results.parquet as --kernel numpy (noise on:
    per-member seeds), and a row is its run alone (``forcetrack simulate``, numpy) to the last bit."""
    import pyarrow.parquet as pq

    from forcetrack.cli import main
    from forcetrack.sweep import AXIS_METRICS

    args = ["sweep", "paper-curved-case2", "--set", "run.duration=0.5", "--set", "sensor.noise_std=0.2",
            "--grid", "controller.B_r=20:400:4", "--grid", "controller.K_r=0.5,1.5"]
    assert main([*args, "--kernel", "numpy", "--out", str(tmp_path / "np")]) == 0
    assert main([*args, "--kernel", "numba", "--out", str(tmp_path / "nb")]) == 0
    a = pq.read_table(tmp_path / "np" / "results.parquet")
    b = pq.read_table(tmp_path / "nb" / "results.parquet")
    assert a.equals(b) and a.num_rows == 8
    row = b.slice(5, 1).to_pylist()[0]
    alone = ft.simulate(ft.load_scenario("paper-curved-case2", {
        "run.duration": 0.5, "sensor.noise_std": 0.2, "controller.B_r": row["controller.B_r"],
        "controller.K_r": row["controller.K_r"], "run.seed": row["run.seed"]})).metrics
    for k in AXIS_METRICS:
        assert row[k] == alone[k] or (row[k] is None and alone[k] is None), k


def test_sweep_kernel_numba_without_numba_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    from forcetrack.cli import main

    monkeypatch.setattr(kernels, "numba_available", lambda: False)
    code = main(["sweep", "paper-curved-case2", "--grid", "controller.B_r=20:400:2", "--kernel", "numba",
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "pip install 'forcetrack[fast]'" in err[0], err
