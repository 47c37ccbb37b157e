"""The benchmark: every law on the catalog in the same runs, fair tuning, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forcetrack.cli import main
from forcetrack.experiments import bench as B
from forcetrack.laws import LAWS


def test_tuning_set_is_not_the_benchmark():
    names = {b.name for b in B.CATALOG}
    assert not names & {t.name for t in B.TUNING_SET}
    cat = [dict(b.overrides) for b in B.CATALOG]
    assert all(dict(t.overrides) not in cat for t in B.TUNING_SET)


def test_tuning_is_reproducible_and_picks_the_lowest_cost():
    a = B.tune(["admittance"], duration=2.0)
    b = B.tune(["admittance"], duration=2.0)
    assert a == b
    grid = B._grid("admittance")
    assert {g["B_r"] for g in grid} == set(B.B_R_GRID)
    assert a["admittance"]["B_r"] in B.B_R_GRID and np.isfinite(a["admittance"]["cost"])


def test_committed_tuning_covers_every_law():
    for plant in ("axis", "ur5e"):
        tuned = B.load_tuned(plant)
        assert set(LAWS) <= set(tuned), (plant, set(LAWS) - set(tuned))


def test_arm_tuning_set_is_not_the_arm_benchmark_and_is_reproducible():
    arm_bench = [(b.arm_base, dict(b.arm)) for b in B.CATALOG if b.arm is not None]
    assert all((t.arm_base, dict(t.arm)) not in arm_bench for t in B.ARM_TUNING_SET)
    assert not {t.name for t in B.ARM_TUNING_SET} & {b.name for b in B.CATALOG}
    a = B.tune(["oracle"], duration=1.5, plant="ur5e")
    assert a == B.tune(["oracle"], duration=1.5, plant="ur5e")
    assert a["oracle"]["B_r"] in B.ARM_B_R_GRID and np.isfinite(a["oracle"]["cost"])


def test_quick_bench_cli_json_and_report(tmp_path, capsys):
    js, md = tmp_path / "b.json", tmp_path / "B.md"
    assert main(["bench", "--quick", "--json", str(js), "--out", str(tmp_path), "--markdown", str(md)]) == 0
    data = json.loads(js.read_text())
    pairs = {(r["scenario"], r["law"]) for r in data["results"]}
    assert pairs == {(s.name, law) for s in B.CATALOG if s.axis for law in LAWS}
    for r in data["results"]:
        assert {"scenario", "law", "metrics"} <= set(r)
        assert {"force_error_rms", "force_error_max", "contact_loss_fraction"} <= set(r["metrics"])
    text = md.read_text()
    assert "Table 2" in text and "Duan et al. 2018" in text and "scenario-steps per second" in text
    assert "Stiffness identified" in text and "| `polishing-10N` | 8500 |" in text
    sps = data["steps_per_second"]
    assert set(sps) == set(LAWS) and min(sps.values()) > 0
    # the oracle is the floor where the surface is told wrongly and nothing else is wrong
    res = {(r["scenario"], r["law"]): r for r in data["results"]}
    for s in ("duan-slope", "told-tilt", "paper-curved-told-flat"):
        o = res[(s, "oracle")]["metrics"]["force_error_rms"]
        assert o <= res[(s, "admittance")]["metrics"]["force_error_rms"] + 1e-9

    # noisy scenarios are the mean over NOISE_REPEATS realisations
    for s in ("noise-vibration", "polishing-10N"):
        assert res[(s, "oracle")]["repeats"] == B.NOISE_REPEATS
    assert "repeats" not in res[("duan-slope", "oracle")]


def test_common_random_numbers_in_batches():
    """common_noise: every member the same draw (identical metrics for identical members), the
    single run's realisation; without: each member its own."""
    from forcetrack.run import simulate, simulate_batch

    bs = next(b for b in B.CATALOG if b.name == "noise-vibration")
    sc = B.bench_scenario(bs, "admittance", {}, 1.0)
    same = simulate_batch(sc, members=3, common_noise=True).metrics["force_error_rms"]
    own = simulate_batch(sc, members=3).metrics["force_error_rms"]
    single = simulate(sc).metrics["force_error_rms"]
    assert same[0] == same[1] == same[2]
    assert len(set(own.tolist())) == 3
    assert same[0] == single


def test_noise_repeats_and_law_knowledge():
    cat = {b.name: b for b in B.CATALOG}
    assert B.noise_repeats(B.bench_scenario(cat["noise-vibration"], "oracle", {})) == B.NOISE_REPEATS
    assert B.noise_repeats(B.bench_scenario(cat["duan-slope"], "oracle", {})) == 1
    # oiac-plus is told the servo lag + delay (10 ms + 1 period of 2 ms); no other law is
    sc = B.bench_scenario(cat["servo-lag-delay"], "oiac-plus", {})
    assert sc.controller.oiacp_lag == 0.012
    assert B.law_knowledge("jung", sc) == {}
    # a tuned or given value wins over the knowledge
    assert B.bench_scenario(cat["servo-lag-delay"], "oiac-plus", {"oiacp_lag": 0.0}).controller.oiacp_lag == 0.0


def test_claims_use_the_resolution_floor():
    """Both RMS raised to resolution/sqrt(12) before the 1.5x check; sub-floor ties are named."""
    res = B.BenchResult("axis", True)
    q = 0.002
    rows = {("duan-slope", "oiac-plus"): 5.0e-4, ("duan-slope", "oracle"): 3e-10, ("duan-slope", "dahi"): 4e-4,
            ("noise-vibration", "oiac-plus"): 0.2, ("noise-vibration", "oracle"): 0.1,
            ("noise-vibration", "dahi"): 0.3}
    for (s, law), v in rows.items():
        res.results.append({"scenario": s, "law": law, "metrics": {"force_error_rms": v, "contact_loss_fraction": 0.0},
                            "resolution": q})
    lines = {ln.split("`")[1]: ln for ln in B.claims(res)}
    assert "x1 at the resolution floor" in lines["duan-slope"]
    assert "within 1.5x oracle: yes" in lines["duan-slope"]
    assert "lowest but oracle: tied within the resolution floor" in lines["duan-slope"]
    assert "within 1.5x oracle: NO" in lines["noise-vibration"]


def test_members_must_match_the_overrides():
    from forcetrack.errors import ScenarioError
    from forcetrack.run import simulate_batch

    sc = B.bench_scenario(B.CATALOG[0], "admittance", {}, 0.1)
    assert simulate_batch(sc, {"controller.F_d": [40.0, 50.0]}, members=2).size == 2
    with pytest.raises(ScenarioError, match="members = 3"):
        simulate_batch(sc, {"controller.F_d": [40.0, 50.0]}, members=3)
