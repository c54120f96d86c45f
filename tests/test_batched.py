"""The batched stepping path (``obsjax.envs.batched``): same transitions, same distributions, other draws."""

from __future__ import annotations

import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.wrappers import LogWrapper
from scipy import stats

import obsjax
from obsjax.agents.acting import act_and_step
from obsjax.agents.config import TrainConfig
from obsjax.envs import cartpole
from obsjax.envs.batched import (
    LARGE_BATCH,
    RESET_POOL_DIVISOR,
    Uniforms,
    batch_step,
    default_reset_pool,
    draws_per_step,
    pooled_resets_from,
    reset_draws,
    reset_pool_divisor,
    reset_pool_size,
    reset_states,
    step_uses_key,
)
from obsjax.experiment import build_trainer
from obsjax.observation import CostlyObservation
from obsjax.observation.noise import NoiseModel
from obsjax.observation.scenarios import continuous, random_skip

N = 4096


def _cartpole_states(n, x):
    """``n`` CartPole states at position ``x`` (|x| > 2.4 terminates on the next step)."""
    z = jnp.zeros(n, jnp.float32)
    return cartpole.EnvState(x=jnp.asarray(x, jnp.float32), x_dot=z, theta=z, theta_dot=z, time=jnp.zeros(n, jnp.int32))


@pytest.mark.parametrize(
    "ending, pool", [(100, N // 16), (N, N // 16), (100, None)],
    ids=["from-the-pool", "more-than-the-pool", "cartpoles-own-draws"],
)  # fmt: skip
def test_every_new_episode_starts_from_its_own_draw_of_the_reset_distribution(ending, pool):
    """``ending`` envs end their episode in one step: with 100 (< a pool of N // 16) they take pool
    states, with all N the step draws one per env, and so it does always by CartPole's own default
    (``reset_pool_divisor`` 1: no pool). Either way each new episode's start is its own (no two
    alike) and uniform on [-0.05, 0.05]^4, as CartPole's reset draws it; the others go on."""
    env = cartpole.CartPole()
    params = env.default_params
    assert reset_pool_divisor(env) == 1 and default_reset_pool(N, reset_pool_divisor(env)) == N
    assert pool is None or ending < default_reset_pool(N) == pool or ending == N
    x = jnp.where(jnp.arange(N) < ending, 2.45, 0.0)
    step = jax.jit(
        lambda k: batch_step(env, k, _cartpole_states(N, x), jnp.ones(N, jnp.int32), params, reset_pool=pool)
    )
    starts = []
    for seed in range(8 if ending < N else 1):
        obs, state, _, term, trunc, info = step(jax.random.PRNGKey(seed))
        assert np.array_equal(np.asarray(term), np.arange(N) < ending) and not np.any(trunc)
        kept = np.asarray(info["final_observation"])[ending:]
        np.testing.assert_array_equal(np.asarray(obs)[ending:], kept)  # the others step on
        fresh = np.asarray(obs)[:ending]
        assert len(np.unique(fresh, axis=0)) == ending  # no two episodes share a start
        assert np.all(np.asarray(state.time)[:ending] == 0)
        starts.append(fresh)
    starts = np.concatenate(starts)
    assert np.all(np.abs(starts) <= 0.05)
    for column in starts.T:  # each component uniform on [-0.05, 0.05]
        assert stats.kstest(column, stats.uniform(-0.05, 0.1).cdf).pvalue > 1e-3
    np.testing.assert_allclose(starts.mean(0), 0.0, atol=4 * 0.1 / np.sqrt(12 * len(starts)))


@pytest.mark.parametrize(
    "make", [("CartPole-v1", None), ("Pendulum-v0", "B"), ("MountainCarContinuous-v0", "A"),
             ("MountainCarContinuousVertical-v0", None), ("CartPole-v1", "A", ("age", "flag"))],
    ids=["cartpole", "pendulum-B", "mountaincar-A", "vertical", "cartpole-A-memory"],
)  # fmt: skip
def test_reset_states_from_numbers_drawn_ahead_have_the_keys_distribution(make):
    """Every env of ours, wrapped or not, resets from numbers drawn ahead: 8192 starts drawn so and
    8192 from a key each (gymnax's ``reset``) agree in distribution, component by component (two-sample
    KS), with as many distinct values; a wrong count is refused."""
    env, params = obsjax.make(*make[:2], **({"features": make[2]} if len(make) > 2 else {}))
    k = reset_draws(env)
    assert k == {"CartPole-v1": 4, "Pendulum-v0": 2}.get(make[0], 1)
    n = 8192
    ahead = reset_states(env, jax.random.PRNGKey(1), params, jnp.ones(n, bool))  # more than the pool: one each
    by_key = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(2), n), params)
    for a, b in zip(jax.tree.leaves(ahead), jax.tree.leaves(by_key), strict=True):
        a, b = np.asarray(a).reshape(n, -1), np.asarray(b).reshape(n, -1)
        for i in range(a.shape[1]):
            if np.ptp(b[:, i]) == 0:  # a constant of the reset (velocity 0, time 0, features)
                np.testing.assert_array_equal(a[:, i], b[:, i])
            else:
                assert len(np.unique(a[:, i])) > 0.97 * len(np.unique(b[:, i]))  # (a height's float32s collide)
                assert a[:, i].min() >= b[:, i].min() - 1e-3 and a[:, i].max() <= b[:, i].max() + 1e-3
                assert stats.ks_2samp(a[:, i], b[:, i]).pvalue > 1e-3
    with pytest.raises(ValueError, match=rf"numbers drawn ahead have shape \({k + 1},\), this draw needs \({k},\)"):
        env.reset_env(Uniforms(jnp.zeros(k + 1)), params)
    assert reset_draws(gymnax.make("CartPole-v1")[0]) is None
    assert reset_draws(CostlyObservation(gymnax.make("CartPole-v1")[0], "B")) is None  # a key, as gymnax's takes


def close(x, y):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("scenario", [None, "B", "A"])
def test_batched_and_per_env_steps_agree_on_everything_that_is_not_random(scenario):
    """From the same states with the same actions: the same rewards, ends and final observations
    (noise aside, in A), and the same next state for every env whose episode goes on (to the last
    bit XLA may round differently in two differently fused programs)."""
    env, params = obsjax.make("CartPole-v1", scenario)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), 256), params)
    space = env.action_space(params)
    per_env = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))  # both compiled: eager ops round otherwise
    batched = jax.jit(lambda k, s, a: batch_step(env, k, s, a, params))
    key = jax.random.PRNGKey(1)
    for _ in range(40):
        key, k_act, k_a, k_b = jax.random.split(key, 4)
        actions = jax.vmap(space.sample)(jax.random.split(k_act, 256))
        a = per_env(jax.random.split(k_a, 256), state, actions, params)
        b = batched(k_b, state, actions)
        for i in (2, 3, 4):  # reward, terminated, truncated
            np.testing.assert_array_equal(np.asarray(a[i]), np.asarray(b[i]))
        going_on = ~np.asarray(a[3] | a[4])
        if scenario != "A":  # A's readings are noisy: other keys, other noise
            close(a[5]["final_observation"], b[5]["final_observation"])
            close(np.asarray(a[0])[going_on], np.asarray(b[0])[going_on])
        true_a = a[5].get("true_obs", a[5]["final_observation"])
        true_b = b[5].get("true_obs", b[5]["final_observation"])
        close(true_a, true_b)
        state = b[1]
    assert not step_uses_key(obsjax.make("CartPole-v1", "B")[0]) and step_uses_key(obsjax.make("CartPole-v1", "A")[0])


@pytest.mark.parametrize(
    "env_id, auto_reset", [("Pendulum-v0", False), ("Pendulum-v0", True), ("CartPole-v1", True)],
    ids=["keys", "drawn-ahead", "drawn-ahead-four-from-three-words"],
)  # fmt: skip
def test_batched_noise_keeps_its_distribution(env_id, auto_reset):
    """Scenario A's readings stepped batched: (reading - truth) / (Q beta) is uniform on [-1, 1] per
    sensor, whether each env draws from its key (no reset: evaluation) or the batch's numbers are
    drawn ahead in one call (training's auto-reset step; CartPole's four sensors take their four
    numbers from three words, ``random_bits.packed_uniform``); and the sensors' draws are independent."""
    env, params = obsjax.make(env_id, "A")
    assert draws_per_step(env) == env.n == {"Pendulum-v0": 2, "CartPole-v1": 4}[env_id]
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), N), params)
    beta = jnp.full((N, env.n), 0.5)
    control = jnp.zeros((N, 1)) if env_id == "Pendulum-v0" else jnp.zeros(N, jnp.int32)
    step = jax.jit(lambda k: batch_step(env, k, state, (control, beta), params, auto_reset=auto_reset))
    seen, _, _, _, _, info = step(jax.random.PRNGKey(3))
    names = {"Pendulum-v0": ("theta", "theta_dot"), "CartPole-v1": cartpole.CartPole.obs_names}
    assert env.sensors.names == names[env_id]
    readings = np.asarray(jax.vmap(env.sensors.read)(seen))
    truth = np.asarray(jax.vmap(env.sensors.read)(info["final_observation"] if auto_reset else info["true_obs"]))
    if auto_reset:  # no episode ends in one step from its start: every env's reading is of this step
        assert not np.any(np.asarray(info["terminated"]) | np.asarray(info["truncated"]))
        truth = np.asarray(jax.vmap(env.sensors.read)(info["true_obs"]))
    delta = (readings - truth).astype(np.float64)
    if env_id == "Pendulum-v0":
        delta[:, 0] = (delta[:, 0] + np.pi) % (2 * np.pi) - np.pi  # the angle, read back from cos and sin
    scaled = delta / (np.asarray(params.Q) * 0.5)
    for column in scaled.T:
        assert stats.kstest(column, stats.uniform(-1, 2).cdf).pvalue > 1e-3
    corr = np.corrcoef(scaled.T)
    assert np.all(np.abs(corr[np.triu_indices(env.n, 1)]) < 4 / np.sqrt(N))
    for column in scaled.T:
        assert len(np.unique(column)) > 0.99 * N  # each env its own draw


def test_numbers_drawn_ahead_map_to_the_noise_as_the_formulas_say():
    """Handed ``Uniforms`` u, Scenario A reads o + Q beta u (uniform noise) or o + Q beta sqrt(2)
    erfinv(u) (Gaussian); a random skip skips exactly when (u + 1) / 2 < p; a key still draws."""
    u = jnp.asarray([-1.0, -0.5, 0.25, 0.999], jnp.float32)
    beta = jnp.asarray([0.2, 0.4, 0.6, 1.0], jnp.float32)
    above_minus_one = jnp.maximum(u, np.nextafter(np.float32(-1.0), np.float32(0.0)))
    for noise, formula in (("uniform", u), ("gaussian", np.sqrt(2) * jax.scipy.special.erfinv(above_minus_one))):
        env, params = obsjax.make("CartPole-v1", continuous(noise=noise))
        _, state = env.reset(jax.random.PRNGKey(0), params)
        seen, _, _, _, info = env.step_env(Uniforms(u), state, (jnp.int32(1), beta), params)
        expected = info["true_obs"] + params.Q * beta * formula
        assert np.all(np.isfinite(np.asarray(seen)))
        np.testing.assert_allclose(np.asarray(seen), np.asarray(expected), rtol=1e-5, atol=1e-6)
    env, params = obsjax.make("CartPole-v1", random_skip(0.3))
    _, state = env.reset(jax.random.PRNGKey(0), params)
    assert draws_per_step(env) == 1
    for value, taken in ((-0.5, False), (-0.41, False), (-0.39, True), (0.9, True)):  # skip iff u < -0.4
        got = env.step_env(Uniforms(jnp.asarray([value], jnp.float32)), state, (jnp.int32(0), jnp.zeros(0)), params)
        assert bool(np.all(np.asarray(got[4]["sampled"]))) == taken, value


def test_what_takes_numbers_drawn_ahead_and_what_refuses_them():
    """Only a scenario that draws, with a noise model that maps uniforms, over an env that draws
    nothing, takes them; the wrong count or a key-only scenario is refused by name."""
    cartpole_a, params = obsjax.make("CartPole-v1", "A")
    assert draws_per_step(cartpole_a) == 4
    assert draws_per_step(obsjax.make("CartPole-v1", "B")[0]) is None  # an exact sample draws nothing
    assert draws_per_step(obsjax.make("CartPole-v1", "A", features=("age",))[0]) == 4  # through the memory wrapper
    assert draws_per_step(object()) is None  # anything that does not say takes a key
    by_key = NoiseModel("by-key", lambda key, beta, Q: Q * beta * jax.random.uniform(key, beta.shape))
    assert draws_per_step(CostlyObservation(cartpole.CartPole(), continuous(noise=by_key))) is None
    assert draws_per_step(CostlyObservation(gymnax.make("CartPole-v1")[0], "A")) is None  # gymnax's may draw
    _, state = cartpole_a.reset(jax.random.PRNGKey(0), params)
    action = (jnp.int32(1), jnp.full(4, 0.5))
    with pytest.raises(ValueError, match=r"numbers drawn ahead have shape \(3,\), this draw needs \(4,\)"):
        cartpole_a.step_env(Uniforms(jnp.zeros(3)), state, action, params)
    key_only = CostlyObservation(cartpole.CartPole(), continuous(noise=by_key))
    with pytest.raises(ValueError, match="scenario 'A' takes a key, not numbers drawn ahead"):
        key_only.step_env(Uniforms(jnp.zeros(4)), state, action, key_only.default_params)


def test_without_auto_reset_batched_steps_as_the_per_env_keys_would():
    """Evaluation's step (no reset): an env that draws gets split(key, N), gymnax's keys, so
    evaluation is bit for bit what it was with a key per env."""
    env, params = obsjax.make("CartPole-v1", "A")
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(jax.random.PRNGKey(0), 64), params)
    act = lambda carry, o, k: (carry, (jnp.ones(64, jnp.int32), jnp.full((64, 4), 0.3)), None)  # noqa: E731
    key = jax.random.PRNGKey(5)
    # each side one program (eager, each op would compile on its own)
    per_env = jax.jit(lambda o, s, k: act_and_step(env, params, act, (), o, s, k, jax.random.split(k, 64),
                                                   auto_reset=False)[2])(obs, state, key)  # fmt: skip
    batched = jax.jit(lambda o, s, k: act_and_step(env, params, act, (), o, s, k, k, auto_reset=False,
                                                   stepping="batched")[2])(obs, state, key)  # fmt: skip
    for x, y in zip(jax.tree.leaves(per_env), jax.tree.leaves(batched), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_under_vmap_each_lane_steps_as_it_would_alone():
    """vmapped over seeds (the pool's ``cond`` becomes a select), each lane equals its own batch_step."""
    env = cartpole.CartPole()
    params = env.default_params
    n = 64
    x = jnp.stack([jnp.where(jnp.arange(n) < 2, 2.45, 0.0), jnp.full(n, 2.45)])  # lane 0 pooled, lane 1 every env
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    actions = jnp.ones(n, jnp.int32)
    step = jax.jit(lambda k, x: batch_step(env, k, _cartpole_states(n, x), actions, params))  # jitted, not eager
    lanes = jax.jit(jax.vmap(step))(keys, x)
    for i in range(2):
        alone = step(keys[i], x[i])
        for lane, one in zip(jax.tree.leaves(lanes), jax.tree.leaves(alone), strict=True):
            np.testing.assert_array_equal(np.asarray(lane)[i], np.asarray(one))


def test_a_wrapper_that_works_in_step_is_stepped_per_env_not_bypassed():
    env = LogWrapper(gymnax.make("CartPole-v1")[0])
    params = env._env.default_params
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), 8), params)
    act = lambda carry, o, k: (carry, jnp.ones(8, jnp.int32), None)  # noqa: E731
    key = jax.random.PRNGKey(1)
    step = act_and_step(env, params, act, (), obs, state, key, key, stepping="batched")[2]
    assert np.all(np.asarray(step.env_state.episode_lengths) == 1)  # LogWrapper's own bookkeeping ran


def test_each_env_declares_its_reset_pool_and_the_wrappers_pass_it_on():
    """CartPole and Mountain Car draw every env's reset state each batched step (cheaper than a
    pool's gathers, docs/benchmarks.md), Pendulum keeps a pool of one per 16 envs (its reset's cos
    and sin cost more than the gathers); a wrapped env resets as its inner env does."""
    for env_id, divisor in [("CartPole-v1", 1), ("MountainCarContinuous-v0", 1), ("Pendulum-v0", RESET_POOL_DIVISOR)]:
        for scenario in ("none", "B", "A"):
            assert reset_pool_divisor(obsjax.make(env_id, scenario)[0]) == divisor
    with pytest.raises(ValueError, match="reset_pool_divisor must be >= 1, got 0"):
        reset_pool_divisor(type("Env", (), {"reset_pool_divisor": 0})())


def test_scenario_a_pools_its_resets_from_a_large_batch_on():
    """Scenario A declares ``pooled_resets_from`` (from LARGE_BATCH envs its resets come from the
    default pool, over any env: faster there, docs/benchmarks.md); other scenarios and smaller batches
    keep the env's divisor. ``reset_states`` with no pool given takes that size: at LARGE_BATCH
    envs CartPole A's resets equal those of the explicit pool, and not those of a draw for every env."""
    for env_id in ("CartPole-v1", "MountainCarContinuous-v0", "Pendulum-v0"):
        a, b = obsjax.make(env_id, "A")[0], obsjax.make(env_id, "B")[0]
        assert pooled_resets_from(a) == LARGE_BATCH and pooled_resets_from(b) is None
        assert reset_pool_size(a, LARGE_BATCH) == LARGE_BATCH // RESET_POOL_DIVISOR
        assert reset_pool_size(b, LARGE_BATCH) == default_reset_pool(LARGE_BATCH, reset_pool_divisor(b))
        assert reset_pool_size(a, LARGE_BATCH - 1) == default_reset_pool(LARGE_BATCH - 1, reset_pool_divisor(a))
    assert reset_pool_size(obsjax.make("CartPole-v1", "A")[0], LARGE_BATCH - 1) == LARGE_BATCH - 1
    with pytest.raises(ValueError, match="pooled_resets_from must be >= 1 or None, got 0"):
        pooled_resets_from(type("Env", (), {"pooled_resets_from": 0})())

    env, params = obsjax.make("CartPole-v1", "A")
    done = jnp.arange(LARGE_BATCH) % 500 == 0  # 66 episodes end, fewer than the pool holds
    resets = jax.jit(
        lambda key: [
            reset_states(env, key, params, done, pool)
            for pool in (None, LARGE_BATCH // RESET_POOL_DIVISOR, LARGE_BATCH)
        ]
    )(jax.random.PRNGKey(3))
    (default, _), (pooled, _), (own, _) = resets
    np.testing.assert_array_equal(np.asarray(default)[np.asarray(done)], np.asarray(pooled)[np.asarray(done)])
    assert not np.array_equal(np.asarray(default)[np.asarray(done)], np.asarray(own)[np.asarray(done)])


def test_reset_pool_and_stepping_names_are_checked():
    env = cartpole.CartPole()
    with pytest.raises(ValueError, match="reset_pool must be >= 1"):
        reset_states(env, jax.random.PRNGKey(0), env.default_params, jnp.ones(4, bool), reset_pool=0)
    with pytest.raises(ValueError, match="unknown stepping 'fast'; valid: per-env, batched"):
        TrainConfig.create(stepping="fast").validate()


@pytest.mark.slow
def test_training_with_batched_stepping_is_deterministic_and_differs_only_in_its_draws():
    """Same seed, same run; and per-env and batched runs of one seed are different draws of the same training."""
    base = TrainConfig.create(env="CartPole-v1", scenario="B", total_timesteps=512, num_envs=8, timesteps_per_batch=256)
    batched = jax.jit(build_trainer(base.replace(stepping="batched")).train)  # compiled once, run twice
    per_env = jax.jit(build_trainer(base).train)
    first, again = (np.asarray(batched(jax.random.PRNGKey(0))[1].value_loss) for _ in range(2))
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, np.asarray(per_env(jax.random.PRNGKey(0))[1].value_loss))
