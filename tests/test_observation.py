"""Layer 2: semantics of the costly-observation layer — exact formulas, hold-last, noise statistics."""

from __future__ import annotations

import chex
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import obsjax
from obsjax import observation as ob
from obsjax.envs import cartpole, mountain_car
from tests import exact


def _mc_state(pos=-0.5, vel=0.01):
    return ob.ObsState(
        env_state=mountain_car.EnvState(position=jnp.float32(pos), velocity=jnp.float32(vel), time=0),
        held_obs=jnp.array([pos, vel], jnp.float32),
    )


def _many_steps(env, params, state, control, decision, n, seed=0):
    """Step ``n`` copies of ``state`` with different keys (vmapped, jitted)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    step = jax.jit(jax.vmap(env.step_env, in_axes=(0, None, None, None)))
    return step(keys, state, (control, decision), params)


# ---------------------------------------------------------------- exactness at beta = 0
@pytest.mark.parametrize(
    "env_id, noise",
    [(e, "uniform") for e in obsjax.ENV_IDS] + [("Pendulum-v1", "gaussian"), ("CartPole-v1", "gaussian-variance")],
)
def test_beta_zero_is_exact(env_id, noise):
    env, params = obsjax.make(env_id, ob.continuous(noise=noise))
    keys = jax.random.split(jax.random.PRNGKey(1), 64)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    control = jax.vmap(env.control_space(params).sample)(keys)
    decision = jnp.zeros((64, env.n))
    step = exact.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))  # the reading and the truth agree to the bit
    for _ in range(5):
        obs, state, r, term, trunc, info = step(keys, state, (control, decision), params)
        np.testing.assert_array_equal(np.asarray(info["final_observation"]), np.asarray(info["true_obs"]))
        keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)


# ---------------------------------------------------------------- noise statistics at beta = 1
N_DRAWS = 100_000


def test_uniform_noise_at_beta_one_is_uniform_on_minus_q_q():
    env, params = obsjax.make("MountainCarContinuous-v0", "A")
    obs, *_, info = _many_steps(env, params, _mc_state(), jnp.zeros(1), jnp.ones(2), N_DRAWS)
    noise = np.asarray(obs - info["true_obs"], np.float64)
    Q = np.asarray(params.Q, np.float64)
    np.testing.assert_allclose(Q, [0.18, 0.014], rtol=1e-6)
    for i in range(2):
        assert np.abs(noise[:, i]).max() <= Q[i] * (1 + 1e-5)
        assert stats.kstest(noise[:, i], stats.uniform(loc=-Q[i], scale=2 * Q[i]).cdf).pvalue > 1e-3
        # and not merely some symmetric distribution: the variance of U(-Q, Q) is Q^2 / 3
        np.testing.assert_allclose(noise[:, i].var(), Q[i] ** 2 / 3, rtol=0.02)
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.02  # components independent


def test_uniform_noise_scales_with_beta():
    env, params = obsjax.make("MountainCarContinuous-v0", "A")
    obs, *_, info = _many_steps(env, params, _mc_state(), jnp.zeros(1), jnp.array([0.25, 0.5]), N_DRAWS)
    noise = np.asarray(obs - info["true_obs"], np.float64)
    half_width = np.array([0.25 * 0.18, 0.5 * 0.014])
    for i in range(2):
        assert stats.kstest(noise[:, i], stats.uniform(loc=-half_width[i], scale=2 * half_width[i]).cdf).pvalue > 1e-3


@pytest.mark.parametrize("parametrization, beta", [("std", 1.0), ("std", 0.5), ("variance", 0.25)])
def test_gaussian_noise(parametrization, beta):
    env, params = obsjax.make("MountainCarContinuous-v0", ob.continuous(noise=ob.gaussian(parametrization)))
    obs, *_, info = _many_steps(env, params, _mc_state(), jnp.zeros(1), jnp.full(2, beta), N_DRAWS)
    noise = np.asarray(obs - info["true_obs"], np.float64)
    sigma = np.asarray(params.Q) * (beta if parametrization == "std" else np.sqrt(beta))
    for i in range(2):
        assert stats.kstest(noise[:, i] / sigma[i], "norm").pvalue > 1e-3


def test_pendulum_angle_sensor_noise_is_on_the_angle():
    env, params = obsjax.make("Pendulum-v1", "A")
    st = ob.ObsState(
        env_state=obsjax.envs.pendulum.EnvState(
            theta=jnp.float32(0.4), theta_dot=jnp.float32(0.5), last_u=jnp.float32(0), time=0
        ),
        held_obs=jnp.zeros(3),
    )
    obs, *_, info = _many_steps(env, params, st, jnp.zeros(1), jnp.ones(2), N_DRAWS)
    obs, true = np.asarray(obs, np.float64), np.asarray(info["true_obs"], np.float64)
    np.testing.assert_allclose(obs[:, 0] ** 2 + obs[:, 1] ** 2, 1.0, atol=1e-5)  # still on the circle
    dtheta = np.angle(np.exp(1j * (np.arctan2(obs[:, 1], obs[:, 0]) - np.arctan2(true[:, 1], true[:, 0]))))
    q = np.asarray(params.Q, np.float64)
    np.testing.assert_allclose(q, [0.2 * np.pi, 3.2], rtol=1e-6)
    assert stats.kstest(dtheta, stats.uniform(loc=-q[0], scale=2 * q[0]).cdf).pvalue > 1e-3
    assert stats.kstest(obs[:, 2] - true[:, 2], stats.uniform(loc=-q[1], scale=2 * q[1]).cdf).pvalue > 1e-3


def test_beta_is_clipped_to_bounds():
    env, params = obsjax.make("MountainCarContinuous-v0", ob.continuous(beta_bounds=(0.1, 0.6)))
    _, _, _, _, info = env.step_env(jax.random.PRNGKey(0), _mc_state(), (jnp.zeros(1), jnp.array([-3.0, 7.0])), params)
    np.testing.assert_allclose(np.asarray(info["beta"]), [0.1, 0.6])


# ---------------------------------------------------------------- hold-last
def _rollout(env, params, decisions, controls, seed=0, jit=jax.jit):
    """Step one env through ``decisions`` with auto-reset, compiled by ``jit``; return per-step outputs as NumPy."""
    key = jax.random.PRNGKey(seed)
    obs0, state = env.reset(key, params)

    def body(carry, xs):
        state, key = carry
        key, sub = jax.random.split(key)
        c, d = xs
        obs, state, r, term, trunc, info = env.step(sub, state, (c, d), params)
        return (state, key), (obs, r, term | trunc, info)

    _, out = jit(lambda carry, xs: jax.lax.scan(body, carry, xs))((state, key), (controls, decisions))
    return np.asarray(obs0), jax.tree.map(np.asarray, out)


def test_skip_holds_last_acquired_observation_across_steps_and_resets():
    env, params = obsjax.make("CartPole-v1", "B")
    T = 3000
    rng = np.random.default_rng(0)
    decisions = jnp.asarray(rng.random(T) < 0.7, jnp.int32)  # mostly skip
    controls = jnp.asarray(rng.integers(0, 2, T), jnp.int32)
    obs0, (obs, r, done, info) = _rollout(env, params, decisions, controls)
    assert done.sum() > 20  # many episode resets happened
    expected, held = [], obs0
    for t in range(T):
        if done[t]:
            held = obs[t]  # a new episode starts from its exact first observation
        elif decisions[t] == 0:
            held = info["true_obs"][t]
        expected.append(held)
        if not done[t]:
            assert bool(info["sampled"][t].all()) == (decisions[t] == 0)
    np.testing.assert_array_equal(obs, np.array(expected))
    # after a reset, skipping shows the reset observation
    t = int(np.flatnonzero(done[:-1] & (np.asarray(decisions[1:]) == 1))[0])
    np.testing.assert_array_equal(obs[t + 1], obs[t])


def test_component_skip_holds_each_component_on_its_own():
    env, params = obsjax.make("CartPole-v1", "component-skip")
    T = 2000
    rng = np.random.default_rng(1)
    decisions = jnp.asarray(rng.random((T, 4)) < np.array([0.1, 0.5, 0.8, 0.95]), jnp.int32)
    controls = jnp.asarray(rng.integers(0, 2, T), jnp.int32)
    obs0, (obs, r, done, info) = _rollout(env, params, decisions, controls)
    held = obs0.copy()
    for t in range(T):
        if done[t]:
            held = obs[t].copy()
        else:
            take = np.asarray(decisions[t]) == 0
            held[take] = info["true_obs"][t][take]
            np.testing.assert_array_equal(info["sampled"][t], take)
        np.testing.assert_array_equal(obs[t], held)
    # a component that was skipped keeps its value while another changes
    assert (np.diff(obs[:, 3], axis=0) == 0).mean() > 0.8 and (np.diff(obs[:, 0], axis=0) == 0).mean() < 0.3


def test_component_skip_on_pendulum_holds_cos_and_sin_together():
    env, params = obsjax.make("Pendulum-v1", "component-skip")
    T = 400
    decisions = jnp.tile(jnp.array([[1, 0]], jnp.int32), (T, 1))  # never refresh the angle
    controls = jnp.zeros((T, 1))
    obs0, (obs, r, done, info) = _rollout(env, params, decisions, controls)
    first = slice(0, 199)  # first episode, before the 200-step truncation
    np.testing.assert_array_equal(obs[first, :2], np.broadcast_to(obs0[:2], (199, 2)))
    np.testing.assert_array_equal(obs[first, 2], info["true_obs"][first, 2])


def test_levels_with_zero_and_infinity_equal_scenario_b():
    env_b, params_b = obsjax.make("Pendulum-v1", "B")
    env_l, params_l = obsjax.make("Pendulum-v1", ob.levels(betas=(0.0, np.inf), weights=(1.0, 0.0)))
    rng = np.random.default_rng(2)
    T = 500
    decisions = jnp.asarray(rng.integers(0, 2, T), jnp.int32)
    controls = jnp.asarray(rng.uniform(-2, 2, (T, 1)), jnp.float32)
    _, out_b = _rollout(env_b, params_b, decisions, controls, jit=exact.jit)  # two programs, agreeing to the bit
    _, out_l = _rollout(env_l, params_l, decisions, controls, jit=exact.jit)
    for a, b in zip(jax.tree.leaves(out_b), jax.tree.leaves(out_l)):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------- fixed schedules (sweep baselines)
def _no_decisions(T):
    return jnp.zeros((T, 0), jnp.float32)


def test_periodic_samples_every_kth_step_of_each_episode_and_holds_between():
    env, params = obsjax.make("CartPole-v1", "periodic")
    params = params.replace(schedule=jnp.asarray(3.0))
    T = 1500
    controls = jnp.asarray(np.random.default_rng(3).integers(0, 2, T), jnp.int32)
    obs0, (obs, r, done, info) = _rollout(env, params, _no_decisions(T), controls)
    assert done.sum() > 20
    held, t_in_episode = obs0, 0
    for t in range(T):
        t_in_episode += 1
        take = t_in_episode % 3 == 0
        assert bool(info["sampled"][t].all()) == take and bool(info["sampled"][t].any()) == take
        assert float(info["obs_cost"][t]) == pytest.approx(float(params.kappa) * take)
        if done[t]:
            held, t_in_episode = obs[t], 0
        elif take:
            held = info["true_obs"][t]
        np.testing.assert_array_equal(obs[t], held)


def test_random_skip_rate_is_the_schedule_and_equals_b_with_those_decisions():
    env, params = obsjax.make("CartPole-v1", "random-skip")
    T = 4000
    controls = jnp.asarray(np.random.default_rng(4).integers(0, 2, T), jnp.int32)
    for p_skip in (0.2, 0.75):
        _, (obs, r, done, info) = _rollout(
            env, params.replace(schedule=jnp.asarray(p_skip)), _no_decisions(T), controls
        )
        taken = info["sampled"][:, 0]
        # binomial: 4000 draws, std of the rate ~0.007
        assert abs(1 - taken.mean() - p_skip) < 0.03
        # what it saw is exactly Scenario B's hold-last under the same take/skip sequence
        env_b, params_b = obsjax.make("CartPole-v1", "B")
        _, (obs_b, _, _, info_b) = _rollout(env_b, params_b, jnp.asarray(~taken, jnp.int32), controls)
        np.testing.assert_array_equal(obs, obs_b)
        np.testing.assert_array_equal(info["sampled"], info_b["sampled"])


def test_fixed_beta_is_scenario_a_at_that_beta():
    env, params = obsjax.make("MountainCarContinuous-v0", "fixed-beta")
    env_a, params_a = obsjax.make("MountainCarContinuous-v0", "A")
    T = 300
    controls = jnp.asarray(np.random.default_rng(5).uniform(-1, 1, (T, 1)), jnp.float32)
    _, (obs, r, done, info) = _rollout(env, params.replace(schedule=jnp.asarray(0.3)), _no_decisions(T), controls)
    _, (obs_a, r_a, _, info_a) = _rollout(env_a, params_a, jnp.full((T, 2), 0.3, jnp.float32), controls)
    np.testing.assert_allclose(obs, obs_a, atol=1e-6)
    np.testing.assert_allclose(r, r_a, atol=1e-6)
    np.testing.assert_allclose(info["beta"], 0.3, atol=1e-7)
    assert np.abs(obs - info["true_obs"]).max() > 0  # noise was applied


@pytest.mark.parametrize(
    "env_id, delta, max_gap", [("CartPole-v1", 0.5, None), ("Pendulum-v0", 0.2, None), ("CartPole-v1", 1.0, 6)]
)
def test_send_on_delta_samples_when_a_component_has_moved_more_than_delta_q_from_the_held_one(env_id, delta, max_gap):
    """A plain-Python replay of the rule on a random rollout: exact sample iff some component j of
    the true observation is more than delta Q_i(j) from the held one (Pendulum: cos and sin in
    units of the angle's Q), or (with ``max_gap`` K) on the K-th step since the last sample; hold
    otherwise, kappa per sample; the held one and the count reset with the episode."""
    from obsjax.agents import TrainConfig
    from obsjax.experiment import build_env

    # as the commands build it: by name, its threshold the schedule and its bound the config's max_gap
    env, params = build_env(TrainConfig(env=env_id, scenario="send-on-delta", schedule=delta, max_gap=max_gap))
    T = 1500
    rng = np.random.default_rng(6)
    controls = (
        jnp.asarray(rng.integers(0, 2, T), jnp.int32)
        if env_id.startswith("CartPole")
        else jnp.asarray(rng.uniform(-2, 2, (T, 1)), jnp.float32)
    )
    obs0, (obs, r, done, info) = _rollout(env, params, _no_decisions(T), controls)
    q = np.asarray(params.Q)[list(env.sensors.obs_index)]
    held, takes, since = np.asarray(obs0), 0, 0
    for t in range(T):
        true = np.asarray(info["true_obs"][t])
        take = bool(np.any(np.abs(true - held) > delta * q)) or (max_gap is not None and since + 1 >= max_gap)
        takes += take
        since = 0 if take or done[t] else since + 1
        assert bool(info["sampled"][t].all()) == take and bool(info["sampled"][t].any()) == take
        assert float(info["obs_cost"][t]) == pytest.approx(float(params.kappa) * take)
        if done[t]:
            held = np.asarray(obs[t])
        elif take:
            held = true
        np.testing.assert_array_equal(np.asarray(obs[t]), held)
    assert 0.02 * T < takes < 0.9 * T  # the rule both took and held
    with pytest.raises(ValueError, match="max_gap must be a whole number >= 1 or None, got 0"):
        ob.send_on_delta(1.0, 0)
    with pytest.raises(ValueError, match="schedule, noise, timer_max and max_gap apply to a scenario given by name"):
        ob.scenarios.get_scenario(ob.send_on_delta(1.0), max_gap=3)


def test_schedules_take_no_decision_and_check_their_setting():
    for name in ob.SCHEDULES:
        env, params = obsjax.make("CartPole-v1", name)
        assert env.decision_space(params).shape == (0,)
        assert params.schedule.shape == ()
    with pytest.raises(ValueError, match="p_skip must lie in"):
        ob.random_skip(1.5)
    with pytest.raises(ValueError, match="every must lie in"):
        ob.periodic(0)
    with pytest.raises(ValueError, match="only to the fixed schedules"):
        ob.scenarios.get_scenario("B", 0.5)


# ---------------------------------------------------------------- shaped rewards
SCENARIO_CASES = ["none", "A", "B", "levels", "component-skip"]


def _expected_cost(scenario, decision, params, info):
    kappa = float(params.kappa)
    d = np.asarray(decision)
    if scenario == "none":
        return 0.0
    if scenario == "A":
        return -kappa * np.clip(d, 0, 1).mean()  # r + kappa_A mean(beta), eq. 10
    if scenario == "B":
        return kappa * (d == 0)  # r + kappa_B g, g = -1 when sampled (A.2)
    if scenario == "levels":
        return kappa * np.asarray(params.level_weight)[d]
    return kappa * (d == 0).mean()


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v0", "MountainCarContinuous-v0"])
@pytest.mark.parametrize("scenario", SCENARIO_CASES)
def test_shaped_reward_formula_and_task_reward(env_id, scenario):
    env, params = obsjax.make(env_id, scenario, kappa=0.3)
    base, base_params = obsjax.make(env_id)
    key = jax.random.PRNGKey(5)
    _, state = env.reset(key, params)
    step = jax.jit(env.step_env)
    space = env.action_space(params)
    for _ in range(30):
        key, k_act, k_step = jax.random.split(key, 3)
        control, decision = space.sample(k_act)
        if scenario == "A":
            decision = decision * 1.4 - 0.2  # also outside [0, 1], so clipping is exercised
        obs, new_state, r, term, info = step(k_step, state, (control, decision), params)
        _, _, r_task, _, _ = base.step_env(k_step, state.env_state, control, base_params)
        assert float(info["task_reward"]) == pytest.approx(float(r_task), abs=1e-6)
        cost = _expected_cost(scenario, decision, params, info)
        assert float(info["obs_cost"]) == pytest.approx(cost, abs=1e-6)
        assert float(r) == pytest.approx(float(r_task) - cost, abs=1e-5)
        state = new_state


def test_paper_kappas_and_cost_signs():
    _, p = obsjax.make("CartPole-v1", "A")
    assert float(p.kappa) == pytest.approx(0.2)
    _, p = obsjax.make("CartPole-v1", "B")
    assert float(p.kappa) == pytest.approx(0.04)
    _, p = obsjax.make("MountainCarContinuous-v0", "A")
    assert float(p.kappa) == pytest.approx(5e-6)
    _, p = obsjax.make("MountainCarContinuous-v0", "B")
    assert float(p.kappa) == pytest.approx(0.5)
    _, p = obsjax.make("Pendulum-v0", "B")
    assert float(p.kappa) == pytest.approx(0.2)
    np.testing.assert_allclose(obsjax.make("MountainCarContinuousVertical-v0", "A")[1].Q, [0.09, 0.014], rtol=1e-6)


def test_additive_and_awgn_costs():
    def c(beta):
        return jnp.array([2.0, 3.0]) * (1.0 - beta)

    env, params = obsjax.make("MountainCarContinuous-v0", ob.continuous(cost=ob.additive(c)), lambda_=0.5)
    beta = jnp.array([0.2, 0.6])
    _, _, r, _, info = env.step_env(jax.random.PRNGKey(0), _mc_state(), (jnp.zeros(1), beta), params)
    assert float(info["obs_cost"]) == pytest.approx(0.5 * (2 * 0.8 + 3 * 0.4), rel=1e-6)
    awgn = ob.continuous(noise=ob.gaussian("variance"), cost=ob.awgn_power(noise_power=2.0, beta_min=0.01))
    env, params = obsjax.make("MountainCarContinuous-v0", awgn, lambda_=0.1)
    _, _, r, _, info = env.step_env(jax.random.PRNGKey(0), _mc_state(), (jnp.zeros(1), jnp.array([0.5, 0.0])), params)
    # P_x = P_v / beta: 2 / 0.5 = 4, and 2 / beta_min = 200 for a noiseless reading
    assert float(info["obs_cost"]) == pytest.approx(0.1 * (4.0 + 200.0), rel=1e-6)
    assert float(info["task_reward"]) - float(r) == pytest.approx(float(info["obs_cost"]), rel=1e-6)


# ---------------------------------------------------------------- jit, vmap, retracing
def test_vmap_over_4096_envs_equals_a_plain_loop():
    env, params = obsjax.make("CartPole-v1", "component-skip")
    n = 4096
    keys = jax.random.split(jax.random.PRNGKey(7), n)
    space = env.action_space(params)
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    obs, state = reset(keys, params)
    next_keys = jax.jit(jax.vmap(lambda k: jax.random.split(k)[0]))
    sample = jax.jit(jax.vmap(space.sample))
    outs = []
    actions_seq = []
    for _ in range(20):
        keys = next_keys(keys)
        actions = sample(keys)
        obs, state, r, term, trunc, info = step(keys, state, actions, params)
        outs.append((obs, r, term, trunc, info["sampled"]))
        actions_seq.append((keys, actions))
    # a plain Python loop over the first few envs, without jit
    with jax.disable_jit():
        for i in range(3):
            o, s = env.reset(jax.random.split(jax.random.PRNGKey(7), n)[i], params)
            for t in range(20):
                k, a = actions_seq[t]
                o, s, r, term, trunc, info = env.step(k[i], s, (a[0][i], a[1][i]), params)
                exp = outs[t]
                np.testing.assert_allclose(np.asarray(o), np.asarray(exp[0][i]), atol=1e-6)
                assert float(r) == pytest.approx(float(exp[1][i]), abs=1e-6)
                assert bool(term) == bool(exp[2][i]) and bool(trunc) == bool(exp[3][i])
                np.testing.assert_array_equal(np.asarray(info["sampled"]), np.asarray(exp[4][i]))


def test_vmap_over_a_grid_of_kappa_and_q():
    env, params = obsjax.make("MountainCarContinuous-v0", "A")
    kappas = jnp.array([0.0, 1.0, 2.0])
    grid = params.replace(kappa=kappas, Q=jnp.stack([params.Q] * 3))
    axes = jax.tree.map(lambda _: None, params).replace(kappa=0, Q=0)
    step = jax.vmap(env.step_env, in_axes=(None, None, None, axes))
    beta = jnp.array([0.5, 1.0])
    _, _, r, _, info = step(jax.random.PRNGKey(0), _mc_state(), (jnp.zeros(1), beta), grid)
    np.testing.assert_allclose(np.asarray(info["obs_cost"]), -np.asarray(kappas) * 0.75, rtol=1e-6)


def test_repeated_steps_do_not_retrace():
    env, params = obsjax.make("Pendulum-v1", "A")

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(key, state, action, params):
        return env.step(key, state, action, params)

    chex.clear_trace_counter()
    key = jax.random.PRNGKey(0)
    _, state = env.reset(key, params)
    for i in range(5):
        _, state, *_ = step(
            jax.random.fold_in(key, i), state, (jnp.ones(1), jnp.full(2, 0.1 * i)), params.replace(kappa=jnp.float32(i))
        )


# ---------------------------------------------------------------- foreign gymnax environment
def test_wraps_gymnax_acrobot():
    base, base_params = gymnax.make("Acrobot-v1")
    for scenario in ["A", "B", "component-skip"]:
        env = ob.CostlyObservation(base, scenario, Q=np.full(6, 0.1), kappa=0.1, env_params=base_params)
        params = env.default_params
        assert env.n == 6
        decisions = {
            "A": jnp.zeros((300, 6)),
            "B": jnp.ones(300, jnp.int32),
            "component-skip": jnp.ones((300, 6), jnp.int32),
        }[scenario]
        obs0, (obs, r, done, info) = _rollout(env, params, decisions, jnp.ones(300, jnp.int32))
        if scenario == "A":  # beta = 0: exact
            np.testing.assert_array_equal(obs[~done], info["true_obs"][~done])
            np.testing.assert_allclose(r, info["task_reward"], atol=1e-7)
        else:  # always skip: the first observation is held throughout the first episode
            first_done = int(np.flatnonzero(done)[0]) if done.any() else len(done)
            np.testing.assert_array_equal(obs[:first_done], np.broadcast_to(obs0, obs[:first_done].shape))
            assert not info["sampled"][:first_done].any()


# ---------------------------------------------------------------- construction and input checks
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(kappa=-0.1), "kappa must be finite and >= 0"),
        (dict(lambda_=-1.0), "lambda_ must be finite and >= 0"),
        (dict(Q=[0.1, -0.2]), "Q must be finite and >= 0"),
        (dict(Q=[0.1, 0.2, 0.3]), r"Q must have one entry per sensor \['position', 'velocity'\]"),
        (dict(Q=[0.1, np.nan]), "Q must be finite"),
    ],
)
def test_bad_coefficients_raise_at_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        obsjax.make("MountainCarContinuous-v0", "A", **kwargs)


def test_bad_configuration_raises():
    with pytest.raises(ValueError, match=r"unknown scenario 'C'; valid scenarios: none, A, B, levels, component-skip"):
        obsjax.make("CartPole-v1", "C")
    with pytest.raises(ValueError, match=r"beta_bounds\[1\] must lie in \[0, 1\]"):
        ob.continuous(beta_bounds=(0.0, 1.5))
    with pytest.raises(ValueError, match=r"beta_bounds\[0\] must lie in \[0, 1\]"):
        ob.continuous(beta_bounds=(-0.1, 1.0))
    with pytest.raises(ValueError, match="low <= high"):
        ob.continuous(beta_bounds=(0.8, 0.2))
    with pytest.raises(ValueError, match="beta_f must lie in"):
        ob.skip(beta_f=2.0)
    with pytest.raises(ValueError, match="level betas"):
        ob.levels(betas=(0.0, -1.0), weights=(1.0, 0.0))
    with pytest.raises(ValueError, match="matching 1-D betas and weights"):
        ob.levels(betas=(0.0, 1.0), weights=(1.0,))
    with pytest.raises(ValueError, match="unknown noise model 'laplace'; valid: uniform, gaussian"):
        ob.continuous(noise="laplace")
    with pytest.raises(ValueError, match="unknown overrides"):
        obsjax.make("CartPole-v1", "A", kapa=0.1)
    env, _ = obsjax.make("CartPole-v1", "A")
    with pytest.raises(ValueError, match="unknown coefficients"):
        env.make_params(Qs=1)


@pytest.mark.parametrize(
    "scenario, bad",
    [
        ("A", jnp.zeros(3)),
        ("A", jnp.zeros(())),
        ("B", jnp.zeros(2, jnp.int32)),
        ("component-skip", jnp.zeros(3, jnp.int32)),
    ],
)
def test_wrongly_shaped_decision_raises_at_trace_time(scenario, bad):
    env, params = obsjax.make("MountainCarContinuous-v0", scenario)
    with pytest.raises(ValueError, match="expects a decision of shape"):
        jax.jit(env.step)(
            jax.random.PRNGKey(0), env.reset(jax.random.PRNGKey(0), params)[1], (jnp.zeros(1), bad), params
        )
    with pytest.raises(ValueError, match="action pair"):
        env.step(jax.random.PRNGKey(0), env.reset(jax.random.PRNGKey(0), params)[1], jnp.zeros(1), params)


def test_action_space_describes_both_parts():
    env, params = obsjax.make("CartPole-v1", "A")
    space = env.action_space(params)
    assert isinstance(space.spaces[0], gymnax.environments.spaces.Discrete) and space.spaces[0].n == 2
    assert space.spaces[1].shape == (4,)
    env, params = obsjax.make("Pendulum-v1", "component-skip")
    assert env.decision_space(params).shape == (2,)  # two sensors: angle, angular velocity
    env, params = obsjax.make("MountainCarContinuous-v0", "levels")
    assert env.decision_space(params).n == 3


def test_cartpole_state_fields():
    env, params = obsjax.make("CartPole-v1")
    _, s = env.reset(jax.random.PRNGKey(0), params)
    assert isinstance(s, cartpole.EnvState) and {"x", "x_dot", "theta", "theta_dot", "time"} <= set(vars(s))


def test_pendulum_components_preset_puts_noise_on_each_observed_component():
    """A.2's other reading: Q = 0.1 and 0.2 of each observation's range, on cos, sin and theta_dot."""
    from obsjax.agents import TrainConfig
    from obsjax.experiment import build_env

    env, params = build_env(TrainConfig(env="Pendulum-v0", scenario="A", sensor_preset="components"))
    assert env.sensors.names == ("cos_theta", "sin_theta", "theta_dot")
    np.testing.assert_allclose(np.asarray(params.Q), [0.2, 0.2, 3.2], rtol=1e-6)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    step = jax.vmap(env.step, in_axes=(0, None, None, None))
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)
    seen, _, _, _, _, info = step(keys, state, (jnp.array([0.0]), jnp.array([1.0, 0.0, 0.0])), params)
    delta = np.asarray(seen - info["true_obs"])
    assert np.all(delta[:, 1:] == 0.0)  # only cos theta is read with noise
    assert np.abs(delta[:, 0]).max() <= 0.2 + 1e-6 and np.abs(delta[:, 0]).max() > 0.19  # U(-0.2, 0.2)
    assert abs(delta[:, 0].mean()) < 0.01
    default, dparams = build_env(TrainConfig(env="Pendulum-v0", scenario="A"))
    assert default.sensors.names == ("theta", "theta_dot")  # the default reading is unchanged
    with pytest.raises(ValueError, match="unknown sensor preset 'components' for CartPole-v1"):
        TrainConfig(env="CartPole-v1", sensor_preset="components").validate()
