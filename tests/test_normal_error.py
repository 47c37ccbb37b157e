"""The tool's angle off the real normal (``normal_error_max``) and the F/T sensor's lateral noise
on the simulated arm."""

from __future__ import annotations

import math

import numpy as np

import forcetrack as ft


def _curved(**over):
    return ft.load_scenario("paper-ur5e-curved", {"path.kind": "horizontal", "run.duration": 3.0, **over})


def test_normal_error_is_the_tilt_of_the_told_normal():
    """Told the part, the tool stands on its normal (a fraction of a degree: the arm's tracking);
    told the flat plane, the tool stays vertical while the path starts 75 mm from the crown of a
    0.3 m cylinder: asin(0.075 / 0.3) = 14.5 deg off the normal there."""
    right = ft.simulate(_curved()).metrics["normal_error_max"]
    flat = ft.simulate(_curved(**{"workpiece.reference": "flat"})).metrics["normal_error_max"]
    tilt = math.degrees(math.asin(0.075 / 0.3))
    assert 0.0 <= right < 1.0
    assert abs(flat - tilt) < 1.0


def test_the_lateral_force_axes_read_the_sensors_noise_and_the_axial_reading_is_unchanged():
    """In free air (the settle, where the arm holds its command whatever it reads) the wrench's
    lateral force components are the arm's own plus the sensor's noise (noise_std on every axis of
    the F/T sensor); the noise comes from a generator of its own, so the axial reading, and every
    metric from it, is what it is without it (to the rounding of a rotation)."""
    sc = _curved(**{"run.duration": 1.0})
    r = ft.simulate(sc, trace=True)
    quiet = ft.simulate(sc.with_overrides({"sensor.noise_std": 0.0}), trace=True)
    settle = np.asarray(r.trace.phase) == 0
    assert np.array_equal(settle, np.asarray(quiet.trace.phase) == 0)
    d = (np.asarray(r.trace.wrench) - np.asarray(quiet.trace.wrench))[settle][:, :2]
    std = sc.sensor.noise_std
    assert settle.sum() > 50 and np.all(np.abs(np.std(d, axis=0) - std) < 0.2 * std)
    assert np.all(np.abs(np.mean(d, axis=0)) < 0.3 * std)
    assert not np.allclose(d[:, 0], d[:, 1])  # two axes, two draws
    from forcetrack.backends import mujoco_arm

    real = mujoco_arm._LateralNoise
    try:  # the lateral draws switched off: the axial reading and the metrics to the last bit
        mujoco_arm._LateralNoise = lambda std, seed: None  # type: ignore[assignment]
        without = ft.simulate(sc)
    finally:
        mujoco_arm._LateralNoise = real
    # (the axial force is the wrench projected back on the tool axis: the lateral noise is orthogonal
    # to it, so it enters only through the rotation's rounding, which the closed loop carries on)
    for key in ("force_error_rms", "force_error_max", "force_true_max"):
        assert math.isclose(without.metrics[key], r.metrics[key], rel_tol=1e-9), key


def test_numbered_freeform_parts_are_new_surfaces_drawn_from_their_seed():
    """workpiece.freeform_seed = k >= 1: a freeform of FREEFORM's form and scales, the same for the
    same k, another for another k, and neither is the analytic part; 0 is the analytic part."""
    from forcetrack.errors import ScenarioError
    from forcetrack.plants.parts import FREEFORM, freeform_terms
    from forcetrack.runtime.build import make_part

    import pytest

    assert freeform_terms(1) == freeform_terms(1) != freeform_terms(2)
    for k in (1, 2, 3):
        terms = freeform_terms(k)
        assert terms != FREEFORM and len(terms) == 3 and terms[0][0] == 1.0
        assert all(0.08 <= lx <= 0.3 and 0.12 <= ly <= 0.5 for _, lx, ly, _ in terms)
        assert [t[1] for t in terms] == sorted((t[1] for t in terms), reverse=True)
    parts = [make_part(ft.load_scenario("paper-ur5e-complex", {"workpiece.freeform_seed": k})) for k in (0, 1, 2)]
    xs = np.linspace(-0.09, 0.09, 37)
    heights = [np.array([p.surface(x, 0.01)[0] for x in xs]) for p in parts]
    assert not np.allclose(heights[0], heights[1]) and not np.allclose(heights[1], heights[2])
    assert all(0.005 < np.ptp(h) < 0.04 for h in heights)  # the same scale: about 2 cm of relief
    p1 = parts[1]
    e = 1e-6  # the slope the contact and the normal use is the height's own derivative
    assert abs((p1.surface(0.02 + e, 0.01)[0] - p1.surface(0.02 - e, 0.01)[0]) / (2 * e) - p1.surface(0.02, 0.01)[1]) < 1e-6
    with pytest.raises(ScenarioError, match="freeform_seed"):
        ft.load_scenario("paper-ur5e-complex", {"workpiece.freeform_seed": -1})


def test_the_arm_benchmark_holds_out_freeform_parts_told_flat():
    from forcetrack.experiments import bench as B

    held = [b for b in B.CATALOG if b.arm and b.arm.get("workpiece.freeform_seed")]
    assert {b.name for b in held} == {"freeform-1-told-flat", "freeform-2-told-flat",
                                      "freeform-1-estimated", "freeform-2-estimated",
                                      "freeform-1-learned", "freeform-2-learned"}
    # told flat, or (the *-learned rows) the surface a first pass told flat learned (tests/test_surface_map.py)
    assert all(b.told_wrong and not b.axis and (b.arm.get("workpiece.reference") == "flat" or b.learn_from)
               for b in held)
    # no tuning scenario is one of them (tuning runs the analytic freeform: seed 0)
    assert all(not (t.arm or {}).get("workpiece.freeform_seed") for t in B.ARM_TUNING_SET)
