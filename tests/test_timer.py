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
    # plain bookkeeping: a decision is read when the agent has just seen a fresh reading
    ready, wait, read = True, 0, np.zeros(T, bool)
    expected = np.zeros(T, bool)
    for t in range(T):
        if ready:
            wait, read[t] = int(decisions[t]) + 1, True
        wait -= 1
        expected[t] = wait == 0
        ready = expected[t] or bool(done[t])  # an episode starts with a fresh (free) observation
        if done[t]:
            wait = 0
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
