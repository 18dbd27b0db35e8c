"""The controllers built for uncertainty in the experiments: the claims compare them with the CTC
(claim 1's variant) and count them for claim 6; mismatch and table2 plan their runs."""

from __future__ import annotations

from evaluate import claims, experiments
from evaluate.plan import UNCERTAINTY, Settings
from tests.test_experiments import _claims_records, _record


def test_claims_compare_the_new_controllers_with_the_ctc(tmp_path):
    records = _claims_records(3.0)
    for seed in range(5):
        for noise in (0.0, 0.25):
            records += [_record("smc", None, noise, seed, 0.0005 + 1e-4 * seed),  # better than the CTC's 0.002
                        _record("adaptive-ctc", None, noise, seed, 0.01 + 1e-3 * seed)]  # worse
    summary = claims.summarize(Settings(methods=("max", "mean"), seeds=tuple(range(5))), records, tmp_path)
    by_claim = {c["claim"]: c for c in summary["claims"]}
    assert by_claim[1]["verdict"] == "holds"  # among the paper's controllers
    variants = by_claim[1]["variants"]
    assert "smc 0.0007 m [0.000504, 0.000896] (CTC worse than it)" in variants
    assert "adaptive-ctc 0.012 m [0.01, 0.014] (CTC better than it)" in variants
    assert by_claim[6]["verdict"] == "holds"
    records += [_record("pid-g", None, noise, seed, 400.0 + seed) for seed in range(5) for noise in (0.0, 0.25)]
    summary = claims.summarize(Settings(methods=("max", "mean"), seeds=tuple(range(5))), records, tmp_path)
    assert {c["claim"]: c["verdict"] for c in summary["claims"]}[6] == "fails"  # PD is no longer the worst


def test_the_experiments_plan_the_new_controllers():
    for name in ("table2", "mismatch"):
        planned = {job.spec.controller for job in experiments.EXPERIMENTS[name].plan(
            experiments.default_settings(name, seeds=(0,)))}
        assert set(UNCERTAINTY) <= planned, name
    sweep = {job.spec.controller for job in experiments.EXPERIMENTS["sweep"].plan(
        experiments.default_settings("sweep", seeds=(0,)))}
    assert {"ctc-i", "smc"} <= sweep and "adaptive-ctc" not in sweep  # it never reads the noisy model
    claims_plan = {job.spec.controller for job in claims.plan(Settings(seeds=(0,)))}
    assert set(UNCERTAINTY) <= claims_plan
