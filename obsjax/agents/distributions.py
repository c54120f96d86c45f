"""Factored action distributions over (control, observation decision).

A distribution is described by a static ``ActionDist`` (which parts, their sizes) and a pytree of
parameters produced by the policy network. The product distribution's log-prob, entropy and KL
are the sums over its parts:

    log pi(a) = log pi_c(control) + log pi_d(decision)
    H[pi]     = H[pi_c] + H[pi_d]
    KL(p||q)  = KL(p_c||q_c) + KL(p_d||q_d)

with the decision's term left out of each at samples where the env did not read the decision (``read``).

Parts (each a small set of pure functions):

- ``categorical(k)``: logits (k,); sample an int scalar.
- ``diag_gaussian(d)``: mean (d,) and a state-independent log std (d,), as stable-baselines'
  ``DiagGaussianProbabilityDistribution``.
- ``bernoulli(shape)``: logits of shape ``shape`` (``()`` for one bit); sample int32 bits.
- ``categoricals(n, k)``: ``n`` independent k-way choices (stable-baselines' MultiDiscrete).
- ``empty()``: the "none" scenario's decision, shape (0,); contributes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

LOG_2PI = math.log(2 * math.pi)


class Part(NamedTuple):
    name: str
    num_inputs: int  # network outputs this part consumes (Gaussian log std is a separate param)
    logstd_dim: int  # size of a state-independent log std parameter (0 if none)
    params: Callable[[jax.Array, jax.Array], Any]  # (net outputs slice, logstd) -> dist params
    sample: Callable[[jax.Array, Any], jax.Array]
    mode: Callable[[Any], jax.Array]
    log_prob: Callable[[Any, jax.Array], jax.Array]
    entropy: Callable[[Any], jax.Array]
    kl: Callable[[Any, Any], jax.Array]


def categorical(k: int) -> Part:
    def log_prob(p, a):
        logp = jax.nn.log_softmax(p)
        return jnp.take_along_axis(logp, a[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(p):
        logp = jax.nn.log_softmax(p)
        return -jnp.sum(jnp.exp(logp) * logp, axis=-1)

    def kl(p, q):
        lp, lq = jax.nn.log_softmax(p), jax.nn.log_softmax(q)
        return jnp.sum(jnp.exp(lp) * (lp - lq), axis=-1)

    return Part(
        "categorical",
        k,
        0,
        lambda out, logstd: out,
        lambda key, p: jax.random.categorical(key, p).astype(jnp.int32),
        lambda p: jnp.argmax(p, axis=-1).astype(jnp.int32),
        log_prob,
        entropy,
        kl,
    )


def diag_gaussian(d: int) -> Part:
    def log_prob(p, a):
        mean, logstd = p
        z = (a - mean) * jnp.exp(-logstd)
        return jnp.sum(-0.5 * z**2 - logstd - 0.5 * LOG_2PI, axis=-1)

    def entropy(p):
        _, logstd = p
        return jnp.sum(logstd + 0.5 * (LOG_2PI + 1.0), axis=-1)

    def kl(p, q):
        (m0, s0), (m1, s1) = p, q
        return jnp.sum(s1 - s0 + (jnp.exp(2 * s0) + (m0 - m1) ** 2) / (2 * jnp.exp(2 * s1)) - 0.5, axis=-1)

    return Part(
        "diag_gaussian",
        d,
        d,
        lambda out, logstd: (out, jnp.broadcast_to(logstd, out.shape)),
        lambda key, p: p[0] + jnp.exp(p[1]) * jax.random.normal(key, p[0].shape),
        lambda p: p[0],
        log_prob,
        entropy,
        kl,
    )


def bernoulli(shape: tuple[int, ...] = ()) -> Part:
    size = math.prod(shape)
    axes = tuple(range(-len(shape), 0))

    def log_prob(p, a):
        a = a.astype(p.dtype)
        return jnp.sum(a * jax.nn.log_sigmoid(p) + (1 - a) * jax.nn.log_sigmoid(-p), axis=axes)

    def entropy(p):
        q = jax.nn.sigmoid(p)
        return jnp.sum(-(q * jax.nn.log_sigmoid(p) + (1 - q) * jax.nn.log_sigmoid(-p)), axis=axes)

    def kl(p, q):
        a = jax.nn.sigmoid(p)
        return jnp.sum(
            a * (jax.nn.log_sigmoid(p) - jax.nn.log_sigmoid(q))
            + (1 - a) * (jax.nn.log_sigmoid(-p) - jax.nn.log_sigmoid(-q)),
            axis=axes,
        )

    return Part(
        "bernoulli",
        size,
        0,
        lambda out, logstd: out.reshape(out.shape[:-1] + shape),
        lambda key, p: jax.random.bernoulli(key, jax.nn.sigmoid(p)).astype(jnp.int32),
        lambda p: (p > 0).astype(jnp.int32),
        log_prob,
        entropy,
        kl,
    )


def categoricals(n: int, k: int) -> Part:
    """``n`` independent categoricals over ``k`` values each (stable-baselines' ``MultiDiscrete([k] * n)``):
    logits (n * k,); sample int32 (n,)."""

    def split(p):
        return p.reshape(p.shape[:-1] + (n, k))

    def log_prob(p, a):
        logp = jax.nn.log_softmax(p, axis=-1)
        return jnp.sum(jnp.take_along_axis(logp, a[..., None].astype(jnp.int32), axis=-1)[..., 0], axis=-1)

    def entropy(p):
        logp = jax.nn.log_softmax(p, axis=-1)
        return -jnp.sum(jnp.exp(logp) * logp, axis=(-2, -1))

    def kl(p, q):
        lp, lq = jax.nn.log_softmax(p, axis=-1), jax.nn.log_softmax(q, axis=-1)
        return jnp.sum(jnp.exp(lp) * (lp - lq), axis=(-2, -1))

    return Part(
        "categoricals",
        n * k,
        0,
        lambda out, logstd: split(out),
        lambda key, p: jax.random.categorical(key, p).astype(jnp.int32),
        lambda p: jnp.argmax(p, axis=-1).astype(jnp.int32),
        log_prob,
        entropy,
        kl,
    )


def empty() -> Part:
    def zero(p, *_):
        return jnp.zeros(p.shape[:-1])

    return Part(
        "empty",
        0,
        0,
        lambda out, logstd: out,
        lambda key, p: jnp.zeros(p.shape[:-1] + (0,), jnp.float32),
        lambda p: jnp.zeros(p.shape[:-1] + (0,), jnp.float32),
        lambda p, a: zero(p),
        zero,
        lambda p, q: zero(p),
    )


class ActionDist(NamedTuple):
    """The product of a control part and a decision part."""

    control: Part
    decision: Part

    @property
    def num_outputs(self) -> int:
        return self.control.num_inputs + self.decision.num_inputs

    @property
    def logstd_dims(self) -> tuple[int, int]:
        return self.control.logstd_dim, self.decision.logstd_dim

    def from_outputs(self, out: jax.Array, logstd: tuple[jax.Array, jax.Array]) -> tuple[Any, Any]:
        k = self.control.num_inputs
        return self.control.params(out[..., :k], logstd[0]), self.decision.params(out[..., k:], logstd[1])

    def sample(self, key, p):
        kc, kd = jax.random.split(key)
        return self.control.sample(kc, p[0]), self.decision.sample(kd, p[1])

    def mode(self, p):
        return self.control.mode(p[0]), self.decision.mode(p[1])

    # ``read`` (optional, a bool per sample): whether the env read the decision at that sample (the
    # timer scenario reads none while its countdown runs). Where it did not, the decision changed
    # nothing, so its term is left out: log pi(a) = log pi_c(control), likewise entropy and KL.
    def log_prob(self, p, a, read=None):
        return self.control.log_prob(p[0], a[0]) + _where_read(read, self.decision.log_prob(p[1], a[1]))

    def entropy(self, p, read=None):
        return self.control.entropy(p[0]) + _where_read(read, self.decision.entropy(p[1]))

    def kl(self, p, q, read=None):
        return self.control.kl(p[0], q[0]) + _where_read(read, self.decision.kl(p[1], q[1]))


def _where_read(read, term):
    return term if read is None else jnp.where(read, term, 0.0)


FAMILIES = ("categorical", "bernoulli", "gaussian")


def part_for_space(space, family: str | None = None) -> Part:
    """The distribution part for a gymnax space.

    By default the space decides: Discrete -> categorical, Box (d,) -> diagonal Gaussian (empty for
    shape (0,)), MultiBinary -> Bernoullis. ``family`` (one of ``FAMILIES``) asks for another
    family the space admits: ``"bernoulli"`` for a ``Discrete(2)`` bit (Scenario B's skip decision
    declares it, since a bit is a Bernoulli and not a two-way softmax of two free logits).
    """
    from gymnax.environments import spaces

    from obsjax.observation.spaces import MultiBinary

    if family is not None and family not in FAMILIES:
        raise ValueError(f"unknown distribution family {family!r}; valid: {', '.join(FAMILIES)}")
    if isinstance(space, MultiBinary):
        inferred, part = "bernoulli", lambda: bernoulli(space.shape)
    elif isinstance(space, spaces.Discrete):
        if family == "bernoulli" and space.n == 2:
            return bernoulli(())
        inferred, part = "categorical", lambda: categorical(space.n)
    elif isinstance(space, spaces.Box):
        if len(space.shape) == 0:
            raise ValueError("scalar Box action spaces are not supported; use shape (1,)")
        if len(space.shape) != 1:
            raise ValueError(f"only flat Box action spaces are supported, got shape {space.shape}")
        if space.shape[0] == 0:
            return empty()
        inferred, part = "gaussian", lambda: diag_gaussian(space.shape[0])
    else:
        raise ValueError(f"no distribution for action space {space!r}; supported: Discrete, Box (d,), MultiBinary")
    if family is not None and family != inferred:
        raise ValueError(f"a {family} distribution does not fit the action space {space!r} (it takes {inferred})")
    return part()
