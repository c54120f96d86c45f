"""Acting: one act-and-step function for a batch of environments, and training's ``collect``.

``act_and_step`` is the only place where a policy meets an environment (brax's ``acting.py`` is
the model). The policy is a function ``act(carry, obs, key) -> (carry, env_action, record)``, so
training (``policy_actor``: sampled actions and their log-probs), evaluation (sampled or modal
actions) and a random-action rollout share it; the environment is any gymnax-API env, stepped
with gymnax's auto-reset (``env.step``) or without it (``env.step_env``, for one episode per env).

``collect`` runs ``num_steps`` steps of ``num_envs`` environments with the current policy and
returns the time-major ``Trajectory`` (T, N, ...). Values are computed afterwards in one batched
critic call on the observations and on each step's ``final_observation`` (the observation its
transition ended in, before any auto-reset), which GAE bootstraps from on truncation.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from obsjax.envs.batched import batch_step, check_stepping, step_envs

# How a policy acts (``policy_actor``): every part sampled (stochastic: stable-baselines' ``predict``
# default, how the paper's agents acted), every part's mode (deterministic), or one part's mode and
# the other sampled: ``deterministic-control`` acts on the control's mode (a Gaussian's mean, the
# likeliest push) and samples the observation decision, so a skip probability below one half still
# skips at its rate; ``deterministic-decision`` the other way round (beyond the paper, for measuring
# what each part's sampling costs).
POLICY_MODES = ("stochastic", "deterministic", "deterministic-control", "deterministic-decision")

# act(carry, obs (N, ...), key) -> (carry, the action sent to the envs, what the caller records)
Act = Callable[[Any, jax.Array, jax.Array], tuple[Any, Any, Any]]


class EnvStep(NamedTuple):
    """A batch's step: gymnax's outputs, with ``truncated`` also when stepping without auto-reset."""

    obs: jax.Array
    env_state: Any
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    info: dict


def policy_actor(policy, actor_params, mode: str = "stochastic") -> Act:
    """``act`` for a ``Policy``: a sample of its distribution, or a part's mode where ``mode``
    (``POLICY_MODES``) says so. A part that is sampled draws what it draws in ``stochastic`` mode
    from the same key.

    The env gets the action clipped to its Box bounds (``policy.to_env``); the record is the
    unclipped action and its log-prob, which training learns from.
    """
    if mode not in POLICY_MODES:
        raise ValueError(f"unknown policy mode {mode!r}; valid: {', '.join(POLICY_MODES)}")

    def act(carry, obs, key):
        if policy.explore is None:
            carry, dist_params = policy.actor(actor_params, carry, obs)
            sample = None
        else:  # a policy that draws its own samples (gSDE: noise held in its carry)
            carry, dist_params, sample = policy.explore(actor_params, carry, obs, key)
        action = _act(policy.dist, mode, key, dist_params, sample)
        return carry, policy.to_env(action), (action, policy.dist.log_prob(dist_params, action))

    return act


def _act(dist, mode: str, key, dist_params, sample=None):
    """The action of ``mode``: ``sample`` (else ``dist.sample`` with ``key``) where a part is sampled."""
    if mode == "deterministic":
        return dist.mode(dist_params)
    if sample is None:
        sample = dist.sample(key, dist_params)
    if mode == "stochastic":
        return sample
    control, decision = sample  # the same draws as stochastic mode
    modes = dist.mode(dist_params)
    return (modes[0], decision) if mode == "deterministic-control" else (control, modes[1])


def steps_itself(env) -> bool:
    """Whether ``env.step`` is gymnax's own (step_env, then auto-reset), so that stepping through
    ``step_env`` skips nothing; a gymnax wrapper (``LogWrapper``) does work in ``step``."""
    from gymnax.environments import environment

    return isinstance(env, environment.Environment) and type(env).step is environment.Environment.step


def act_and_step(
    env, env_params, act: Act, carry, obs, env_state, k_act, env_keys, auto_reset: bool = True, stepping="per-env"
):
    """One step of a batch of envs: the policy acts on ``obs`` with ``k_act``, then the envs step.

    ``stepping="per-env"`` (gymnax's way): ``env_keys`` holds a key per env, each env steps with its
    own. ``"batched"`` (``obsjax.envs.batched``): ``env_keys`` is one key for the whole batch, and
    random numbers are drawn per batch (a gymnax wrapper that does work in ``step``, which the
    batched path would bypass, steps per env from keys split off it).

    With ``auto_reset`` (training) the envs step as gymnax's ``env.step`` does and start a new
    episode when one ends; without it through ``env.step_env`` with ``env.is_truncated``, so an
    episode's end is seen and nothing resets. Returns ``(carry, record, EnvStep)``.
    """
    check_stepping(stepping)
    carry, action, record = act(carry, obs, k_act)
    if stepping == "batched":
        if steps_itself(env):
            out = batch_step(env, env_keys, env_state, action, env_params, auto_reset=auto_reset)
            return carry, record, EnvStep(*out)
        env_keys = jax.random.split(env_keys, jax.tree.leaves(env_state)[0].shape[0])
    if auto_reset:
        out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(env_keys, env_state, action, env_params)
        return carry, record, EnvStep(*out)
    return carry, record, EnvStep(*step_envs(env, env_keys, 0, env_state, action, env_params))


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
    # the policy's carry before this step, and after acting on ``obs`` (the GRU's state h_t, which its
    # critic reads); () for an MLP
    carry: Any = ()
    memory: Any = ()
    # (T, N) whether the env read each step's decision (``info["decision_read"]``, the timer's);
    # () for an env that reads every decision
    decision_read: Any = ()


def init_runner(policy, env, env_params, key, num_envs: int) -> RunnerState:
    obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), env_params)
    zeros = jnp.zeros(num_envs, jnp.float32)
    return RunnerState(env_state, obs, policy.initial_carry(num_envs), zeros, zeros, jnp.zeros(num_envs, jnp.int32))


def collect(policy, env, actor_params, runner: RunnerState, key, env_params, num_steps: int, stepping: str = "per-env"):
    """Step the envs ``num_steps`` times with sampled actions. Returns ``(runner, trajectory)``.

    ``stepping``: ``per-env`` (a key per env per step) or ``batched`` (one per step, ``envs.batched``)."""
    num_envs = runner.obs.shape[0]
    act = policy_actor(policy, actor_params)
    env_keys = (lambda k: k[1:]) if check_stepping(stepping) == "per-env" else (lambda k: k[1])  # noqa: E731

    def body(runner: RunnerState, keys):
        carry, (action, log_prob), step = act_and_step(
            env, env_params, act, runner.carry, runner.obs, runner.env_state, keys[0], env_keys(keys), stepping=stepping
        )
        obs, env_state, reward, term, trunc, info = step
        done = term | trunc
        task = runner.ep_task_return + info["task_reward"]
        shaped = runner.ep_shaped_return + reward
        length = runner.ep_length + 1
        out = Trajectory(
            carry=runner.carry,
            memory=carry,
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
            decision_read=info.get("decision_read", ()),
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
    # for the policy and one per environment (per-env), or one for all the environments (batched)
    keys = jax.random.split(key, (num_steps, 1 + (num_envs if stepping == "per-env" else 1)))
    return jax.lax.scan(body, runner, keys)
