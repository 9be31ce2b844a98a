"""The teaching study's statistics and claims on hand-made rows (no simulation)."""

import math

import pytest

from lopal_envs.experiments.metrics import study_metrics
from lopal_envs.experiments.teaching.analysis import (
    CLAIMS,
    MEAN_OF_TRIALS,
    check_claims,
    teaching_statistics,
)

MODES = ("gc", "sa-gmr", "sa-p-gmr", "lopal")
# per mode: a base value of every effort metric (lopal the lowest) and its performance
BASE = {"gc": 4.0, "sa-gmr": 3.0, "sa-p-gmr": 2.0, "lopal": 1.0}


def _rows(trials=2, participants=8):
    rows = []
    for mode in MODES:
        for k in range(participants):
            for trial in range(trials + 1):
                row = {m.name: "nan" for m in study_metrics("teaching")}
                row.update(mode=mode, participant=f"P{k + 1}", trial=str(trial))
                if trial:
                    for metric in MEAN_OF_TRIALS:
                        row[metric] = str(BASE[mode] + 0.01 * k + 0.001 * trial)
                    # trial 1's peak force: lopal above sa-p-gmr (the claim fails)
                    peak = 15.0 if mode == "lopal" else 10 + BASE[mode]
                    row["user_peak_force"] = str(peak + 0.1 * k)
                row["performance"] = str(50 + 10 * trial * (mode == "lopal") + k)
                rows.append(row)
    return rows


def test_every_claim_of_section_v_is_checked():
    stats = teaching_statistics(_rows(), MODES, n_resamples=200)
    claims = check_claims(stats)
    by_group = {}
    for c in claims:
        by_group.setdefault(c["group"], []).append(c)
    assert {g: len(v) for g, v in by_group.items()} == {
        "energy": 4, "peak force": 1, "physical demand": 8, "mental demand": 4,
        "LfD performance": 2}  # one per teaching trial (1, 2), not the initial model
    # effort: lopal (1) and sa-p-gmr (2) below gc (4) and sa-gmr (3) for every participant
    for claim in by_group["energy"] + by_group["physical demand"] + by_group["mental demand"]:
        assert claim["holds"] and claim["r"] == -1.0 and claim["p_value"] < 0.01, claim
    (peak,) = by_group["peak force"]
    assert peak["median_low"] == pytest.approx(15.35) and peak["median_high"] == \
        pytest.approx(12.35)
    assert not peak["direction"] and not peak["holds"] and peak["r"] == 1.0
    # lopal's performance rises by 10 per trial, sa-gmr's does not
    assert all(c["holds"] and c["claim"].endswith("sa-gmr < lopal")
               for c in by_group["LfD performance"])
    assert {c["trial"] for c in by_group["LfD performance"]} == {"1", "2"}
    assert all(c["paper"] for c in claims)


def test_claims_of_modes_not_run_are_left_out():
    rows = [r for r in _rows() if r["mode"] in ("gc", "lopal")]
    claims = check_claims(teaching_statistics(rows, ("gc", "lopal"), n_resamples=100))
    assert {c["claim"].split(": ")[1] for c in claims} == {"lopal < gc"}
    assert len(CLAIMS) == 4 + 1 + 8 + 4 + 1
    assert not any(math.isnan(c["p_value"]) for c in claims)
