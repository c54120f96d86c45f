"""MLPs as in stable-baselines' ``MlpPolicy``: tanh hidden layers, orthogonal init.

Hidden layers use orthogonal weights (``orthogonal`` below) with scale sqrt(2) and zero biases; the
policy's output layer uses scale 0.01 and the value's scale 1, as stable-baselines' ``linear(..., init_scale)`` does.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


def orthogonal(scale: float = 1.0):
    """Orthogonal initialisation (Haar-distributed, like ``flax.linen.initializers.orthogonal``).

    Built by Gram-Schmidt (twice, for stability) from plain matrix products rather than a LAPACK
    QR: under ``jax.vmap`` over seeds a batched QR runs through jaxlib's CPU ``ParallelBatchMap``,
    which was seen to deadlock on this 2-core machine (both pool threads waiting on each other).
    Gram-Schmidt's R has a positive diagonal, so Q has the same distribution as a sign-corrected QR.
    """

    def init(key, shape, dtype=jnp.float32):
        n_rows, n_cols = int(np.prod(shape[:-1])), shape[-1]
        m, n = max(n_rows, n_cols), min(n_rows, n_cols)
        a = jax.random.normal(key, (m, n), jnp.float32)

        def column(j, q):
            v = a[:, j]
            for _ in range(2):  # unfilled columns of q are zero, so q q^T v projects on the filled ones
                v = v - q @ (q.T @ v)
            return q.at[:, j].set(v / jnp.linalg.norm(v))

        q = jax.lax.fori_loop(0, n, column, jnp.zeros((m, n), jnp.float32))
        if n_rows < n_cols:
            q = q.T
        return (scale * q).reshape(shape).astype(dtype)

    return init


class MLP(nn.Module):
    hidden: Sequence[int]
    out_dim: int
    out_scale: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for h in self.hidden:
            x = nn.Dense(h, kernel_init=orthogonal(np.sqrt(2.0)), bias_init=nn.initializers.zeros)(x)
            x = jnp.tanh(x)
        return nn.Dense(self.out_dim, kernel_init=orthogonal(self.out_scale), bias_init=nn.initializers.zeros)(x)


class RecurrentMLP(nn.Module):
    """A tanh embedding of ``hidden[0]`` units, a GRU cell of ``gru`` units, then tanh layers of
    ``hidden[1:]`` and a linear output; ``(h, x) -> (h', y)``, over any leading batch dims.

    Every kernel is orthogonal (``orthogonal``, no LAPACK QR): the embedding and hidden layers at
    sqrt(2), the GRU's input and recurrent kernels at 1, the output at ``out_scale``."""

    hidden: Sequence[int]
    gru: int
    out_dim: int
    out_scale: float

    @nn.compact
    def __call__(self, h: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = jnp.tanh(nn.Dense(self.hidden[0], kernel_init=orthogonal(np.sqrt(2.0)), bias_init=nn.initializers.zeros)(x))
        h, y = nn.GRUCell(self.gru, kernel_init=orthogonal(1.0), recurrent_kernel_init=orthogonal(1.0))(h, x)
        for size in self.hidden[1:]:
            y = jnp.tanh(nn.Dense(size, kernel_init=orthogonal(np.sqrt(2.0)), bias_init=nn.initializers.zeros)(y))
        out = nn.Dense(self.out_dim, kernel_init=orthogonal(self.out_scale), bias_init=nn.initializers.zeros)(y)
        return h, out
