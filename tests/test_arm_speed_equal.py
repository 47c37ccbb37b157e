"""The arm loop's fast paths give what the general code gives, bit for bit: the fixed-settings IK
step (``ik_stepper``) against ``ik_step``, the MuJoCo arm's written-out substep loop against its
``_apply_forces`` path, the task's cached target quaternion against the pose, and the sensor's
scalar reader against ``Sensor.read``. (UR's servoJ model's fast path: tests/test_ur_servo_fast.py.)"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from forcetrack.backends.mujoco_arm import MujocoArm, mat_to_quat
from forcetrack.plants.arm_model import build_arm
from forcetrack.plants.ik import ik_step, ik_stepper
from forcetrack.plants.sensor import Sensor
from forcetrack.plants.ur5e import HOME_Q
from forcetrack.runtime.build import make_task, mujoco_config
from forcetrack.scenario import load_builtin_scenario

from conftest import planar_xml



def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """The same float64 values to the bit (a zero's sign and NaNs too)."""
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _cases(arm, q0, rng, n):
    """(q, target position, target rotation): near and far targets, targets at and beyond the joint
    limits, the identity and half-turn rotations, and non-finite positions."""
    lo, hi = arm.jnt_range.T
    for k in range(n):
        q = np.asarray(q0, dtype=float) + rng.normal(0.0, [0.02, 0.3, 1.0][k % 3], arm.n)
        if k % 4 == 3:  # at a joint's limit
            j = k % arm.n
            q[j] = hi[j] if k % 8 == 3 else lo[j]
        p, R = arm.fk(q + rng.normal(0.0, [0.001, 0.05, 0.5, 2.0][k % 4], arm.n))
        if k % 9 == 0:
            R = np.eye(3)
        elif k % 9 == 1:
            R = R @ np.diag([-1.0, -1.0, 1.0])  # a half turn about the tool axis
        if k % 50 == 7:
            p = p.copy()
            p[k % 3] = [math.nan, math.inf, -math.inf][k % 3]
        yield q, p, np.ascontiguousarray(R)


@pytest.mark.parametrize("damping, max_dq", [(1e-2, math.pi * 0.002), (0.02, 10.0), (1e-4, 0.1)])
def test_ik_stepper_is_ik_step_on_the_ur5e(damping, max_dq):
    arm = build_arm()
    step = ik_stepper(arm, None, damping, max_dq)
    rng = np.random.default_rng(11)
    for q, p, R in _cases(arm, HOME_Q, rng, 600):
        want = ik_step(arm, None, q, p, R, damping, max_dq)
        assert _same(step(q, p, _quat(R)), want)


def test_ik_stepper_is_ik_step_where_it_clips(tmp_path):
    path = tmp_path / "planar.xml"
    path.write_text(planar_xml())
    arm = build_arm("mjcf", path, flange_site="ee")
    data = mujoco.MjData(arm.model)  # a scratch MjData of its own
    step = ik_stepper(arm, data, 0.01, 0.5)
    rng = np.random.default_rng(12)
    clipped = 0
    for q, p, R in _cases(arm, np.zeros(3), rng, 600):
        want = ik_step(arm, data, q, p, R, 0.01, 0.5)
        got = step(q, p, _quat(R))
        assert _same(got, want)
        clipped += bool(np.any(want == arm.jnt_range[:, 1]) or np.any(want == arm.jnt_range[:, 0]))
    assert clipped > 20  # the clip was exercised


class _General(MujocoArm):
    """The simulated arm whose substeps call _apply_forces (as a recorder's do)."""

    def _apply_forces(self, t: float, tb: int) -> None:
        super()._apply_forces(t, tb)


def _states_equal(a, b) -> bool:
    return (a.t == b.t and a.seq == b.seq and repr(a.F_true) == repr(b.F_true)
            and all(_same(x, y) for x, y in zip((a.tcp_pos, a.tcp_quat, a.q, a.wrench),
                                                (b.tcp_pos, b.tcp_quat, b.q, b.wrench))))


def test_the_arms_written_out_substeps_are_its_general_path():
    sc = load_builtin_scenario("paper-ur5e-curved")
    task = make_task(sc)
    cfg = mujoco_config(sc, task)
    fast, general, multiplied = MujocoArm(cfg), _General(cfg), MujocoArm(cfg)
    assert fast._vibration_only and not general._vibration_only and fast._unit_gear
    multiplied._unit_gear = False  # ctrl = gear * q by the product
    states = [arm.start() for arm in (fast, general, multiplied)]
    assert _states_equal(states[0], states[1]) and _states_equal(states[0], states[2])
    X, touched = -task.times.start_gap, 0
    for k in range(1500):
        tau = max(0.0, (k - 300) * cfg.Ts)  # still, then along the path
        p, n = task.frame(tau)
        X += 1e-5 if X < 0.002 else 0.0  # down into the part
        target = task.target(p, n, X) if k % 400 != 399 else None  # and a held period now and then
        states = [arm.exchange(target) for arm in (fast, general, multiplied)]
        assert _states_equal(states[0], states[1]) and _states_equal(states[0], states[2]), k
        touched += states[0].F_true > 0.0
    assert touched > 500  # in contact, the force from MuJoCo's contact


def test_the_arms_ik_is_ik_step_on_the_tasks_rotation():
    """The arm's IK takes the target's quaternion: the step ik_step takes for the task's rotation
    matrix itself (not for the matrix of its quaternion, which rounds)."""
    sc = load_builtin_scenario("paper-ur5e-curved")
    task = make_task(sc)
    arm = MujocoArm(mujoco_config(sc, task))
    q = arm.start().q
    for k in range(200):
        p, n = task.frame(0.05 * k)
        X = 0.002 * (k % 3)
        target = task.target(p, n, X)
        want = ik_step(arm.arm, None, q, target.pos, task.pose(p, n, X)[1], arm.damping, arm.max_dq)
        got = arm._ik(q, target.pos, target.quat)
        assert _same(got, want)
        q = got


def test_the_tasks_cached_quaternion_is_the_poses():
    sc = load_builtin_scenario("paper-ur5e-curved")
    task = make_task(sc)
    rng = np.random.default_rng(13)
    normals = []
    for k in range(200):
        n = rng.normal(size=3)
        n[2] = abs(n[2]) + 0.5
        n /= np.linalg.norm(n)
        if k % 5 == 1:
            n[1] = 0.0
        elif k % 5 == 2:
            n[1] = -0.0
        normals.append(tuple(float(v) for v in n))
    p = (0.1, -0.2, 0.3)
    seq = []
    for k, n in enumerate(normals):
        seq += [n, n, tuple(n)]  # the same tuple again, an equal one
        if k % 3 == 0:
            seq.append((n[0], -n[1] if n[1] == 0.0 else n[1], n[2]))  # the other zero
    seq.append(np.array(normals[0]))  # not a tuple
    for n in seq:
        t = task.target(p, n, 0.003)
        pos, R = task.pose(p, n, 0.003)
        assert _same(t.quat, _quat(R)) and _same(t.quat, mat_to_quat(R)) and _same(t.pos, pos)


@pytest.mark.parametrize("accuracy, bias", [(0.0, 0.0), (0.025, 0.2)])
def test_the_sensors_scalar_reader_is_read(accuracy, bias):
    sensor = Sensor(noise_std=0.1, bias=bias, resolution=0.002, accuracy=accuracy)
    sensor = sensor.with_gain_error(np.random.default_rng(1), ())
    read = sensor.scalar_reader(np.random.default_rng(2), block=64)
    rng = np.random.default_rng(2)  # the same stream, one draw per read()
    forces = np.random.default_rng(3).normal(0.0, 20.0, 3000).tolist()
    forces += [0.0, -0.0, 1e-4, -1e-4, 0.001, -0.001, 0.003, 4.5e12, -4.5e12, 1e13, 1e300, -1e300,
               math.inf, -math.inf, math.nan]  # halves, zeros' signs, round()'s range and beyond
    for k, F in enumerate(forces):
        assert repr(read(F, 0.002 * k)) == repr(float(sensor.read(F, 0.002 * k, rng)))
