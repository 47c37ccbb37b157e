"""The numbers behind REPRODUCTION.md's wording: each claim checked on what the code computes."""

from __future__ import annotations

import numpy as np
import pytest

from forcetrack.analysis import uncertainty as unc
from forcetrack.experiments import bench as B
from forcetrack.experiments import section4 as s4
from forcetrack.laws import LAWS, oiac
from forcetrack.run import simulate_batch

K_NOM, F_D = 5000.0, 50.0
CURVED = {"I": (500.0, 1000.0, 1500.0), "II": (3000.0, 5000.0, 8000.0)}  # Fig. 9, as printed
COMPLEX = (1500.0, 2800.0, 3800.0)  # Fig. 14, as printed


# -- Figs. 9 and 14: K_e_nominal |Khat_e| (Eq. 22 without its 1/K_r) -----------------------------

def test_curved_sets_are_eq22_without_its_1_over_K_r_within_0p04_percent():
    D = -F_D / K_NOM  # the reference's D = X_e - X_d
    for case, reported in CURVED.items():
        K_r = np.array(s4.K_R_SETS["curved"][case])
        product = K_NOM * np.abs(oiac.K_hat(F_D, K_r, D))
        # the same as K_r |K*_e| (Eq. 22 times K_r), and ~ 5000 K_r
        assert product == pytest.approx(K_r * np.abs(oiac.K_star(K_NOM, F_D, K_r, D)), rel=1e-12)
        assert product == pytest.approx(s4.stiffness_times_K_r(K_NOM, K_r, F_D), rel=1e-12)
        dev = product / np.array(reported) - 1.0
        assert np.all(np.abs(dev) <= 4e-4), (case, dev)  # within 0.04 %
        assert np.all(np.abs(dev) <= s4.PRODUCT_FITS)
    # ... while Eq. 22 itself gives ~K_e_nominal for all of them (the 'cannot come out' statement)
    K_star = np.abs(oiac.K_star(K_NOM, F_D, np.array(s4.K_R_SETS["curved"]["I"]), -F_D / K_NOM))
    assert np.all(np.abs(K_star / np.array(CURVED["I"]) - 1.0) > 2.0)


def test_complex_set_does_not_fit_with_the_case_I_K_r():
    K_r = np.array(s4.K_R_SETS["complex"]["I"])  # 0.25 / 0.5 / 0.75
    dev = s4.stiffness_times_K_r(K_NOM, K_r, F_D) / np.array(COMPLEX) - 1.0
    assert dev == pytest.approx([-0.1667, -0.1072, -0.0133], abs=5e-4)
    assert np.max(np.abs(dev)) > s4.PRODUCT_FITS
    need = s4.K_r_for_product(np.array(COMPLEX), K_NOM)
    assert s4.stiffness_times_K_r(K_NOM, need, F_D) == pytest.approx(COMPLEX, rel=1e-12)
    assert need == pytest.approx([0.3, 0.56, 0.76], abs=1e-3)
    # nor with Case II's
    K_r2 = np.array(s4.K_R_SETS["complex"]["II"])
    assert np.all(s4.stiffness_times_K_r(K_NOM, K_r2, F_D) / np.array(COMPLEX) - 1.0 > 1.0)


# -- oiac with the measured force is admittance -----------------------------------------------------

def _pair(name: str, duration: float, members: int = 1):
    bs = next(b for b in B.CATALOG if b.name == name)
    params = {"K_r": 0.6, "B_r": 20.0}
    runs = []
    for law in ("oiac", "admittance"):
        sc = B.bench_scenario(bs, law, params, duration)
        assert law != "oiac" or sc.controller.force_source == "measured"
        runs.append(simulate_batch(sc, members=members, trace=True))
    return runs


def test_oiac_measured_force_trace_is_the_admittance_trace():
    # told flat (Xdot_d = 0): the same floating-point operations, bit for bit
    o, a = _pair("duan-sine", 2.0)
    for k in ("X_t", "X_a", "F_true"):
        assert np.array_equal(o.trace.columns[k], a.trace.columns[k]), k
    assert o.metrics["force_error_rms"][0] == a.metrics["force_error_rms"][0]
    # told a moving surface: the same law, the terms summed in another order (rounding only)
    o, a = _pair("polishing-10N", 1.0, members=2)
    dX = np.max(np.abs(o.trace.columns["X_t"] - a.trace.columns["X_t"]))
    dF = np.max(np.abs(o.trace.columns["F_true"] - a.trace.columns["F_true"]))
    assert dX < 1e-15 and dF < 1e-11, (dX, dF)  # X_t ~ 1e-2 m, F ~ 10 N: ~1e-15 relative
    assert not np.all(o.trace.columns["K_star"] == 0)  # the stiffness is identified, just not used


def test_oiac_vs_admittance_in_the_table2_rebuild():
    d = B.oiac_vs_admittance(quick=True)
    assert d["params"] == {"K_r": 0.6, "B_r": B.load_tuned()["oiac"]["B_r"]}
    assert d["repeats"] == B.NOISE_REPEATS
    assert d["max_dX_t"] < 1e-15 and d["max_dF_true"] < 1e-11 and d["max_rel_metric"] < 1e-12
    assert d["stiffness_estimate"] == pytest.approx(K_NOM ** 2 / (K_NOM + 0.6), rel=1e-9)


# -- Table 1's roughness row: matched only by mixing units ------------------------------------------

def test_table1_roughness_is_matched_only_by_mixing_nm_and_um():
    rows = unc.table1()
    r = rows[2]
    assert r["parameter"] == "Surface roughness" and r["matches"] and not r["reproduces"]
    # the number behind it: 2.5 (nm) with 0.002 (um) gives 2.5; in one unit it is 0.0032 um
    assert unc.roughness_uncertainty(2.5, 0.002) == pytest.approx(unc.PAPER_TABLE1["roughness"], abs=5e-4)
    assert unc.roughness_uncertainty(2.5e-3, 0.002) == pytest.approx(0.0032, abs=1e-5)
    assert r["consistent_at_1um"] == pytest.approx(0.32, abs=0.005)
    assert r["agreement"] == "matched only by mixing nm and µm"
    assert [x["agreement"] for x in rows[:2]] == ["does not reproduce"] * 2
    md = unc.format_table1_markdown(rows)
    assert "| matched only by mixing nm and µm | mixed_units" in md and "reproduces |" not in md


# -- Sect. 6: oiac-plus alone is told the lag; the rebuild is for the laws implemented here ----------

def test_only_oiac_plus_is_told_anything():
    for bs in B.CATALOG:
        if not bs.axis:
            continue
        for law in LAWS:
            known = B.law_knowledge(law, B.bench_scenario(bs, law, {}, 1.0))
            assert (law == "oiac-plus") or known == {}, (bs.name, law)
    sc = B.bench_scenario(next(b for b in B.CATALOG if b.name == "polishing-10N"), "oiac-plus", {}, 1.0)
    assert B.law_knowledge("oiac-plus", sc) == {"oiacp_lag": pytest.approx(0.008)}
    assert B.knowledge_defaults("oiac-plus", sc) == {"oiacp_lag": 0.0}


@pytest.fixture(scope="module")
def section6(tmp_path_factory):
    out = tmp_path_factory.mktemp("s6") / "out"
    res = B.reproduce_section6(out, quick=True, laws=["admittance", "oiac", "oiac-plus", "oracle"],
                               scenarios=["polishing-10N"])
    return res, out, (out / "REPRODUCTION.md").read_text(encoding="utf-8")


def test_section6_default_file_and_json(section6):
    res, out, text = section6
    assert (out / "bench.json").is_file()
    assert text.startswith("# ") and text.count("<!-- section6:begin -->") == 1
    assert "--reproduction REPRODUCTION.md" in text


def test_section6_wording_and_untold_figures(section6):
    res, _, text = section6
    assert "rebuilt for the laws implemented here" in text
    assert "Li et al. [16], Zhou et al. [33] and Shen et al. [34] are not implemented here" in text
    assert "alone is also told" in text and "`bench.law_knowledge`" in text
    un = B.run_untold("oiac-plus", quick=True)
    assert un["untold"] == {"oiacp_lag": 0.0}
    told = res.row("polishing-10N", "oiac-plus")
    assert told["tuned"] == un["tuned"] and told["repeats"] == un["repeats"] == B.NOISE_REPEATS
    m = un["metrics"]
    row = next(ln for ln in text.splitlines() if ln.startswith("| `oiac-plus`, not told the servo lag |"))
    assert f"+-{B._fmt(m['force_error_max'])} | {B._fmt(m['force_error_rms'])} |" in row
    assert f"gives +-{B._fmt(m['force_error_max'])} N, rms {B._fmt(m['force_error_rms'])} N" in text
    # the untold run really differs from the told one (it is another run, not a copy)
    assert m["force_error_rms"] != told["metrics"]["force_error_rms"]


def test_section6_says_oiac_is_admittance_where_the_rows_show_it(section6):
    res, _, text = section6
    assert "`oiac` computes exactly what `admittance` does" in text
    a, o = res.row("polishing-10N", "admittance"), res.row("polishing-10N", "oiac")
    for k in ("force_error_max", "force_error_rms", "contact_loss_fraction"):
        assert B._fmt(a["metrics"][k]) == B._fmt(o["metrics"][k]), k
    assert "in every column but O. E. S" in text
    assert f"rms {a['metrics']['force_error_rms']:.6g} vs {o['metrics']['force_error_rms']:.6g} N" in text
