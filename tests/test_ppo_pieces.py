"""PPO's update choices beyond stable-baselines3's: what the gradient clip bounds, and the clipped
value loss. The defaults stay stable-baselines3's."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from obsjax.agents import TrainConfig
from obsjax.agents.ppo import GRAD_CLIPS, optimizer, per_network_clip, value_loss
from obsjax.experiment import build_trainer


def _norm(tree):
    return float(optax.tree.norm(tree))


def test_the_gradient_clip_bounds_what_it_says():
    grads = {"actor": {"w": jnp.full((4,), 0.1)}, "critic": {"w": jnp.full((4,), 10.0)}}  # norms 0.2 and 20
    clipped, _ = per_network_clip(0.5).update(grads, per_network_clip(0.5).init(grads))
    assert _norm(clipped["critic"]) == pytest.approx(0.5, rel=1e-6)  # the critic's cut to 0.5 ...
    np.testing.assert_array_equal(clipped["actor"]["w"], grads["actor"]["w"])  # ... the actor's left alone
    joint, _ = optax.clip_by_global_norm(0.5).update(grads, optax.EmptyState())
    assert _norm(joint["actor"]) < 0.01  # under one norm over both, the critic's shrinks the actor's
    # through the optimiser: after one step Adam's first moment is (1 - b1) = 0.1 times the clipped gradient
    for name, actor, critic in (("global", 0.1 * 0.5 / _norm(grads), 10.0 * 0.5 / _norm(grads)),
                                ("per_network", 0.1, 0.5 / 2), ("elementwise", 0.1, 0.5)):  # fmt: skip
        tx = optimizer(0.5, name)
        _, state = tx.update(grads, tx.init(grads))
        np.testing.assert_allclose(np.asarray(state[1].mu["actor"]["w"]) / 0.1, actor, rtol=1e-5)
        np.testing.assert_allclose(np.asarray(state[1].mu["critic"]["w"]) / 0.1, critic, rtol=1e-5)
    with pytest.raises(ValueError, match="valid: global, per_network, elementwise"):
        optimizer(0.5, "norm")
    assert GRAD_CLIPS[0] == "global" and TrainConfig.create(algo="ppo").grad_clip == "global"  # sb3's, the default


def test_a_bad_grad_clip_is_refused_by_validate_naming_the_choices():
    with pytest.raises(ValueError, match="unknown grad_clip 'norm'; valid: global, per_network, elementwise"):
        TrainConfig.create(algo="ppo", grad_clip="norm").validate()
    with pytest.raises(ValueError, match="vf_clip must be >= 0"):
        TrainConfig.create(algo="ppo", vf_clip=-0.1).validate()


def test_the_clipped_value_loss_is_ppo2s():
    targets = jnp.array([1.0, 1.0, 1.0, 1.0])
    advantages = jnp.array([1.0, 1.0, -1.0, 0.0])  # old values 0, 0, 2, 1
    value = jnp.array([0.5, 3.0, 1.5, 1.0])
    plain = np.mean((np.asarray(value) - 1.0) ** 2)
    assert float(value_loss(value, targets, advantages)) == pytest.approx(plain)
    assert float(value_loss(value, targets, advantages, 100.0)) == pytest.approx(plain)  # a clip never reached
    # clip 0.2: clipped values 0.2, 0.2, 1.8, 1.0; the larger squared error of each pair counts
    expect = np.mean([max(0.25, 0.64), max(4.0, 0.64), max(0.25, 0.64), 0.0])
    assert float(value_loss(value, targets, advantages, 0.2)) == pytest.approx(expect)
    # where the clipped error is the larger and the value has left the band, the gradient is nil
    grad = jax.grad(lambda v: value_loss(v, targets, advantages, 0.2))(value)
    assert float(grad[0]) == 0.0 and float(grad[2]) == 0.0 and float(grad[1]) == pytest.approx(2 * 2.0 / 4)


@pytest.mark.slow
def test_each_choice_trains_deterministically_and_changes_the_update():
    """One update each (the elementwise clip shares per_network's way to the optimiser, and its
    transform is checked above)."""
    base = TrainConfig.create(env="Pendulum-v1", scenario="none", algo="ppo", num_envs=4, timesteps_per_batch=64,
                              total_timesteps=64, epochs=2, minibatch=32).validate()  # fmt: skip
    runs = {}
    choices = {"default": {}, "per_network": {"grad_clip": "per_network"}, "vf_clip": {"vf_clip": 0.001}}
    for name, choice in choices.items():
        trainer = build_trainer(base.replace(**choice).validate())
        train = jax.jit(trainer.train)
        state, _ = train(jax.random.PRNGKey(0))
        again, _ = train(jax.random.PRNGKey(0))
        leaves = jax.tree.leaves(state.params)
        assert all(np.isfinite(np.asarray(x)).all() for x in leaves)
        for a, b in zip(leaves, jax.tree.leaves(again.params)):
            np.testing.assert_array_equal(a, b)  # same seed, same result
        runs[name] = leaves
    for name in choices:
        if name != "default":  # each is a different update
            assert any(not np.array_equal(a, b) for a, b in zip(runs["default"], runs[name])), name
