"""The fast path of UR's servoJ model gives what the reference gives, bit for bit: ``ur_servo.ticker``
(one internal tick on Python floats) against ``ur_servo.step``, and the MuJoCo arm's written-out
servo substeps (its ``exchange`` with ``robot.servo_model = "ur"``) against its general path, which
calls ``ur_servo.step`` every physics step; with the speed and acceleration limits active too."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from forcetrack.backends import ur_servo as us
from forcetrack.backends.base import PoseTarget
from forcetrack.backends.mujoco_arm import MujocoArm
from forcetrack.errors import ForcetrackError
from forcetrack.runtime.build import make_task, mujoco_config
from forcetrack.scenario import load_builtin_scenario


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """The same float64 values to the bit (a zero's sign and NaNs too)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


CONFIGS = [
    us.ServoConfig(),  # ur_rtde's defaults
    us.ServoConfig(lookahead_time=0.03, gain=2000.0),
    us.ServoConfig(lookahead_time=0.2, gain=100.0, internal_dt=0.001),
    us.ServoConfig(lookahead_time=0.05, gain=1000.0, gain_scale=1.5, Ts=0.004,
                   speed_limit=(0.5, 1.0, math.inf, 2.0, 0.1, math.pi), accel_limit=(5.0, math.inf, 1.0, 40.0, 2.0, 0.5)),
]


class _Counting:
    """Wraps ur_servo._tick: how often step's clips act (to show the limits are exercised)."""

    def __init__(self) -> None:
        self.a = self.v = 0
        self._tick = us._tick

    def __call__(self, q, qd, q_t, K, T, h, v_max, a_max):  # type: ignore[no-untyped-def]
        a = K * (q_t - q - T * qd)
        self.a += int(np.sum(np.abs(a) > a_max))
        self.v += int(np.sum(np.abs(qd + np.clip(a, -a_max, a_max) * h) > v_max))
        return self._tick(q, qd, q_t, K, T, h, v_max, a_max)


@pytest.mark.parametrize("config", CONFIGS)
def test_the_ticker_is_step_to_the_bit(config, monkeypatch):
    count = _Counting()
    monkeypatch.setattr(us, "_tick", count)
    tick = us.ticker(config, 6)
    rng = np.random.default_rng(5)
    h = config.internal_dt
    q0 = rng.normal(0.0, 1.0, 6)
    state = us.init(config, q0)
    q, qd = q0.tolist(), [0.0] * 6
    for k in range(3000):
        if k % 200 == 0:  # a new step target: small, large (the limits), or odd values
            q_t = q0 + rng.normal(0.0, [1e-4, 0.01, 0.5, 3.0][(k // 200) % 4], 6)
            if k % 1000 == 600:
                q_t[k % 6] = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300][(k // 1000) % 6]
        if k % 700 == 350:  # a state moving beyond the speed limit, with zeros of both signs
            v = rng.normal(0.0, 8.0, 6)
            v[0], v[1] = 0.0, -0.0
            state = us.State(state.q, v, 0.0)
            qd = v.tolist()
        q_set, state = us.step(config, state, q_t, h)  # one tick: dt = h
        tick(q, qd, q_t.tolist())
        assert _same(np.array(q), q_set) and _same(np.array(q), state.q) and _same(np.array(qd), state.qd), k
        assert state.phase == 0.0
        if not np.all(np.isfinite(state.q)):  # a non-finite target: start again from q0
            state, q, qd = us.init(config, q0), q0.tolist(), [0.0] * 6
    assert count.a > 100 and count.v > 100  # both limits acted (and left the rest linear)


def test_the_ticker_checks_its_size():
    with pytest.raises(ForcetrackError, match="ticker n = 0"):
        us.ticker(us.ServoConfig(), 0)
    with pytest.raises(ForcetrackError, match=r"ur_servo.speed_limit = \(1.0, 2.0\): .*3 here"):
        us.ticker(us.ServoConfig(speed_limit=(1.0, 2.0)), 3)


def _arm_config(servo: us.ServoConfig, **kw):  # type: ignore[no-untyped-def]
    sc = load_builtin_scenario("paper-ur5e-curved", {"robot.servo_model": "ur"})
    task = make_task(sc)
    cfg = dataclasses.replace(mujoco_config(sc, task), servo=servo, **kw)
    return cfg, task


class _General(MujocoArm):
    """The simulated arm whose substeps call _apply_forces (as a recorder's do)."""

    def _apply_forces(self, t: float, tb: int) -> None:
        super()._apply_forces(t, tb)


def _states_equal(a, b) -> bool:  # type: ignore[no-untyped-def]
    return (a.t == b.t and a.seq == b.seq and repr(a.F_true) == repr(b.F_true)
            and all(_same(x, y) for x, y in zip((a.tcp_pos, a.tcp_quat, a.q, a.wrench),
                                                (b.tcp_pos, b.tcp_quat, b.q, b.wrench))))


ARM_CASES = [
    (us.ServoConfig(lookahead_time=0.03, gain=2000.0), {}),
    (us.ServoConfig(), {}),  # ur_rtde's defaults
    (us.ServoConfig(lookahead_time=0.03, gain=2000.0, internal_dt=0.001), {}),  # at the physics rate
    # 4 physics steps a period, a tick every other one, per-joint limits (some small)
    (us.ServoConfig(lookahead_time=0.05, gain=1500.0, Ts=0.002, internal_dt=0.001,
                    speed_limit=(1.0, 0.4, math.pi, 2.0, math.inf, 0.8), accel_limit=(10.0, 40.0, 3.0, math.inf, 20.0, 5.0)),
     {"physics_dt": 0.0005}),
    # a period of 3 physics steps, the tick at the third
    (us.ServoConfig(lookahead_time=0.1, gain=300.0, Ts=0.003, internal_dt=0.003), {"Ts": 0.003}),
]


@pytest.mark.parametrize("servo, kw", ARM_CASES)
def test_the_arms_written_out_servo_is_ur_servo_step(servo, kw, monkeypatch):
    """The arm's fast servo substeps (vibration written out, or _apply_forces; ctrl by a view, by
    the gear's product, or by the actuator ids) against ur_servo.step each substep, through still
    periods, steps of the target large enough for both limits, held periods and hold()."""
    count = _Counting()
    monkeypatch.setattr(us, "_tick", count)
    cfg, task = _arm_config(servo, **kw)
    ref, fast, general, multiplied, indexed = (MujocoArm(cfg), MujocoArm(cfg), _General(cfg), MujocoArm(cfg),
                                               MujocoArm(cfg))
    ref._servo_fast = False
    assert fast._servo_fast and fast._vibration_only and not general._vibration_only and fast._unit_gear
    multiplied._unit_gear = False  # ctrl = gear * q by the product
    indexed._ctrl = None  # ctrl[actuator_ids] = gear * q
    arms = (ref, fast, general, multiplied, indexed)
    states = [arm.start() for arm in arms]
    assert all(_states_equal(states[0], s) for s in states[1:])
    p0, quat = np.array(states[0].tcp_pos), np.array(states[0].tcp_quat)
    X = -task.times.start_gap
    Ts = cfg.Ts
    for k in range(1400):
        if k < 300:  # along the path, down into the part
            p, n = task.frame(k * Ts)
            X += 1e-5 if X < 0.002 else 0.0
            target = task.target(p, n, X)
        elif k < 600:
            target = PoseTarget(p0 + np.array([0.3, 0.0, 0.05]), quat)  # a large step: the limits
        elif k < 900:
            target = PoseTarget(p0 + np.array([-0.3, 0.1, 0.0]), quat)
        else:
            target = PoseTarget(p0, quat)
        if k % 250 == 249:
            target = None  # a held period
        if k == 650:
            for arm in arms:
                arm.hold()
        states = [arm.exchange(target) for arm in arms]
        assert all(_states_equal(states[0], s) for s in states[1:]), k
        # what the physics was given: the setpoint in ctrl (written only where it changed) and the
        # tool force (its zero torque written once a period)
        for arm in arms[1:]:
            assert _same(arm.data.ctrl, ref.data.ctrl) and _same(arm.data.xfrc_applied, ref.data.xfrc_applied), k
        s0 = ref._srv
        for arm in arms[1:]:
            s = arm._srv
            assert _same(s.q, s0.q) and _same(s.qd, s0.qd) and repr(s.phase) == repr(s0.phase), k
    assert count.a > 20 and count.v > 20  # the reference's limits acted (tens to thousands of times)
