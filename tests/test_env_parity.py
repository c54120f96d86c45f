"""Layer 1: our environments against gymnasium's, one step at a time from gymnasium's own states.

Before every step our state is set to gymnasium's (float64 -> float32), both take the same
action, and observations, rewards and terminated flags must agree to 1e-5. The trajectories
include random actions, the left wall, the goal, falling poles, carts leaving the track, and
speed clipping; episode-level behaviour (time limits, auto-reset) is checked after.
"""

from __future__ import annotations

import math

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import obsjax
from obsjax.envs import cartpole, mountain_car, pendulum

ATOL = 1e-5


@pytest.fixture(scope="module")
def jit_step():
    cache = {}

    def get(env):
        if env.name not in cache:
            cache[env.name] = jax.jit(env.step_env)
        return cache[env.name]

    return get


def _compare(ours, theirs):
    obs, r, term = ours
    gobs, gr, gterm = theirs
    np.testing.assert_allclose(np.asarray(obs), np.asarray(gobs, np.float64), atol=ATOL, rtol=0)
    # Relative for rewards: Pendulum's reaches -16, where float32 state rounding alone is ~1e-6.
    assert abs(float(r) - float(gr)) <= ATOL * max(1.0, abs(float(gr))), (float(r), gr)
    assert bool(term) == bool(gterm)


def _run(gym_id, env_id, to_state, policy, steps, jit_step, setups=(), obs_map=lambda o: o):
    """Walk a gymnasium trajectory of ``steps`` steps and compare each step. Returns event counts."""
    genv = gym.make(gym_id).unwrapped
    env, params = obsjax.make(env_id)
    step = jit_step(env)
    rng = np.random.default_rng(0)
    genv.reset(seed=0)
    events = {"terminated": 0}
    setups = dict(setups)
    key = jax.random.PRNGKey(0)
    for t in range(steps):
        if t in setups:
            genv.state = np.asarray(setups[t], dtype=np.float64)
        gstate = np.asarray(genv.state, dtype=np.float64).copy()
        action = policy(rng, gstate)
        obs, _, r, term, _ = step(key, to_state(gstate), jnp.asarray(action), params)
        gobs, gr, gterm, _, _ = genv.step(action)
        _compare((obs, r, term), (obs_map(gobs), gr, gterm))
        if gterm:
            events["terminated"] += 1
            genv.reset(seed=t + 1)
    return events


def test_cartpole_parity(jit_step):
    def to_state(s):
        s = jnp.asarray(s, jnp.float32)
        return cartpole.EnvState(x=s[0], x_dot=s[1], theta=s[2], theta_dot=s[3], time=0)

    # A cart driven off the right end of the track, and one off the left, with the pole upright.
    setups = {500: [2.35, 1.5, 0.0, 0.0], 900: [-2.35, -1.5, 0.0, 0.0]}

    def policy(rng, s):
        if abs(s[0]) > 2.0:  # keep pushing off the track
            return int(s[0] > 0)
        return int(rng.integers(2))

    events = _run("CartPole-v1", "CartPole-v1", to_state, policy, 3000, jit_step, setups)
    assert events["terminated"] > 50  # poles fell (and carts left the track) many times


def test_cart_leaves_track_terminates():
    env, params = obsjax.make("CartPole-v1")
    state = cartpole.EnvState(
        x=jnp.float32(2.39), x_dot=jnp.float32(1.0), theta=jnp.float32(0.0), theta_dot=jnp.float32(0.0), time=0
    )
    _, state, r, term, _ = env.step_env(jax.random.PRNGKey(0), state, 1, params)
    assert float(state.x) > 2.4 and bool(term) and float(r) == 1.0


def _pendulum_policy(rng, s):
    return np.array([rng.uniform(-2.5, 2.5)], dtype=np.float32)  # beyond +-2: clipped


def _pendulum_to_state(s):
    s = jnp.asarray(s, jnp.float32)
    return pendulum.EnvState(theta=s[0], theta_dot=s[1], last_u=jnp.float32(0.0), time=0)


PENDULUM_FAST = {200: [0.3, 7.95], 400: [-2.0, -7.9], 600: [3.0, 7.99]}  # speed clipping


def test_pendulum_v1_parity(jit_step):
    _run("Pendulum-v1", "Pendulum-v1", _pendulum_to_state, _pendulum_policy, 1500, jit_step, PENDULUM_FAST)


def _pendulum_v0_reference(th, thdot, u, g=10.0, m=1.0, l=1.0, dt=0.05):  # noqa: E741 (gym's name)
    """gym 0.21's Pendulum-v0 step, as quoted in openai/gym issue #2156 (float64)."""
    u = float(np.clip(u, -2.0, 2.0))
    costs = (((th + np.pi) % (2 * np.pi)) - np.pi) ** 2 + 0.1 * thdot**2 + 0.001 * u**2
    newthdot = thdot + (-3 * g / (2 * l) * np.sin(th + np.pi) + 3.0 / (m * l**2) * u) * dt
    newth = th + newthdot * dt
    newthdot = np.clip(newthdot, -8, 8)
    return newth, newthdot, -costs


def test_pendulum_v0_parity_and_difference(jit_step):
    env, params = obsjax.make("Pendulum-v0")
    env1, _ = obsjax.make("Pendulum-v1")
    rng = np.random.default_rng(1)
    step, step1 = jit_step(env), jit_step(env1)
    th, thdot = 0.3, 7.9
    differed = 0
    for t in range(400):
        u = rng.uniform(-2.5, 2.5)
        if t % 100 == 0:
            th, thdot = rng.uniform(-np.pi, np.pi), rng.choice([-7.95, 7.95])
        state = _pendulum_to_state([th, thdot])
        obs, new, r, term, _ = step(jax.random.PRNGKey(0), state, jnp.array([u], jnp.float32), params)
        obs1, *_ = step1(jax.random.PRNGKey(0), state, jnp.array([u], jnp.float32), params)
        th, thdot, gr = _pendulum_v0_reference(th, thdot, u)
        _compare((obs, r, term), (np.array([np.cos(th), np.sin(th), thdot]), gr, False))
        differed += int(np.max(np.abs(np.asarray(obs) - np.asarray(obs1))) > 1e-4)
    assert differed > 0  # v0 and v1 really differ where the speed is clipped


def _mc_to_state(s):
    s = jnp.asarray(s, jnp.float32)
    return mountain_car.EnvState(position=s[0], velocity=s[1], time=0)


def _mc_policy(rng, s):
    if rng.uniform() < 0.3:
        return np.array([rng.uniform(-1.5, 1.5)], dtype=np.float32)  # beyond +-1: clipped
    return np.array([1.0 if s[1] >= 0 else -1.0], dtype=np.float32)  # energy pumping reaches the goal


@pytest.mark.parametrize("env_id", ["MountainCarContinuous-v0", "MountainCarContinuousVertical-v0"])
def test_mountain_car_parity(env_id, jit_step):
    vertical = env_id != "MountainCarContinuous-v0"
    obs_map = (lambda o: np.array([0.45 * math.sin(3 * o[0]) + 0.55, o[1]])) if vertical else (lambda o: o)
    # Drive into the left wall several times.
    setups = {0: [-1.15, -0.05], 300: [-1.19, -0.07], 700: [-1.1, -0.06]}
    events = _run("MountainCarContinuous-v0", env_id, _mc_to_state, _mc_policy, 2000, jit_step, setups, obs_map=obs_map)
    assert events["terminated"] >= 3  # the goal was reached


def test_mountain_car_left_wall_zeroes_velocity():
    """gymnasium's numbers: from (-1.15, -0.05) with action -1 the second step is (-1.2, 0.0) (gymnax: -0.048)."""
    env, params = obsjax.make("MountainCarContinuous-v0")
    state = _mc_to_state([-1.15, -0.05])
    for _ in range(2):
        obs, state, *_ = env.step_env(jax.random.PRNGKey(0), state, jnp.array([-1.0]), params)
    np.testing.assert_allclose(np.asarray(obs), [-1.2, 0.0], atol=1e-7)


@pytest.mark.parametrize(
    "env_id, limit, action",
    [
        ("CartPole-v1", 500, None),
        ("Pendulum-v1", 200, jnp.zeros(1)),
        ("Pendulum-v0", 200, jnp.zeros(1)),
        ("MountainCarContinuous-v0", 999, jnp.zeros(1)),
    ],
)
def test_time_limit_truncation_and_auto_reset(env_id, limit, action):
    env, params = obsjax.make(env_id)
    gym_id = "Pendulum-v1" if env_id.startswith("Pendulum") else env_id
    assert gym.make(gym_id).spec.max_episode_steps == limit
    key = jax.random.PRNGKey(3)
    obs, state = env.reset(key, params)
    if env_id == "CartPole-v1":  # a balancing controller keeps the pole up for all 500 steps

        def act(o):
            return (o[2] + 0.5 * o[3] + 0.01 * o[0] + 0.1 * o[1] > 0).astype(jnp.int32)
    else:

        def act(o):
            return action

    def body(carry, key):
        obs, state = carry
        obs2, state2, r, term, trunc, info = env.step(key, state, act(obs), params)
        return (obs2, state2), (term, trunc, info["final_observation"], obs2, state2.time)

    _, (term, trunc, final_obs, obs_seq, times) = jax.lax.scan(body, (obs, state), jax.random.split(key, limit + 5))
    term, trunc = np.asarray(term), np.asarray(trunc)
    assert not term.any()
    assert np.flatnonzero(trunc).tolist() == [limit - 1]
    assert int(times[limit - 1]) == 0  # auto-reset: the episode starts again
    assert int(times[limit]) == 1
    # The returned observation is the new episode's; the last one is kept in final_observation.
    assert not np.allclose(np.asarray(obs_seq[limit - 1]), np.asarray(final_obs[limit - 1]))


def test_reset_distributions_match_gymnasium():
    """Reset states come from the same uniform ranges gymnasium uses."""
    keys = jax.random.split(jax.random.PRNGKey(0), 4096)
    ranges = {
        "CartPole-v1": (np.full(4, -0.05), np.full(4, 0.05)),
        "Pendulum-v1": (np.array([-1, -1, -1.0]), np.array([1, 1, 1.0])),
        "MountainCarContinuous-v0": (np.array([-0.6, 0.0]), np.array([-0.4, 0.0])),
    }
    for env_id, (lo, hi) in ranges.items():
        env, params = obsjax.make(env_id)
        obs, _ = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
        obs = np.asarray(obs)
        assert (obs >= lo - 1e-6).all() and (obs <= hi + 1e-6).all()
        spread = obs.max(0) - obs.min(0)
        assert (spread >= 0.95 * (hi - lo)).all()


def test_make_rejects_unknown_id():
    with pytest.raises(ValueError, match="valid ids: .*CartPole-v1.*Pendulum-v0"):
        obsjax.make("CartPole-v0")


@pytest.mark.parametrize("env_id", obsjax.ENV_IDS)
def test_reset_and_step_states_have_identical_types(env_id):
    """A scan carry must keep its types: reset's state has the dtypes and shapes a step returns."""
    env, params = obsjax.make(env_id)
    key = jax.random.PRNGKey(0)
    _, s0 = env.reset(key, params)
    _, s1, *_ = env.step(key, s0, env.action_space(params).sample(key), params)
    sig = lambda s: [(x.dtype, x.shape, getattr(x, "weak_type", False)) for x in jax.tree.leaves(s)]  # noqa: E731
    assert sig(s0) == sig(s1)
