"""The recurrent (GRU) policy: its carry across episode ends, the sequence replay the algorithms
train through, and a probe task that memory solves and no memoryless policy can."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import obsjax
from obsjax.agents import TrainConfig
from obsjax.agents.acting import collect
from obsjax.agents.algorithm import batch_dist_params, segments
from obsjax.agents.policy import make_policy
from obsjax.agents.trainer import make_trainer
from obsjax.observation import CostlyObservation
from tests.probe_envs import CueProbe


def _gru(env_id="CartPole-v1", scenario="B", hidden=(16,)):
    env, params = obsjax.make(env_id, scenario)
    return env, params, make_policy(env, params, hidden, head="paper", network="gru", gru_size=8)


def _normal(rng, shape, scale=1.0):
    """float32 normal data from numpy: drawn with jax.random outside a jit, each shape would compile
    a program of its own (docs/benchmarks.md, the test suite's compile time)."""
    return jnp.asarray(scale * rng.standard_normal(shape), jnp.float32)


@pytest.mark.parametrize("hidden", [(16,), (16, 12, 10)], ids=["no-layer-after", "two-layers-after"])
def test_a_replayed_sequence_equals_acting_step_by_step(hidden):
    """The replay (``networks.recurrent_mlp_sequence``: the layers that do not read the state applied
    to the whole sequence at once) gives what the actor gives one step at a time."""
    env, params, policy = _gru("Pendulum-v0", "B", hidden)
    net = jax.jit(policy.init)(jax.random.PRNGKey(0))["actor"]
    T, B = 12, 3
    rng = np.random.default_rng(1)  # numpy's data and jitted steps: no eager jax op compiles on its own
    obs, starts, carry0 = _normal(rng, (T, B, 3)), jnp.asarray(rng.random((T, B)) < 0.25), _normal(rng, (B, 8))
    sequence = jax.jit(policy.sequence_actor)
    replay = jax.tree.map(np.asarray, sequence(net, carry0, obs, starts))
    carry, actor, reset = carry0, jax.jit(policy.actor), jax.jit(policy.reset_carry)
    for t in range(T):  # one step at a time, zeroing the carry where an episode starts
        carry = reset(carry, starts[t])
        carry, step = actor(net, carry, obs[t])
        for a, b in zip(jax.tree.leaves(step), jax.tree.leaves(jax.tree.map(lambda x, t=t: x[t], replay))):
            np.testing.assert_allclose(np.asarray(a), b, rtol=1e-6, atol=1e-6)
    # the carry matters: a replay from another carry differs before the first reset
    other = sequence(net, jnp.zeros_like(carry0), obs, starts)
    assert not np.allclose(np.asarray(jax.tree.leaves(other)[0][0]), jax.tree.leaves(replay)[0][0])


def _replay_losses(policy, obs, starts, weights):
    """A loss of the actor's outputs over a sequence, through the replay and through a scan of the
    actor's own step (flax's GRUCell, differentiated by JAX as it stands)."""

    def outputs(dist_params):
        return sum(jnp.sum(w * x) for w, x in zip(weights, jax.tree.leaves(dist_params)))

    def replay(net, carry0):
        return outputs(policy.sequence_actor(net, carry0, obs, starts))

    def stepwise(net, carry0):
        def step(carry, x):
            o, start = x
            carry, d = policy.actor(net, policy.reset_carry(carry, start), o)
            return carry, d

        return outputs(jax.lax.scan(step, carry0, (obs, starts))[1])

    return replay, stepwise


@pytest.mark.slow
def test_the_replays_derivatives_equal_those_of_the_actor_stepped():
    """``networks.gru_states`` has its derivative written out (so that reverse mode does not add a
    weight cotangent every step): the gradient, the Hessian-vector product TRPO's Fisher takes
    (forward over reverse) and the Jacobian-vector product of the Gauss-Newton form equal JAX's own
    derivatives of the actor's step scanned, in the weights and in the first carry, across resets,
    and under vmap over seeds."""
    env, params, policy = _gru("Pendulum-v0", "B", (16, 12))
    T, B = 40, 3
    # the data from numpy, the networks from one jitted init: eager jax ops would compile one tiny
    # program each
    rng = np.random.default_rng(1)
    obs, starts = _normal(rng, (T, B, 3)), jnp.asarray(rng.random((T, B)) < 0.1)
    nets = jax.jit(jax.vmap(lambda k: policy.init(k)["actor"]))(jax.random.split(jax.random.PRNGKey(0), 2))
    carry0 = _normal(rng, (2, B, 8))
    first = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
    out = jax.eval_shape(lambda n, c: policy.sequence_actor(first(n), first(c), obs, starts), nets, carry0)
    weights = [_normal(rng, x.shape) for x in jax.tree.leaves(out)]
    replay, stepwise = _replay_losses(policy, obs, starts, weights)
    tangent = jax.tree.map(lambda x: _normal(rng, x.shape, 0.3), (nets, carry0))

    def derivatives(loss):
        def one(net, c0, v):
            grad = jax.grad(loss, argnums=(0, 1))
            return grad(net, c0), jax.jvp(grad, (net, c0), v)[1], jax.jvp(loss, (net, c0), v)[1]

        return jax.jit(jax.vmap(one))(nets, carry0, tangent)

    ours, reference = derivatives(replay), derivatives(stepwise)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(reference)):
        scale = float(np.max(np.abs(np.asarray(b)))) + 1e-6
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5 * scale)
    assert any(float(np.max(np.abs(np.asarray(g)))) > 1e-3 for g in jax.tree.leaves(ours[0][1]))  # carry0 matters


def test_the_carry_resets_on_done_and_the_batch_replays_the_collected_log_probs():
    env = CostlyObservation(CueProbe(), "none")  # 3-step episodes
    params = env.default_params
    config = TrainConfig.create(policy="gru", gru_size=8, hidden=(16,), num_envs=4, timesteps_per_batch=48,
                                vf_minibatch=16, total_timesteps=48)  # fmt: skip
    trainer = make_trainer(config, env, params)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))  # each piece jitted: no eager op compiles alone
    policy = trainer.policy
    runner, traj = jax.jit(lambda actor, runner, key: collect(policy, env, actor, runner, key, params, 12))(
        state.params["actor"], state.runner, jax.random.PRNGKey(1)
    )
    done = np.asarray(traj.terminated | traj.truncated)
    carry = np.asarray(traj.carry)  # (T, N, H): before each step
    assert done.sum() == 4 * 4  # every third step of each env
    np.testing.assert_array_equal(carry[1:][done[:-1]], 0.0)  # zeroed after an episode's end
    assert np.all(np.abs(carry[1:][~done[:-1]]).sum(-1) > 0)  # and carried otherwise
    np.testing.assert_array_equal(np.asarray(runner.carry), 0.0)  # the batch ended with every episode
    # the whole-sequence replay from the stored first carry gives back the collected log-probs
    batch = jax.jit(trainer.make_batch)(state.params, traj, trainer.hyper)
    replay = jax.jit(lambda actor, b: policy.dist.log_prob(batch_dist_params(policy, actor, b), b.actions))
    replayed = replay(state.params["actor"], batch)
    np.testing.assert_allclose(np.asarray(replayed), np.asarray(batch.log_prob), rtol=1e-5, atol=1e-5)
    # and so does each segment replayed from its own stored first carry (PPO's minibatches)

    @jax.jit
    def by_segment(actor, sequences):
        seg = segments(sequences, 4)
        p = policy.sequence_actor(actor, seg.carry, seg.obs, seg.starts)
        return policy.dist.log_prob(p, seg.actions), seg.log_prob

    replayed, collected = by_segment(state.params["actor"], batch.sequences)
    np.testing.assert_allclose(np.asarray(replayed), np.asarray(collected), atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "trpo"])
def test_a_gru_learns_a_cue_that_no_memoryless_policy_can_use(algo):
    env = CostlyObservation(CueProbe(), "none")
    common = dict(num_envs=8, timesteps_per_batch=96, total_timesteps=96 * 40, hidden=(16,), gamma=0.99)
    settings = {"ppo": dict(seq_len=12, minibatch=24), "trpo": dict(max_kl=0.01, vf_minibatch=32)}[algo]
    returns = {}
    for network in ("gru", "mlp") if algo == "ppo" else ("gru",):
        config = TrainConfig.create(algo=algo, policy=network, gru_size=8, **common, **settings)
        _, metrics = jax.jit(make_trainer(config, env, env.default_params).train)(jax.random.PRNGKey(0))
        returns[network] = float(np.asarray(metrics.task_return)[-1])  # mean of the last 100 episodes
    assert returns["gru"] >= 0.9
    if "mlp" in returns:  # its last observation is 0 whatever the cue: right half the time at best
        assert returns["mlp"] <= 0.65


def test_bad_recurrent_settings_are_refused_before_compile():
    with pytest.raises(ValueError, match="unknown policy 'lstm'; valid: mlp, gru"):
        TrainConfig.create(policy="lstm").validate()
    with pytest.raises(ValueError, match="gru_size must be >= 1"):
        TrainConfig.create(policy="gru", gru_size=0).validate()
    with pytest.raises(ValueError, match=r"seq_len \(24\) must divide the steps per env in a batch \(1024\)"):
        TrainConfig.create(algo="ppo", policy="gru", seq_len=24).validate()
