"""Arms that are not ours (issue 10, item 4): on any MJCF arm a run tracks (max steady error <= 2 N
at 10 N), or is refused before moving, or is stopped safely under the force limit; never a runaway
force. The F/T frame, the compensation and the tool axis hold whatever the flange's orientation,
the joint zeros or the number of joints; a sagging arm is lifted before the tare."""

from __future__ import annotations


import numpy as np
import pytest

import forcetrack as ft
from forcetrack.arm_run import simulate_arm
from forcetrack.errors import SafetyStop, ScenarioError
from foreign_arms import POSITIONS, SITES, write_arms

TRACK = 3


@pytest.fixture(scope="module")
def arms(tmp_path_factory):
    return write_arms(tmp_path_factory.mktemp("arms"))


def _scenario(arms, name, **ov):
    # (an MJCF arm's own actuators: the joint PD, servo_model "auto"; B_r 130 N s/m, stable on the
    # UR5e's own PD servos, where the built-in scenario's 400 is for UR's servoJ)
    base = {"robot.plant": "mjcf", "robot.model": str(arms[name]), "robot.flange_site": SITES[name],
            "path.kind": "horizontal", "run.duration": 5.0, "controller.B_r": 130.0, **ov}
    if name in POSITIONS:
        base["workpiece.position"] = POSITIONS[name]
    return ft.load_builtin_scenario("paper-ur5e-curved", base)


def _outcome(sc):
    """("track" | "refused" | "stopped", result or message)."""
    try:
        return "track", simulate_arm(sc, trace=True)
    except ScenarioError as exc:
        return "refused", str(exc)
    except SafetyStop as exc:
        return "stopped", exc.partial


@pytest.mark.parametrize("name", ["rotated-flange", "joint-zeros", "seven-dof", "sagging", "weak-actuators"])
def test_every_arm_tracks_or_is_refused_or_stopped_safely(arms, name):
    kind, res = _outcome(_scenario(arms, name))
    if kind == "refused":
        assert res.count("\n") == 0 and ("stability check" in res or "scenario error" in res)
        assert name == "weak-actuators", f"{name} refused: {res}"
        return
    if kind == "stopped":
        assert res.metrics["force_true_max"] < 1.2 * res.safety["limits"]["force_max"]
        return
    m = res.metrics
    assert m["force_error_max"] <= 2.0 and m["contact_loss_fraction"] == 0.0, (name, m)
    assert m["force_true_max"] < res.safety["limits"]["force_max"]


def test_the_weak_arm_of_the_report_is_refused_before_moving(arms, capsys):
    """The third-party model that pressed 173 N at 10 N: the check measures its servo (12 periods
    of delay and a 17 ms lag) and its sag (17 mm under the tool), and refuses in one line naming
    the limit: first the damping, then the start gap it would fall through."""
    from forcetrack.cli import main

    kind, msg = _outcome(_scenario(arms, "weak-actuators"))
    assert kind == "refused" and "controller.B_r = 130 N s/m is below the smallest stable" in msg
    kind, msg = _outcome(_scenario(arms, "weak-actuators", **{"controller.B_r": 250.0}))
    assert kind == "refused" and "robot.start_gap = 0.005 m: the arm sags 16.8 mm" in msg
    args = ["run", "--set", "robot.plant=mjcf", "--set", f"robot.model={arms['weak-actuators']}",
            "--set", "path.kind=horizontal", "--set", "run.duration=2.0", "--set", "controller.B_r=130",
            "--out", str(arms["weak-actuators"].parent)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("forcetrack: stability check: controller.B_r = 130 N s/m")


def _tool_axis_error_deg(tr):
    """The largest angle (deg) between the TCP's z axis and the told normal's inward direction over
    the track phase, from the logged TCP quaternion and the command's direction (X_t along -n)."""
    q = tr.tcp_quat[tr.phase == TRACK]
    w, x, y, z = q.T
    zx, zy, zz = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
    return q, np.stack([zx, zy, zz], axis=1)


def test_a_rotated_flange_keeps_the_tool_axis_the_frame_and_the_compensation(arms):
    """The flange site turned 90 degrees: the tool goes on its z, the F/T frame and the gravity
    compensation follow, so the run is the built-in arm's within a few percent."""
    kind, rot = _outcome(_scenario(arms, "rotated-flange"))
    kind0, ref = _outcome(_scenario(arms, "joint-zeros"))
    assert kind == "track" and kind0 == "track"
    # in free air after the tare the reading is zero (the tool's weight compensated in any frame)
    tr = rot.trace
    approach = tr.phase == 1
    assert np.max(np.abs(tr.F[approach][:20])) < 0.6  # noise 0.1 N, vibration 0.5 N
    # the tool axis points the same way on both arms along the whole path (within 0.5 degree)
    _, z_rot = _tool_axis_error_deg(tr)
    _, z_ref = _tool_axis_error_deg(ref.trace)
    n = min(len(z_rot), len(z_ref))
    cosang = np.sum(z_rot[:n] * z_ref[:n], axis=1)
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 0.5
    assert rot.metrics["force_error_rms"] == pytest.approx(ref.metrics["force_error_rms"], rel=0.15)


def test_a_sagging_arm_is_lifted_to_its_clearance_before_the_tare(arms):
    kind, res = _outcome(_scenario(arms, "sagging"))
    assert kind == "track"
    tr = res.trace
    settle = tr.phase == 0
    # the command was raised by the sag, the tool then hung at the start gap, out of contact
    assert tr.X_t[settle][-1] < -0.008 and abs(tr.X_a[settle][-1] + 0.005) < 0.001
    assert tr.F_true[settle][-1] == 0.0
    assert res.metrics["force_error_max"] <= 2.0


class _Stuck:
    """The simulated arm with its commands ignored after the start (a robot whose motion is
    blocked): the settle cannot lift it."""

    def __init__(self, inner):
        self.inner, self.Ts, self.kind = inner, inner.Ts, "mujoco"

    def start(self):
        return self.inner.start()

    def exchange(self, target):
        return self.inner.exchange(None)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_tare_in_contact_is_refused():
    """The tool hangs within half the gap of the told surface and cannot be lifted: no tare there;
    the run stops before the approach, the robot held (exit 3, rule tare_clearance)."""
    from forcetrack.arm_run import make_backend

    sc = ft.load_builtin_scenario("paper-ur5e-curved", {"path.kind": "horizontal", "run.duration": 3.0,
                                                        "robot.start_gap": 0.002})  # sags 1.3 mm of it
    with pytest.raises(SafetyStop, match="tare_clearance") as info:
        simulate_arm(sc, backend=_Stuck(make_backend(sc)))
    res = info.value.partial
    assert res.safety["rule"] == "tare_clearance" and res.safety["action"] == "stop"
    assert res.metrics["first_contact_time"] is None  # it never approached


def test_a_part_higher_than_told_is_refused_before_moving():
    """A part 4.5 mm above the told surface, under a 4 mm start gap: the check's step test in free
    air touches it (its force reading moves by 7.6 N, free air's noise 0.4 N), and the check refuses
    (exit 2) rather than tare in contact."""
    sc = ft.load_builtin_scenario("paper-ur5e-curved", {"path.kind": "horizontal", "run.duration": 3.0,
                                                        "workpiece.reference_offset": -0.0045,
                                                        "robot.start_gap": 0.004})
    kind, msg = _outcome(sc)
    assert kind == "refused" and "the tool touched something" in msg and "no tare in contact" in msg
