"""Stepping a batch of environments with randomness drawn per batch, not per environment.

gymnax's API steps one env with one key: vmapped over N envs, every step splits N keys, each env
splits its own again (one half for the step, one for the reset), and every env draws a fresh
reset state on every step, which is kept only where its episode ended. On this CPU one threefry
word costs ~5.5 ns against ~10 ns for a whole CartPole step (docs/benchmarks.md), so that
bookkeeping, not the physics, was the cost of stepping. ``batch_step`` is the same transition
with the randomness drawn once for the batch:

- one key per batch step. An env whose ``step_env`` draws nothing (``step_uses_key(env)`` is
  False: ours, and a ``CostlyObservation`` whose scenario draws no noise) gets no key of its own;
  one that can take its random numbers drawn ahead (``draws_per_step(env)`` = k: Scenario A's
  noise, a random skip) gets k numbers uniform on [-1, 1), ``Uniforms``, all N k of them drawn
  in one call laid out (k, N) (for four numbers an env, ~22 ns an env against ~86 ns for a key
  split per env, split again inside the wrapper, then drawn; in a whole step the layout, (k, N)
  or (N, k), changed the rate by under 5%), by ``random_bits.packed_uniform`` (jax's threefry
  words, unrolled and with both words of each block used: 3-4x ``jax.random.uniform``'s rate
  here; four 23-bit numbers from every three words, as many random bits a number as
  ``jax.random.uniform`` gives, and a quarter fewer words for CartPole's four); any
  other env that draws gets a key from a single ``split`` of the batch's key;
- reset states drawn only as often as needed: a pool of ``reset_pool`` states (default N // d,
  d the env's ``reset_pool_divisor``: 16 unless it says otherwise) per step, in one vmapped draw,
  handed to the envs whose episode ended, in order of their index. CartPole and Mountain Car
  declare d = 1, a state of its own for every env each step: their resets are a few uniforms, and
  drawing N of them cost less than a pool's gathers (one element per env per state component,
  which XLA's CPU backend runs as scalar loops): CartPole B 29M -> 47M env-steps/s at 8192 envs
  (docs/benchmarks.md). Pendulum keeps the pool: its reset's cos and sin for N envs cost more.
  An env whose ``reset_env`` takes its numbers drawn ahead (``reset_draws(env)`` = k: ours, and a
  wrapper over them) gets them as ``Uniforms`` drawn by ``random_bits.packed_uniform`` in one call, (k,
  pool), in place of a key split per pool state (which, at 8192 envs, was half of CartPole's step).
  Scenario A declares ``pooled_resets_from`` = ``LARGE_BATCH``: from 32768 envs on it takes the
  default pool even over CartPole and Mountain Car (at 65536 envs, side by side, CartPole A 1.00-1.28x
  the rate of a reset for every env over nine runs, seven of them 1.14x or more, and Mountain Car A
  1.15-1.22x; at 8192 the pool lost or tied, and it did not help levels; docs/benchmarks.md).
  When more episodes end in one step than the pool holds, that step draws a state for every env
  instead (``lax.cond``): no env ever shares a reset state, so each new episode starts from its
  own independent draw of the env's reset distribution, exactly as with gymnax's step.

What differs from gymnax's vmapped ``env.step`` is only which random numbers are drawn: states,
rewards, ``terminated``, ``truncated`` and ``info["final_observation"]`` follow the same rules,
and for a deterministic env and the same actions everything but the new episodes' start states
is equal. Without auto-reset (evaluation: one episode per env) ``batch_step`` hands an env that
draws the same key gymnax's vmapped ``step_env`` would get (never numbers drawn ahead), so
evaluation is bit for bit as before.

``STEPPINGS`` names the two paths for the training config (``TrainConfig.stepping``): ``per-env``
(gymnax's, a key per env per step) and ``batched`` (this module).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from obsjax.envs import random_bits

STEPPINGS = ("per-env", "batched")
RESET_POOL_DIVISOR = 16  # the default pool: one reset state per 16 envs per step
LARGE_BATCH = 32768  # Scenario A's resets come from the default pool from this many envs on


class Uniforms(NamedTuple):
    """One env step's random numbers, drawn ahead: ``u`` of shape (k,), uniform on [-1, 1), handed to
    ``step_env`` in place of its key by an env that declares ``draws_per_step`` = k."""

    u: jax.Array


def step_uses_key(env: Any) -> bool:
    """Whether ``env.step_env`` draws random numbers from its key (an env that does not say: True)."""
    return bool(getattr(env, "step_uses_key", True))


def draws_per_step(env: Any) -> int | None:
    """How many U[-1, 1) numbers ``env.step_env`` takes as ``Uniforms`` in place of its key, if it can
    (None: it draws from a key, or nothing; an env that does not say: None)."""
    k = getattr(env, "draws_per_step", None)
    return None if k is None else int(k)


def reset_draws(env: Any) -> int | None:
    """How many U[-1, 1) numbers ``env.reset_env`` takes as ``Uniforms`` in place of its key, if it can
    (an env that does not say: None, it draws from a key)."""
    k = getattr(env, "reset_draws", None)
    return None if k is None else int(k)


def drawn(source: Uniforms, shape: tuple[int, ...]) -> jax.Array:
    """The numbers drawn ahead in ``source``, checked to have ``shape`` (for a step's noise or a reset)."""
    if tuple(source.u.shape) != tuple(shape):
        raise ValueError(f"numbers drawn ahead have shape {tuple(source.u.shape)}, this draw needs {tuple(shape)}")
    return source.u


def check_stepping(stepping: str) -> str:
    if stepping not in STEPPINGS:
        raise ValueError(f"unknown stepping {stepping!r}; valid: {', '.join(STEPPINGS)}")
    return stepping


def reset_pool_divisor(env: Any) -> int:
    """One reset state drawn per this many envs a step (1: every env's own, no pool): what the env
    declares as ``reset_pool_divisor`` (an env that does not say: ``RESET_POOL_DIVISOR``)."""
    d = int(getattr(env, "reset_pool_divisor", RESET_POOL_DIVISOR))
    if d < 1:
        raise ValueError(f"reset_pool_divisor must be >= 1, got {d}")
    return d


def default_reset_pool(num_envs: int, divisor: int = RESET_POOL_DIVISOR) -> int:
    return max(1, num_envs // divisor)


def pooled_resets_from(env: Any) -> int | None:
    """From how many envs a batch's resets come from a pool of one per ``RESET_POOL_DIVISOR`` envs even
    where ``reset_pool_divisor`` says 1: what the env declares as ``pooled_resets_from`` (None, an env
    that does not say: never)."""
    m = getattr(env, "pooled_resets_from", None)
    if m is not None and int(m) < 1:
        raise ValueError(f"pooled_resets_from must be >= 1 or None, got {m}")
    return None if m is None else int(m)


def reset_pool_size(env: Any, num_envs: int) -> int:
    """The reset pool of a batch of ``num_envs`` envs: one state per ``reset_pool_divisor(env)`` envs,
    or per ``RESET_POOL_DIVISOR`` from ``pooled_resets_from(env)`` envs on if that is larger."""
    divisor = reset_pool_divisor(env)
    large = pooled_resets_from(env)
    if large is not None and num_envs >= large:
        divisor = max(divisor, RESET_POOL_DIVISOR)
    return default_reset_pool(num_envs, divisor)


def _step_keys(env, key: jax.Array, n: int, ahead: bool):
    """The keys of the batch's envs, and their vmap axis: ``Uniforms`` of shape (k, n) drawn in one call
    if ``ahead`` and the env takes them, else ``split(key, n)`` if the env draws, else ``key`` for all."""
    if not step_uses_key(env):
        return key, None
    k = draws_per_step(env) if ahead else None
    if k:
        return Uniforms(random_bits.packed_uniform(key, (k, n), -1.0, 1.0)), 1
    return jax.random.split(key, n), 0


def _select(done: jax.Array, new: Any, old: Any) -> Any:
    def pick(a, b):
        return jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)


def reset_states(env, key: jax.Array, params: Any, done: jax.Array, reset_pool: int | None = None):
    """``(obs, state)`` per env, fresh where ``done``: env i's is the pool's ``rank(i)``-th draw, its rank
    among the done envs, or, when more than ``reset_pool`` are done, a draw of its own. Where not
    ``done`` the values are some valid reset state, to be discarded by the caller."""
    n = done.shape[0]
    pool = reset_pool_size(env, n) if reset_pool is None else int(reset_pool)
    if pool < 1:
        raise ValueError(f"reset_pool must be >= 1, got {reset_pool}")
    k = reset_draws(env)

    def reset(key, m):  # m reset states: from numbers drawn ahead in one call if the env takes them
        if k:
            return jax.vmap(env.reset_env, in_axes=(1, None))(
                Uniforms(random_bits.packed_uniform(key, (k, m), -1.0, 1.0)), params
            )
        return jax.vmap(env.reset_env, in_axes=(0, None))(jax.random.split(key, m), params)

    if pool >= n:
        return reset(key, n)

    def pooled(key):
        drawn = reset(key, pool)
        rank = jnp.clip(jnp.cumsum(done) - 1, 0, pool - 1)
        return jax.tree.map(lambda x: x[rank], drawn)

    def every(key):
        return reset(key, n)

    return jax.lax.cond(jnp.sum(done) > pool, every, pooled, key)


def step_envs(env, keys: jax.Array, key_axis: int | None, state: Any, action: Any, params: Any):
    """Every env of a batch one step through ``step_env``, no reset: ``(obs, state, reward,
    terminated, truncated, info)`` with ``truncated`` from ``env.is_truncated``. ``keys`` has a key per
    env (``key_axis`` 0), is one key for all (None), or ``Uniforms`` with the envs on axis 1."""
    obs, state, reward, terminated, info = jax.vmap(env.step_env, in_axes=(key_axis, 0, 0, None))(
        keys, state, action, params
    )
    truncated = jax.vmap(env.is_truncated, in_axes=(0, None))(state, params)
    return obs, state, reward, terminated, truncated, info


def batch_step(env, key: jax.Array, state: Any, action: Any, params: Any, auto_reset: bool = True, reset_pool=None):
    """One step of a batch of envs (leading axis N) with one key: gymnax's ``step`` semantics.

    Returns ``(obs, state, reward, terminated, truncated, info)``, batched. With ``auto_reset`` a
    finished episode restarts (the returned obs is the new episode's first), and ``info`` carries
    ``terminated``, ``truncated`` and ``final_observation`` as gymnax's ``step`` does; without it
    the envs step through ``step_env`` alone and ``truncated`` is ``env.is_truncated``.
    ``env.step`` must be gymnax's own (``acting.steps_itself``): a wrapper that does work in
    ``step`` would be bypassed.
    """
    n = jax.tree.leaves(state)[0].shape[0]
    if auto_reset:
        key, k_reset = jax.random.split(key)
    keys, key_axis = _step_keys(env, key, n, ahead=auto_reset)
    stepped = step_envs(env, keys, key_axis, state, action, params)
    if not auto_reset:
        return stepped
    obs_st, state_st, reward, terminated, truncated, info = stepped
    done = jnp.logical_or(terminated, truncated)
    obs_re, state_re = reset_states(env, k_reset, params, done, reset_pool)
    info = {**info, "terminated": terminated, "truncated": truncated, "final_observation": obs_st}
    return _select(done, obs_re, obs_st), _select(done, state_re, state_st), reward, terminated, truncated, info
