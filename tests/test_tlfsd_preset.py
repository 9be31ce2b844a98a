"""TLFSD's preset="released": the released reference code's settings, each overridable."""

import numpy as np
import pytest

import lopal
import lopal_baselines  # noqa: F401  (registers "tlfsd")
from lopal import Demonstration
from lopal_baselines.tlfsd import PRESETS, IndefiniteCostError, IndefiniteCostWarning

pytestmark = pytest.mark.filterwarnings("ignore::lopal.methods.DegenerateDataWarning")


def _bump(height, penalty, n=120, pause=0):
    t = np.linspace(0.0, 1.0, n)
    poses = np.column_stack([10.0 * t, height * np.sin(np.pi * t)])
    if pause:  # the demo rests mid-way: resampling by time and by arc length differ
        poses = np.insert(poses, n // 3, np.repeat(poses[n // 3][None], pause, axis=0), axis=0)
    return Demonstration(poses=poses, penalties=np.full(len(poses), float(penalty)), dt=0.02)


def _demos():
    return [_bump(1.0, 0, pause=40), _bump(1.2, 0), _bump(-0.5, 1), _bump(-0.7, 1, pause=20)]


def test_released_preset_settings():
    assert PRESETS["released"] == {"failure_metric": "covariance", "on_indefinite": "raise",
                                   "min_curvature": 0.0, "resample_by": "time"}
    assert PRESETS[None] == {"failure_metric": "inverse", "on_indefinite": "scale_weights",
                             "min_curvature": 0.5, "resample_by": "arc_length"}
    model = lopal.fit(_demos(), "tlfsd", preset="released", K=50.0, n_components=3)
    for name, value in PRESETS["released"].items():
        assert model.params[name] == value
    assert model.params["preset"] == "released" and model.K == 50.0


@pytest.mark.filterwarnings("ignore::lopal_baselines.tlfsd.IndefiniteCostWarning")
def test_released_preset_is_the_named_settings_and_explicit_values_win():
    kw = {"K": 50.0, "n_components": 3}
    released = lopal.fit(_demos(), "tlfsd", preset="released", **kw)
    by_hand = lopal.fit(_demos(), "tlfsd", failure_metric="covariance", on_indefinite="raise",
                        min_curvature=0.0, resample_by="time", **kw)
    np.testing.assert_array_equal(released.trajectory, by_hand.trajectory)
    project = lopal.fit(_demos(), "tlfsd", **kw)
    assert project.params["failure_metric"] == "inverse"
    assert not np.allclose(released.trajectory, project.trajectory, atol=1e-3)
    overridden = lopal.fit(_demos(), "tlfsd", preset="released", failure_metric="inverse",
                           resample_by="arc_length", on_indefinite="scale_weights",
                           min_curvature=0.5, **kw)
    np.testing.assert_array_equal(overridden.trajectory, project.trajectory)


def test_released_preset_needs_k_and_has_no_curvature_handling():
    with pytest.raises(ValueError, match="needs K"):
        lopal.fit(_demos(), "tlfsd", preset="released")
    with pytest.raises(ValueError, match="preset"):
        lopal.fit(_demos(), "tlfsd", preset="paper", K=1.0)
    # failures only, widely spread: their uninverted covariance makes the repulsion
    # outweigh the straight line's attraction; the released code has no fix for it
    failures = [_bump(4.0, 1), _bump(2.0, 1), _bump(-1.0, 1)]
    with pytest.raises(IndefiniteCostError):
        lopal.fit(failures, "tlfsd", preset="released", K=1e-3, n_components=2)
    with pytest.warns(IndefiniteCostWarning, match="scaled"):
        model = lopal.fit(failures, "tlfsd", K=1e-3, n_components=2)
    assert model.weight_scale < 1.0
