"""The imperfection benchmark: seeded family generators, the env's own penalties, the
study's plan, a tiny run through the runner, its reports and the leave-one-family-out
choice."""

import json

import numpy as np
import pytest

from lopal_envs.experiments.imperfection.families import (
    CAR_ENV,
    FAMILIES,
    PIPE_ENV,
    family_env,
    generate,
)
from lopal_envs.experiments.imperfection.report import comparison, summary
from lopal_envs.experiments.imperfection.selection import leave_one_family_out
from lopal_envs.experiments.imperfection.study import ImperfectionStudy, Variant
from lopal_envs.experiments.runner import run_study, study_rows


@pytest.fixture(scope="module")
def envs():
    made = {name: family_env(name) for name in FAMILIES}
    yield made
    for env in made.values():
        env.close()


def test_at_least_six_car_and_three_pipe_families_on_held_out_geometry():
    car = [f for f in FAMILIES.values() if f.env_id == CAR_ENV]
    pipe = [f for f in FAMILIES.values() if f.env_id == PIPE_ENV]
    assert len(car) >= 6 and len(pipe) >= 3
    for f in car:  # not the default track 7 nor the ablation study's 101-106
        assert f.env_kwargs["track"] not in (7, *range(101, 107))
    for f in pipe:  # not the pipe studies' pipe 0
        assert f.env_kwargs["pipe"] != 0


@pytest.mark.parametrize("family", list(FAMILIES))
def test_family_is_seeded_and_deterministic(family, envs):
    a = generate(family, 3, 3, envs[family])
    b = generate(family, 3, 3, envs[family])
    c = generate(family, 4, 3, envs[family])
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.poses, y.poses)
        np.testing.assert_array_equal(x.penalties, y.penalties)
    assert not all(x.poses.shape == z.poses.shape and np.array_equal(x.poses, z.poses)
                   for x, z in zip(a, c, strict=True))
    # demo i does not depend on how many are drawn
    np.testing.assert_array_equal(generate(family, 3, 1, envs[family])[0].poses, a[0].poses)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_penalties_are_the_envs_own(family, envs):
    env = envs[family]
    demos = generate(family, 0, 3, env)
    for demo in demos:
        np.testing.assert_array_equal(demo.penalties, env.pose_penalties(demo.poses))
        assert demo.env_id == FAMILIES[family].env_id and demo.dt == env.dt
        assert demo.meta["family"] == family and demo.meta["tier"]
    # imperfect: some penalised samples in the set, but mostly on the road / pipe
    fraction = np.mean(np.concatenate([d.penalties for d in demos]))
    assert 0.0 < fraction < 0.5


def test_plan_keys_every_variant_and_method():
    study = ImperfectionStudy(families=("car-one-side",), sessions={CAR_ENV: 2},
                              n_demos=(1, 2),
                              variants=(Variant(), Variant({"eq3": "clip"}, ("lp-gmr+i",))))
    plan = study.plan()
    assert [u.spec for u in plan] == [("car-one-side", s, n) for s in (0, 1) for n in (1, 2)]
    assert all(len(u.keys) == 5 for u in plan)
    assert len({k for u in plan for k in u.keys}) == 20
    # each session draws its own demo set
    assert study.demos("car-one-side", 0)[0].poses.shape != \
        study.demos("car-one-side", 1)[0].poses.shape or not np.array_equal(
            study.demos("car-one-side", 0)[0].poses, study.demos("car-one-side", 1)[0].poses)


def test_tiny_run_through_the_runner_resumes(tmp_path):
    """References only (fast): one family, one session, one demo."""
    study = ImperfectionStudy(families=("car-one-side",), sessions={CAR_ENV: 1},
                              n_demos=(1,), rollout=False)
    board = tmp_path / "leaderboard.csv"
    assert run_study(study, board, jobs=1, progress=False) == []
    rows = study_rows(study, board)
    assert len(rows) == 4 and all(r["rollout_completed"] == "nan" for r in rows)
    size = board.stat().st_size
    assert run_study(study, board, jobs=1, progress=False) == []  # resumed: nothing new
    assert board.stat().st_size == size


@pytest.mark.slow
def test_tiny_closed_loop_run_through_the_runner_and_its_reports(tmp_path):
    study = ImperfectionStudy(families=("car-one-side",), sessions={CAR_ENV: 1},
                              n_demos=(1,))
    board = tmp_path / "leaderboard.csv"
    assert run_study(study, board, jobs=1, progress=False) == []
    rows = study_rows(study, board)
    assert sorted(r["method"] for r in rows) == sorted(["gmr", "p-gmr", "lp-gmr",
                                                        "lp-gmr+i"])
    for r in rows:
        assert 0.0 <= float(r["ref_penalty_path_fraction"]) <= 1.0
        assert r["rollout_completed"] in ("0", "1")
        assert r["demos"] == "imperfection/car-one-side"
    table = summary(rows)
    assert {t["method"] for t in table} == {"gmr", "p-gmr", "lp-gmr", "lp-gmr+i"}
    cmp = comparison(rows)
    assert {c["metric"] for c in cmp} == {"ref", "closed"}
    assert all(c["verdict"] in ("best", "tie", "worse") for c in cmp)


def _grid_row(family, session, n, method, config, value):
    return {"demos": f"imperfection/{family}", "session": str(session), "n_demos": str(n),
            "method": method, "params": json.dumps({"fit": config, "policy": {}}),
            "ref_penalty_path_fraction": str(value)}


def test_leave_one_family_out_never_scores_its_own_choice():
    """Family a favours config X, b, c and d favour Y: a is scored with Y."""
    x = {"n_components": "auto", "eq3": "widen", "normalize": "all"}
    y = {"n_components": 12, "eq3": "clip", "normalize": "none"}
    rows = []
    for family, best in (("a", x), ("b", y), ("c", y), ("d", y)):
        for session in range(3):
            for config in (x, y):
                good = config is best
                rows.append(_grid_row(family, session, 1, "lp-gmr+i", config,
                                      0.01 if good else 0.2))
                rows.append(_grid_row(family, session, 1, "lp-gmr", config, 0.3))
                other = {"n_components": config["n_components"],
                         "normalize": config["normalize"]}
                rows.append(_grid_row(family, session, 1, "gmr", other, 0.4))
                rows.append(_grid_row(family, session, 1, "p-gmr", other, 0.1))
    lofo = {r["held_out"]: r for r in leave_one_family_out(rows)}
    assert (lofo["a"]["n_components"], lofo["a"]["eq3"]) == (12, "clip")
    assert lofo["a"]["held_out_lp_gmr_i"] == pytest.approx(0.2)
    assert lofo["a"]["best_other"] == "p-gmr" and lofo["a"]["verdict"] in ("worse", "tie")
    assert lofo["b"]["eq3"] == "clip" and lofo["b"]["verdict"] == "best"
    assert lofo["(none)"]["eq3"] == "clip"
