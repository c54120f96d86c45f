"""The gymnasium adapter (``obsjax.gymnasium``): gymnasium's own checker on every env and
scenario, the vector env against the JAX env step for step, and the flattened action form."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import obsjax
import obsjax.gymnasium as og
from obsjax.observation import SCENARIOS


@pytest.mark.parametrize("env_id", obsjax.ENV_IDS)
def test_gymnasiums_checker_passes_on_every_env_and_scenario(env_id):
    # the flattened form depends only on the kind of control: checked for one discrete, one continuous;
    # so do the scenarios beyond the paper's (wrappers that read only the sensors' count): every one on
    # those two envs, the paper's A and B on the others
    both = env_id in ("CartPole-v1", "Pendulum-v0")
    forms = (False, True) if both else (False,)
    for scenario in (None, *SCENARIOS) if both else (None, "A", "B"):
        for flatten in forms:
            env = og.make(env_id, scenario, flatten=flatten)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # (its advice on asymmetric Box bounds: Pendulum's torque is +-2)
                check_env(env, skip_render_check=True)
            obs, _ = env.reset(seed=3)
            step = env.step(env.action_space.sample())
            if scenario is not None:
                assert set(step[4]) == set(og.INFO_KEYS)
                assert step[4]["true_obs"].shape == obs.shape


def test_the_vector_env_equals_the_jax_env_on_the_same_keys():
    n, steps = 6, 40
    vec = og.make_vec("CartPole-v1", "B", num_envs=n)
    env, params = obsjax.make("CartPole-v1", "B")
    obs, _ = vec.reset(seed=11)
    key = jax.random.PRNGKey(11)
    key, k = jax.random.split(key)
    want_obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k, n), params)
    np.testing.assert_array_equal(obs, np.asarray(want_obs))
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(steps):
        actions = (rng.integers(0, 2, n), rng.integers(0, 2, n))
        obs, reward, term, trunc, info = vec.step(actions)
        key, k = jax.random.split(key)
        jax_actions = (jnp.asarray(actions[0], jnp.int32), jnp.asarray(actions[1], jnp.int32))
        want = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k, n), state, jax_actions, params)
        want_obs, state, want_reward, want_term, want_trunc, want_info = want
        np.testing.assert_allclose(obs, np.asarray(want_obs), atol=1e-6)
        np.testing.assert_allclose(reward, np.asarray(want_reward), atol=1e-6)
        np.testing.assert_array_equal(term, np.asarray(want_term))
        np.testing.assert_array_equal(trunc, np.asarray(want_trunc))
        np.testing.assert_array_equal(info["sampled"], np.asarray(want_info["sampled"]))
        np.testing.assert_array_equal(info["_final_obs"], np.asarray(want_term | want_trunc))
        np.testing.assert_allclose(info["final_obs"], np.asarray(want_info["final_observation"]), atol=1e-6)
        ends += int((term | trunc).sum())
    assert ends >= 3  # some envs reset on the way (the same step, as AutoresetMode.SAME_STEP says)


def test_the_flattened_action_is_the_paper_agents_and_never_clipped():
    pend = og.make("Pendulum-v0", "B", flatten=True)
    assert pend.action_space.shape == (2,)  # torque, and B's bit as a Box dimension in [0, 1]
    assert pend.jax_action(np.array([1.5, 0.49], np.float32))[1] == 0  # below 0.5: take the sample
    assert pend.jax_action(np.array([1.5, 0.5], np.float32))[1] == 1  # from 0.5: skip
    cart = og.make("CartPole-v1", "A", flatten=True)
    control, beta = cart.jax_action(np.array([-0.2, 0.1, 0.2, 0.3, 0.4], np.float32))
    assert int(control) == 0 and np.allclose(np.asarray(beta), [0.1, 0.2, 0.3, 0.4])  # the sign pushes
    assert og.make("CartPole-v1", "B", flatten=True).action_space.nvec.tolist() == [2, 2]
    pend.reset(seed=0)
    with pytest.raises(ValueError, match="outside the action space"):
        pend.step(np.array([2.5, 0.2], np.float32))  # a torque past its bound: refused, not clipped
    with pytest.raises(ValueError, match="outside the action space"):
        _step(og.make("CartPole-v1", "B"), (1, 2))  # a skip bit of 2
    vec = og.make_vec("Pendulum-v0", "B", num_envs=3, flatten=True)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="outside the action space"):
        vec.step(np.array([[0.0, 0.2], [0.0, 1.7], [0.0, 0.0]], np.float32))
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        og.make_vec("Pendulum-v0", "B", num_envs=0)


def _step(env, action):
    env.reset(seed=0)
    return env.step(action)


def test_seeding_reproduces_an_episode_and_step_needs_a_reset():
    env = og.make("Pendulum-v0", "A")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=5)
        trace = [obs]
        for _ in range(5):
            trace.append(env.step((np.array([0.3], np.float32), np.array([0.5, 0.5], np.float32)))[0])
        runs.append(np.stack(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
