"""Each law's own linearisation (``laws.<law>.linearize``, composed with the plant by
``analysis.stability``): against its ``step`` in open loop, in the loop against ``forcetrack.simulate``
sample by sample, and its verdict against simulations on both sides of the computed limits. Plus the
issue's jung example, the refusals and the absence of per-law branches. SI units throughout."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from forcetrack.analysis import stability
from forcetrack.analysis.stability import linear_loop, loop_analysis, stability_report
from forcetrack.errors import ForcetrackError
from forcetrack.laws import LAWS, get_law, jung, oiac_plus
from forcetrack.laws.base import LawLinearization, NotLinearizable, OperatingPoint, Reference
from forcetrack.run import simulate, simulate_batch
from conftest import contact_flat, study_safety
from forcetrack.scenario import scenario_from_dict

Ts = 0.002  # s
LAG = {"servo_lag": 0.004, "delay_steps": 1}  # 4 ms servo lag, one period of delay


def flat(**sections):
    """conftest.contact_flat, 1 s by default."""
    return contact_flat(duration=1.0, **sections)


def _scheduled_B(K_e=5000.0):
    """oiac-plus's scheduled damping at k_hat = K_e (N s/m), default gains."""
    p = oiac_plus.params(dict(M_r=1.0, B_r=40.0, K_r=0.6, F_d=50.0, K_e_nominal=5000.0), Ts)
    return float(oiac_plus.scheduled_damping(p, K_e))


# ------------------------------------------------------------------------------------------------
# 1. the interface, and each linearisation against its own step (open loop)
# ------------------------------------------------------------------------------------------------
def test_every_law_has_a_linearization():
    for name, mod in LAWS.items():
        fn = getattr(mod, "linearize", None)
        assert callable(fn) or isinstance(getattr(mod, "LINEARIZE_REFUSAL", None), str), name
        if callable(fn):
            doc = fn.__doc__ or ""
            assert "States" in doc or "states" in doc, name  # states and units are documented
            assert "(m)" in doc and "(N)" in doc, name


#: law -> ([controller] values, force amplitude (N), relative tolerance). Affine laws: exact; the
#: others to first order (amplitudes small enough for their nonlinearity).
OPEN_LOOP = {
    "admittance": ({}, 2.0, 1e-9),
    "oracle": ({}, 2.0, 1e-9),
    "oiac": ({}, 2.0, 1e-9),
    "oiac as-printed": ({"law": "oiac", "variant": "as-printed"}, 2.0, 1e-9),
    "oiac model force": ({"law": "oiac", "force_source": "model"}, 2.0, 1e-9),
    "rls": ({}, 2.0, 1e-9),
    "ekf": ({}, 2.0, 1e-9),
    "seraji-indirect": ({}, 2.0, 1e-9),
    "oiac-plus": ({}, 2.0, 1e-9),  # inside the tracking band |dF| <= 5 N
    "jung": ({"jung_sigma": 0.05}, 2.0, 1e-9),
    "duan active": ({"law": "duan", "duan_sigma": 0.05, "duan_eps": 1e-12}, 2.0, 1e-6),
    "duan faded": ({"law": "duan", "duan_sigma": 0.05, "duan_eps": 1.0}, 1e-3, 1e-3),
    "dahi": ({}, 1e-4, 1e-3),
    "seraji-direct": ({}, 0.01, 1e-5),
    "lee-buss": ({}, 0.01, 1e-3),
}


@pytest.mark.parametrize("case", list(OPEN_LOOP))
def test_linearization_reproduces_the_step(case):
    """From the rest state at the equilibrium (X0 = X*, the true environment told), 300 periods of a
    random force about F_d (and X_a = X_e + F / k, what the contact gives): the affine model's X_t
    is the step's, exactly for the affine laws, to first order for the others."""
    extra, amp, tol = OPEN_LOOP[case]
    name = extra.get("law", case.split()[0])
    law = get_law(name)
    F_d, K, regime = 50.0, 5000.0, 1 if case == "duan faded" else 0
    values = {"M_r": 1.0, "B_r": 100.0, "K_r": 0.6, "F_d": F_d, "K_e_nominal": K, **extra}
    p = law.params(values, Ts)
    ref = Reference(0.0, F_d / K, 0.0, 0.0)
    op = OperatingPoint(ref, F_d, Ts, 0.0, F_d / K, K, 0.0)
    lins = law.linearize(p, op)
    lin = lins[regime] if isinstance(lins, tuple) else lins
    assert isinstance(lin, LawLinearization) and lin.A.shape == (len(lin.states),) * 2
    X0 = op.X_star
    s, x = law.init(p, X0, ref), lin.rest_state(X0)
    assert np.allclose(x, [float(getattr(s, n)) for n in lin.states]) if set(lin.states) <= set(type(s)._fields) \
        else x[0] == X0
    F = F_d + amp * np.random.default_rng(7).uniform(-1.0, 1.0, 300)
    X_step, X_lin = [], []
    for f in F:
        X, s = law.step(p, s, float(f), ref, float(f / K))
        Xl, x = lin.step(x, float(f))
        X_step.append(X)
        X_lin.append(Xl)
    X_step, X_lin = np.array(X_step), np.array(X_lin)
    dev = np.max(np.abs(X_step - X0))
    if lin.feeds_force:
        assert dev > 1e-9 * amp  # the input moved the command
    assert np.max(np.abs(X_lin - X_step)) <= tol * max(dev, 1e-300) + 1e-15


# ------------------------------------------------------------------------------------------------
# 2. in the loop: the linear model is the simulation, sample by sample
# ------------------------------------------------------------------------------------------------
#: case -> (scenario kwargs, regime index or None, tolerance on |F_lin - F_sim| / F_d)
LOOP_CASES = {
    "jung": (dict(controller={"law": "jung", "B_r": 100.0, "F_d": 20.0, "jung_sigma": 0.05},
                  environment={"K_e": 8000.0}, robot=LAG), None, 1e-9),
    "dahi (ideal servo; F_d 1 mN: |dF| << U / alpha)": (
        dict(controller={"law": "dahi", "B_r": 100.0, "F_d": 1e-3}, environment={"K_e": 8000.0}), None, 1e-3),
    "duan, |e_dot| >> eps": (dict(controller={"law": "duan", "B_r": 100.0, "F_d": 20.0, "duan_sigma": 0.05,
                                              "duan_eps": 1e-12}, environment={"K_e": 8000.0}, robot=LAG), 0, 1e-6),
    "duan, |e_dot| << eps": (dict(controller={"law": "duan", "B_r": 100.0, "F_d": 1e-3, "duan_sigma": 0.05,
                                              "duan_eps": 1.0}, environment={"K_e": 8000.0}, robot=LAG), 1, 1e-4),
    "seraji-direct (F_d 10 mN)": (dict(controller={"law": "seraji-direct", "B_r": 100.0, "F_d": 0.01}, robot=LAG),
                                  None, 1e-8),
    "seraji-indirect": (dict(controller={"law": "seraji-indirect", "B_r": 100.0}, robot=LAG), None, 1e-9),
    "lee-buss (F_d 10 mN)": (dict(controller={"law": "lee-buss", "B_r": 100.0, "F_d": 0.01}, robot=LAG),
                             None, 1e-3),
    "rls": (dict(controller={"law": "rls", "B_r": 100.0}, robot=LAG), None, 1e-9),
    "ekf": (dict(controller={"law": "ekf", "B_r": 100.0}, robot=LAG), None, 1e-9),
    "oracle": (dict(controller={"law": "oracle", "B_r": 100.0}, environment={"K_e": 7000.0}, robot=LAG), None, 1e-9),
    "oiac-plus, no integral": (dict(controller={"law": "oiac-plus", "B_r": _scheduled_B(), "oiacp_tau_i": 0.0,
                                                "oiacp_f_min": 0.0}, robot=LAG), None, 1e-9),
}


def _compare(sc, regime):
    import control

    loop = linear_loop(sc, regime=regime)
    tr = simulate(sc, trace=True).trace
    first = int(np.argmax(tr.F_true > 0))
    assert first <= 4 and np.all(tr.F_true[first:] > 0)  # in contact all along: the linear regime
    y = control.forced_response(loop.closed_loop, T=tr.t, U=0.0, X0=loop.rest_state(tr.X_a[0])).outputs
    return loop, tr, y


@pytest.mark.parametrize("case", list(LOOP_CASES))
def test_law_loop_reproduces_the_simulation(case):
    kw, regime, tol = LOOP_CASES[case]
    sc = flat(**kw)
    loop, tr, y = _compare(sc, regime)
    F_d, K_e = sc.controller.F_d, sc.environment.K_e
    assert np.max(np.abs(y[0] + loop.X_star - tr.X_t)) <= tol * F_d / K_e
    assert np.max(np.abs(y[1] + loop.X_star - tr.X_a)) <= tol * F_d / K_e
    assert np.max(np.abs(y[2] + loop.F_star - tr.F_true)) <= tol * F_d
    assert np.max(np.abs(y[3] + loop.F_star - tr.F_ctrl)) <= tol * F_d
    assert np.max(np.abs(tr.F_true - loop.F_star)) > 0.5 * F_d  # a large transient: not trivial
    assert abs(tr.F_true[-1] - loop.F_star) < 0.05 * F_d  # and it settles where the model says


@pytest.mark.parametrize("case", ["dahi (ideal servo; F_d 1 mN: |dF| << U / alpha)", "duan, |e_dot| << eps",
                                  "lee-buss (F_d 10 mN)"])
def test_first_order_models_err_in_proportion_to_the_amplitude(case):
    """For the laws linearised to first order, the mismatch relative to the transient shrinks with
    it: a tenth of the force, a tenth of the relative error (the linearisation is the derivative)."""
    kw, regime, _ = LOOP_CASES[case]
    rel = []
    for scale in (1.0, 0.1):
        c = {**kw["controller"], "F_d": kw["controller"]["F_d"] * scale}
        sc = flat(**{**kw, "controller": c})
        loop, tr, y = _compare(sc, regime)
        rel.append(np.max(np.abs(y[2] + loop.F_star - tr.F_true)) / sc.controller.F_d)
    assert rel[1] == pytest.approx(0.1 * rel[0], rel=0.2)


def test_oiac_plus_with_its_integral_reproduces_the_simulation():
    """oiac-plus integrates the force error only in the tracking band |dF_(k-1)| <= 0.1 F_d (and in
    contact): the model without the integral until the run enters the band, then the law's
    linearisation (with the integral) from the state reached there, reproduce the run."""
    F_d = 50.0
    sc = flat(controller={"law": "oiac-plus", "B_r": _scheduled_B(), "oiacp_f_min": 0.0}, robot=LAG)
    tr = simulate(sc, trace=True).trace
    band = np.abs(F_d - tr.F_ctrl) <= 0.1 * F_d
    k0 = int(np.argmax(band[:-1] & (tr.F_ctrl[1:] > 0))) + 1  # the first period that integrates
    assert 5 < k0 < 100 and band[k0 - 1:].all() and np.all(tr.F_true[2:] > 0)
    off, on = linear_loop(sc.with_overrides({"controller.oiacp_tau_i": 0.0})), linear_loop(sc)
    assert "phi" in on.state_names and "phi" not in off.state_names
    A0, C0 = np.asarray(off.closed_loop.A), np.asarray(off.closed_loop.C)
    A1, C1 = np.asarray(on.closed_loop.A), np.asarray(on.closed_loop.C)
    x, F_lin = off.rest_state(tr.X_a[0]), []
    for _ in range(k0):
        F_lin.append(C0[2] @ x + off.F_star)
        x = A0 @ x
    absolute = x + off.x_star  # the state reached, in SI units
    x1 = np.array([absolute[off.state_names.index(n)] if n in off.state_names else 0.0 for n in on.state_names])
    x1[on.state_names.index("dF")] = F_d - tr.F_ctrl[k0 - 1]  # phi is still 0
    x1 -= on.x_star
    for _ in range(k0, len(tr.t)):
        F_lin.append(C1[2] @ x1 + on.F_star)
        x1 = A1 @ x1
    assert np.max(np.abs(np.array(F_lin) - tr.F_true)) < 1e-9 * F_d
    assert on.F_star == pytest.approx(F_d) and abs(tr.F_true[-1] - F_d) < 1e-3


# ------------------------------------------------------------------------------------------------
# 3. verdicts against simulations on both sides of the computed limits
# ------------------------------------------------------------------------------------------------
def _envelope(F, F_star, a, b):
    return float(np.max(np.abs(F[int(a / Ts):int(b / Ts)] - F_star)))


def _limit(sc, key, lo, hi):
    """The boundary of stability in ``key`` between lo and hi (bisection on loop_analysis)."""
    s_lo = loop_analysis(sc.with_overrides({key: lo}), search=False).stable
    assert loop_analysis(sc.with_overrides({key: hi}), search=False).stable != s_lo
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if loop_analysis(sc.with_overrides({key: mid}), search=False).stable == s_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


#: case -> (scenario kwargs, key varied, how its limit is found, [also set to the same value])
#: limits: "K_e_max" / "B_r_min" / "B_r_max" of loop_analysis, or (lo, hi) for a bisection on the key
VERDICT_CASES = {
    "jung sigma": (dict(controller={"law": "jung", "B_r": 100.0, "F_d": 20.0, "jung_sigma": 0.05},
                        environment={"K_e": 8000.0}, robot={**LAG, "start_gap": 0.005}),
                   "controller.jung_sigma", (0.05, 0.12), []),
    "jung K_e": (dict(controller={"law": "jung", "B_r": 100.0, "F_d": 20.0, "jung_sigma": 0.05},
                      environment={"K_e": 8000.0}, robot=LAG), "environment.K_e", "K_e_max", []),
    "duan sigma": (dict(controller={"law": "duan", "B_r": 100.0, "F_d": 20.0, "duan_sigma": 0.05},
                        environment={"K_e": 8000.0}, robot={**LAG, "start_gap": 0.005}),
                   "controller.duan_sigma", (0.05, 0.12), []),
    "duan K_e": (dict(controller={"law": "duan", "B_r": 100.0, "F_d": 20.0, "duan_sigma": 0.05},
                      environment={"K_e": 8000.0}, robot=LAG), "environment.K_e", "K_e_max", []),
    "dahi B_r (ideal servo)": (dict(controller={"law": "dahi", "B_r": 100.0, "F_d": 1e-3},
                                    environment={"K_e": 8000.0}), "controller.B_r", "B_r_max", []),
    "seraji-direct B_r": (dict(controller={"law": "seraji-direct", "B_r": 100.0, "F_d": 0.01},
                               environment={"K_e": 8000.0}, robot=LAG), "controller.B_r", "B_r_min", []),
    "seraji-direct K_e": (dict(controller={"law": "seraji-direct", "B_r": 100.0, "F_d": 0.01},
                               environment={"K_e": 8000.0}, robot=LAG), "environment.K_e", "K_e_max", []),
    "seraji-indirect K_e": (dict(controller={"law": "seraji-indirect", "B_r": 100.0}, environment={"K_e": 8000.0},
                                 robot=LAG), "environment.K_e", "K_e_max", ["controller.K_e_nominal"]),
    "lee-buss B_r": (dict(controller={"law": "lee-buss", "B_r": 100.0, "F_d": 0.01}, environment={"K_e": 8000.0},
                          robot=LAG), "controller.B_r", "B_r_min", []),
    "lee-buss K_e": (dict(controller={"law": "lee-buss", "B_r": 100.0, "F_d": 0.01}, environment={"K_e": 8000.0},
                          robot=LAG), "environment.K_e", "K_e_max", ["controller.K_e_nominal"]),
    "rls K_e": (dict(controller={"law": "rls", "B_r": 100.0}, environment={"K_e": 8000.0}, robot=LAG),
                "environment.K_e", "K_e_max", ["controller.K_e_nominal"]),
    "ekf B_r": (dict(controller={"law": "ekf", "B_r": 100.0}, environment={"K_e": 8000.0}, robot=LAG),
                "controller.B_r", "B_r_min", []),
    "oracle K_e": (dict(controller={"law": "oracle", "B_r": 100.0}, environment={"K_e": 8000.0}, robot=LAG),
                   "environment.K_e", "K_e_max", []),
    "admittance B_r": (dict(controller={"law": "admittance", "B_r": 100.0}, environment={"K_e": 8000.0}, robot=LAG),
                       "controller.B_r", "B_r_min", []),
    "oiac-plus zeta": (dict(controller={"law": "oiac-plus"}, robot={**LAG, "start_gap": 0.005}),
                       "controller.oiacp_zeta", (1.0, 0.05), []),
    "oiac-plus tau_i": (dict(controller={"law": "oiac-plus"}, robot={**LAG, "start_gap": 0.005}),
                        "controller.oiacp_tau_i", (0.1, 0.001), []),
}


@pytest.mark.parametrize("case", list(VERDICT_CASES))
def test_verdict_agrees_with_simulation_on_both_sides_of_the_limit(case):
    """3 % inside the computed limit the run settles, at the decay rate of the spectral radius (for
    a law with regimes, at least that fast); 3 %
    outside it does not: it loses contact or its oscillation grows (oiac-plus, whose integral stops
    outside the tracking band: does not decay)."""
    kw, key, how, also = VERDICT_CASES[case]
    base = flat(**kw, run={"duration": 4.0})
    if isinstance(how, tuple):
        limit = _limit(base, key, *how)
    else:
        limit = getattr(loop_analysis(base), how)
        assert limit is not None and math.isfinite(limit) and limit > 0
    s_lo = loop_analysis(base.with_overrides({key: 0.97 * limit}), search=False).stable
    inside, outside = (0.97, 1.03) if s_lo else (1.03, 0.97)
    values = [inside * limit, outside * limit]
    batch = simulate_batch(base, {k: values for k in (key, *also)}, trace=True)
    F_d = base.controller.F_d
    for i, (value, expected) in enumerate(zip(values, (True, False))):
        ana = loop_analysis(base.with_overrides({k: value for k in (key, *also)}), search=False)
        assert ana.stable == expected
        F, m = batch.trace.F_true[:, i], batch.member(i).metrics
        early, late = _envelope(F, ana.F_star, 1.0, 2.0), _envelope(F, ana.F_star, 3.0, 4.0)
        if expected:
            assert m["contact_loss_fraction"] == 0.0 and late < 0.7 * early
            rate = math.log(late / early) / 1000  # per period
            if len(ana.regimes) > 1:  # at least as fast as the least stable regime (duan: the faster
                assert rate < 0.85 * math.log(ana.spectral_radius)  # faded regime takes over late)
            else:
                assert rate == pytest.approx(math.log(ana.spectral_radius), rel=0.15)
        else:
            assert m["contact_loss_fraction"] > 0.0 or late > 0.9 * early
            assert m["contact_loss_fraction"] > 0.0 or late > 0.01 * F_d


# ------------------------------------------------------------------------------------------------
# 4. the issue's example, and what the analysis says of dahi with a delay
# ------------------------------------------------------------------------------------------------
def _issue(sigma, supervised=False, **run):
    """The issue's jung example: flat part, B_r 100 N s/m, K_e 8000 N/m, 4 ms lag, one period of
    delay, F_d 20 N (default start gap 5 mm); the model as it is (the supervisor's limits opened)
    unless ``supervised``."""
    return scenario_from_dict({
        "controller": {"law": "jung", "B_r": 100.0, "F_d": 20.0, "jung_sigma": sigma},
        "environment": {"K_e": 8000.0}, "surface": {"profile": "flat", "reference_profile": "flat"},
        "robot": LAG, "run": {"duration": 4.0, **run}, **({} if supervised else {"safety": study_safety()})})


def test_jung_issue_example_is_analysed_as_jung():
    rep = stability_report(_issue(0.12))
    assert rep["law"] == "jung" and rep["note"].startswith("law 'jung'") and "law 'oiac'" not in rep["note"]
    assert "Phi" in rep["note"]
    assert rep["stable"] is False and rep["spectral_radius"] > 1.005
    radii = {s: loop_analysis(_issue(s), search=False).spectral_radius for s in (0.02, 0.05, 0.08, 0.12)}
    assert len({round(r, 9) for r in radii.values()}) == 4  # depends on sigma
    assert radii[0.02] < 1 and radii[0.05] < 1 and radii[0.08] < 1 and radii[0.12] > 1
    limit = _limit(_issue(0.05), "controller.jung_sigma", 0.05, 0.12)
    assert 0.09 < limit < 0.11 < jung.sigma_bound(1.0, 100.0, Ts)  # Jung's own bound (no lag) is 0.167
    batch = simulate_batch(_issue(0.12), {"controller.jung_sigma": [0.05, 0.12]})
    ok, bad = batch.member(0).metrics, batch.member(1).metrics
    assert ok["contact_loss_fraction"] == 0.0 and ok["force_error_rms"] < 0.01
    assert bad["contact_loss_fraction"] > 0.5 and bad["force_error_rms"] > 20.0
    held = simulate_batch(_issue(0.12, supervised=True), {"controller.jung_sigma": [0.05, 0.12]})
    assert list(held.safety["stopped"]) == [False, True]  # the default supervisor stops the unstable one
    assert held.metrics["force_true_max"][1] < 1.2 * 2.5 * 20.0


def test_dahi_with_a_delay_is_unstable_at_its_settled_rate_and_never_settles():
    """dahi's rate climbs to 1/U (Jung's bound, which assumes no lag) as the error settles; with one
    period of delay the loop there is unstable for every B_r, and the run keeps oscillating (a limit
    cycle: larger errors lower the rate) instead of settling."""
    sc = flat(controller={"law": "dahi", "B_r": 100.0, "F_d": 20.0}, environment={"K_e": 8000.0},
              robot={"delay_steps": 1}, run={"duration": 4.0})
    la = loop_analysis(sc)
    assert not la.stable and la.B_r_min is None and "1/U" in la.note
    tr = simulate(sc, trace=True).trace
    late = _envelope(tr.F_true, 20.0, 3.0, 4.0)
    assert late > 0.02 * 20.0 and late > 0.5 * _envelope(tr.F_true, 20.0, 2.0, 3.0)
    # without the delay it settles, as the analysis says
    ideal = sc.with_overrides({"robot.delay_steps": 0})
    assert loop_analysis(ideal, search=False).stable
    assert _envelope(simulate(ideal, trace=True).trace.F_true, 20.0, 3.0, 4.0) < 1e-4


# ------------------------------------------------------------------------------------------------
# 5. every law is analysed as itself; refusals; no per-law branches
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(LAWS))
def test_report_names_the_law_analysed(name):
    rep = stability_report(flat(controller={"law": name, "B_r": 100.0}, robot=LAG))
    assert rep["law"] == name and f"law '{name}'" in rep["note"]
    if name != "oiac":
        assert "law 'oiac'" not in rep["note"]
    assert rep["note"].count("\n") == 0


def test_B_r_goes_through_the_laws_params():
    """dahi's U = (M_r + B_r Ts)/(B_r Ts) is computed by its params: B_r = 60 given to loop_analysis
    is the scenario with B_r = 60."""
    sc = flat(controller={"law": "dahi", "F_d": 1e-3}, environment={"K_e": 8000.0})
    a = loop_analysis(sc, B_r=60.0, search=False)
    b = loop_analysis(sc.with_overrides({"controller.B_r": 60.0}), search=False)
    assert a.spectral_radius == b.spectral_radius and a.B_r == 60.0
    assert "0.107143" in a.note  # 1/U = 60 * 0.002 / (1 + 0.12)


def test_oiac_plus_is_rescheduled_at_each_K_e():
    """Its linearisation depends on the contact (converged k_hat): K_e is not only a loop gain."""
    sc = flat(controller={"law": "oiac-plus"}, robot=LAG)
    lo, hi = (linear_loop(sc, K_e=K).law_linearization for K in (2000.0, 20000.0))
    assert lo.uses_contact and lo.impedance[1] == pytest.approx(2 * math.sqrt(2000.6))
    assert hi.impedance[1] == pytest.approx(2 * math.sqrt(20000.6))
    assert "K_e enters the loop as a gain" not in loop_analysis(sc, search=False).note


def test_a_law_without_linearization_is_refused(monkeypatch, example_path, capsys):
    from forcetrack.cli import main

    monkeypatch.setattr(jung, "linearize", None)
    monkeypatch.setattr(jung, "LINEARIZE_REFUSAL", "test: no linearisation here", raising=False)
    with pytest.raises(ForcetrackError, match=r"law 'jung' cannot be analysed: test: no linearisation here"):
        stability_report(flat(controller={"law": "jung"}))
    with pytest.raises(NotLinearizable):
        loop_analysis(flat(controller={"law": "jung"}))
    assert main(["stability", str(example_path), "--set", "controller.law=jung"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "law 'jung'" in err[0] and "oiac" not in err[0]


def test_lee_buss_without_an_equilibrium_in_contact_is_refused(example_path, capsys):
    """Told surface 5 cm out of the part: the reference X_e,told + 20 mm lies outside, no positive
    target stiffness reaches F_d. One line, exit 2, and no analysis of another law."""
    from forcetrack.cli import main

    sc = flat(controller={"law": "lee-buss"}).with_overrides({"surface.reference_offset": -0.05})
    with pytest.raises(NotLinearizable, match=r"law 'lee-buss'.*no equilibrium in contact"):
        loop_analysis(sc)
    code = main(["stability", str(example_path), "--set", "controller.law=lee-buss",
                 "--set", "surface.reference_offset=-0.05"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no equilibrium in contact" in err[0]


def test_stability_module_has_no_per_law_branches():
    """No law name appears as a string in the analysis, and it imports no law module: each law's
    linearisation lives next to its step."""
    tree = ast.parse(Path(stability.__file__).read_text())
    names = set(LAWS)
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            assert node.value not in names
        if isinstance(node, ast.ImportFrom) and node.module and "laws" in node.module:
            assert not {a.name for a in node.names} & {m.__name__.rsplit(".", 1)[-1] for m in LAWS.values()}
