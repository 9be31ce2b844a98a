"""The evaluation figures draw the numbers they are given."""

import numpy as np
import pytest
import test_evaluate_fakes as fakes

from lopal_envs.experiments import plots


def _rows():
    rows = []
    for session in range(4):
        for n in (1, 2, 3):
            for method, base in (("gmr", 0.3), ("lp-gmr", 0.1)):
                rows.append({"method": method, "n_demos": str(n), "session": str(session),
                             "seed": "0", "ref_penalty_path_fraction": str(base / n + session / 100),
                             "demo_penalty_path_fraction_mean": str(0.2 + session / 10),
                             "demo_penalty_path_fraction_min": str(0.1)})
    return rows


def test_penalties_vs_demos_draws_medians_bands_and_demo_lines():
    fig = plots.plot_penalties_vs_demos(_rows(), "ref_penalty_path_fraction", band="iqr")
    ax = fig.axes[0]
    by_label = {line.get_label(): line for line in ax.lines}
    sessions = np.arange(4) / 100
    for method, base in (("gmr", 0.3), ("lp-gmr", 0.1)):
        line = by_label[method]
        np.testing.assert_array_equal(line.get_xdata(), [1, 2, 3])
        np.testing.assert_allclose(line.get_ydata(),
                                   [np.median(base / n + sessions) for n in (1, 2, 3)])
    assert by_label["gmr"].get_color() == "tab:blue"  # the paper's colours
    mean, minimum = by_label["demos (mean)"], by_label["demos (min)"]
    np.testing.assert_allclose(mean.get_ydata(), np.mean(0.2 + np.arange(4) / 10))
    np.testing.assert_allclose(minimum.get_ydata(), 0.1)
    assert mean.get_linestyle() == "--" and minimum.get_linestyle() == ":"
    assert len(ax.collections) == 2  # one band per method
    plots.plt.close(fig)


def test_std_band_and_method_selection():
    fig = plots.plot_penalties_vs_demos(_rows(), band="std", methods=["lp-gmr"])
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.lines]
    assert "gmr" not in labels and "lp-gmr" in labels
    line = next(line for line in ax.lines if line.get_label() == "lp-gmr")
    np.testing.assert_allclose(line.get_ydata()[0], np.mean(0.1 + np.arange(4) / 100))
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    values = 0.1 + np.arange(4) / 100  # lp-gmr at n_demos = 1
    for edge in (values.mean() + values.std(ddof=1), values.mean() - values.std(ddof=1)):
        assert np.isclose(band, edge).any()
    plots.plt.close(fig)
    with pytest.raises(ValueError, match="band"):
        plots.plot_penalties_vs_demos(_rows(), band="minmax")


class _Track:
    def __init__(self):
        angle = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        self.centerline = np.column_stack([50 * np.cos(angle), 50 * np.sin(angle)])
        self.track_width = 10.0


class _Env:
    def __init__(self):
        self.unwrapped = self
        self.track = _Track()


def test_track_figure_draws_geometry_demos_penalties_and_references():
    demos = fakes.make_demos(2)
    ref = np.column_stack([np.linspace(0, 1, 30), np.zeros(30)])
    fig = plots.plot_track(_Env(), demos, {"lp-gmr": ref})
    ax = fig.axes[0]
    # two closed borders at radius 50 +- 5 around the closed centerline
    radii = sorted(np.linalg.norm(line.get_xydata(), axis=1).mean() for line in ax.lines[:3])
    assert radii == pytest.approx([45.0, 50.0, 55.0], abs=0.1)
    assert np.allclose(ax.lines[0].get_xydata()[0], ax.lines[0].get_xydata()[-1])
    red = ax.collections[0].get_offsets()
    np.testing.assert_allclose(red, demos[0].poses[demos[0].penalties > 0])
    lp = next(line for line in ax.lines if line.get_label() == "lp-gmr")
    np.testing.assert_allclose(lp.get_xydata(), ref)
    plots.plt.close(fig)


def test_training_curve_splits_episodes_by_penalty_and_marks_the_first_clean_lap():
    episodes = [{"timesteps": str(t), "progress": str(p), "penalty": str(pen)}
                for t, p, pen in ((100, 0.2, 3.0), (250, 1.0, 0.0), (400, 0.6, 1.0), (520, 1.0, 0.0))]
    evaluations = [{"timesteps": "200", "progress": "0.5"}, {"timesteps": "500", "progress": "0.9"}]
    fig = plots.plot_training(episodes, evaluations,
                              first_penalty_free={"episodes": 2, "steps": 250})
    ax = fig.axes[0]
    points = {c.get_label(): c.get_offsets() for c in ax.collections}
    np.testing.assert_array_equal(points["penalty-free episode"], [[250, 1.0], [520, 1.0]])
    np.testing.assert_array_equal(points["episode with penalties"], [[100, 0.2], [400, 0.6]])
    lines = {line.get_label(): line for line in ax.lines}
    np.testing.assert_array_equal(lines["evaluation (deterministic)"].get_ydata(), [0.5, 0.9])
    marker = lines["first penalty-free lap: episode 2"]
    assert list(marker.get_xdata()) == [250, 250]


def test_seeds_figure_orders_the_seeds_and_names_those_that_never_got_there(tmp_path):
    rows = [{"seed": "10", "episodes": "30"}, {"seed": "2", "episodes": "20"},
            {"seed": "3", "episodes": "nan"}]
    long_label = "training episodes up to the first penalty-free complete one"
    fig = plots.plot_seeds(rows, ["episodes"], labels={"episodes": long_label},
                           title="RLPD seeds")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["2", "3", "10"]  # numeric order
    (points, mean) = ax.lines
    np.testing.assert_array_equal(points.get_xdata(), [0, 2])  # seed 3 is not drawn
    np.testing.assert_array_equal(points.get_ydata(), [20, 30])
    assert mean.get_ydata()[0] == 25 and "n=2" in mean.get_label()
    assert ax.get_xlabel() == "seed (none reached: 3)"
    assert "\n" in ax.get_ylabel() and ax.get_ylabel().replace("\n", " ") == long_label
    fig.savefig(tmp_path / "seeds.png")  # constrained layout: labels inside the figure
    renderer = fig.canvas.get_renderer()
    box = ax.yaxis.label.get_window_extent(renderer)
    assert box.x0 >= 0 and box.y0 >= 0 and box.y1 <= fig.bbox.height
