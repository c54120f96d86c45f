"""The timer scenario (beyond the paper): the decision, read only when a fresh reading was just
seen, is the delay until the next sample."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import obsjax
from obsjax.agents import TrainConfig
from obsjax.observation import scenarios


def _run(env, params, decisions, controls, seed=0):
    """Step with the given decisions and controls (gymnax auto-reset); each step's arrays."""

    def body(state, x):
        key, control, decision = x
        obs, state, reward, term, trunc, info = env.step(key, state, (control, decision), params)
        return state, (obs, reward, info["task_reward"], term | trunc, info["sampled"][0], info["obs_cost"])

    _, state = env.reset(jax.random.PRNGKey(seed), params)
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), len(decisions))
    _, rec = jax.jit(lambda s, xs: jax.lax.scan(body, s, xs))(state, (keys, controls, decisions))
    return jax.tree.map(np.asarray, rec)


def _bookkeeping(decisions, done):
    """Plain bookkeeping: (whether each step's decision is read, whether it samples). A decision is
    read when the agent has just seen a fresh reading."""
    T = len(decisions)
    ready, wait, read, sampled = True, 0, np.zeros(T, bool), np.zeros(T, bool)
    for t in range(T):
        if ready:
            wait, read[t] = int(decisions[t]) + 1, True
        wait -= 1
        sampled[t] = wait == 0
        ready = sampled[t] or bool(done[t])  # an episode starts with a fresh (free) observation
        if done[t]:
            wait = 0
    return read, sampled


def test_sample_times_equal_the_chosen_delays_and_running_decisions_are_ignored():
    env, params = obsjax.make("CartPole-v1", "timer", kappa=0.25)
    K = env.decision_space(params).n
    assert K == scenarios.TIMER_MAX
    T = 600
    rng = np.random.default_rng(0)
    decisions = jnp.asarray(rng.integers(0, K, T), jnp.int32)
    controls = jnp.asarray(rng.integers(0, 2, T), jnp.int32)
    obs, reward, task, done, sampled, cost = _run(env, params, decisions, controls)
    assert done.sum() >= 3  # resets inside the record
    read, expected = _bookkeeping(decisions, done)
    np.testing.assert_array_equal(sampled, expected)
    np.testing.assert_allclose(cost, 0.25 * expected)  # kappa per sample, nothing for a held step
    np.testing.assert_allclose(reward, task - cost)
    # decisions while the timer runs change nothing: replace every unread one
    other = jnp.where(jnp.asarray(read), decisions, (decisions + 3) % K)
    again = _run(env, params, other, controls)
    for a, b in zip((obs, reward, sampled, cost), (again[0], again[1], again[4], again[5])):
        np.testing.assert_array_equal(a, b)
    # and a read one does change the schedule
    changed = _run(env, params, decisions.at[0].set((decisions[0] + 1) % K), controls)
    assert not np.array_equal(changed[4], sampled)


@pytest.mark.parametrize("delay", [1, 3, 7])
def test_a_constant_delay_is_the_periodic_schedule(delay):
    timer, params = obsjax.make("CartPole-v1", "timer")
    periodic, pparams = obsjax.make("CartPole-v1", scenarios.periodic(delay))
    controls = jnp.asarray(np.random.default_rng(1).integers(0, 2, 300), jnp.int32)
    got = _run(timer, params, jnp.full(300, delay - 1, jnp.int32), controls)
    want = _run(periodic, pparams, jnp.zeros((300, 0)), controls)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


def test_an_invalid_delay_samples_now_at_full_cost_and_bad_settings_are_refused():
    env, params = obsjax.make("CartPole-v1", scenarios.timer(4), kappa=1.0)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    _, state, _, _, _, info = env.step(jax.random.PRNGKey(1), state, (jnp.int32(0), jnp.int32(9)), params)
    assert bool(info["invalid_decision"]) and bool(info["sampled"][0]) and float(info["obs_cost"]) == 1.0
    with pytest.raises(ValueError, match="max_delay K must be an integer >= 1"):
        scenarios.timer(0)
    with pytest.raises(ValueError, match="timer_max must be >= 1"):
        TrainConfig.create(scenario="timer", timer_max=0).validate()
    config = TrainConfig.create(scenario="timer", timer_max=4).validate()
    from obsjax.experiment import build_env

    assert build_env(config)[0].decision_space().n == 4


@pytest.mark.slow
def test_unread_decisions_are_reported_and_training_ignores_them():
    from obsjax.agents.acting import collect
    from obsjax.agents.trainer import make_trainer
    from obsjax.experiment import build_env

    config = TrainConfig.create(
        scenario="timer", mask_unread=True, timesteps_per_batch=128, vf_minibatch=64, total_timesteps=128
    )
    env, params = build_env(config)
    plain, _ = obsjax.make("CartPole-v1", "B")
    assert not env.reads_every_decision and plain.reads_every_decision
    trainer = make_trainer(config, env, params)
    state = trainer.init(jax.random.PRNGKey(0))
    _, traj = collect(trainer.policy, env, state.params["actor"], state.runner, jax.random.PRNGKey(1), params, 128)
    decisions, done = np.asarray(traj.actions[1][:, 0]), np.asarray(traj.terminated | traj.truncated)[:, 0]
    read = np.asarray(traj.decision_read[:, 0])
    np.testing.assert_array_equal(read, _bookkeeping(decisions, done)[0])  # info["decision_read"]
    assert 0 < read.sum() < len(read)
    # the batch's log-prob is of the control alone where the decision was not read
    batch = trainer.make_batch(state.params, traj, trainer.hyper)
    dist = trainer.policy.dist
    p = trainer.policy.actor(state.params["actor"], (), batch.obs)[1]
    control_lp = np.asarray(dist.control.log_prob(p[0], batch.actions[0]))
    full = np.asarray(traj.log_prob[:, 0])
    np.testing.assert_allclose(np.asarray(batch.log_prob), np.where(read, full, control_lp), rtol=1e-5, atol=1e-6)
    # so another unread decision changes no update, TRPO's or PPO's; without the mask it does
    unread_other = jnp.where(traj.decision_read, traj.actions[1], (traj.actions[1] + 3) % 10)
    other = traj._replace(actions=(traj.actions[0], unread_other))
    for algo, mask in (("trpo", True), ("trpo", False), ("ppo", True)):
        cfg = config.replace(algo=algo, mask_unread=mask, **({"minibatch": 64} if algo == "ppo" else {}))
        first, second = _updated_actors(cfg, env, params, (traj, other))
        assert np.array_equal(first, second) == mask, (algo, mask)


def _updated_actors(config, env, params, trajectories):
    """The actor's parameters, flat, after one update of ``config``'s algorithm on each trajectory
    (one compiled update for all)."""
    from jax.flatten_util import ravel_pytree

    from obsjax.agents.registry import get_algorithm
    from obsjax.agents.trainer import make_trainer

    t = make_trainer(config, env, params)
    s0 = t.init(jax.random.PRNGKey(0))
    algorithm = get_algorithm(config.algo)

    @jax.jit
    def update(traj):
        batch = t.make_batch(s0.params, traj, t.hyper)
        out = algorithm.update(t.policy, s0.params, s0.opt_state, batch, jax.random.PRNGKey(2), t.hyper.algo)
        return ravel_pytree(out[0]["actor"])[0]

    return [np.asarray(update(traj)) for traj in trajectories]
