"""What an algorithm is: its config, ``init`` and ``update``, and the pieces algorithms share.

An algorithm module (``trpo.py``, ``ppo.py``) defines

- ``Config``: a ``flax.struct`` dataclass of its hyperparameters, each declared once with
  ``setting(default, help, traced=...)``. A *traced* setting is a pytree leaf: it reaches the
  compiled program as an array, so ``jax.vmap`` over a grid of it trains the whole grid in one
  call. A *static* one (sizes, loop counts) is part of the pytree's structure and shapes the
  program. Settings declare their valid range too (``low``, ``high``), checked in one place;
- ``init(params, config) -> opt_state``;
- ``update(policy, params, opt_state, batch, key, config) -> (params, opt_state, UpdateStats)``,
  where ``config``'s traced leaves are arrays;

and one ``Algorithm`` value naming them, which ``agents/registry.py`` lists. Adding an algorithm
is one new module and one registry line; the trainer and the command line find everything else
(flags, help, validation) in the registered ``Config``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct


def setting(
    default: Any,
    help: str,
    *,
    traced: bool = False,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
) -> Any:
    """A config field: its default, help text, whether it is traced, and its valid range.

    ``low``/``high`` bound the value (``low_open``: strictly above ``low``); numbers must also be
    finite. Used by the algorithm configs and by ``TrainConfig``.
    """
    metadata = {"help": help, "low": low, "high": high, "low_open": low_open}
    return struct.field(pytree_node=traced, default=default, metadata=metadata)


def check_range(name: str, value: Any, f: dataclasses.Field) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite number within ``f``'s declared range."""
    low, high, low_open = f.metadata.get("low"), f.metadata.get("high"), f.metadata.get("low_open", False)
    if (low is None and high is None) or value is None:  # no range declared, or an optional setting left unset
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {value}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be <= {high:g}, got {value}")


_TYPE_NAMES = {
    bool: ("true or false", "booleans"),
    int: ("an integer", "integers"),
    float: ("a number", "numbers"),
    str: ("a string", "strings"),
    type(None): ("null", "nulls"),
}


def _type_name(hint: Any) -> str:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(hint))
    if typing.get_origin(hint) is tuple:
        return "a list of " + _TYPE_NAMES.get(typing.get_args(hint)[0], ("", "values"))[1]
    return _TYPE_NAMES.get(hint, (str(hint), ""))[0]


def _has_type(value: Any, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_has_type(value, a) for a in typing.get_args(hint))
    if origin is tuple:
        item = typing.get_args(hint)[0]
        return isinstance(value, tuple) and all(_has_type(v, item) for v in value)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    return True  # an unannotated or structured field (algo_config) is checked by its owner


def check_type(name: str, value: Any, hint: Any) -> None:
    """Raise ``ValueError`` naming the field, the value and the expected type unless ``value`` has
    ``hint``'s type (ints count as floats; a bool is not a number, nor a string a bool)."""
    if not _has_type(value, hint):
        raise ValueError(f"{name} must be {_type_name(hint)}, got {value!r} ({type(value).__name__})")


def without_none(hint: Any) -> Any:
    """An optional field's type without its None (``X | None`` -> ``X``); any other type as it is."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def parse_text(name: str, text: str, hint: Any) -> Any:
    """A command-line word as ``hint``'s type (the element type for a tuple): bools accept
    true/false/1/0/yes/no, anything else is refused with the field's name."""
    hint = without_none(hint)
    if typing.get_origin(hint) is tuple:
        hint = typing.get_args(hint)[0]
    if hint is bool:
        words = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
        if text.lower() not in words:
            raise ValueError(f"{name} must be one of true, false, 1, 0, yes, no; got {text!r}")
        return words[text.lower()]
    try:
        return hint(text)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {_type_name(hint)}, got {text!r}") from None


def check_settings(config: Any) -> None:
    """Check every field of a config dataclass: its annotated type, then its declared range (``setting``)."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        check_type(f.name, value, hints.get(f.name, Any))
        check_range(f.name, value, f)


def is_traced(f: dataclasses.Field) -> bool:
    return bool(f.metadata.get("pytree_node", True))


def traced(config: Any) -> Any:
    """``config`` with every traced setting as a float32 array (static ones stay Python values)."""
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), config)


class Sequences(NamedTuple):
    """A recurrent policy's view of a batch: time-major (T, N, ...), one sequence per env."""

    obs: jax.Array
    actions: Any
    log_prob: jax.Array
    advantages: jax.Array
    targets: jax.Array
    memory: Any  # the policy's state after each step (its critic reads it)
    starts: jax.Array  # (T, N): an episode begins at this step (the carry is zeroed before it)
    carry: Any  # (T, N, ...): the policy's carry before each step, as collected
    decision_read: Any = None  # (T, N) as ``Batch.decision_read``


class Batch(NamedTuple):
    """One update's data, flattened time-major (index t * num_envs + n).

    For a recurrent policy also ``memory`` (its state after each step, which its critic reads) and
    ``sequences``, the same data unflattened; both None for an MLP. ``decision_read``: where the
    env read the decision (the timer's), to leave the others out of log-probs, entropy and KL
    (``log_prob`` is then of the read parts alone); None: every decision counts."""

    obs: jax.Array
    actions: Any
    log_prob: jax.Array
    advantages: jax.Array
    targets: jax.Array
    memory: Any = None
    sequences: Sequences | None = None
    decision_read: jax.Array | None = None


def batch_dist_params(policy, actor_params, batch: Batch) -> Any:
    """The policy's distribution parameters at every sample of ``batch`` (flat, time-major): for a
    recurrent policy replayed over each env's whole sequence from the carry stored at the batch start."""
    if not policy.recurrent:
        return policy.actor(actor_params, (), batch.obs)[1]
    seq = batch.sequences
    if seq is None:
        raise ValueError("a recurrent policy's batch needs its sequences (Batch.sequences)")
    out = policy.sequence_actor(actor_params, jax.tree.map(lambda c: c[0], seq.carry), seq.obs, seq.starts)
    return jax.tree.map(lambda x: x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:]), out)


def segments(seq: Sequences, length: int) -> Sequences:
    """``seq`` (T, N, ...) cut into T / length segments per env: (length, T / length * N, ...), each
    segment's carry its first step's stored one (shape (T / length * N, ...))."""
    T, N = seq.starts.shape
    if T % length:
        raise ValueError(f"the sequence length {length} must divide the steps per env in a batch ({T})")
    k = T // length

    def cut(x):  # (T, N, ...) -> (length, k * N, ...): segment j of env n is column j * N + n
        return x.reshape((k, length, N) + x.shape[2:]).swapaxes(0, 1).reshape((length, k * N) + x.shape[2:])

    cut_seq = jax.tree.map(cut, seq._replace(carry=()))

    def first(c):  # the carry before each segment's first step: (k * N, ...)
        return c.reshape((k, length, N) + c.shape[2:])[:, 0].reshape((k * N,) + c.shape[2:])

    return cut_seq._replace(carry=jax.tree.map(first, seq.carry))


class UpdateStats(NamedTuple):
    """What every algorithm reports of an update."""

    kl: jax.Array  # mean KL(old || new) of the policy step
    entropy: jax.Array
    value_loss: jax.Array
    accepted: jax.Array  # TRPO: the line search took a step; PPO: always


class Split(NamedTuple):
    """An update that is a policy step and then a value fit which the next rollout does not wait for
    (TRPO's): ``actor_update(policy, actor_params, batch, config) -> out`` (``actor(out)`` the new
    actor parameters; no random numbers), ``critic_update(policy, critic_params, opt_state, batch,
    key, config) -> (critic_params, opt_state, value_loss)``, and ``stats(out, value_loss) ->
    UpdateStats``. The update must be the policy step then the value fit with the update's key, so
    that the trainer's pipelined run (``Trainer.run_pipelined``: the value fit of one update beside
    the next rollout, on another device) is the same training."""

    actor: Callable[[Any], Any]
    actor_update: Callable[..., Any]
    critic_update: Callable[..., tuple[Any, Any, Any]]
    stats: Callable[[Any, Any], UpdateStats]


class Algorithm(NamedTuple):
    name: str
    Config: type  # its config dataclass; ``Config()`` are the defaults
    init: Callable[[Any, Any], Any]  # (params, config) -> opt_state
    update: Callable[..., tuple[Any, Any, UpdateStats]]  # (policy, params, opt_state, batch, key, config)
    # (config, batch_size) -> None; raises ValueError on settings that do not fit the batch
    check: Callable[[Any, int], None] = lambda config, batch_size: None
    # True for an algorithm that differentiates its networks in reverse mode only (never ``jax.jvp``):
    # their layers then get ``networks.reverse_mode_dot_general``'s faster backward pass
    reverse_mode_only: bool = False
    # an update that splits into a policy step and a value fit (``Split``), or None (PPO's joint update)
    split: Split | None = None


PERMUTATION_TIE_BOUND = 2.0**-20  # at most this chance that some pair is tied in every round (below)
PACKED_PERMUTATION_MAX = 2**16  # larger permutations are jax.random.permutation's


def _index_bits(n: int) -> int:
    """The low bits of ``permutation``'s packed words that hold an index below ``n``."""
    return max(1, (n - 1).bit_length())


def permutation_rounds(n: int) -> int:
    """Rounds of ``permutation`` for ``n`` items: the fewest for which the chance that some pair of
    items draws the same random bits in every round, n(n-1)/2 * 2^-(32-b) per round with b the index
    bits, is at most ``PERMUTATION_TIE_BOUND`` (n = 2048: 2 rounds)."""
    bits = _index_bits(n)
    pairs = n * (n - 1) / 2
    rounds = 1
    while pairs * 2.0 ** (-(32 - bits) * rounds) > PERMUTATION_TIE_BOUND:
        rounds += 1
    return rounds


def permutation(key: jax.Array, n: int) -> jax.Array:
    """A uniformly random permutation of ``range(n)`` (int32), drawn by sorting single 32-bit words.

    ``jax.random.permutation`` sorts random keys carrying the indices, a two-operand sort, which XLA's
    CPU backend runs 4-5x slower than a sort of one array of words (measured: 5.0 against 1.1 ms for
    16 vmapped sorts of 2048); at PPO's and TRPO's minibatch shuffles it was a quarter of a PPO
    update with 16 seeds (profiled). Here each round packs random bits above each position's index
    into one uint32 word, ``(bits << b) | i`` with b = the bits an index needs, sorts the words and
    reads the indices from their low bits. Items whose random parts tie keep their order from the
    round before, so ``permutation_rounds(n)`` rounds make a pair tied in every round (the only way
    the result can differ from uniform) rarer than ``PERMUTATION_TIE_BOUND``; jax's own tie rate for
    one round of 32-bit keys at n = 1024 is about 1e-4. For n above ``PACKED_PERMUTATION_MAX`` this
    is ``jax.random.permutation``."""
    if n > PACKED_PERMUTATION_MAX:
        return jax.random.permutation(key, n).astype(jnp.int32)
    bits = _index_bits(n)
    index = jnp.arange(n, dtype=jnp.uint32)
    perm = index
    for k in jax.random.split(key, permutation_rounds(n)):
        words = (jax.random.bits(k, (n,), jnp.uint32) << bits) | index
        perm = perm[jnp.sort(words) & jnp.uint32((1 << bits) - 1)]
    return perm.astype(jnp.int32)


def shuffled_minibatches(key: jax.Array, size: int, minibatch: int) -> jax.Array:
    """Indices of one epoch: a random permutation of ``size`` (``permutation``) cut into
    (size // minibatch, minibatch); the partial last minibatch is dropped."""
    num_mb = size // minibatch
    return permutation(key, size)[: num_mb * minibatch].reshape(num_mb, minibatch)
