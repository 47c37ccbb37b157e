"""The loop's fast paths give what the general code gives, bit for bit: oiac's step on floats
(``oiac.step_scalar``) against its numpy step, the supervisor's merged per-period call
(``Supervisor.force_command``) against ``force`` then ``command``, the IK step's quaternion error on
floats (``ik.rotation_error``) against MuJoCo's routines. (The arm's fast paths:
tests/test_arm_speed_equal.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

import mujoco

from forcetrack.laws import oiac
from forcetrack.laws.base import Reference
from forcetrack.plants.ik import rotation_error
from forcetrack.safety.supervisor import SafetyLimits, Supervisor


def _bits(x) -> bytes:
    return np.asarray(x, dtype=float).tobytes()


def _same_state(a, b) -> bool:
    return all(_bits(x) == _bits(y) for x, y in zip(a[:5], b[:5])) and bool(a.singular) == bool(b.singular)


@pytest.mark.parametrize("variant", oiac.VARIANTS)
@pytest.mark.parametrize("source", oiac.FORCE_SOURCES)
def test_oiac_step_scalar_is_step(variant, source):
    rng = np.random.default_rng(21)
    for case in range(40):
        K_r = [0.6, 0.0, 50.0, 1e4][case % 4]
        F_d = [10.0, 5.0, 20.0][case % 3]
        X_e = rng.normal(0.0, 0.002)
        X_d = X_e + F_d / 5000.0
        if case % 10 == 9:  # K_r D = F_d: the singularity, the previous estimates held
            K_r = F_d / (X_e - X_d)
        p = oiac.Params(1.0, [40.0, 130.0, 400.0][case % 3], K_r, F_d, 5000.0, float(case % 2), 0.002,
                        variant, source)
        ref = Reference(X_e, X_d, rng.normal(0.0, 0.01), rng.normal(0.0, 0.1))
        assert oiac.scalar(p, ref)
        s = oiac.init(p, -0.005, ref)
        s2 = s
        for k in range(300):
            F = float(rng.normal(F_d, 3.0)) if k % 50 != 7 else [math.nan, math.inf, -0.0][case % 3]
            X, s = oiac.step(p, s, F, ref)
            X2, s2 = oiac.step_scalar(p, s2, F, ref)
            assert _bits(X) == _bits(X2) and _same_state(s, s2), (case, k)
            if k % 97 == 5:  # the loop's anti-windup: the law goes on from another command
                s = s._replace(X_t=s.X_t * 0.5, Xdot_t=0.0)
                s2 = s2._replace(X_t=s2.X_t * 0.5, Xdot_t=0.0)
        assert _bits(oiac.stiffness_estimate(s)) == _bits(oiac.stiffness_estimate(s2))


def test_oiac_scalar_refuses_a_batch():
    p = oiac.Params(1.0, 40.0, np.array([0.6, 0.7]), 10.0, 5000.0, 1.0, 0.002)
    assert not oiac.scalar(p, Reference(0.0, 0.002, 0.0, 0.0))


def _limits(**kw):
    base = dict(Ts=0.002, F_d=10.0, force_max=30.0, speed_max=0.05, accel_max=5.0, contact_lost_max=0.01)
    base.update(kw)
    return SafetyLimits(**base)


@pytest.mark.parametrize("kw", [{}, {"clamp_fraction": 0.3}, {"contact_lost_max": 1.0}])
def test_force_command_is_force_then_command(kw):
    rng = np.random.default_rng(22)
    a, b = Supervisor(_limits(**kw)), Supervisor(_limits(**kw))
    X = 0.0
    for k in range(4000):
        t = 0.002 * k
        F = float(rng.normal(10.0, 12.0)) if k % 300 != 150 else [math.nan, math.inf, 50.0][k % 3]
        X += float(rng.normal(0.0, 2e-4))
        Xc = X if k % 411 != 200 else [math.nan, math.inf, -math.inf][k % 3]
        on_path = k % 700 > 100
        a.force(t, F, on_path)
        want = a.command(t, Xc)
        got = b.force_command(t, F, on_path, Xc)
        assert _bits(want) == _bits(got), k
        assert a.counts == b.counts and a.trip == b.trip and _bits(a.rate) == _bits(b.rate), k
        assert (a._near_limit, repr(a._lost_since)) == (b._near_limit, repr(b._lost_since)), k
        if a.trip is not None and k % 500 == 0:  # go on after a trip too: it keeps the first
            a.trip = b.trip = None
    assert a.counts["clamps"] > 100


def _mju_rotation_error(a, c) -> np.ndarray:
    """What ik_step computes: mju_negQuat, mju_mulQuat, mju_quat2Vel."""
    cn, e, r = np.empty(4), np.empty(4), np.empty(3)
    mujoco.mju_negQuat(cn, np.asarray(c, dtype=float))
    mujoco.mju_mulQuat(e, np.asarray(a, dtype=float), cn)
    mujoco.mju_quat2Vel(r, e, 1.0)
    return r


def test_rotation_error_is_mujocos_to_the_bit():
    """Random unit quaternions, pairs that differ by a little (the IK's near its target), by
    nothing (the axis below mjMINVAL), by nearly a half turn (the angle wrapped past pi), of
    opposite signs, not normalised, and zeros of both signs, NaN and inf in them."""
    rng = np.random.default_rng(9)
    odd = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e-300]
    wrapped = small = 0
    for k in range(60000):
        a = rng.normal(size=4)
        a /= np.linalg.norm(a)
        kind = k % 6
        if kind == 0:
            c = rng.normal(size=4)
            c /= np.linalg.norm(c)
        elif kind == 1:
            c = a + rng.normal(size=4) * 1e-9
        elif kind == 2:
            c = a.copy()
        elif kind == 3:
            c = -a + rng.normal(size=4) * 1e-6
        elif kind == 4:
            c = a + rng.normal(size=4) * 1e-3
        else:
            c = rng.normal(size=4) * 3.0
        if k % 500 == 7:
            (a if k % 1000 == 7 else c)[k % 4] = odd[(k // 500) % len(odd)]
        want = _mju_rotation_error(a, c)
        got = np.array(rotation_error(a.tolist(), c.tolist()))
        if np.isnan(want).any():  # a NaN's sign is not kept (the operands' order may differ)
            assert np.array_equal(np.isnan(want), np.isnan(got)) and _bits(want[~np.isnan(want)]) == _bits(
                got[~np.isnan(got)]), (k, a, c)
        else:
            assert _bits(want) == _bits(got), (k, a, c, want, got)
        wrapped += kind == 3 and bool(np.all(np.isfinite(want)))
        small += kind == 2
    assert wrapped > 1000 and small > 1000
