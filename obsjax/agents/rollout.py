"""Collecting a batch: a ``lax.scan`` of vmapped policy and environment steps, on the device.

``collect`` runs ``num_steps`` steps of ``num_envs`` environments with the current policy and
returns the time-major ``Trajectory`` (T, N, ...). Values are computed afterwards in one batched
critic call on the observations and on each step's ``final_observation`` (the observation its
transition ended in, before any auto-reset), which GAE bootstraps from on truncation.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RunnerState:
    env_state: Any
    obs: jax.Array  # (N, obs_dim): what the agent sees now
    carry: Any  # the policy's recurrent carry (empty for MLPs)
    ep_task_return: jax.Array  # (N,) running sums of the episode in progress
    ep_shaped_return: jax.Array
    ep_length: jax.Array


class Trajectory(NamedTuple):
    obs: jax.Array
    actions: Any
    log_prob: jax.Array
    reward: jax.Array  # shaped reward r~
    task_reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    final_obs: jax.Array
    beta: jax.Array
    sampled: jax.Array
    # at episode ends (done), the finished episode's task/shaped return and length; else 0
    ep_task_return: jax.Array
    ep_shaped_return: jax.Array
    ep_length: jax.Array


def init_runner(policy, env, env_params, key, num_envs: int) -> RunnerState:
    obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), env_params)
    zeros = jnp.zeros(num_envs, jnp.float32)
    return RunnerState(env_state, obs, policy.initial_carry(num_envs), zeros, zeros, jnp.zeros(num_envs, jnp.int32))


def collect(policy, env, actor_params, runner: RunnerState, key, env_params, num_steps: int):
    """Step the envs ``num_steps`` times. Returns ``(runner, trajectory)``."""
    num_envs = runner.obs.shape[0]
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def body(runner: RunnerState, keys):
        k_act, k_env = keys[0], keys[1:]
        carry, dist_params = policy.actor(actor_params, runner.carry, runner.obs)
        action = policy.dist.sample(k_act, dist_params)
        log_prob = policy.dist.log_prob(dist_params, action)
        obs, env_state, reward, term, trunc, info = step(k_env, runner.env_state, policy.action_clip(action), env_params)
        done = term | trunc
        task = runner.ep_task_return + info["task_reward"]
        shaped = runner.ep_shaped_return + reward
        length = runner.ep_length + 1
        out = Trajectory(
            obs=runner.obs,
            actions=action,
            log_prob=log_prob,
            reward=reward,
            task_reward=info["task_reward"],
            terminated=term,
            truncated=trunc,
            final_obs=info["final_observation"],
            beta=info["beta"],
            sampled=info["sampled"],
            ep_task_return=jnp.where(done, task, 0.0),
            ep_shaped_return=jnp.where(done, shaped, 0.0),
            ep_length=jnp.where(done, length, 0),
        )
        runner = RunnerState(
            env_state=env_state,
            obs=obs,
            carry=policy.reset_carry(carry, done),
            ep_task_return=jnp.where(done, 0.0, task),
            ep_shaped_return=jnp.where(done, 0.0, shaped),
            ep_length=jnp.where(done, 0, length),
        )
        return runner, out

    # every key of the batch in one vectorised draw, outside the sequential loop: per step, one
    # for the policy and one per environment
    keys = jax.random.split(key, (num_steps, 1 + num_envs))
    return jax.lax.scan(body, runner, keys)
