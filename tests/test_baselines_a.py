"""Baseline laws from the literature (jung, duan, dahi, seraji-indirect, seraji-direct, lee-buss):
one step by hand, the defining property in closed loop, batch == scalar."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forcetrack.laws import Reference, dahi, duan, get_law, jung, lee_buss, seraji_direct, seraji_indirect
from forcetrack.run import simulate
from forcetrack.scenario import scenario_from_dict

from conftest import study_safety

REF = Reference(X_e=0.0, X_d=0.01, Xdot_d=0.05, Xddot_d=0.2)
NEW = ("jung", "duan", "dahi", "seraji-indirect", "seraji-direct", "lee-buss")


def _run(law, controller=None, surface=None, environment=None, duration=4.0):
    c = {"law": law, **(controller or {})}
    s = {"profile": "slope", "slope": 0.1, "reference_profile": "flat", "feed": 0.1, **(surface or {})}
    sc = scenario_from_dict({"controller": c, "surface": s, "environment": environment or {},
                             "sensor": {"resolution": 0.0}, "run": {"duration": duration},
                             "safety": study_safety()})
    return simulate(sc, trace=True)


# -- one step by hand ---------------------------------------------------------------------------

def test_jung_step_by_hand():
    p = jung.Params(M_r=2.0, B_r=10.0, F_d=50.0, sigma=0.1, Ts=0.01)
    s = jung.State(X_t=0.001, Xdot_t=0.1, Phi=0.02, dF=5.0)
    X_t, s2 = jung.step(p, s, 40.0, REF)
    # Phi = 0.02 - 0.1 * 5 / 10 = -0.03; Xddot = 0.2 + (10 - 10 (0.1 - 0.05 - 0.03)) / 2 = 5.1
    assert s2.Phi == pytest.approx(-0.03, rel=1e-12)
    assert s2.Xdot_t == pytest.approx(0.1 + 5.1 * 0.01, rel=1e-12)
    assert X_t == pytest.approx(0.001 + 0.151 * 0.01, rel=1e-12)
    assert s2.dF == 10.0 and s2.X_t == X_t
    assert jung.sigma_bound(1.0, 40.0, 0.002) == pytest.approx(0.08 / 1.08)


def test_duan_step_by_hand():
    p = duan.Params(M_r=2.0, B_r=10.0, F_d=50.0, sigma=0.1, eps=0.01, Ts=0.01)
    s = duan.State(X_t=0.001, Xdot_t=0.1, Phi=0.02, dB=0.0, dF=5.0)
    X_t, s2 = duan.step(p, s, 40.0, REF)
    # Phi = -0.03; e_dot = 0.05; dB = 10 (-0.03) / (0.05 + 0.01) = -5
    # Xddot = 0.2 + (10 - (10 - 5) 0.05) / 2 = 5.075
    assert s2.dB == pytest.approx(-5.0, rel=1e-12)
    assert s2.Xdot_t == pytest.approx(0.1 + 5.075 * 0.01, rel=1e-12)
    assert X_t == pytest.approx(0.001 + s2.Xdot_t * 0.01, rel=1e-12)
    # e_dot < 0: the guarded denominator e_dot - eps = -0.06, dB = +5, Xddot = 0.2 + (10 + 15 * 0.05)/2
    _, s3 = duan.step(p, s._replace(Xdot_t=0.0), 40.0, REF)
    assert s3.dB == pytest.approx(5.0, rel=1e-12)
    assert s3.Xdot_t == pytest.approx((0.2 + 10.75 / 2.0) * 0.01, rel=1e-12)


def test_duan_is_jung_where_e_dot_is_not_small():
    pj = jung.Params(1.0, 40.0, 50.0, 0.02, 0.002)
    pd = duan.Params(1.0, 40.0, 50.0, 0.02, 1e-4, 0.002)
    for e_dot in (0.05, -0.02, 0.3):
        sj = jung.State(0.002, e_dot + REF.Xdot_d, -0.01, 3.0)
        sd = duan.State(0.002, e_dot + REF.Xdot_d, -0.01, 0.0, 3.0)
        Xj, sj2 = jung.step(pj, sj, 47.0, REF)
        Xd, sd2 = duan.step(pd, sd, 47.0, REF)
        # the acceleration differs by B Phi eps / (|e_dot| + eps) / M: relative eps/|e_dot| of B Phi
        bound = 40.0 * abs(sj2.Phi) * 1e-4 / (abs(e_dot) + 1e-4) * 0.002 ** 2 * 1.0001
        assert abs(Xd - Xj) <= bound


def test_dahi_step_by_hand():
    p = dahi.params(dict(M_r=2.0, B_r=10.0, F_d=50.0, dahi_alpha=0.5, dahi_beta=0.01), 0.01)
    assert p.U == pytest.approx(2.1 / 0.1)  # (M + B T) / (B T) = 21
    s = dahi.State(X_t=0.001, Xdot_t=0.1, Phi=0.02, sigma=0.0, dF_prev=3.0, dF=5.0)
    X_t, s2 = dahi.step(p, s, 40.0, REF)
    # sigma = 1 / (0.5 * 5 + 0.01 * |5 - 3| / 0.01 + 21) = 1 / 25.5
    assert s2.sigma == pytest.approx(1.0 / 25.5, rel=1e-12)
    Phi = 0.02 - 5.0 / 25.5 / 10.0
    assert s2.Phi == pytest.approx(Phi, rel=1e-12)
    xdd = 0.2 + (10.0 - 10.0 * (0.1 - 0.05 + Phi)) / 2.0
    assert s2.Xdot_t == pytest.approx(0.1 + xdd * 0.01, rel=1e-12)
    assert X_t == pytest.approx(0.001 + s2.Xdot_t * 0.01, rel=1e-12)
    assert s2.dF_prev == 5.0 and s2.dF == 10.0
    # a settled error adapts at Jung's bound
    _, s3 = dahi.step(p, s._replace(dF=0.0, dF_prev=0.0), 50.0, REF)
    assert s3.sigma == pytest.approx(jung.sigma_bound(2.0, 10.0, 0.01), rel=1e-12)


def _rls_by_matrix(theta, P, phi, F, lam):
    G = P @ phi / (lam + phi @ P @ phi)
    return theta + G * (F - phi @ theta), (P - np.outer(G, phi) @ P) / lam


def test_seraji_indirect_step_by_hand():
    p = seraji_indirect.Params(M_r=2.0, B_r=10.0, K=100.0, F_d=50.0, K_e_nominal=5000.0, lam=0.9, Ts=0.01)
    s = seraji_indirect.State(X_t=0.001, Xdot_t=0.1, theta1=4000.0, theta2=10.0, P11=1e6, P12=0.0,
                              P22=100.0, X_d=0.0, dF=0.0)
    ref = Reference(X_e=0.002, X_d=0.012, Xdot_d=0.05, Xddot_d=0.2)
    X_t, s2 = seraji_indirect.step(p, s, 40.0, ref, X_a=0.011)
    theta, P = _rls_by_matrix(np.array([4000.0, 10.0]), np.diag([1e6, 100.0]), np.array([0.009, 1.0]), 40.0, 0.9)
    assert [s2.theta1, s2.theta2] == pytest.approx(theta.tolist(), rel=1e-12)
    assert [s2.P11, s2.P12, s2.P22] == pytest.approx([P[0, 0], P[0, 1], P[1, 1]], rel=1e-12)
    X_d = 0.002 + (50.0 - theta[1]) / theta[0]  # x^_e + F_d / k^_e
    assert s2.X_d == pytest.approx(X_d, rel=1e-12)
    xdd = 0.2 + (10.0 - 10.0 * (0.1 - 0.05) - 100.0 * (0.001 - X_d)) / 2.0
    assert s2.Xdot_t == pytest.approx(0.1 + xdd * 0.01, rel=1e-12)
    assert X_t == pytest.approx(0.001 + s2.Xdot_t * 0.01, rel=1e-12)
    assert seraji_indirect.stiffness_estimate(s2) == s2.theta1
    # no contact, no information: the estimate is frozen
    _, s3 = seraji_indirect.step(p, s, 0.0, ref, X_a=0.011)
    assert (s3.theta1, s3.theta2, s3.P11, s3.P12, s3.P22) == (4000.0, 10.0, 1e6, 0.0, 100.0)
    # a non-positive stiffness estimate is guarded in the reference
    _, s4 = seraji_indirect.step(p, s._replace(theta1=-10.0, P11=0.0, P22=0.0), 40.0, ref, X_a=0.011)
    assert s4.X_d == pytest.approx(0.002 + (50.0 - 10.0) / 250.0, rel=1e-12)


def test_seraji_indirect_covariance_is_bounded():
    p = seraji_indirect.params(dict(M_r=1.0, B_r=40.0, F_d=50.0, K_e_nominal=5000.0,
                                    seraji_indirect_lambda=0.98), 0.002)
    s = seraji_indirect.init(p, 0.01, REF)
    P0_11, P0_22 = seraji_indirect.prior(p)
    for _ in range(3000):  # constant regressor: one direction never informed
        _, s = seraji_indirect.step(p, s, 50.0, REF, X_a=0.01)
    assert s.P11 / P0_11 + s.P22 / P0_22 <= 2.0 + 1e-9
    assert math.isfinite(s.theta1) and math.isfinite(s.theta2)


def test_seraji_direct_step_by_hand():
    p = seraji_direct.Params(M_r=2.0, B_r=10.0, K=100.0, F_d=50.0, delta1=0.01, delta2=0.001, Ts=0.01)
    s = seraji_direct.State(X_t=0.001, Xdot_t=0.1, Sq=1.0, SqE=2.0, SqEd=3.0, x_r=0.0, dF=8.0)
    X_t, s2 = seraji_direct.step(p, s, 40.0, REF)
    E, Ed = 10.0, (10.0 - 8.0) / 0.01
    q = E + seraji_direct.W_D * Ed
    Sq, SqE, SqEd = 1.0 + q * 0.01, 2.0 + q * E * 0.01, 3.0 + q * Ed * 0.01
    x_r = 0.01 + 50.0 / 100.0 + 0.01 * Sq + 0.001 * q + seraji_direct.ALPHA_1 * SqE * E \
        + seraji_direct.BETA_1 * SqEd * Ed
    assert s2.x_r == pytest.approx(x_r, rel=1e-12)
    xdd = 0.2 + (E - 10.0 * 0.05 - 100.0 * (0.001 - x_r + 0.5)) / 2.0
    assert s2.Xdot_t == pytest.approx(0.1 + xdd * 0.01, rel=1e-12)
    assert X_t == pytest.approx(0.001 + s2.Xdot_t * 0.01, rel=1e-12)


def test_lee_buss_step_by_hand():
    p = lee_buss.Params(M_r=2.0, B_r=10.0, F_d=50.0, K_e_nominal=5000.0, gamma=3.0, depth=0.02,
                        K_max=1e4, Ts=0.01)
    assert lee_buss.K0(p) == pytest.approx(250000.0 / 50.0)
    s = lee_buss.State(X_t=0.001, Xdot_t=0.1, K=2000.0, dF=5.0)
    X_t, s2 = lee_buss.step(p, s, 40.0, REF)
    assert s2.K == 2015.0 and s2.dF == 10.0
    xdd = 0.2 + (-40.0 - 10.0 * 0.05 - 2015.0 * (0.001 - 0.02)) / 2.0
    assert s2.Xdot_t == pytest.approx(0.1 + xdd * 0.01, rel=1e-12)
    assert X_t == pytest.approx(0.001 + s2.Xdot_t * 0.01, rel=1e-12)
    assert lee_buss.step(p, s._replace(K=9990.0), 40.0, REF)[1].K == 1e4  # clipped
    assert lee_buss.step(p, s._replace(K=5.0, dF=-10.0), 40.0, REF)[1].K == 0.0
    with pytest.raises(ValueError, match="lee_buss_depth"):
        lee_buss.params(dict(M_r=1.0, B_r=40.0, F_d=50.0, K_e_nominal=5000.0, lee_buss_depth=0.005), 0.002)


# -- defining properties in closed loop ----------------------------------------------------------

V = 0.1 * 0.1  # m/s: slope 0.1 m/m at feed 0.1 m/s, the surface's speed along the normal


def test_jung_removes_the_slope_error_a_fixed_admittance_leaves():
    fixed = _run("admittance", {"K_r": 0.0})
    assert fixed.metrics["force_error_max"] == pytest.approx(40.0 * V, rel=1e-3)  # B_r v = 0.4 N
    res = _run("jung")
    assert res.metrics["force_error_max"] < 1e-4
    assert res.metrics["contact_loss_fraction"] == 0.0


def test_duan_tracks_like_jung_in_closed_loop():
    rj, rd = _run("jung"), _run("duan")
    assert rd.metrics["force_error_max"] < 1e-4
    assert np.max(np.abs(rd.trace.F_true - rj.trace.F_true)) < 0.5  # N, over the whole run


def test_dahi_scheduled_rate_tames_the_fastest_fixed_rate():
    """With alpha = beta = 0, sigma sits on Jung's bound all the time (barely stable at Ts 2 ms);
    the error-scheduled rate settles and overshoots less."""
    fast = _run("dahi", {"dahi_alpha": 0.0, "dahi_beta": 0.0})
    res = _run("dahi")
    assert res.metrics["force_error_rms"] < 0.1 * fast.metrics["force_error_rms"]
    assert res.metrics["force_overshoot"] < fast.metrics["force_overshoot"] - 10.0
    assert res.metrics["force_error_max"] < 0.5


WRONG = dict(surface={"profile": "flat", "reference_offset": 0.003}, environment={"K_e": 10000.0})


def test_seraji_indirect_identifies_stiffness_and_surface():
    """Told surface 3 mm too deep and K_e twice the nominal: a fixed impedance with the same K keeps
    a steady error; the identified environment removes it."""
    fixed = _run("admittance", {"K_r": 1000.0}, **WRONG)
    assert fixed.metrics["force_error_max"] > 5.0
    res = _run("seraji-indirect", {}, **WRONG)
    assert res.metrics["force_error_max"] < 0.01
    assert res.metrics["stiffness_estimate"] == pytest.approx(10000.0, rel=0.01)


def test_seraji_direct_integral_removes_the_error_of_a_wrong_environment():
    res = _run("seraji-direct", {}, **WRONG)
    assert res.metrics["force_error_max"] < 0.01
    # on a moving surface the integral of q leaves v / delta_1
    slope = _run("seraji-direct")
    assert slope.metrics["force_error_max"] == pytest.approx(V / 0.01, rel=0.02)


def test_lee_buss_adapted_stiffness_removes_the_error_a_fixed_one_leaves():
    fixed = _run("lee-buss", {"lee_buss_gamma": 0.0}, **WRONG)
    assert fixed.metrics["force_error_max"] > 10.0
    res = _run("lee-buss", {}, **WRONG)
    assert res.metrics["force_error_max"] < 0.01


# -- batch == scalar, plain floats ------------------------------------------------------------------

@pytest.mark.parametrize("name", NEW)
def test_batch_equals_scalar(name):
    law = get_law(name)
    rng = np.random.default_rng(2)
    B_r = rng.uniform(20.0, 80.0, 5)
    F = rng.uniform(0.0, 80.0, (6, 5))
    F[1, 2] = 0.0  # no contact for one member, one period
    X_a = rng.uniform(0.0, 0.02, (6, 5))
    vals = dict(M_r=1.0, B_r=B_r, K_r=0.0, F_d=50.0, K_e_nominal=5000.0)
    p = law.params(vals, 0.002)
    ref = Reference(0.001, 0.011, 0.003, -0.01)
    s = law.init(p, np.full(5, -0.002), ref)
    for k in range(6):
        X, s = law.step(p, s, F[k], ref, X_a[k])
    for i in range(5):
        pi = law.params({**vals, "B_r": float(B_r[i])}, 0.002)
        si = law.init(pi, -0.002, ref)
        for k in range(6):
            Xi, si = law.step(pi, si, float(F[k, i]), ref, float(X_a[k, i]))
        assert isinstance(Xi, float)
        assert Xi == pytest.approx(X[i], rel=1e-12)
        assert si.dF == pytest.approx(s.dF[i], rel=1e-12)


@pytest.mark.parametrize("name", NEW)
def test_state_has_the_common_fields_and_step_is_pure(name):
    law = get_law(name)
    p = law.params(dict(M_r=1.0, B_r=40.0, K_r=0.0, F_d=50.0, K_e_nominal=5000.0), 0.002)
    s = law.init(p, 0.0, REF)
    assert {"X_t", "Xdot_t", "dF"} <= set(type(s)._fields)
    a = law.step(p, s, 30.0, REF, 0.001)
    assert a == law.step(p, s, 30.0, REF, 0.001)
    for key, decl in getattr(law, "PARAMETERS", {}).items():
        assert key.startswith(name.split("-")[0].replace("-", "_")) and decl["unit"] and decl["doc"]
