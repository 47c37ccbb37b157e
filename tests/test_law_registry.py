"""Every registered law runs on the axis, batches, and honours each of its own [controller] keys."""

from __future__ import annotations

import numpy as np
import pytest

from forcetrack.laws import LAWS, law_parameters
from forcetrack.run import simulate, simulate_batch
from forcetrack.scenario import scenario_from_dict

#: (a key's effect is shown on the model as it is: an unstable setting runs, the check allows it)
BASE = {"surface": {"profile": "curved", "reference_profile": "flat", "feed": 0.05},
        "sensor": {"resolution": 0.0}, "run": {"duration": 2.0}, "safety": {"allow_unstable": True}}


def _sc(law, **controller):
    return scenario_from_dict({**BASE, "controller": {"law": law, **controller}})


@pytest.mark.parametrize("law", sorted(LAWS))
def test_law_runs_makes_contact_and_batches(law):
    r = simulate(_sc(law), trace=True)
    assert r.metrics["first_contact_time"] is not None
    assert np.all(np.isfinite(r.trace.X_t))
    b = simulate_batch(_sc(law), {"controller.B_r": [40.0, 60.0]})
    assert b.metrics["force_error_rms"][0] == pytest.approx(r.metrics["force_error_rms"], rel=1e-9)


def _candidates(decl):
    """In-bounds values other than the default, from near to far."""
    v = decl["default"]
    if isinstance(v, bool):
        return [not v]
    lo = decl.get("ge", decl.get("gt", -np.inf))
    hi = decl.get("le", decl.get("lt", np.inf))
    out = []
    for cand in (v * 2.0, v * 0.5, v * 10.0, v * 0.1, v * 0.01, v + 1.0, v - 0.5, v * 0.999, v * 1.001,
                 0.5 * (v + lo) if np.isfinite(lo) else v, 0.5 * (v + hi) if np.isfinite(hi) else v):
        cand = type(v)(cand)
        ok = cand != v and lo <= cand <= hi and ("gt" not in decl or cand > decl["gt"]) \
            and ("lt" not in decl or cand < decl["lt"])
        if ok and cand not in out:
            out.append(cand)
    return out


#: keys that act only in a particular situation: the scenario that exercises them
SITUATION = {"oiacp_B_min": {"controller": {"B_r": 40.0}, "environment": {"K_e": 200.0}}}


@pytest.mark.parametrize("key", sorted(law_parameters()))
def test_every_law_key_is_honoured(key):
    """Some in-bounds value of each law-specific key changes the run (the command X_t)."""
    decl = law_parameters()[key]
    law = decl["laws"][0]
    extra = SITUATION.get(key, {})

    def run(**controller):
        data = {**BASE, "controller": {"law": law, **extra.get("controller", {}), **controller}}
        data.update({k: {**BASE.get(k, {}), **v} for k, v in extra.items() if k != "controller"})
        return simulate(scenario_from_dict(data), trace=True).trace.X_t

    a = run()
    cands = _candidates(decl)
    assert cands, f"no in-bounds change for {key}"
    assert any(not np.array_equal(a, run(**{key: c})) for c in cands[:6]), f"{key} changed nothing for {law}"


def test_oracle_is_eq14_on_the_true_reference():
    """The oracle steps like Eq. 14 (hand-checked in test_laws) on the reference the loop builds from
    the real surface and stiffness, and tracks moving, wrongly told surfaces at the noise floor."""
    from forcetrack.laws import Reference, admittance, oracle

    p = oracle.params({"M_r": 2.0, "B_r": 10.0, "K_r": 3.0, "F_d": 50.0}, 0.01)
    ref = Reference(0.0, 0.01, 0.05, 0.2)
    s = admittance.State(0.001, 0.1, 0.0)
    assert oracle.step(p, s, 40.0, ref) == admittance.step(p, s, 40.0, ref)
    base = {"controller": {"law": "oracle", "K_r": 0.0, "F_d": 50.0, "K_e_nominal": 3000.0},
            "environment": {"K_e": 8000.0}, "sensor": {"resolution": 0.0}, "run": {"duration": 6.0}}
    told_wrong = [
        {"surface": {"profile": "slope", "slope": 0.5, "feed": 1.0, "reference_profile": "flat"}},
        {"surface": {"profile": "curved", "amplitude": 0.2, "wavelength": 2.0, "feed": 0.2,
                     "reference_profile": "flat"}},
        {"surface": {"profile": "flat", "reference_profile": "flat", "reference_tilt": 0.05, "feed": 0.05}},
    ]
    for extra in told_wrong:
        r = simulate(scenario_from_dict({**base, **extra}), trace=True)
        tr = r.trace
        # X_d is the REAL surface plus the TRUE penetration, whatever the controller is told
        assert np.allclose(tr.X_d, tr.X_e + 50.0 / 8000.0, atol=1e-12)
        assert r.metrics["force_error_rms"] < 0.06  # without noise: sampling only (Duan's sine: 0.04 N)
        adm = simulate(scenario_from_dict({**base, **extra, "controller": {**base["controller"],
                                                                         "law": "admittance"}}))
        assert r.metrics["force_error_rms"] < 0.2 * adm.metrics["force_error_rms"]
    noisy = simulate(scenario_from_dict({**base, **told_wrong[0], "sensor": {"resolution": 0.0, "noise_std": 0.5}}))
    quiet = simulate(scenario_from_dict({**base, **told_wrong[0]}))
    assert noisy.metrics["force_error_rms"] < 0.5  # the noise floor: 0.5 N of noise through the loop
    assert noisy.metrics["force_error_rms"] > 10 * quiet.metrics["force_error_rms"]
