"""Memory and belief: the memory features (``observation.memory``: age, fresh/held flag, previous
action, the controls summed since a reading), checked against plain Python bookkeeping of recorded
steps, across resets and per sensor; and the predict fill, checked against the env's own dynamics."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import obsjax
from obsjax.agents import TrainConfig
from obsjax.observation import FEATURES, MemoryFeatures


def _record(env, params, steps: int, seed: int = 0, info_keys=("sampled", "memory")):
    """Step ``env`` with uniformly random actions (gymnax auto-reset); every step's arrays:
    (obs before, action, obs after, done, then ``info[k]`` for each of ``info_keys``)."""
    space = env.action_space(params)

    def body(carry, key):
        obs, state = carry
        k_act, k_env = jax.random.split(key)
        action = space.sample(k_act)
        nobs, state, _, term, trunc, info = env.step(k_env, state, action, params)
        return (nobs, state), (obs, action, nobs, term | trunc, *(info[k] for k in info_keys))

    obs, state = env.reset(jax.random.PRNGKey(seed), params)
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), steps)
    _, rec = jax.jit(lambda c, k: jax.lax.scan(body, c, k))((obs, state), keys)
    return obs, jax.tree.map(np.asarray, rec)


@pytest.mark.parametrize("env_id, scenario", [("CartPole-v1", "B"), ("Pendulum-v0", "component-skip")])
def test_age_and_flag_equal_a_plain_count_across_resets(env_id, scenario):
    age_max = 4
    env, params = obsjax.make(env_id, scenario, features=("age", "flag"), age_max=age_max)
    n, d = env.n, env.obs_dim
    first, (_, _, nobs, done, sampled, memory) = _record(env, params, 400)
    np.testing.assert_array_equal(np.asarray(first[d:]), np.r_[np.zeros(n), np.ones(n)])  # a reset: fresh
    assert done.sum() >= 2  # the record crosses episode ends
    if scenario == "component-skip":  # the sensors really are held one by one
        assert (sampled[:, 0] != sampled[:, 1]).any()
    age = np.zeros(n, int)
    for t in range(len(done)):
        age = np.where(sampled[t], 0, age + 1)
        np.testing.assert_allclose(memory[t], np.r_[np.minimum(age, age_max) / age_max, sampled[t]], atol=1e-7)
        np.testing.assert_allclose(nobs[t][d:], memory[t] if not done[t] else np.r_[np.zeros(n), np.ones(n)])
        if done[t]:
            age = np.zeros(n, int)  # the next episode starts fresh
    assert (age_max * memory[:, :n]).max() == age_max  # ages reached the cap


@pytest.mark.parametrize("env_id, scenario", [("CartPole-v1", "B"), ("Pendulum-v0", "component-skip")])
def test_control_sum_equals_a_plain_sum_of_the_controls_since_each_reading_across_resets(env_id, scenario):
    age_max = 8
    env, params = obsjax.make(env_id, scenario, features=("age", "control-sum"), age_max=age_max)
    n, d = env.n, env.obs_dim
    assert env.feature_names[n:] == tuple(f"control_sum_{s}" for s in env.sensors.names)
    first, (_, action, nobs, done, sampled, memory) = _record(env, params, 400)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    assert type(state).__name__ == "ControlSumState" and state.control_sum.shape == (n, 1)
    np.testing.assert_array_equal(np.asarray(first[d + n :]), np.zeros(n))  # a reset: nothing pushed yet
    control = np.asarray(action[0], np.float64).reshape(len(done), -1)[:, 0]
    # a push of CartPole as -1 / +1; Pendulum's torque clipped to [-2, 2] and scaled to [-1, 1]
    push = 2.0 * control - 1.0 if env_id == "CartPole-v1" else np.clip(control, -2.0, 2.0) / 2.0
    total = np.zeros(n)
    for t in range(len(done)):
        total = np.where(sampled[t], 0.0, total + push[t])
        np.testing.assert_allclose(memory[t][n:], np.clip(total / age_max, -1, 1), atol=1e-6)
        if done[t]:
            total = np.zeros(n)  # the next episode starts fresh
    assert done.sum() >= 2 and np.abs(memory[:, n:]).max() > 2 / age_max  # sums of several pushes
    if scenario == "component-skip":  # each sensor's own sum
        assert (memory[:, n] != memory[:, n + 1]).any()


def test_a_state_without_control_sum_is_the_memory_state_it_always_was():
    from obsjax.observation import MemoryState

    env, params = obsjax.make("CartPole-v1", "B", features=("age", "flag", "last-action"))
    _, state = env.reset(jax.random.PRNGKey(0), params)
    assert type(state) is MemoryState  # so a checkpoint of such a run holds what it did before


def test_previous_action_lags_one_step_and_resets_at_an_episode_start():
    env, params = obsjax.make("CartPole-v1", "B", features=("last-action",))
    assert env.feature_names == ("prev_control", "prev_decision")
    first, (obs, action, _, done, _, _) = _record(env, params, 300)
    d = env.obs_dim
    np.testing.assert_array_equal(np.asarray(first[d:]), [0, 0])
    control, decision = action
    for t in range(1, len(done)):
        expected = [0, 0] if done[t - 1] else [control[t - 1], decision[t - 1]]
        np.testing.assert_array_equal(obs[t][d:], expected)  # what the agent sees at t: the action at t - 1
    assert done.sum() >= 2 and len(set(control.tolist())) == 2 and len(set(decision.tolist())) == 2


def test_previous_action_of_a_box_is_clipped_and_scaled_and_levels_are_one_hot():
    env, params = obsjax.make("Pendulum-v0", "A", features=("last-action",))
    assert env.feature_names == ("prev_control", "prev_decision0", "prev_decision1")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    obs, *_ = env.step(jax.random.PRNGKey(1), state, (jnp.array([5.0]), jnp.array([0.25, -3.0])), params)
    np.testing.assert_allclose(np.asarray(obs[3:]), [1.0, -0.5, -1.0])  # torque 5 -> 2 -> 1; beta 0.25 -> -0.5
    env, params = obsjax.make("CartPole-v1", obsjax.observation.levels((0.0, 0.5, 1.0)), features=("last-action",))
    assert env.feature_names == ("prev_control", "prev_decision=0", "prev_decision=1", "prev_decision=2")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    obs, *_ = env.step(jax.random.PRNGKey(1), state, (jnp.int32(1), jnp.int32(2)), params)
    np.testing.assert_array_equal(np.asarray(obs[4:]), [1, 0, 0, 1])


def test_the_features_are_declared_and_everything_else_is_the_wrapped_envs():
    env, params = obsjax.make("Pendulum-v0", "B", features=FEATURES)
    plain, _ = obsjax.make("Pendulum-v0", "B")
    space = env.observation_space(params)
    assert space.shape == (len(env.obs_names),) == (3 + 2 + 2 + 2 + 2,)
    assert env.obs_names[:3] == ("cos_theta", "sin_theta", "theta_dot") and env.obs_names[3] == "age_theta"
    assert env.decision_family == plain.decision_family and env.n == plain.n == 2
    assert env.scenario.name == "B" and env.sensors.names == plain.sensors.names
    _, (obs, _, _, _, _, _) = _record(env, params, 50)
    assert np.all(obs >= np.asarray(space.low) - 1e-6) and np.all(obs <= np.asarray(space.high) + 1e-6)
    # the sensors read the observation part only: Pendulum's angle and angular velocity
    readings = env.sensors.read(jnp.asarray(obs))
    np.testing.assert_allclose(np.asarray(readings), np.asarray(plain.sensors.read(obs[:, :3])))


@pytest.mark.parametrize(
    "settings, message",
    [
        (
            {"features": ("age", "clock")},
            "unknown memory features ['clock']; valid: age, flag, last-action, control-sum",
        ),
        ({"features": ("age",), "age_max": 0}, "age_max must be >= 1"),
        ({"features": ("age", "age")}, "memory features repeated"),
    ],
)
def test_bad_features_are_refused_before_anything_is_built(settings, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        TrainConfig.create(**settings).validate()
    with pytest.raises(ValueError, match="unknown memory features"):
        obsjax.make("CartPole-v1", "B", features=("clock",))
    with pytest.raises(ValueError, match="wraps a CostlyObservation"):
        MemoryFeatures(obsjax.make("CartPole-v1")[0], ("age",))


# ---------------------------------------------------------------- the predict fill


def test_predict_fill_steps_the_last_acquired_observation_with_the_recorded_controls():
    from obsjax.observation import scenarios

    noisy_b = scenarios.skip(beta_f=0.5)  # noisy samples, so the belief differs from the truth
    env, params = obsjax.make("Pendulum-v0", noisy_b, fill="predict")
    inner, inner_params = env.unwrapped, params.env_params
    _, (seen_before, (control, _), seen, _, sampled, true) = _record(
        env, params, 150, info_keys=("sampled", "true_obs")
    )
    sampled = sampled[:, 0]
    step = jax.jit(lambda o, u: inner.step_env(jax.random.PRNGKey(0), inner.state_from_obs(o), u, inner_params)[0])
    skipped = np.flatnonzero(~np.asarray(sampled))
    assert 40 < len(skipped) < 110  # (150 steps: inside the first 200-step episode, no reset)
    for t in skipped:  # a skip shows the previous belief one step on under this step's control
        np.testing.assert_allclose(np.asarray(seen[t]), np.asarray(step(seen_before[t], control[t])), atol=1e-5)
    assert float(np.abs(np.asarray(seen)[skipped] - np.asarray(true)[skipped]).max()) > 0.05  # a belief, not the truth
    # hold would have shown the previous observation itself
    assert not np.allclose(np.asarray(seen)[skipped], np.asarray(seen_before)[skipped])


def test_predict_fill_with_exact_samples_is_the_exact_observation():
    env, params = obsjax.make("CartPole-v1", "B", fill="predict")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    for t in range(8):  # skip every step: the known model carries the exact state along
        obs, state, _, term, _, info = env.step(jax.random.PRNGKey(t), state, (jnp.int32(t % 2), jnp.int32(1)), params)
        assert not bool(info["sampled"][0]) and not bool(term)
        np.testing.assert_allclose(np.asarray(obs), np.asarray(info["true_obs"]), atol=1e-6)


def test_bad_fills_are_refused_naming_the_choices():
    with pytest.raises(ValueError, match="unknown fill 'kalmann'; valid: hold, predict, kalman"):
        obsjax.make("CartPole-v1", "B", fill="kalmann")
    with pytest.raises(ValueError, match="unknown fill"):
        TrainConfig.create(fill="kalmann").validate()
    with pytest.raises(ValueError, match="state_from_obs"):  # a height shows two positions
        obsjax.make("MountainCarContinuousVertical-v0", "B", fill="predict")


# ---------------------------------------------------------------- the Kalman fill


def _squared_errors(env_id, fill, betas, steps=300):
    """Per beta in ``betas``: each step's squared error of what the agent is shown, on the same keys."""
    env, params = obsjax.make(env_id, "A", fill=fill)
    control_space = env.control_space(params)

    def body(carry, key, beta):
        obs, state = carry
        k_act, k_env = jax.random.split(key)
        action = (control_space.sample(k_act), jnp.full(env.n, beta))
        nobs, state, _, term, trunc, info = env.step(k_env, state, action, params)
        err = jnp.where(term | trunc, jnp.nan, jnp.sum((nobs - info["true_obs"]) ** 2))
        return (nobs, state), err

    obs, state = env.reset(jax.random.PRNGKey(0), params)
    keys = jax.random.split(jax.random.PRNGKey(1), steps)
    run = jax.vmap(lambda beta: jax.lax.scan(lambda c, k: body(c, k, beta), (obs, state), keys)[1])
    return np.asarray(jax.jit(run)(jnp.asarray(betas, jnp.float32)))


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v0"])
def test_the_kalman_estimate_beats_the_raw_noisy_reading(env_id):
    (raw,) = _squared_errors(env_id, "hold", [0.8])
    filtered, exact = _squared_errors(env_id, "kalman", [0.8, 0.0])
    assert np.nanmean(filtered) < 0.1 * np.nanmean(raw)  # the same keys: the same readings, filtered
    assert np.nanmean(exact) < 1e-8  # exact readings are believed


def test_the_kalman_fill_in_b_is_exact_on_samples_and_the_prediction_between():
    kalman, params = obsjax.make("CartPole-v1", "B", fill="kalman")
    predict, _ = obsjax.make("CartPole-v1", "B", fill="predict")
    keys = jax.random.split(jax.random.PRNGKey(2), 12)
    (_, sk), (_, sp) = kalman.reset(keys[0], params), predict.reset(keys[0], params)
    for t, key in enumerate(keys[1:]):
        action = (jnp.int32(t % 2), jnp.int32(t % 3 != 0))  # a sample every third step
        ok, sk, *_, info = kalman.step(key, sk, action, params)
        op, sp, *_ = predict.step(key, sp, action, params)
        np.testing.assert_allclose(np.asarray(ok), np.asarray(op), atol=1e-5)
        if bool(info["sampled"][0]):
            np.testing.assert_allclose(np.asarray(ok), np.asarray(info["true_obs"]), atol=1e-6)


def test_the_kalman_steps_equal_a_hand_written_filter():
    from obsjax.observation.scenarios import Acquisition

    env, params = obsjax.make("Pendulum-v0", "A", fill="kalman")
    prior = jnp.asarray([np.cos(0.4), np.sin(0.4), 1.5], jnp.float32)
    P = jnp.asarray(np.diag([0.02, 0.03, 0.5]) + 0.01, jnp.float32)  # an uncertain belief
    u = jnp.asarray([0.7])
    # prediction: the mean through the dynamics, the covariance through a finite-difference Jacobian
    mean, cov = env._kalman_predict(prior, P, u, params)
    step = lambda x: np.asarray(env._predict(jnp.asarray(x, jnp.float32), u, params), np.float64)  # noqa: E731
    F = np.stack([(step(prior + h) - step(prior - h)) / 2e-3 for h in np.eye(3, dtype=np.float32) * 1e-3], 1)
    np.testing.assert_allclose(np.asarray(mean), step(prior), atol=1e-6)
    np.testing.assert_allclose(np.asarray(cov), F @ np.asarray(P) @ F.T + 1e-6 * np.eye(3), rtol=2e-2, atol=1e-4)
    # update: angle read at beta 0.5, angular velocity held (no information)
    z = jnp.asarray([np.cos(0.55), np.sin(0.55), 9.0], jnp.float32)
    got = Acquisition(z, jnp.asarray([0.5, 1.0]), jnp.asarray([True, False]), jnp.asarray(0.0))
    post, post_cov = env._kalman_update(prior, P, got, params)
    var_angle = (float(params.Q[0]) * 0.5) ** 2 / 3  # uniform noise of half-width Q beta
    J = np.array([[-np.sin(0.4)], [np.cos(0.4)], [0.0]])  # d perturb / d angle at the prior
    R = var_angle * J @ J.T + 1e8 * np.diag([0, 0, 1.0]) + 1e-8 * np.eye(3)
    K = np.asarray(P) @ np.linalg.inv(np.asarray(P) + R)
    np.testing.assert_allclose(np.asarray(post), np.asarray(prior) + K @ (np.asarray(z) - np.asarray(prior)), atol=1e-5)
    np.testing.assert_allclose(np.asarray(post_cov), (np.eye(3) - K) @ np.asarray(P), atol=1e-5)
    assert abs(float(post[2]) - 1.5) < 0.05  # the held theta_dot reading (9.0) moved nothing
