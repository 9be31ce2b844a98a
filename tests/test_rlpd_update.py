"""RLPD's compiled critic update (``compile_critic=True``) is the eager one.

The same seed and state, the same replay contents and the same random draws: after
``n`` gradient updates the three update paths (eager, the critic loss compiled, the whole
step compiled) hold the same weights to float32 rounding, and the RNG streams are where
the eager path left them. Tolerances on every parameter: ``rtol=1e-4, atol=1e-5`` after
100 updates (measured: at most 5e-7 absolute, float32 rounding); ``rtol=1e-3, atol=1e-3``
after 1,000 (measured: 1.2e-4 for the compiled step, 3.0e-4 for the compiled loss
(``"loss"``); Adam's ``m / sqrt(v)`` carries rounding differences of parameters with tiny
gradients up to about one step of lr = 3e-4, against a total movement of ~0.1-0.3).
"""

import random

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from test_rlpd_envs import ENV_ID, record_demos

from lopal_baselines.rlpd.sac import RLPD, critic_step

pytestmark = pytest.mark.filterwarnings(  # torch's compiler imports a deprecated jit helper
    "ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")

UTD, BATCH = 20, 16


@pytest.fixture(scope="module")
def demos():
    return record_demos(2, seed=0)


def _trained(demos, compile_critic, n_updates: int, uncompiled_step: bool = False,
             **kwargs) -> RLPD:
    """A small RLPD after its warm-up, then ``n_updates`` critic updates (train() calls)."""
    kwargs.setdefault("policy_kwargs", {"net_arch": [16, 16], "n_critics": 5})
    model = RLPD(env=gym.make(ENV_ID), seed=0, batch_size=BATCH, learning_starts=50, utd=UTD,
                 replay_buffer_kwargs={"demos": demos}, compile_critic=compile_critic, **kwargs)
    if uncompiled_step:  # the very function that is compiled, run eagerly
        model._critic_step_fn = critic_step
    model.learn(50)  # random steps only: no update yet
    for _ in range(n_updates // UTD):
        model.train(UTD, BATCH)
    assert model._n_updates == n_updates
    return model


def _assert_same(model, reference, rtol, atol):
    for (name, p), q in zip(model.policy.named_parameters(), reference.policy.parameters(),
                            strict=True):
        th.testing.assert_close(p, q, rtol=rtol, atol=atol, msg=name)
    th.testing.assert_close(model.log_ent_coef, reference.log_ent_coef, rtol=rtol, atol=atol)


def _rng_states():
    return (th.get_rng_state(), np.random.get_state()[1].copy(), random.getstate())  # noqa: NPY002


def _assert_same_rng(states, reference):
    assert th.equal(states[0], reference[0])
    assert np.array_equal(states[1], reference[1]) and states[2] == reference[2]


def test_the_critic_step_function_is_the_eager_update(demos):
    eager = _trained(demos, False, 100)
    eager_rng = _rng_states()
    functional = _trained(demos, True, 100, uncompiled_step=True)
    _assert_same_rng(_rng_states(), eager_rng)
    _assert_same(functional, eager, rtol=1e-4, atol=1e-5)
    # the optimizer state is torch's Adam's: the eager path continues from it
    steps = {int(s["step"]) for s in functional.critic.optimizer.state.values()}
    assert steps == {100}


def test_compiled_update_equals_the_eager_one(demos):
    eager = _trained(demos, False, 100)
    eager_rng = _rng_states()
    compiled = _trained(demos, True, 100)
    assert compiled._critic_step_fn.compiled is not None  # it did compile
    _assert_same_rng(_rng_states(), eager_rng)
    _assert_same(compiled, eager, rtol=1e-4, atol=1e-5)
    assert "_critic_step_fn" in compiled._excluded_save_params()


@pytest.mark.slow
def test_1000_updates_equal_in_every_update_path(demos):
    eager = _trained(demos, False, 1000)
    eager_rng = _rng_states()
    for mode in ("loss", True):
        model = _trained(demos, mode, 1000)
        _assert_same_rng(_rng_states(), eager_rng)
        _assert_same(model, eager, rtol=1e-3, atol=1e-3)


def test_paths_switch_mid_run_on_the_same_optimizer_state(demos):
    # --compile may be switched on or off on --resume: the eager path continues the
    # compiled path's Adam state (and the reverse) as if it had run all along.
    eager = _trained(demos, False, 60)
    mixed = _trained(demos, True, 20, uncompiled_step=True)
    mixed._critic_step_fn = None
    mixed.train(UTD, BATCH)
    mixed._critic_step_fn = critic_step
    mixed.train(UTD, BATCH)
    _assert_same(mixed, eager, rtol=1e-4, atol=1e-5)


def test_compile_critic_values_are_checked(demos):
    with pytest.raises(ValueError, match="compile_critic"):
        _trained(demos, "step", 0)
    with pytest.raises(ValueError, match="weight decay"):
        _trained(demos, True, 0, policy_kwargs={
            "net_arch": [16], "n_critics": 5, "optimizer_kwargs": {"weight_decay": 1e-4}})
