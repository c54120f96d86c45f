"""N-episode evaluation, jit-compiled and vmapped: every episode runs in its own env, in one call.

Each of the ``num_episodes`` environments plays exactly one episode: the scan runs for the time
limit and a finished episode's statistics stop accumulating. Memory is a few numbers per episode,
whatever the episode count. Steps go through the same ``agents.acting.act_and_step`` as training,
without auto-reset where the env's ``step`` is gymnax's own, and with it (the finished episode
masked out) where a wrapper does work in ``step``.

Any gymnax-API env with a Tuple (control, decision) action space evaluates: a ``CostlyObservation``
reports its ``info`` (task reward, beta, sampled, true observation) and its sensor readings; for
another env the reward is the task reward, every reading is fresh and exact, and the readings are
the observation components.

Policy mode: ``stochastic`` samples actions, as stable-baselines' ``model.predict`` does by default
(``deterministic=False``), which is how the paper's agents acted; ``deterministic`` takes each
part's mode (Gaussian mean, most likely category or bit); ``deterministic-control`` takes the
control's mode and samples the observation decision, ``deterministic-decision`` the other way
round (``agents.acting.POLICY_MODES``). The default is ``stochastic``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from obsjax import binning
from obsjax.agents.acting import POLICY_MODES, act_and_step, policy_actor, steps_itself
from obsjax.binning import BinSpec

__all__ = ["POLICY_MODES", "EpisodeStats", "Evaluation", "StepRecord", "make_evaluate", "summarize"]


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


def _horizon(env, max_steps: int | None) -> int:
    """The scan length: ``max_steps``, else the time limit in the env's default params (or the inner env's)."""
    if max_steps is not None:
        return int(max_steps)
    params = env.default_params
    for candidate in (params, getattr(params, "env_params", None)):
        limit = getattr(candidate, "max_steps_in_episode", None)
        if limit is not None:
            return int(limit)
    raise ValueError(f"{type(env).__name__}'s params have no max_steps_in_episode: pass max_steps")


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

    horizon = _horizon(env, max_steps)  # static
    sensors = getattr(env, "sensors", None)
    read = sensors.read if sensors is not None else (lambda obs: obs)
    auto_reset = not steps_itself(env)

    def evaluate(actor_params, key, env_params):
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, num_episodes), env_params)
        n = sensors.n if sensors is not None else obs.shape[-1]
        true_dim = getattr(env, "obs_dim", obs.shape[-1])  # the env's own observation, before any features
        zeros = jnp.zeros(num_episodes)
        empty = binning.zeros(bins, n) if bins is not None else None
        act = policy_actor(policy, actor_params, mode)
        init = (
            state,
            obs,
            policy.initial_carry(num_episodes),
            jnp.ones(num_episodes, bool),
            EpisodeStats(zeros, zeros, zeros, jnp.zeros((num_episodes, n)), jnp.zeros((num_episodes, n))),
            obs[..., :true_dim],  # the true observation now (the first one is exact; memory features cut off)
            (empty, empty),
        )

        def body(carry, key):
            state, obs, pcarry, alive, acc, true_obs, (b_obs, b_true) = carry
            x_obs, x_true = read(obs), read(true_obs)
            k_act, k_env = jax.random.split(key)
            pcarry, _, step = act_and_step(
                env,
                env_params,
                act,
                pcarry,
                obs,
                state,
                k_act,
                k_env,  # one key for the batch: envs that draw get split(k_env, E), as gymnax's vmap gives them
                auto_reset=auto_reset,
                stepping="batched",
            )
            obs, state, reward, term, trunc, info = step
            task_reward = info.get("task_reward", reward)
            sampled = info.get("sampled", jnp.ones((num_episodes, n), bool))
            beta = info.get("beta", jnp.zeros((num_episodes, n)))
            a = alive.astype(jnp.float32)
            acc = EpisodeStats(
                task_return=acc.task_return + a * task_reward,
                shaped_return=acc.shaped_return + a * reward,
                length=acc.length + a,
                sampled=acc.sampled + a[:, None] * sampled,
                beta_sum=acc.beta_sum + a[:, None] * beta,
            )
            skipped = 1.0 - sampled.astype(jnp.float32)
            if bins is not None:
                b_obs = binning.accumulate(b_obs, bins, x_obs, beta, skipped, a)
                b_true = binning.accumulate(b_true, bins, x_true, beta, skipped, a)
            rec = StepRecord(x_obs, x_true, beta, skipped, alive) if record else None
            next_true = info.get("true_obs", obs)
            carry = (state, obs, pcarry, alive & ~(term | trunc), acc, next_true, (b_obs, b_true))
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


def aggregate(per_seed: list[dict]) -> dict:
    """Every number of ``summarize`` over seeds (equal episodes each): means of the means, and the
    task return's std over all episodes pooled, sqrt(mean_s(std_s^2 + mean_s^2) - mean^2)."""
    mean = float(np.mean([r["task_return_mean"] for r in per_seed]))
    second = np.mean([r["task_return_std"] ** 2 + r["task_return_mean"] ** 2 for r in per_seed])
    names = list(per_seed[0]["mean_beta"])

    def per_sensor(key):
        return {n: float(np.mean([r[key][n] for r in per_seed])) for n in names}

    return {
        "task_return_mean": mean,
        "task_return_std": float(np.sqrt(max(second - mean**2, 0.0))),
        "shaped_return_mean": float(np.mean([r["shaped_return_mean"] for r in per_seed])),
        "episode_length_mean": float(np.mean([r["episode_length_mean"] for r in per_seed])),
        "observation_fraction": float(np.mean([r["observation_fraction"] for r in per_seed])),
        "observation_fraction_per_sensor": per_sensor("observation_fraction_per_sensor"),
        "mean_beta": per_sensor("mean_beta"),
    }
