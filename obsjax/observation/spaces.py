"""A gymnax-style space gymnax lacks: independent binary choices."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from gymnax.environments import spaces


class MultiBinary(spaces.Space):
    """``n`` independent bits in {0, 1} (int32), sampled uniformly."""

    def __init__(self, n: int):
        self.n = int(n)
        self.shape = (self.n,)
        self.dtype = jnp.int32

    def __repr__(self) -> str:
        return f"MultiBinary({self.n})"

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.bernoulli(key, 0.5, self.shape).astype(self.dtype)

    def contains(self, x: jax.Array) -> jax.Array:
        x = jnp.asarray(x)
        return jnp.logical_and(x.shape == self.shape, jnp.all((x == 0) | (x == 1)))
