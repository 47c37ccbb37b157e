"""Stability analysis: Sect. 3.3 as written (Eqs. 27-37) and the discrete loop that really runs,
checked against hand-computed numbers and against ``run.simulate``. SI units throughout."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from forcetrack.analysis.stability import (
    STABILITY_TOL,
    linear_loop,
    loop_analysis,
    lyapunov_Q_matrix,
    lyapunov_V_matrix,
    paper_analysis,
    stability_report,
)
from forcetrack.run import simulate, simulate_batch
from conftest import contact_flat
from forcetrack.scenario import load_scenario

Ts = 0.002  # s, the default control period


def flat(**sections):
    """conftest.contact_flat, 2 s by default."""
    return contact_flat(duration=2.0, **sections)


#: the paper-notes example: B_r = 40 N s/m, K_e = 8000 N/m, 4 ms servo lag, one period of delay
NOTES_EXAMPLE = dict(environment={"K_e": 8000.0}, robot={"servo_lag": 0.004, "delay_steps": 1})


# ------------------------------------------------------------------------------------------------
# Sect. 3.3 as written
# ------------------------------------------------------------------------------------------------
def test_paper_poles_omega_zeta_phi_hand_values():
    pa = paper_analysis(1.0, 40.0, 0.6)
    # Eq. 31 by hand: (-40 +- sqrt(1600 - 2.4)) / 2, sqrt(1597.6) = 39.969988...
    r = math.sqrt(1597.6)
    assert pa.poles[0] == pytest.approx(complex((-40 + r) / 2, 0), rel=1e-9)
    assert pa.poles[0].real == pytest.approx(-0.0150056, abs=1e-7)
    assert pa.poles[1].real == pytest.approx(-39.98499, abs=1e-5)
    assert pa.poles[0].imag == 0.0 and pa.poles[1].imag == 0.0
    assert pa.omega_n == pytest.approx(math.sqrt(0.6), rel=1e-12)  # 0.774597 rad/s
    assert pa.zeta == pytest.approx(40 / (2 * math.sqrt(0.6)), rel=1e-12)  # 25.8199
    assert pa.stable
    assert pa.phi_V_max == pytest.approx(0.7745967, rel=1e-6)
    assert pa.phi_Q_max == pytest.approx(0.6 * 40 / (0.6 + 400), rel=1e-12)
    assert pa.phi_range == (0.0, pytest.approx(0.0599101, abs=1e-7))
    assert "stable=True" in repr(pa) and "phi_range" in repr(pa)
    d = pa.to_dict()
    assert d["poles"][1] == [pytest.approx(-39.98499, abs=1e-5), 0.0]
    json.dumps(d, allow_nan=False)


def test_paper_poles_complex_and_degenerate_cases():
    pa = paper_analysis(2.0, 1.0, 8.0)  # B^2 - 4 K M = 1 - 64 < 0
    assert pa.poles[0] == pytest.approx(complex(-0.25, math.sqrt(63) / 4), rel=1e-12)
    assert pa.poles[1] == pytest.approx(complex(-0.25, -math.sqrt(63) / 4), rel=1e-12)
    assert pa.zeta == pytest.approx(1.0 / (2 * 4.0))
    # the poles are the roots of M s^2 + B s + K (Eq. 31), not of Eq. 30 as printed
    for p in pa.poles:
        assert abs(2.0 * p * p + 1.0 * p + 8.0) < 1e-12
        assert abs(p * p - (1.0 / 2.0) * p - 8.0 / 2.0) > 1.0
    k0 = paper_analysis(1.0, 40.0, 0.0)
    assert k0.poles == (0j, complex(-40.0, 0.0))
    assert k0.zeta == math.inf and k0.to_dict()["zeta"] is None
    assert k0.phi_range is None and not k0.stable
    b0 = paper_analysis(1.0, 0.0, 4.0)
    assert b0.poles == (complex(0, 2.0), complex(0, -2.0))
    assert b0.zeta == 0.0 and b0.phi_range is None and not b0.stable
    with pytest.raises(ValueError):
        paper_analysis(0.0, 1.0, 1.0)


def _pd(m):
    return bool(np.all(np.linalg.eigvalsh(m) > 0.0))


@pytest.mark.parametrize("M_r, B_r, K_r", [(1.0, 40.0, 0.6), (1.0, 2.0, 1.0), (2.0, 1.0, 8.0),
                                           (1.0, 40.0, 1.75), (3.0, 0.5, 100.0)])
def test_phi_range_is_where_V_pd_and_Vdot_nd(M_r, B_r, K_r):
    pa = paper_analysis(M_r, B_r, K_r)
    lo, hi = pa.phi_range
    assert lo == 0.0 and 0.0 < hi <= pa.phi_V_max * (1 + 1e-12)  # AM-GM: the Q bound binds
    for phi in (1e-6 * hi, 0.5 * hi, 0.999 * hi):
        assert _pd(lyapunov_V_matrix(M_r, K_r, phi)) and _pd(lyapunov_Q_matrix(M_r, B_r, K_r, phi))
    for phi in (1.001 * hi, -1e-3 * hi):
        assert not _pd(lyapunov_Q_matrix(M_r, B_r, K_r, phi))
    vmax = math.sqrt(K_r / M_r)
    assert _pd(lyapunov_V_matrix(M_r, K_r, 0.999 * vmax)) and _pd(lyapunov_V_matrix(M_r, K_r, -0.999 * vmax))
    assert not _pd(lyapunov_V_matrix(M_r, K_r, 1.001 * vmax))
    # a dense scan: Q is PD exactly on (0, phi_Q_max)
    phis = np.linspace(-0.5 * hi, 2.0 * hi, 2001)
    pd = np.array([_pd(lyapunov_Q_matrix(M_r, B_r, K_r, p)) for p in phis])
    assert np.array_equal(pd, (phis > 0) & (phis < pa.phi_Q_max))


def test_critical_damping_makes_both_phi_bounds_equal():
    pa = paper_analysis(1.0, 2.0, 1.0)  # B = 2 sqrt(K M)
    assert pa.phi_Q_max == pytest.approx(pa.phi_V_max, rel=1e-12)
    assert pa.zeta == pytest.approx(1.0)


@pytest.mark.parametrize("M_r, B_r, K_r, phi", [(1.0, 4.0, 3.0, 0.3), (2.0, 1.0, 8.0, 0.05)])
def test_eq37_vdot_along_a_simulated_trajectory(M_r, B_r, K_r, phi):
    """dV/dt of Eq. 36's V along Eq. 27, by finite differences, is -z^T Q z (no 1/2 factor)."""
    def f(t, z):
        return [z[1], -(K_r * z[0] + B_r * z[1]) / M_r]

    t = np.linspace(0.0, 3.0, 30001)
    sol = solve_ivp(f, (0.0, 3.0), [0.02, -0.3], t_eval=t, rtol=1e-12, atol=1e-14, method="DOP853")
    z = sol.y
    P = lyapunov_V_matrix(M_r, K_r, phi)
    Q = lyapunov_Q_matrix(M_r, B_r, K_r, phi)
    V = 0.5 * np.einsum("ik,ij,jk->k", z, P, z)
    dV_fd = np.gradient(V, t, edge_order=2)
    quad = np.einsum("ik,ij,jk->k", z, Q, z)
    inner = slice(5, -5)
    scale = np.max(np.abs(quad))
    assert np.max(np.abs(dV_fd[inner] + quad[inner])) < 1e-5 * scale
    # the paper's printed -1/2 z^T Q z is half of it
    assert np.max(np.abs(dV_fd[inner] + 0.5 * quad[inner])) > 0.1 * scale
    # and with phi in range, V decreases monotonically
    assert np.all(np.diff(V) < 0)


# ------------------------------------------------------------------------------------------------
# the loop that runs: the linear model is the simulation
# ------------------------------------------------------------------------------------------------
LINEAR_CASES = {
    "admittance, lag, 2 delays": dict(controller={"law": "admittance", "B_r": 100.0},
                                      robot={"servo_lag": 0.004, "delay_steps": 2}),
    "oiac consistent, filter": dict(controller={"law": "oiac", "B_r": 100.0, "filter_cutoff": 30.0},
                                    robot={"servo_lag": 0.002, "delay_steps": 1}),
    "oiac as-printed": dict(controller={"law": "oiac", "variant": "as-printed", "B_r": 100.0},
                            robot={"servo_lag": 0.004, "delay_steps": 1}),
    "oiac model force": dict(controller={"law": "oiac", "force_source": "model", "B_r": 100.0},
                             environment={"K_e": 7000.0}, robot={"servo_lag": 0.004, "delay_steps": 1}),
    "kelvin-voigt, K_r = 0": dict(controller={"law": "admittance", "B_r": 100.0, "K_r": 0.0},
                                  environment={"contact": "kelvin-voigt", "B_e": 20.0},
                                  robot={"servo_lag": 0.003, "delay_steps": 1}),
    # the notches at the vibration frequency f and 2f are in the loop too (signal.force_filters)
    "low-pass and notches": dict(controller={"law": "admittance", "B_r": 100.0, "filter_cutoff": 40.0,
                                             "notch_q": 2.0},
                                 sensor={"vibration_frequency": 83.0}, robot={"servo_lag": 0.004, "delay_steps": 1}),
    "jung (Phi in the loop)": dict(controller={"law": "jung", "B_r": 100.0, "jung_sigma": 0.05},
                                   robot={"servo_lag": 0.004, "delay_steps": 1}),
}


@pytest.mark.parametrize("case", list(LINEAR_CASES))
def test_linear_loop_reproduces_the_simulation(case):
    import control

    sc = flat(**LINEAR_CASES[case], run={"duration": 1.0})
    la = loop_analysis(sc, search=False)
    assert la.stable
    tr = simulate(sc, trace=True).trace
    # contact is never lost once made: the linear model holds all along
    first = int(np.argmax(tr.F_true > 0))
    assert first <= 4 and np.all(tr.F_true[first:] > 0) and np.all(tr.X_a >= tr.X_e)
    loop = la.loop
    assert la.law == sc.controller.law and f"law '{la.law}'" in la.note
    if sc.controller.notch_q > 0:
        assert len(loop.biquads) == 3 and "notch 83 Hz" in la.note and "notch 166 Hz" in la.note
    x0 = loop.rest_state(tr.X_a[0])
    y = control.forced_response(loop.closed_loop, T=tr.t, U=0.0, X0=x0).outputs
    F_d = sc.controller.F_d
    assert np.max(np.abs(y[0] + loop.X_star - tr.X_t)) < 1e-9 * F_d / sc.environment.K_e
    assert np.max(np.abs(y[1] + loop.X_star - tr.X_a)) < 1e-9 * F_d / sc.environment.K_e
    assert np.max(np.abs(y[2] + loop.F_star - tr.F_true)) < 1e-9 * F_d
    assert np.max(np.abs(y[3] + loop.F_star - tr.F_ctrl)) < 1e-9 * F_d
    # the transient is large, so the match is not trivial
    assert np.max(np.abs(tr.F_true - loop.F_star)) > 0.5 * F_d


def test_closed_loop_poles_predict_the_trace_modally():
    """F(k) - F* = sum_i c_i z_i^k with z_i the closed-loop poles (modal expansion)."""
    sc = flat(**NOTES_EXAMPLE, run={"duration": 2.0})
    la = loop_analysis(sc, search=False)
    loop = la.loop
    A = np.asarray(loop.closed_loop.A)
    C = np.asarray(loop.closed_loop.C)[2]
    lam, Vr = np.linalg.eig(A)
    assert np.allclose(sorted(np.abs(lam))[::-1], [abs(p) for p in la.closed_loop_poles], atol=1e-12)
    tr = simulate(sc, trace=True).trace
    coef = (C @ Vr) * np.linalg.solve(Vr, loop.rest_state(tr.X_a[0]))
    k = np.arange(len(tr.t))
    F_modal = np.real(np.power.outer(lam, k).T @ coef) + loop.F_star
    assert np.all(tr.F_true[2:] > 0)
    assert np.max(np.abs(F_modal - tr.F_true)) < 1e-9 * 50.0


# ------------------------------------------------------------------------------------------------
# closed-form checks of the loop analysis
# ------------------------------------------------------------------------------------------------
def test_ideal_servo_no_delay_closed_form():
    """Ideal servo, no delay: F(k) = K_e (X_t(k-1) - X_e), so the loop is the semi-implicit Euler of
    M s^2 + B s + (K_r + K_e): det A = 1 - Ts B/M, and it loses stability through z = -1 at
    K_r + K_e = M (4 - 2 Ts B/M) / Ts^2."""
    sc = flat()
    la = loop_analysis(sc)
    M, B, K_r, K_e = 1.0, 40.0, 0.6, 5000.0
    assert la.stable
    assert la.spectral_radius == pytest.approx(math.sqrt(1 - Ts * B / M), rel=1e-12)
    K_max = M * (4 - 2 * Ts * B / M) / Ts**2 - K_r
    assert la.K_e_max == pytest.approx(K_max, rel=1e-8)
    assert la.gain_margin * K_e == pytest.approx(K_max, rel=1e-8)  # crossover at Nyquist
    assert la.phase_crossover_hz == pytest.approx(0.5 / Ts)
    assert la.B_r_max == pytest.approx((4 * M - Ts**2 * (K_e + K_r)) / (2 * Ts), rel=1e-8)
    # B_r = 0: the undamped semi-implicit Euler is marginal, any B_r > 0 is stable
    assert la.B_r_zero_marginal and la.B_r_min < 1e-5
    # continuous poles with the environment vs the paper's (Eq. 31) poles
    cp = la.continuous_poles_with_environment
    assert cp[0] == pytest.approx(complex(-20.0, math.sqrt(K_e + K_r - 400.0)), rel=1e-12)
    pp = paper_analysis(M, B, K_r).poles
    assert abs(cp[0] - pp[0]) > 50.0
    # the dominant pole's equivalent s: z = exp(s Ts)
    z = la.dominant_pole
    s = complex(-la.dominant_zeta * la.dominant_omega_n,
                la.dominant_omega_n * math.sqrt(1 - la.dominant_zeta**2))
    assert np.exp(s * Ts) == pytest.approx(z, rel=1e-9)


def test_k_r_zero_law_integrates_but_closed_loop_has_no_pole_at_one():
    sc = flat(controller={"law": "admittance", "K_r": 0.0}, robot={"servo_lag": 0.004, "delay_steps": 1})
    loop = linear_loop(sc)
    assert np.min(np.abs(np.linalg.eigvals(np.asarray(loop.law.A)) - 1.0)) < 1e-12
    la = loop_analysis(sc, search=False)
    assert la.stable
    assert min(abs(p - 1.0) for p in la.closed_loop_poles) > 1e-3
    # as-printed oiac behaves like K_r = 0 in the loop (K_r acts on X_d only)
    ap = loop_analysis(flat(controller={"variant": "as-printed"}, robot={"servo_lag": 0.004, "delay_steps": 1}),
                       search=False)
    assert np.allclose(ap.closed_loop_poles, la.closed_loop_poles, atol=1e-12)
    assert "as-printed" in ap.note


def test_model_force_source_is_the_laws_own_loop():
    K_e_nom, K_r, B = 5000.0, 0.6, 40.0
    sc = flat(controller={"force_source": "model"}, environment={"K_e": 1e8})
    la = loop_analysis(sc)
    K_star = K_e_nom**2 / (K_e_nom + K_r)
    assert "not fed back" in la.note and la.margins_of == "internal model-force loop"
    # stable with any real K_e, and the law's poles are those of M s^2 + B s + (K_r + |K*_e|)
    assert la.stable and la.K_e_max == math.inf and la.to_dict()["K_e_max_unbounded"]
    measured = loop_analysis(sc.with_overrides({"controller.force_source": "measured"}), search=False)
    assert not measured.stable
    A = np.asarray(la.loop.law.A)
    assert np.linalg.det(A) == pytest.approx(1 - Ts * B, rel=1e-12)
    assert np.trace(A) == pytest.approx(2 - Ts * B - Ts**2 * (K_r + K_star), rel=1e-12)
    # the internal loop's gain margin: |K*_e| may grow until K_r + GM |K*_e| = (4 - 2 Ts B/M) M / Ts^2
    assert la.gain_margin == pytest.approx(((4 - 2 * Ts * B) / Ts**2 - K_r) / K_star, rel=1e-6)


# ------------------------------------------------------------------------------------------------
# analysis vs simulation: verdicts agree
# ------------------------------------------------------------------------------------------------
def _envelope(F, F_star, a, b):
    return float(np.max(np.abs(F[int(a / Ts):int(b / Ts)] - F_star)))


def test_paper_notes_example_is_barely_stable_and_settles():
    sc = flat(**NOTES_EXAMPLE, run={"duration": 5.0, "steady_state_from": 4.0})
    la = loop_analysis(sc)
    assert la.stable and la.spectral_radius > 0.99
    assert 1.0 < la.gain_margin < 1.2 and 0.0 < la.phase_margin_deg < 5.0
    assert 8000.0 < la.K_e_max < 9000.0
    assert la.gain_margin * 8000.0 == pytest.approx(la.K_e_max, rel=1e-6)  # K_e is a loop gain
    assert la.dominant_zeta < 0.05  # vs zeta = 0.22 of M s^2 + B s + K_r + K_e
    cz = la.continuous_poles_with_environment[0]
    assert -cz.real / abs(cz) > 0.2
    assert 30.0 < la.B_r_min < 40.0
    res = simulate(sc)
    m = res.metrics
    assert m["contact_loss_fraction"] == 0.0 and m["force_error_rms"] < 0.1 and m["force_error_max"] < 0.3


def test_verdicts_just_below_and_above_the_limits_agree_with_simulation():
    base = flat(**NOTES_EXAMPLE, run={"duration": 4.0})
    la = loop_analysis(base)
    K_max, B_min = la.K_e_max, la.B_r_min
    members = [("K_e", 0.97 * K_max, True), ("K_e", 1.03 * K_max, False), ("B_r", 0.9 * B_min, False),
               ("B_r", 1.1 * B_min, True)]
    batch = simulate_batch(base, {"environment.K_e": [v if k == "K_e" else 8000.0 for k, v, _ in members],
                                  "controller.B_r": [v if k == "B_r" else 40.0 for k, v, _ in members]},
                           trace=True)
    for i, (key, value, expected) in enumerate(members):
        ana = loop_analysis(base, **{key: value}, search=False)
        assert ana.stable == expected
        F = batch.trace.F_true[:, i]
        m = batch.member(i).metrics
        early, late = _envelope(F, ana.F_star, 1.0, 2.0), _envelope(F, ana.F_star, 3.0, 4.0)
        if ana.stable:
            assert m["contact_loss_fraction"] == 0.0 and late < 0.7 * early
            # the decay rate over 1000 periods is the spectral radius'
            assert math.log(late / early) / 1000 == pytest.approx(math.log(ana.spectral_radius), rel=0.1)
        else:
            assert m["contact_loss_fraction"] > 0.0 or late > 2.0 * early
            assert m["force_error_max"] > 0.5 * base.controller.F_d


def test_unstable_with_more_delay_diverges():
    sc = flat(**{**NOTES_EXAMPLE, "robot": {"servo_lag": 0.004, "delay_steps": 5}}, run={"duration": 2.0})
    la = loop_analysis(sc)
    assert not la.stable and la.gain_margin < 1.0 and la.phase_margin_deg < 0.0
    assert la.K_e_max < 8000.0 and la.B_r_min > 40.0
    m = simulate(sc).metrics
    assert m["contact_loss_fraction"] > 0.0


# ------------------------------------------------------------------------------------------------
# the report
# ------------------------------------------------------------------------------------------------
REPORT_KEYS = {"stable", "paper_stable", "paper_poles", "closed_loop_poles", "phi_range", "omega_n", "zeta",
               "continuous_poles_with_environment", "gain_margin", "gain_margin_db", "phase_margin_deg",
               "K_e_max", "B_r_min", "note"}


def test_stability_report_is_json_ready():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "paper-curved-case2.toml"
    rep = stability_report(load_scenario(path))
    assert REPORT_KEYS <= set(rep)
    text = json.dumps(rep, allow_nan=False)
    back = json.loads(text)
    assert back["stable"] is True and back["paper_stable"] is True
    assert all(len(p) == 2 and all(isinstance(v, float) for v in p) for p in back["closed_loop_poles"])
    assert back["phi_range"] == [0.0, pytest.approx(0.0599101, abs=1e-7)]
    assert isinstance(back["note"], str) and back["note"]
    assert back["gain_margin_db"] == pytest.approx(20 * math.log10(back["gain_margin"]))
    # an unstable scenario with undefined entries still serialises
    rep2 = stability_report(flat(controller={"K_r": 0.0, "B_r": 0.0}, robot={"servo_lag": 0.004, "delay_steps": 1}))
    json.dumps(rep2, allow_nan=False)
    assert rep2["stable"] is False and rep2["phi_range"] is None and rep2["zeta"] is None
    assert STABILITY_TOL == 1e-9
