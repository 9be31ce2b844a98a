"""scripts/ppo_curve.py: the shipped PPO learning curve (CSV) and its plot."""

import pytest


@pytest.fixture(scope="module")
def ppo_curve(script):
    return script("ppo_curve")


def episode(steps, ret, progress, penalised, completed):
    return {"timesteps": str(steps), "return": str(ret), "progress": str(progress),
            "penalised_steps": str(penalised), "completed": str(completed)}


def test_curve_averages_the_episodes_ending_in_each_bin(ppo_curve):
    episodes = [episode(900, -20, 0.1, 250, False), episode(1000, 0, 0.3, 50, False),
                episode(1001, 90, 1.0, 20, True), episode(3500, 100, 1.0, 0, True)]
    rows = ppo_curve.curve(episodes, bin_steps=1000, seed=3)
    assert [r["env_steps"] for r in rows] == [1000, 2000, 4000]  # bins without episodes left out
    first, second, last = rows
    assert first == {"seed": 3, "env_steps": 1000, "episodes": 2, "return": -10.0, "lap_fraction": 0.2,
                     "penalised_steps": 150.0, "laps_completed": 0.0}
    assert second["episodes"] == 1 and second["laps_completed"] == 1.0
    assert last["return"] == 100.0 and last["penalised_steps"] == 0.0


def test_the_shipped_curve_is_a_run_and_plots(ppo_curve, tmp_path):
    rows = ppo_curve.read_csv(ppo_curve.CSV)
    assert tuple(rows[0]) == ppo_curve.COLUMNS and len(rows) >= 10
    for seed in {r["seed"] for r in rows}:
        steps = [int(r["env_steps"]) for r in rows if r["seed"] == seed]
        assert steps == sorted(steps) and steps[-1] >= 200_000
    assert all(0.0 <= float(r["lap_fraction"]) <= 1.0 for r in rows)
    assert all(float(r["penalised_steps"]) <= 5000 for r in rows)
    png = tmp_path / "curve.png"
    ppo_curve.plot(rows, png, "test")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and ppo_curve.PNG.is_file()
