"""Every parameter on the imperfection benchmark (lopal_envs.experiments.imperfection.
effects): the candidates cover PARAMETERS, the leave-one-family-out choice on hand-made
scores and rows, and the CLI's one-line refusal of a bad --out."""

import json

import pytest

from lopal.presets import PARAMETERS
from lopal_envs.experiments.imperfection.effects import (
    CANDIDATES,
    SCOPES,
    Candidates,
    candidate_rows,
    main,
    scores_of,
)
from lopal_envs.experiments.imperfection.selection import NOTHING_HELD_OUT, lofo_choices


def test_every_parameter_has_candidates_in_the_order_of_parameters():
    """A parameter added to PARAMETERS without a Candidates entry fails here."""
    assert list(dict.fromkeys(c.parameter for c in CANDIDATES)) == list(PARAMETERS)
    for name in PARAMETERS:
        entries = [c for c in CANDIDATES if c.parameter == name]
        tried = {json.dumps(v) for c in entries for v in (c.default_value, *c.values)}
        if any(c.values for c in entries):  # the paper's value is among the measured
            assert json.dumps(PARAMETERS[name][2]) in tried, name
        else:  # not measured: the note says why
            assert all(c.note for c in entries), name
    for c in CANDIDATES:
        assert c.scope in SCOPES and c.default_value not in c.values
        assert c.kind == PARAMETERS[c.parameter][0]


def test_lofo_choices_by_hand():
    """Held out a: b and c average D 0.4, X 0.3, Y 0.2 and pick Y; held out b (or c):
    X 0.15 is the others' lowest; nothing held out: X (0.2 against Y's 0.27); the
    earlier candidate (the default) wins a tie."""
    scores = {"a": {"D": 0.5, "X": 0.0, "Y": 0.4},
              "b": {"D": 0.5, "X": 0.3, "Y": 0.1},
              "c": {"D": 0.3, "X": 0.3, "Y": 0.3}}
    picks = lofo_choices(scores, ["D", "X", "Y"])
    assert picks["a"] == ("Y", pytest.approx(0.2))
    assert picks["b"] == ("X", pytest.approx(0.15))
    assert picks["c"][0] == "X" and picks["c"][1] == pytest.approx(0.15)
    assert picks[NOTHING_HELD_OUT] == ("X", pytest.approx(0.2))
    tie = lofo_choices({"a": {"D": 0.1, "X": 0.1}, "b": {"D": 0.2, "X": 0.2}}, ["D", "X"])
    assert {pick for pick, _ in tie.values()} == {"D"}


def _row(family, session, n, params, value, metric="ref_penalty_path_fraction"):
    return {"demos": f"imperfection/{family}", "session": str(session), "n_demos": str(n),
            "method": "lp-gmr+i", "params": json.dumps({"fit": params, "policy": {}}),
            metric: str(value), "rollout_penalty_path_fraction": "nan"}


def test_candidate_rows_by_hand():
    """On the four pipe families: three do better with 0.2 (by 0.02), one worse (by
    0.03); held out one of the three, the others still favour 0.2 (by 0.01 / 3); held out
    the fourth, the three pick 0.2 too: 0.2 is picked four times, the default never."""
    pipes = SCOPES["pipe"]
    rows = []
    for i, family in enumerate(pipes):
        for session in range(2):
            for n in (1, 2):
                base = 0.1 + 0.01 * session
                alternative = base + (0.03 if i == 3 else -0.02)
                rows.append(_row(family, session, n, {}, base))
                rows.append(_row(family, session, n, {"rotation_length": 0.2}, alternative))
    c = Candidates("rotation_length", (0.2,), scope="pipe")
    default, alternative = candidate_rows(c, scores_of(rows))
    assert default["is_default"] and default["value"] == "0.1" and default["is_paper"]
    assert default["difference"] == 0 and default["lofo_picks"] == 0
    assert alternative["value"] == "0.2" and alternative["lofo_picks"] == 4
    assert alternative["pairs"] == 16 and alternative["changed_pairs"] == 16
    assert alternative["max_change"] == pytest.approx(0.03)
    assert alternative["difference"] == pytest.approx((3 * -0.02 + 0.03) / 4)
    assert alternative["lofo_default_picks"] == 0 and alternative["lofo_families"] == 4
    # the picks' held-out score: 0.2 in every family, so the alternative's mean
    assert alternative["lofo_pick_score"] == pytest.approx(alternative["mean"])


def test_a_change_within_rounding_is_no_change():
    rows = []
    for family in SCOPES["pipe"]:
        for session in range(3):
            rows.append(_row(family, session, 1, {}, 0.1 * session))
            rows.append(_row(family, session, 1, {"rotation_length": 0.2},
                             0.1 * session + 1e-12))
    c = Candidates("rotation_length", (0.2,), scope="pipe")
    _, alternative = candidate_rows(c, scores_of(rows))
    assert alternative["changed_pairs"] == 0 and alternative["p_value"] == 1.0
    assert 0 < alternative["max_change"] < 1e-11


def test_a_parameter_not_measured_is_one_row_saying_why():
    (row,) = candidate_rows(next(c for c in CANDIDATES if not c.values), {})
    assert row["is_default"] and row["note"] and "mean" not in row


@pytest.mark.parametrize("bad, message", [("{file}", "is a file, not a folder"),
                                          ("{file}/sub", "is a file, not a folder"),
                                          ("", "expected a folder")])
def test_cli_refuses_a_bad_out_in_one_line(bad, message, tmp_path, capsys):
    a_file = tmp_path / "a_file.txt"
    a_file.write_text("not a folder")
    with pytest.raises(SystemExit) as exit_info:
        main(["--out", bad.format(file=a_file)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_a_policy_candidate_reports_the_laps_completed_beside_its_score():
    """A slower policy lowers the penalised fraction by not arriving: on the car
    families, s_min 0.2 scores 0.01 lower and completes half of its episodes, the default
    all of them (each family weighs the same: 0.5 = (0.25 + 0.75) / 2)."""
    cars = SCOPES["car"]
    assert len(cars) % 2 == 0
    rows = []
    for i, family in enumerate(cars):
        for session in range(4):
            for policy, value, done in (({}, 0.05, 1), ({"s_min": 0.2}, 0.04,
                                                         int(session < 1 + 2 * (i % 2)))):
                rows.append({"demos": f"imperfection/{family}", "session": str(session),
                             "n_demos": "1", "method": "lp-gmr+i",
                             "params": json.dumps({"fit": {}, "policy": policy}),
                             "ref_penalty_path_fraction": "0.1",
                             "rollout_penalty_path_fraction": str(value),
                             "rollout_completed": str(done)})
    c = Candidates("s_min", (0.2,), scope="car")
    default, slower = candidate_rows(c, scores_of(rows))
    assert slower["difference"] == pytest.approx(-0.01)
    assert slower["completed"] == pytest.approx(0.5) and slower["default_completed"] == 1.0
    assert default["completed"] == 1.0
    # a fit parameter is scored on references: no laps
    fit = [{**r, "params": json.dumps({"fit": json.loads(r["params"])["policy"] and
                                       {"q": 10}, "policy": {}}),
            "rollout_penalty_path_fraction": "nan", "rollout_completed": "nan"} for r in rows]
    _, q = candidate_rows(Candidates("q", (10,), scope="car"), scores_of(fit))
    assert q["completed"] == "" and q["default_completed"] == ""
