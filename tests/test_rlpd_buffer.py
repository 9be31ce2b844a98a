"""DemoReplayBuffer: symmetric sampling, masks, paths, checkpoint content."""

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from lopal import Demonstration, DemonstrationError, save_demos
from lopal_baselines.rlpd.buffer import DemoReplayBuffer

OBS = spaces.Box(-10.0, 10.0, (2,), dtype=np.float32)
ACT = spaces.Box(-0.1, 0.1, (1,), dtype=np.float32)
DEMO_MARK, ONLINE_MARK = 7.0, -7.0


def _demo(n=20, seed=0):
    rng = np.random.default_rng(seed)
    obs = np.column_stack([rng.uniform(-1, 1, n + 1), np.full(n + 1, DEMO_MARK)])
    return Demonstration(poses=obs[1:, :1], penalties=np.zeros(n),
                         actions=rng.uniform(-0.1, 0.1, (n, 1)), observations=obs,
                         rewards=rng.normal(size=n), terminated=True)


def _buffer(**kwargs):
    kwargs.setdefault("demos", [_demo(), _demo(seed=1)])
    return DemoReplayBuffer(500, OBS, ACT, device="cpu", **kwargs)


def _add_online(buf, n, rng, done=False, truncated=False, mark=ONLINE_MARK):
    for _ in range(n):
        obs = np.array([[rng.uniform(-1, 1), mark]], dtype=np.float32)
        buf.add(obs, obs + 1, rng.uniform(-1, 1, (1, 1)).astype(np.float32),
                np.array([0.0]), np.array([done]), [{"TimeLimit.truncated": truncated}])


@pytest.mark.parametrize("batch_size, n_demo", [(256, 128), (255, 127), (2, 1)])
def test_exactly_half_of_each_batch_is_demonstrations(batch_size, n_demo):
    buf = _buffer()
    _add_online(buf, 30, np.random.default_rng(0))
    for _ in range(5):
        batch = buf.sample(batch_size)
        marks = batch.observations[:, 1].numpy()
        assert batch.observations.shape == (batch_size, 2)
        assert np.sum(marks == DEMO_MARK) == n_demo
        assert np.sum(marks == ONLINE_MARK) == batch_size - n_demo
        assert np.all(marks[:n_demo] == DEMO_MARK)  # demo rows first


def test_demo_rows_are_stored_transitions_with_scaled_actions():
    demo = _demo()
    buf = _buffer(demos=[demo])
    _add_online(buf, 5, np.random.default_rng(0))
    batch = buf.sample(64)
    obs = batch.observations[:32].numpy()
    rows = [int(np.flatnonzero(np.isclose(demo.observations[:-1, 0], o[0]))[0]) for o in obs]
    np.testing.assert_allclose(batch.actions[:32, 0].numpy(),
                               demo.actions[rows, 0] / 0.1, atol=1e-6)
    np.testing.assert_allclose(batch.next_observations[:32].numpy(),
                               demo.observations[np.array(rows) + 1], atol=1e-6)
    np.testing.assert_allclose(batch.rewards[:32, 0].numpy(), demo.rewards[rows], atol=1e-6)
    last = np.array(rows) == len(demo) - 1
    np.testing.assert_array_equal(batch.dones[:32, 0].numpy(), last.astype(np.float32))


def test_online_timeouts_bootstrap_and_terminals_do_not():
    buf = _buffer()
    _add_online(buf, 1, np.random.default_rng(0), done=True, truncated=True, mark=1.0)
    _add_online(buf, 1, np.random.default_rng(1), done=True, truncated=False, mark=2.0)
    batch = buf.sample(200)
    marks, dones = batch.observations[100:, 1].numpy(), batch.dones[100:, 0].numpy()
    assert set(marks) == {1.0, 2.0}
    np.testing.assert_array_equal(dones[marks == 1.0], 0.0)
    np.testing.assert_array_equal(dones[marks == 2.0], 1.0)


def test_empty_online_buffer_cannot_be_sampled():
    with pytest.raises(RuntimeError, match="online buffer is empty"):
        _buffer().sample(8)


def test_demos_load_from_paths(tmp_path):
    demos = [_demo(), _demo(seed=1)]
    paths = save_demos(demos, tmp_path)
    from_paths = _buffer(demos=(), demo_paths=paths)
    in_memory = _buffer(demos=demos)
    assert from_paths.n_demo_transitions == 40
    np.testing.assert_array_equal(from_paths.demo_observations, in_memory.demo_observations)
    np.testing.assert_array_equal(from_paths.demo_actions, in_memory.demo_actions)


def test_corrupt_demo_file_is_named(tmp_path):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip archive")
    with pytest.raises(DemonstrationError, match="broken.npz"):
        _buffer(demos=(), demo_paths=[bad])


def test_state_arrays_restore_both_buffers_exactly():
    buf = _buffer()
    _add_online(buf, 37, np.random.default_rng(3))
    state = buf.state_arrays()
    assert state["observations"].shape == (37, 1, 2)
    restored = _buffer(demos=[_demo(seed=9)])  # other demos: the checkpoint's win
    restored.load_state_arrays(state)
    # the buffers draw from numpy's global RNG, as SB3's do
    np.random.seed(11)  # noqa: NPY002
    a = buf.sample(64)
    np.random.seed(11)  # noqa: NPY002
    b = restored.sample(64)
    for x, y in zip(a, b, strict=True):
        if x is not None:
            np.testing.assert_array_equal(x.numpy(), y.numpy())
    assert restored.pos == 37 and not restored.full


def test_state_arrays_of_another_size_are_refused():
    buf = _buffer()
    _add_online(buf, 3, np.random.default_rng(0))
    state = dict(buf.state_arrays())
    state["actions"] = state["actions"][:2]
    with pytest.raises(ValueError, match="'actions' has shape"):
        _buffer().load_state_arrays(state)


def test_minibatches_at_once_equal_successive_samples():
    buf = _buffer()
    rng = np.random.default_rng(4)
    _add_online(buf, 10, rng)
    _add_online(buf, 3, rng, done=True, truncated=True)
    _add_online(buf, 3, rng, done=True)
    np.random.seed(5)  # noqa: NPY002
    one_by_one = [buf.sample(32) for _ in range(4)]
    next_draw = np.random.randint(1 << 30)  # noqa: NPY002
    np.random.seed(5)  # noqa: NPY002
    at_once = buf.sample_minibatches(4, 32)
    assert np.random.randint(1 << 30) == next_draw  # noqa: NPY002  (the same RNG use)
    for k, batch in enumerate(one_by_one):
        for x, y in zip(batch[:5], at_once[:5], strict=True):  # [5]: n-step discounts, None
            assert y.shape == (4, *x.shape)
            np.testing.assert_array_equal(y[k].numpy(), x.numpy())


def test_online_half_is_what_sb3_replay_buffer_draws():
    buf = _buffer()
    rng = np.random.default_rng(6)
    _add_online(buf, 10, rng)
    _add_online(buf, 4, rng, done=True, truncated=True)
    _add_online(buf, 4, rng, done=True)
    np.random.seed(8)  # noqa: NPY002
    reference = ReplayBuffer.sample(buf, 32)  # SB3's own sampling of the online arrays
    np.random.seed(8)  # noqa: NPY002
    ours = buf.sample(64)
    for x, y in zip(reference[:5], ours[:5], strict=True):
        np.testing.assert_array_equal(y[32:].numpy(), x.numpy())


def test_memory_optimised_layout_is_refused():
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        _buffer(optimize_memory_usage=True)
