"""Random-policy rollouts: the stepping benchmark's workload, for any environment, wrapped or not.

``make_random_rollout`` steps thousands of environments with uniformly random actions through
``obsjax.agents.acting.act_and_step`` (the same step training and evaluation take), and
``timed`` times a jitted function with compile time apart; ``benchmarks/env_throughput.py`` uses
both. ``python -m benchmarks.random_policy`` is a one-line demo of an env's throughput.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from obsjax.agents.acting import act_and_step
from obsjax.envs import random_bits
from obsjax.envs.batched import check_stepping
from obsjax.observation.sensors import mean_over_sensors


class RolloutStats(NamedTuple):
    steps: jax.Array  # env-steps taken, all envs together
    episodes: jax.Array  # episodes finished
    task_return_sum: jax.Array  # sum over finished episodes of the task return
    sampled_fraction: jax.Array  # share of (step, sensor) readings that were fresh; 1 unwrapped
    # the mean of what the agent saw and of the shaped reward on the last step: returned so that the
    # compiler cannot drop the work that makes them on every step (a random policy reads no
    # observation, so Scenario A's noise, or a decision that only sets a cost, would otherwise be
    # dead code; a gymnasium vector env computes its observations whatever the policy reads)
    last_obs_mean: jax.Array = jnp.zeros(())
    last_shaped_reward_mean: jax.Array = jnp.zeros(())


def uniform_ints(key: jax.Array, shape: tuple[int, ...], n: int, dtype=jnp.int32) -> jax.Array:
    """Uniform integers in [0, n) of ``shape``, from as few random words as can serve. For n a power
    of two, log2(n) bits each, packed 32 bits to a word (CartPole's push: 32 actions a word, where
    ``randint`` hashes two words an action): exactly uniform. For other n up to 2^16, one word
    each, mapped by multiply-shift, floor(u n / 2^32) (Lemire's; each value's probability is off
    1/n by less than 1/2^32). Larger n: ``jax.random.randint``."""
    count = math.prod(shape)
    if n < 1 or n > 2**16:
        return jax.random.randint(key, shape, 0, n, dtype=dtype)
    if n & (n - 1):
        u = random_bits.bits(key, shape)
        m = jnp.uint32(n)
        # floor(u n / 2^32) in 32-bit arithmetic: u = a 2^16 + b, so it is floor((a n + floor(b n / 2^16)) / 2^16)
        high = (u >> 16) * m + (((u & jnp.uint32(0xFFFF)) * m) >> 16)
        return (high >> 16).astype(dtype)
    width = max(1, n.bit_length() - 1)
    per_word = 32 // width
    words = random_bits.bits(key, (-(-count // per_word),))
    shifts = jnp.arange(per_word, dtype=jnp.uint32) * width
    ints = (words[:, None] >> shifts) & jnp.uint32(n - 1)
    return ints.reshape(-1)[:count].reshape(shape).astype(dtype)


def batch_sample(space, key: jax.Array, n: int) -> Any:
    """``n`` uniform samples of a gymnax space in one draw per sub-space (not one key split per env).

    Handles ``Discrete``, ``Box``, ``Tuple`` and ``MultiBinary`` (their integers from as few random
    words as serve, ``uniform_ints``); other spaces fall back to a vmapped ``space.sample``.
    """
    from gymnax.environments import spaces

    from obsjax.observation.spaces import MultiBinary

    if isinstance(space, spaces.Tuple):
        keys = jax.random.split(key, len(space.spaces))
        return tuple(batch_sample(s, k, n) for s, k in zip(space.spaces, keys))
    if isinstance(space, spaces.Discrete):
        return uniform_ints(key, (n,), int(space.n), space.dtype)
    if isinstance(space, MultiBinary):
        return uniform_ints(key, (n, *space.shape), 2, space.dtype)
    if isinstance(space, spaces.Box):
        # drawn (n, ...) and packed along the last axis: no transpose of a (d, n) draw, which at
        # 65536 envs cost CartPole A a quarter of its rate (benchmarks/results/stepping/policy_layout.md)
        shape = (n, *space.shape)
        unit = random_bits.packed_uniform(key, shape, axis=-1) if space.shape else random_bits.uniform(key, shape)
        return (space.low + unit * (jnp.asarray(space.high) - space.low)).astype(space.dtype)
    return jax.vmap(space.sample)(jax.random.split(key, n))


def make_random_rollout(env, params, num_envs: int, num_steps: int, stepping: str = "batched") -> Any:
    """A jitted ``rollout(key) -> RolloutStats``: ``num_envs`` envs, ``num_steps`` random steps each,
    stepped as ``stepping`` says (``obsjax.envs.batched.STEPPINGS``: training's ``per-env`` default, or ``batched``)."""
    check_stepping(stepping)
    if num_envs < 1 or num_steps < 1:
        raise ValueError(f"num_envs and num_steps must be >= 1, got {num_envs} and {num_steps}")
    space = env.action_space(params)
    reset = jax.vmap(env.reset, in_axes=(0, None))

    def act(carry, obs, key):
        return carry, batch_sample(space, key, num_envs), None

    def rollout(key: jax.Array) -> RolloutStats:
        key, sub = jax.random.split(key)
        obs, state = reset(jax.random.split(sub, num_envs), params)

        def body(carry, key):
            state, obs, ep_ret, done_eps, ret_sum, sampled, _ = carry
            k_act, k_step = jax.random.split(key)
            env_keys = jax.random.split(k_step, num_envs) if stepping == "per-env" else k_step
            _, _, step = act_and_step(env, params, act, (), obs, state, k_act, env_keys, stepping=stepping)
            obs, state, reward, term, trunc, info = step
            r = info.get("task_reward", reward)
            fresh = mean_over_sensors(info["sampled"].astype(jnp.float32)) if "sampled" in info else 1.0
            ep_ret = ep_ret + r
            done = jnp.logical_or(term, trunc)
            # the statistics are kept per env and summed once at the end: a sum over the envs on
            # every step would be the benchmark's own work, which gymnasium's vector env does not do
            ret_sum = ret_sum + jnp.where(done, ep_ret, 0.0)
            carry = (state, obs, jnp.where(done, 0.0, ep_ret), done_eps + done, ret_sum, sampled + fresh,
                     jnp.asarray(reward, jnp.float32))  # fmt: skip
            return carry, None

        zeros = jnp.zeros(num_envs)
        init = (state, obs, zeros, jnp.zeros(num_envs, jnp.int32), zeros, zeros, zeros)
        (_, obs, _, episodes, ret_sum, sampled, reward), _ = jax.lax.scan(body, init, jax.random.split(key, num_steps))
        total = num_envs * num_steps
        return RolloutStats(
            jnp.asarray(total), episodes.sum(), ret_sum.sum(), sampled.sum() / total, jnp.mean(obs), jnp.mean(reward)
        )

    return jax.jit(rollout)


def timed(fn: Callable[[jax.Array], Any], key: jax.Array, repeats: int = 1) -> tuple[Any, float, float]:
    """Compile ``fn`` (unless it is compiled), run it once untimed (a first run pays one-time costs:
    buffers, the thread pool), then ``repeats`` times; return (output, compile_s, best run_s)."""
    t0 = time.perf_counter()
    compiled = fn.lower(key).compile() if hasattr(fn, "lower") else fn
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(jax.random.fold_in(key, repeats)))  # warm-up, untimed
    best = float("inf")
    out = None
    for i in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(jax.random.fold_in(key, i)))
        best = min(best, time.perf_counter() - t0)
    return out, compile_s, best


def main(argv: list[str] | None = None) -> None:
    import obsjax

    parser = argparse.ArgumentParser(prog="python -m benchmarks.random_policy", description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="MountainCarContinuous-v0", help=f"one of: {', '.join(obsjax.ENV_IDS)}")
    parser.add_argument(
        "--scenario", default="A", help=f"observation scenario, one of: {', '.join(obsjax.SCENARIOS)} (default A)"
    )
    parser.add_argument("--num-envs", type=int, default=4096, help="parallel environments (default 4096)")
    parser.add_argument("--steps", type=int, default=1000, help="steps per environment (default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.env not in obsjax.ENV_IDS:
        parser.error(f"unknown --env {args.env!r}; valid: {', '.join(obsjax.ENV_IDS)}")
    if args.scenario not in obsjax.SCENARIOS:
        parser.error(f"unknown --scenario {args.scenario!r}; valid: {', '.join(obsjax.SCENARIOS)}")
    if args.num_envs < 1 or args.steps < 1:
        parser.error("--num-envs and --steps must be >= 1")

    env, params = obsjax.make(args.env, args.scenario)
    print(f"{env.name}: {args.num_envs} envs x {args.steps} steps, uniformly random actions")
    print(
        f"  sensors {list(env.sensors.names)}, Q {[round(float(q), 4) for q in params.Q]}, kappa "
        f"{float(params.kappa):g}"
    )
    stats, compile_s, run_s = timed(
        make_random_rollout(env, params, args.num_envs, args.steps), jax.random.PRNGKey(args.seed)
    )
    episodes = int(stats.episodes)
    mean_ret = float(stats.task_return_sum) / max(episodes, 1)
    print(f"  compile {compile_s:.2f} s, run {run_s:.3f} s: {int(stats.steps) / run_s:,.0f} env-steps/s")
    print(
        f"  {episodes} episodes finished, mean task return {mean_ret:.2f}, fresh readings "
        f"{float(stats.sampled_fraction):.1%}"
    )


if __name__ == "__main__":
    main()
