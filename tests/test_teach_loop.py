"""The Algorithm 2 teaching loop (lopal.teaching.teach) with fake trials and fits."""

import numpy as np
import pytest

from lopal import Demonstration
from lopal.teaching import teach

N_SEGMENTS = 5


def segment_demo(bad_segments, dim=2):
    """A demo over 5 segments of 10 samples; penalised where ``bad_segments``."""
    penalties = np.zeros(N_SEGMENTS * 10)
    for s in bad_segments:
        penalties[s * 10:(s + 1) * 10] = 1.0
    poses = np.tile(np.linspace(0, 1, penalties.size)[:, None], (1, dim))
    return Demonstration(poses=poses, penalties=penalties)


def best_segments_fit(demos):
    """A fake 'local performance' model: per segment, is there a penalty-free demo?"""
    good = np.zeros(N_SEGMENTS, dtype=bool)
    for demo in demos:
        good |= demo.penalties.reshape(N_SEGMENTS, -1).max(axis=1) == 0
    return {"good": good, "n": len(demos)}


def correcting_user(model):
    """A user who corrects the first segment the model has no good data for."""
    bad = set(range(N_SEGMENTS)) if model is None else set(np.flatnonzero(~model["good"]))
    if bad:
        bad.discard(min(bad))
    return segment_demo(sorted(bad))


def test_loop_grows_dataset_and_refits_after_every_trial():
    seen_models, fitted_sizes = [], []

    def fit(demos):
        fitted_sizes.append(len(demos))
        return best_segments_fit(demos)

    def run_trial(model):
        seen_models.append(model)
        return correcting_user(model)

    initial = segment_demo([1, 2, 3])  # low-performance initial demonstration
    trials_seen = []
    result = teach([initial], run_trial, fit, n_trials=3, on_trial=trials_seen.append)
    assert fitted_sizes == [1, 2, 3, 4]
    assert [t.n_demos for t in result.trials] == [2, 3, 4]
    assert [t.index for t in result.trials] == [1, 2, 3]
    assert len(result.demos) == 4 and result.demos[0] is initial
    assert trials_seen == result.trials
    # each trial ran with the model fitted *before* it
    assert [m["n"] for m in seen_models] == [1, 2, 3]
    # the user fixed one missing segment per trial: 2 good -> 3 -> 4 -> 5
    assert [int(t.model["good"].sum()) for t in result.trials] == [3, 4, 5]
    assert result.model is result.trials[-1].model
    assert result.initial_model["n"] == 1


def test_no_initial_demo_means_no_model_for_the_first_trial():
    models = []

    def run_trial(model):
        models.append(model)
        return correcting_user(model)

    result = teach([], run_trial, best_segments_fit, n_trials=2)
    assert models[0] is None and models[1]["n"] == 1
    assert result.initial_model is None
    assert len(result.demos) == 2


def test_completed_trials_are_replayed_not_rerun():
    done = [segment_demo([2, 3])]
    calls = []

    def run_trial(model):
        calls.append(model["n"])
        return correcting_user(model)

    result = teach([segment_demo([1, 2, 3])], run_trial, best_segments_fit, n_trials=3,
                   completed=done)
    assert calls == [2, 3]  # trials 2 and 3 ran; trial 1 came from `completed`
    assert result.demos[1] is done[0]
    assert [t.replayed for t in result.trials] == [True, False, False]


def test_zero_trials_returns_initial_model():
    result = teach([segment_demo([0])], lambda m: pytest.fail("must not run"),
                   best_segments_fit, n_trials=0)
    assert result.trials == [] and result.model["n"] == 1


def test_bad_inputs_are_reported():
    with pytest.raises(TypeError, match="trial 1 returned a dict"):
        teach([segment_demo([0])], lambda m: {"poses": 1}, best_segments_fit)
    with pytest.raises(ValueError, match="pose dimensions"):
        teach([segment_demo([0])], lambda m: segment_demo([], dim=3), best_segments_fit)
    with pytest.raises(ValueError, match="n_trials"):
        teach([], correcting_user, best_segments_fit, n_trials=-1)
    with pytest.raises(ValueError, match="completed"):
        teach([], correcting_user, best_segments_fit, n_trials=1,
              completed=[segment_demo([]), segment_demo([])])
    with pytest.raises(TypeError, match="initial demonstration 0"):
        teach([np.zeros((3, 2))], correcting_user, best_segments_fit)


def test_a_trial_the_learner_refuses_is_recorded_but_left_out():
    """A trial in which the robot never moved (zero path length) cannot be learnt from:
    the real fit refuses it, the loop keeps the previous model and dataset, goes on."""
    import lopal

    moving = Demonstration(poses=np.column_stack([np.linspace(0, 1, 60),
                                                  np.sin(np.linspace(0, 3, 60))]),
                           penalties=np.zeros(60))
    still = Demonstration(poses=np.full((40, 2), 0.5), penalties=np.zeros(40))
    trials = iter([still, moving])

    def fit(demos):
        return lopal.fit(demos, "gmr", n_components=2, n_samples=30)

    result = teach([moving], lambda model: next(trials), fit, n_trials=2)
    first, second = result.trials
    assert "zero path length" in first.rejected
    assert first.n_demos == 1 and first.model is result.initial_model
    assert second.rejected is None and second.n_demos == 2
    assert len(result.demos) == 2 and all(d is moving for d in result.demos)
