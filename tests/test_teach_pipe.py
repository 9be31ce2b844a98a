"""Shared autonomy and the teaching protocol on lopal/PipeTrace-v0 (PyBullet)."""

import json

import gymnasium as gym
import numpy as np
import pytest

import lopal_envs  # noqa: F401  (registers the env ids)
from lopal import Demonstration, Reference
from lopal.ds import DSPolicy
from lopal.shared_autonomy import SharedAutonomyPolicy
from lopal_envs.cli.teach import main
from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.metrics import traced_without_penalty
from lopal_envs.experiments.teaching.config import KEY_COLUMNS, TeachingConfig, trial_seed
from lopal_envs.experiments.teaching.run import (
    StallTruncation,
    initial_demonstration,
    run_teaching,
)
from lopal_envs.pipe.user import SimulatedUser
from lopal_envs.rollout import rollout, twist_controller

LIFT = 0.05  # the user wants the probe 5 cm above its start
PUSH_STEPS = range(10, 110)  # 1 s at 100 Hz


class LiftingUser(SimulatedUser):
    """Pulls the handle up towards 5 cm above the start (a 1000 N/m arm, at most 25 N)
    for 1 s, then lets go."""

    def reset(self, *args, **kwargs):
        super().reset(*args, **kwargs)
        self.step_count = 0
        self.start = None

    def wrench(self, position, rotation, twist, compliance, speed_scale):
        self.step_count += 1
        if self.start is None:
            self.start = np.array(position)
        self.correcting = self.step_count in PUSH_STEPS
        if not self.correcting:
            return np.zeros(6)
        force = 1000.0 * (self.start + [0.0, 0.0, LIFT] - position) - 10.0 * twist[:3]
        norm = np.linalg.norm(force)
        return np.r_[force * min(1.0, 25.0 / norm), np.zeros(3)]


def hold_start_policy(env):
    """A DS holding the probe at its start pose (a constant reference)."""
    _, info = env.reset(seed=0)
    poses = np.repeat(info["pose"][None], 50, axis=0)
    ref = Reference(phase=np.linspace(0, 1, 50), poses=poses, performance=np.ones(50),
                    twist=np.zeros_like(poses))
    return DSPolicy(ref), info["pose"]


def lift_trace(env, controller, steps=250):
    heights, compliance = [], []
    obs, info = env.reset(seed=0)
    start = info["pose"][2]
    for _ in range(steps):
        obs, _, _, _, info = env.step(controller(obs, info))
        heights.append(info["pose"][2] - start)
        compliance.append(info["compliance"])
    return np.array(heights), np.array(compliance)


@pytest.fixture(scope="module")
def push_env():
    env = gym.make("lopal/PipeTrace-v0", user=LiftingUser("P1", mode="corrective"))
    yield env
    env.close()


def test_user_who_pushes_takes_over_and_robot_resumes_when_released(push_env):
    env = push_env
    ds, _ = hold_start_policy(env)
    stiff, stiff_compliance = lift_trace(env, twist_controller(env, ds))
    assert np.all(stiff_compliance == 1.0)

    shared = SharedAutonomyPolicy(DSPolicy(ds.reference), substeps=10)
    shared.reset()
    unwrapped = env.unwrapped

    def controller(obs, info):
        twist = shared.act(info["pose"], info["wrench"])
        return unwrapped.twist_to_action(twist, speed_scale=shared.speed_scale,
                                         compliance=shared.compliance)

    lifted, compliance = lift_trace(env, controller)
    pushed = slice(PUSH_STEPS.start, PUSH_STEPS.stop)
    # stiff: at most 25 N / 2500 N/m = 1 cm (less: the DS pulls the target back down)
    assert 0.001 < stiff[pushed].max() < 0.011
    # shared autonomy: the stiffness drops and the user lifts the probe much further
    # (where its pull falls below ~10 N, alpha_w drops and the robot stiffens again:
    # eq. 7's activation must be held)
    assert compliance[pushed].min() < 0.1
    assert lifted[pushed].max() > 0.6 * LIFT > 2.5 * stiff[pushed].max()
    # released: autonomy comes back gradually and the DS returns the probe to its pose
    after = slice(PUSH_STEPS.stop, None)
    # alpha_h shrinks by 0.978^10 = 0.80 per 10 ms step once alpha_w ~ 0: from its value
    # a at release to 0.1 it takes ln(0.1 / a) / ln(0.80) steps (~4 from a = 0.21)
    released = 1.0 - compliance[after][0]
    steps = max(0, int(np.ceil(np.log(0.1 / released) / np.log(0.80))))
    assert abs(np.argmax(compliance[after] > 0.9) - steps) <= 1
    assert compliance[-1] > 0.99
    assert abs(lifted[-1]) < 0.003


def test_traced_without_penalty_by_hand():
    # gains 0.1, 0.2, 0.0, 0.3 of which the second step is penalised: 0.1 + 0.3 = 40 %
    progress = np.array([0.0, 0.1, 0.3, 0.3, 0.6])
    penalties = np.array([0.0, 1.0, 0.0, 0.0])
    assert traced_without_penalty(progress, penalties) == pytest.approx(40.0)
    with pytest.raises(ValueError, match="progress"):
        traced_without_penalty(progress, penalties[:2])


def test_trial_seeds_pair_modes_and_differ_between_participants_and_trials():
    seeds = {trial_seed(0, p, t) for p in ("P1", "P2") for t in (1, 2)}
    assert len(seeds) == 4
    assert trial_seed(0, "P1", 1) != trial_seed(0, "P1", 1, autonomous=True)
    assert trial_seed(3, "P1", 1) == trial_seed(3, "P1", 1)


def test_config_rejects_bad_input():
    with pytest.raises(ValueError, match="mode"):
        TeachingConfig(modes=("nope",))
    with pytest.raises(ValueError, match="participant"):
        TeachingConfig(participants=("P99",))
    with pytest.raises(ValueError, match="arbitration"):
        TeachingConfig(arbitration={"gain": 1.0})
    with pytest.raises(ValueError, match="user"):
        TeachingConfig(env_kwargs={"user": "P1"})
    with pytest.raises(ValueError, match="r_plus"):
        TeachingConfig(arbitration={"r_plus": 2.0})
    with pytest.raises(ValueError, match="unknown gc_method 'foo'"):
        TeachingConfig(gc_method="foo")
    with pytest.raises(ValueError, match="seed"):
        TeachingConfig(seed=-1)


FAST = dict(participants=("P2",), trials=2, max_steps=120,
            method_params={m: {"n_components": 5, "n_samples": 100}
                           for m in ("gmr", "p-gmr", "lp-gmr+i")})


def test_teaching_run_grows_the_dataset_writes_rows_and_resumes(tmp_path):
    config = TeachingConfig(modes=("lopal", "gc"), **FAST)
    rows, failures = run_teaching(config, tmp_path, progress=False)
    assert failures == []
    by = {(r["mode"], int(r["trial"])): r for r in rows}
    assert sorted(by) == [(m, t) for m in ("gc", "lopal") for t in (0, 1, 2)]
    for mode in ("gc", "lopal"):
        assert [int(by[mode, t]["n_demos"]) for t in (0, 1, 2)] == [1, 2, 3]
        for t in (1, 2):
            row = by[mode, t]
            assert 0.0 <= float(row["performance"]) <= 100.0
            assert float(row["user_energy"]) >= 0.0
            assert int(row["trial_steps"]) == 120
            # cut after 120 steps (1.2 s): part of the way along the pipe, at least as
            # far as the trial's recorded observations got (progress is the last entry)
            observed = Demonstration.load(tmp_path / "demos" / mode / "P2"
                                          / f"trial_{t}.npz").observations[:, -1]
            assert observed.max() - 1e-6 <= float(row["trial_progress"]) < 0.9
    # the initial model is the same in every mode that learns with the same method
    assert by["gc", 0]["performance"] == by["lopal", 0]["performance"]
    # gc: the robot is passive all along; lopal: it holds stiffness unless pushed
    assert float(by["gc", 1]["trial_mean_compliance"]) == 0.0
    assert float(by["lopal", 1]["trial_mean_compliance"]) > 0.5
    # every trial's demonstration is saved with its metrics
    demo = Demonstration.load(tmp_path / "demos" / "lopal" / "P2" / "trial_2.npz")
    assert demo.meta["trial"] == 2 and len(demo) == 120
    assert demo.meta["metrics"]["user_energy"] == pytest.approx(
        float(by["lopal", 2]["user_energy"]))

    # a re-run finds everything done: no new rows
    csv = tmp_path / "leaderboard.csv"
    n_lines = len(csv.read_text().splitlines())
    run_teaching(config, tmp_path, progress=False)
    assert len(csv.read_text().splitlines()) == n_lines

    # a lost row (a run killed before it was written) is recomputed, identically: the
    # unit is seeded; only the wall times differ
    lines = csv.read_text().splitlines(keepends=True)
    kept = [ln for ln in lines if not (",lopal," in ln and ",P2,2," in ln)]
    assert len(kept) == len(lines) - 1
    csv.write_text("".join(kept))
    again = {(r["mode"], int(r["trial"])): r for r in run_teaching(config, tmp_path,
                                                                     progress=False)[0]}
    assert len(csv.read_text().splitlines()) == n_lines
    for column in ("performance", "user_energy", "user_peak_force", "trial_max_gap"):
        assert again["lopal", 2][column] == by["lopal", 2][column]


def test_cli_runs_writes_reports_and_rejects_bad_options(tmp_path, capsys):
    args = ["--modes", "sa-p-gmr", "--participants", "P3", "--trials", "1",
            "--max-steps", "80", "--param", "p-gmr.n_components=4",
            "--param", "p-gmr.n_samples=80", "--out", str(tmp_path), "--no-progress",
            "--bootstrap-resamples", "50", "--wrench-b", "1.5"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "performance" in out
    rows = leaderboard.read_rows(tmp_path / "leaderboard.csv")
    assert [r["trial"] for r in rows] == ["0", "1"]
    params = json.loads(rows[0]["params"])
    assert params["arbitration"]["b"] == 1.5 and params["arbitration"]["a"] == 10.0
    for name in ("summary.csv", "statistics.csv", "claims.csv", "user_energy.png",
                 "performance_per_trial.png"):
        assert (tmp_path / name).is_file()
    assert set(KEY_COLUMNS) <= set(rows[0])
    with pytest.raises(SystemExit):
        main(["--participants", "P42"])
    with pytest.raises(SystemExit):
        main(["--trials", "0"])
    with pytest.raises(SystemExit):
        main(["--initial-demo", str(tmp_path / "missing.npz"), "--out", str(tmp_path)])
    assert "missing.npz" in capsys.readouterr().err


@pytest.mark.slow
def test_default_protocol_end_to_end(tmp_path):
    """The full default run (4 modes x 8 participants x 3 trials): ~4 min on 2 cores."""
    config = TeachingConfig()
    rows, _ = run_teaching(config, tmp_path, jobs=2, progress=False)
    assert len(rows) == 4 * 8 * 4
    gc = [r for r in rows if r["mode"] == "gc" and r["trial"] != "0"]
    assert all(float(r["trial_mean_compliance"]) == 0.0 for r in gc)
    lopal_rows = [r for r in rows if r["mode"] == "lopal" and r["trial"] == "1"]
    assert any(float(r["trial_led_time"]) > 0 for r in lopal_rows)


def test_initial_demonstration_is_low_performance_and_shared(tmp_path):
    config = TeachingConfig(modes=("gc",), **{**FAST, "trials": 1})  # 1 trial: rows to key
    first = initial_demonstration(config)
    second = initial_demonstration(config)
    np.testing.assert_array_equal(first.poses, second.poses)
    assert first.penalties.mean() > 0.1  # contact is lost along part of the pipe
    # a given initial demonstration keys its rows apart from the generated one
    path = first.save(tmp_path / "mine.npz")
    mine, _ = run_teaching(config, tmp_path / "a", initial=Demonstration.load(path),
                           initial_label=str(path), progress=False)
    generated, _ = run_teaching(config, tmp_path / "b", progress=False)
    assert {r["demos"] for r in mine} == {str(path)}
    assert {r["demos"] for r in generated} == {"generated"}
    assert {r["demo_set"] for r in mine} == {r["demo_set"] for r in generated}


def test_rollout_of_gc_mode_is_driven_by_the_user_alone():
    env = gym.make("lopal/PipeTrace-v0", user="P5")
    unwrapped = env.unwrapped

    def gc(obs, info):
        return unwrapped.twist_to_action(np.zeros(6), compliance=0.0)

    demo = rollout(env, gc, seed=1, max_steps=300)
    env.close()
    travelled = np.linalg.norm(demo.poses[-1, :3] - demo.poses[0, :3])
    # ~0.05 m/s once the user's push has broken the joints away (~1.5 s): all of it the
    # user's doing (7.7 cm in 3 s)
    assert travelled > 0.04


class CreepingEnv(gym.Env):
    """Progress grows by 0.1 per step up to 0.3, then stays (a stalled robot)."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Box(-1, 1, (1,))
    dt = 0.5

    def reset(self, *, seed=None, options=None):
        self.progress = 0.0
        return np.zeros(1, np.float32), {"progress": 0.0}

    def step(self, action):
        self.progress = min(0.3, self.progress + 0.1)
        return np.zeros(1, np.float32), 0.0, False, False, {"progress": self.progress}


def test_stall_truncation_ends_episodes_that_stopped_progressing():
    env = StallTruncation(CreepingEnv(), stall_time=1.5)  # 3 steps of 0.5 s
    env.reset()
    truncated = [env.step(np.zeros(1))[3] for _ in range(6)]
    # progress grows for 3 steps, then 3 steps without growth truncate
    assert truncated == [False, False, False, False, False, True]
    env.reset()
    assert not env.step(np.zeros(1))[3]


def test_the_episode_limit_stays_20_s_at_the_papers_1_khz_rate():
    from lopal_envs.experiments.teaching.run import make_env

    for n_substeps, steps in ((10, 2000), (1, 20000), (5, 4000)):
        env = make_env(TeachingConfig(env_kwargs={"n_substeps": n_substeps}))
        try:
            assert env.spec.max_episode_steps == steps
            assert steps * env.unwrapped.dt == pytest.approx(20.0)
        finally:
            env.close()


def test_the_lfd_protocol_gets_the_same_20_s_episodes_as_the_teaching_study():
    import gymnasium as gym

    from lopal_envs.experiments.contract import make_study_env
    from lopal_envs.experiments.lfd import lfd_envs

    for n_substeps, steps in ((10, 2000), (1, 20000)):
        envs = lfd_envs("lopal/PipeTrace-v0", {"n_substeps": n_substeps})
        try:
            assert envs.get().spec.max_episode_steps == steps
        finally:
            envs.close()
    explicit = make_study_env("lopal/PipeTrace-v0", {"n_substeps": 1}, max_episode_steps=7)
    car = make_study_env("lopal/CarTrack-v0", {"track": 3})
    other = make_study_env("CartPole-v1")  # no episode_steps_for: the registered limit
    try:
        assert explicit.spec.max_episode_steps == 7
        assert car.spec.max_episode_steps == gym.spec("lopal/CarTrack-v0").max_episode_steps
        assert other.spec.max_episode_steps == 500
    finally:
        for env in (explicit, car, other):
            env.close()
