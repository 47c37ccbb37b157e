"""The identifying laws ``rls``, ``ekf`` and ``oiac-plus``: single steps by hand, estimator
convergence in closed loop, batch == scalar, oiac-plus against the admittance, the stability report."""

from __future__ import annotations

import numpy as np
import pytest

from forcetrack.analysis.stability import stability_report
from forcetrack.laws import Reference, ekf, get_law, rls
from forcetrack.run import simulate
from forcetrack.scenario import scenario_from_dict

from conftest import study_safety

VALS = dict(M_r=1.0, B_r=40.0, K_r=0.6, F_d=50.0, K_e_nominal=5000.0)
REF = Reference(X_e=0.001, X_d=0.011, Xdot_d=0.0, Xddot_d=0.0)


def test_rls_one_update_by_hand():
    p = rls.params(VALS, 0.002)
    s = rls.init(p, 0.0, REF)._replace(X_a_prev=0.004)
    X_a, F = 0.005, 12.0
    _, s2 = rls.step(p, s, F, REF, X_a)
    phi = np.array([X_a - 0.001, (X_a - 0.004) / 0.002, 1.0])
    P = np.diag([5000.0 ** 2, 100.0 ** 2, (0.02 * 5000.0) ** 2])
    th = np.array([5000.0, 0.0, 0.0])
    G = P @ phi / (0.995 + phi @ P @ phi)
    th = th + G * (F - phi @ th)
    Pn = (P - np.outer(G, phi @ P)) / 0.995
    assert [s2.th1, s2.th2, s2.th3] == pytest.approx(th.tolist(), rel=1e-10)
    assert [s2.p11, s2.p12, s2.p13, s2.p22, s2.p23, s2.p33] == pytest.approx(
        [Pn[0, 0], Pn[0, 1], Pn[0, 2], Pn[1, 1], Pn[1, 2], Pn[2, 2]], rel=1e-9, abs=1e-9)
    assert s2.k_hat == pytest.approx(th[0]) and s2.xe_hat == pytest.approx(0.001 - th[2] / th[0])
    # out of contact: frozen
    _, s3 = rls.step(p, s, 0.0, REF, X_a)
    assert (s3.th1, s3.th3, s3.p11) == (s.th1, s.th3, s.p11)


def test_ekf_one_update_by_hand():
    p = ekf.params(VALS, 0.002)
    s = ekf.init(p, 0.0, REF)
    X_a, F = 0.004, 12.0
    _, s2 = ekf.step(p, s, F, REF, X_a)
    P = np.diag([0.02 ** 2 + 1e-6 * 0.002, 5000.0 ** 2 + 1e5 * 0.002])
    delta = X_a - 0.001
    H = np.array([-5000.0, delta])
    S = H @ P @ H + 0.25
    K = P @ H / S
    z = np.array([0.0, 5000.0]) + K * (F - 5000.0 * delta)
    Pn = P - np.outer(K, K) * S
    assert [s2.d, s2.k] == pytest.approx(z.tolist(), rel=1e-10)
    assert [s2.p11, s2.p12, s2.p22] == pytest.approx([Pn[0, 0], Pn[0, 1], Pn[1, 1]], rel=1e-9)
    _, s3 = ekf.step(p, s, 0.5, REF, X_a)
    assert (s3.d, s3.k, s3.p22) == (s.d, s.k, s.p22)


def _scen(law, surface, controller=None, environment=None, robot=None, run=None):
    return scenario_from_dict({
        "controller": {**VALS, "law": law, **(controller or {})},
        "environment": environment or {}, "surface": surface, "robot": robot or {},
        "run": {"duration": 4.0, **(run or {})}, "safety": study_safety()})


FLAT_OFFSET = {"profile": "flat", "reference_profile": "flat", "reference_offset": 0.005}


_XF = pytest.mark.xfail(strict=True, reason="measured: k_hat 5217 N/m (ekf) for a true 8000 - the "
                        "EKF's first-contact update puts the misfit into the surface offset, not k "
                        "(see the issue's report)")


@pytest.mark.parametrize("law,K_e", [("rls", 8000.0), pytest.param("ekf", 8000.0, marks=_XF),
                                     ("oiac-plus", 8000.0)])
def test_estimators_converge_in_closed_loop(law, K_e):
    """Flat surface at 0, told 5 mm too deep, K_e 8000 vs nominal 5000: k_hat within 5 %, x_hat_e
    within 0.2 mm."""
    sc = _scen(law, FLAT_OFFSET, environment={"K_e": K_e})
    mod = get_law(law)
    res = simulate(sc)
    # the same closed loop stepped by hand, to read the law's final state
    from forcetrack.run import make_plant

    plant = make_plant(sc, {}, (1,))
    ref = Reference(0.005, 0.005 + 50.0 / 5000.0, 0.0, 0.0)  # flat, told 5 mm too deep
    p = mod.params(sc.controller.model_dump(), sc.run.Ts)
    obs = plant.reset()
    s = mod.init(p, obs.X_a, ref)
    for _ in range(sc.n_steps):
        X, s = mod.step(p, s, obs.F, ref, obs.X_a)
        obs = plant.step(X)
    assert np.ravel(mod.stiffness_estimate(s))[0] == pytest.approx(K_e, rel=0.05)
    assert abs(np.ravel(mod.surface_estimate(s))[0] - 0.0) < 2e-4
    assert res.metrics["contact_loss_fraction"] == 0.0


@pytest.mark.parametrize("name", ["rls", "ekf", "oiac-plus"])
def test_batch_equals_scalar(name):
    law = get_law(name)
    rng = np.random.default_rng(2)
    B_r = rng.uniform(20.0, 80.0, 4)
    F = np.array([0.0, 20.0, 50.0, 70.0])
    X_a = rng.uniform(0.0, 0.02, 4)
    vals = {**VALS, "B_r": B_r}
    p = law.params(vals, 0.002)
    s = law.init(p, np.full(4, -0.001), REF)
    for _ in range(3):
        X, s = law.step(p, s, F, REF, X_a)
    for i in range(4):
        pi = law.params({**vals, "B_r": float(B_r[i])}, 0.002)
        si = law.init(pi, -0.001, REF)
        for _ in range(3):
            Xi, si = law.step(pi, si, float(F[i]), REF, float(X_a[i]))
        assert Xi == pytest.approx(X[i], rel=1e-12)
        assert float(law.stiffness_estimate(si)) == pytest.approx(law.stiffness_estimate(s)[i], rel=1e-12)


CURVED_FLAT = {"profile": "curved", "amplitude": 0.01, "wavelength": 0.2, "feed": 0.1,
               "reference_profile": "flat"}
CASES = {
    "curved told flat, feed 0.1": dict(surface=CURVED_FLAT),
    "slope 0.5 m/s told flat": dict(surface={"profile": "slope", "slope": 0.5, "feed": 1.0,
                                             "reference_profile": "flat"}),
    "servo lag 10 ms + 1 delay": dict(surface=CURVED_FLAT, robot={"servo_lag": 0.01, "delay_steps": 1},
                                      controller={"oiacp_lag": 0.012}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_oiac_plus_beats_admittance_where_told_wrong(case):
    """With a surface tracker fast enough for the deviation (6 Hz against the 0.5 Hz curve; at the
    default 2 Hz the curve leaves 0.13 N), measured: oiac-plus's steady RMS is 0.0007-0.023 N where
    the admittance has 0.9-38 N; asserted with a wide margin: < 10 % of the admittance's and < 0.1 N,
    no contact loss."""
    kw = CASES[case]
    extra = {"oiacp_surface_bw": 6.0, **kw.get("controller", {})}
    plus = simulate(_scen("oiac-plus", kw["surface"], extra, robot=kw.get("robot"), run={"duration": 6.0}))
    base = simulate(_scen("admittance", kw["surface"], robot=kw.get("robot"), run={"duration": 6.0}))
    assert plus.metrics["contact_loss_fraction"] == 0.0
    assert plus.metrics["force_error_rms"] < 0.1
    assert plus.metrics["force_error_rms"] < 0.1 * base.metrics["force_error_rms"]


def test_stability_report_for_identifying_laws():
    for law in ("oiac-plus", "rls", "ekf"):
        rep = stability_report(_scen(law, {"profile": "flat", "reference_profile": "flat"},
                                     robot={"servo_lag": 0.01, "delay_steps": 1},
                                     controller={"oiacp_lag": 0.012}))
        assert law in rep["note"] and "converged" in rep["note"]
        if law == "oiac-plus":
            # scheduled B = max(2 sqrt(5000.6), 5000 * 0.012 / 0.5) = 141.4 N s/m: stable,
            # where the admittance with B_r = 40 is not
            assert rep["stable"] and rep["phase_margin_deg"] > 30.0
        else:
            assert not rep["stable"]


def _oiacp_Q(p, r):
    """The process noise of one oiac-plus prediction, by hand (jerk chain + stiffness walk)."""
    T = p.Ts
    qj = (2 * np.pi * 2.0) ** 6 * r * T / 5000.0 ** 2  # default oiacp_surface_bw = 2 Hz
    Q = np.zeros((4, 4))
    Q[:3, :3] = qj * np.array([[T ** 5 / 20, T ** 4 / 8, T ** 3 / 6],
                               [T ** 4 / 8, T ** 3 / 3, T ** 2 / 2],
                               [T ** 3 / 6, T ** 2 / 2, T]])
    Q[3, 3] = 100.0 * T  # default oiacp_q_k
    return Q


def _oiacp_P(s):
    from forcetrack.laws.oiac_plus import _IDX

    P = np.zeros((4, 4))
    for (i, j), v in zip(_IDX, s.P):
        P[i, j] = P[j, i] = v
    return P


def test_oiac_plus_steps_by_hand():
    """Two periods in free space (state held, P predicted, noise statistics), then the first contact:
    the surface placed where the force says it is, the filter's update with a zero innovation, the
    reference, the scheduled damping (critical: 2 sqrt(M_r (K_r + k))) and Eq. 14's step."""
    law = get_law("oiac-plus")
    p = law.params(VALS, 0.002)
    T = p.Ts
    Phi = np.array([[1, T, T * T / 2, 0], [0, 1, T, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    s0 = law.init(p, 0.0, REF)
    P = np.diag([0.02 ** 2, 0.05 ** 2, 0.5 ** 2, 5000.0 ** 2])
    assert _oiacp_P(s0) == pytest.approx(P, rel=1e-12)
    X, s1 = law.step(p, s0, 0.3, REF, 0.0)
    P = Phi @ P @ Phi.T + _oiacp_Q(p, 0.25)
    assert _oiacp_P(s1) == pytest.approx(P, rel=1e-12)
    assert (s1.d, s1.v, s1.a, s1.k, s1.B, s1.phi) == (0.0, 0.0, 0.0, 5000.0, 40.0, 0.0)
    # Eq. 14 out of contact with B = B_r: X_d = X_e + F_d / k_hat = 0.011
    acc = (50.0 - 0.3 - 40.0 * 0.0 - 0.6 * (0.0 - 0.011)) / 1.0
    assert s1.Xdot_t == pytest.approx(T * acc, rel=1e-12) and X == pytest.approx(T * T * acc, rel=1e-12)
    _, s2 = law.step(p, s1, 0.5, REF, 0.0)
    assert (s2.nf, s2.f_mean, s2.f_m2, s2.r_f) == pytest.approx((2.0, 0.4, 0.02, 0.25))
    P = Phi @ P @ Phi.T + _oiacp_Q(p, 0.25)
    # first contact: F = 12 N at X_a = 4 mm
    X_a, F = 0.004, 12.0
    X3, s3 = law.step(p, s2, F, REF, X_a)
    P = Phi @ P @ Phi.T + _oiacp_Q(p, 0.25)
    d = X_a - REF.X_e - F / 5000.0
    H = np.array([-5000.0, 0.0, 0.0, X_a - REF.X_e - d])
    S = H @ P @ H + 0.25
    K = P @ H / S
    assert (s3.d, s3.v, s3.a, s3.k) == pytest.approx((d, 0.0, 0.0, 5000.0), abs=1e-15)
    # (P - K S K^T cancels to 1e-6 of its terms in places: compared to 1e-5)
    assert _oiacp_P(s3) == pytest.approx(P - np.outer(K, K) * S, rel=1e-5, abs=1e-15)
    assert s3.xe_hat == pytest.approx(REF.X_e + d)
    B = 2.0 * np.sqrt(1.0 * (0.6 + 5000.0))
    assert s3.B == pytest.approx(B, rel=1e-12)
    # |dF| of the last period (49.5 N) > 0.1 F_d: the integral does not run through the impact
    assert s3.phi == 0.0
    X_d = REF.X_e + d + 50.0 / 5000.0
    acc = (50.0 - F - B * (s2.Xdot_t - 0.0) - 0.6 * (s2.X_t - X_d)) / 1.0
    xdot = s2.Xdot_t + T * acc
    assert s3.Xdot_t == pytest.approx(xdot, rel=1e-12) and X3 == pytest.approx(s2.X_t + T * xdot, rel=1e-12)


def test_oiac_plus_measures_the_noise_in_free_space_and_integrates_only_while_tracking():
    law = get_law("oiac-plus")
    p = law.params(VALS, 0.002)
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 0.9, 200)
    s = law.init(p, 0.0, REF)
    for f in noise:
        _, s = law.step(p, s, float(min(f, 0.99)), REF, 0.0)
    clipped = np.minimum(noise, 0.99)
    assert s.r_f == pytest.approx(np.var(clipped, ddof=1), rel=1e-9)
    assert s.r_f > 0.25  # above the floor oiacp_r_f: it is used
    # in contact and tracking (|dF| <= 0.1 F_d): Phi -= (Ts / tau_i) dF / B
    s = s._replace(seen=True, contact=True, dF=2.0)
    _, s2 = law.step(p, s, 48.0, REF, REF.X_e + 48.0 / 5000.0)
    assert s2.phi == pytest.approx(s.phi - (0.002 / 0.1) * 2.0 / s2.B, rel=1e-12)
    # tau_i = 0: no integral
    p0 = law.params({**VALS, "oiacp_tau_i": 0.0}, 0.002)
    _, s3 = law.step(p0, s, 48.0, REF, REF.X_e + 48.0 / 5000.0)
    assert s3.phi == s.phi


def test_oiac_plus_keeps_contact_over_noise_realisations():
    """The polishing setting (8 ms lag, 0.1 N noise, 0.4 N vibration) over 16 noise realisations:
    never loses contact (an earlier design did in 1 of 8: a spurious surface-rate estimate
    extrapolated out of contact)."""
    from forcetrack.experiments import bench as B
    from forcetrack.run import simulate_batch

    bs = next(b for b in B.CATALOG if b.name == "polishing-10N")
    sc = B.bench_scenario(bs, "oiac-plus", B.load_tuned()["oiac-plus"], 4.0)
    m = simulate_batch(sc, members=16).metrics
    assert np.all(m["contact_loss_fraction"] == 0.0)
    assert np.all(m["force_error_rms"] < 0.1)
