"""N-episode evaluation, jit-compiled and vmapped: every episode runs in its own env, in one call.

Each of the ``num_episodes`` environments plays exactly one episode (no auto-reset): the scan runs
for the time limit and a finished episode's statistics stop accumulating. Memory is a few numbers
per episode, whatever the episode count.

Policy mode: ``stochastic`` samples actions, as stable-baselines' ``model.predict`` does by default
(``deterministic=False``), which is how the paper's agents acted; ``deterministic`` takes each
part's mode (Gaussian mean, most likely category or bit). The default is ``stochastic``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from obsjax import binning
from obsjax.binning import BinSpec

POLICY_MODES = ("stochastic", "deterministic")


class StepRecord(NamedTuple):
    """Per-step arrays (T, E, ...), returned with ``record=True`` (for tests and close analysis)."""

    observed: jax.Array  # sensor readings the agent decided on
    true: jax.Array  # true sensor readings at that moment
    beta: jax.Array
    skipped: jax.Array
    alive: jax.Array


class EpisodeStats(NamedTuple):
    task_return: jax.Array  # (E,)
    shaped_return: jax.Array
    length: jax.Array
    sampled: jax.Array  # (E, n) fresh readings per sensor
    beta_sum: jax.Array  # (E, n) sum of applied beta per sensor


class Evaluation(NamedTuple):
    stats: EpisodeStats
    observed_bins: Any  # binning.Bins by the readings the agent saw, or None
    true_bins: Any  # binning.Bins by the true readings, or None
    record: Any  # StepRecord, or None


def make_evaluate(
    env,
    policy,
    num_episodes: int,
    mode: str = "stochastic",
    max_steps: int | None = None,
    bins: BinSpec | None = None,
    record: bool = False,
):
    """A jitted ``evaluate(actor_params, key, env_params)`` over ``num_episodes`` episodes.

    Returns ``EpisodeStats``, or an ``Evaluation`` when ``bins`` (a ``binning.BinSpec`` over the
    sensor readings) or ``record`` is given: binned beta and skip statistics by observed and by
    true readings, accumulated inside the scan, and optionally every step's arrays.
    """
    if mode not in POLICY_MODES:
        raise ValueError(f"unknown policy mode {mode!r}; valid: {', '.join(POLICY_MODES)}")
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")

    # the scan length is static: the default params' time limit unless given
    horizon = int(max_steps or env.default_params.env_params.max_steps_in_episode)

    def evaluate(actor_params, key, env_params):
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, num_episodes), env_params)
        n = env.n
        zeros = jnp.zeros(num_episodes)
        read = env.sensors.read
        empty = binning.zeros(bins, n) if bins is not None else None
        init = (
            state,
            obs,
            policy.initial_carry(num_episodes),
            jnp.ones(num_episodes, bool),
            EpisodeStats(zeros, zeros, zeros, jnp.zeros((num_episodes, n)), jnp.zeros((num_episodes, n))),
            obs,  # the true observation now (the first one is exact)
            (empty, empty),
        )

        def body(carry, key):
            state, obs, pcarry, alive, acc, true_obs, (b_obs, b_true) = carry
            x_obs, x_true = read(obs), read(true_obs)
            k_act, k_env = jax.random.split(key)
            pcarry, dist_params = policy.actor(actor_params, pcarry, obs)
            if mode == "deterministic":
                action = policy.dist.mode(dist_params)
            else:
                action = policy.dist.sample(k_act, dist_params)
            obs, state, reward, term, info = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, num_episodes), state, policy.action_clip(action), env_params
            )
            trunc = jax.vmap(env.is_truncated, in_axes=(0, None))(state, env_params)
            a = alive.astype(jnp.float32)
            acc = EpisodeStats(
                task_return=acc.task_return + a * info["task_reward"],
                shaped_return=acc.shaped_return + a * reward,
                length=acc.length + a,
                sampled=acc.sampled + a[:, None] * info["sampled"],
                beta_sum=acc.beta_sum + a[:, None] * info["beta"],
            )
            skipped = 1.0 - info["sampled"].astype(jnp.float32)
            if bins is not None:
                b_obs = binning.accumulate(b_obs, bins, x_obs, info["beta"], skipped, a)
                b_true = binning.accumulate(b_true, bins, x_true, info["beta"], skipped, a)
            rec = StepRecord(x_obs, x_true, info["beta"], skipped, alive) if record else None
            carry = (state, obs, pcarry, alive & ~(term | trunc), acc, info["true_obs"], (b_obs, b_true))
            return carry, rec

        (_, _, _, _, acc, _, (b_obs, b_true)), rec = jax.lax.scan(body, init, jax.random.split(k_run, horizon))
        if bins is None and not record:
            return acc
        return Evaluation(acc, b_obs, b_true, rec)

    return jax.jit(evaluate)


def summarize(stats: EpisodeStats, sensor_names, mode: str, seed: int) -> dict:
    """The ``eval.json`` numbers: Table 1's task return, plus what observing cost and took."""
    s = jax.tree.map(np.asarray, stats)
    steps = s.length.sum()
    return {
        "episodes": int(s.task_return.shape[0]),
        "policy_mode": mode,
        "seed": seed,
        "task_return_mean": float(s.task_return.mean()),
        "task_return_std": float(s.task_return.std()),
        "shaped_return_mean": float(s.shaped_return.mean()),
        "episode_length_mean": float(s.length.mean()),
        "observation_fraction": float(s.sampled.sum() / (steps * s.sampled.shape[1])),
        "observation_fraction_per_sensor": dict(zip(sensor_names, (s.sampled.sum(0) / steps).tolist())),
        "mean_beta": dict(zip(sensor_names, (s.beta_sum.sum(0) / steps).tolist())),
    }
