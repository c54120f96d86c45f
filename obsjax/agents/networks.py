"""MLPs as in stable-baselines' ``MlpPolicy``: tanh hidden layers, orthogonal init.

Hidden layers use orthogonal weights with scale sqrt(2) and zero biases; the policy's output layer
uses scale 0.01 and the value's scale 1, as stable-baselines' ``linear(..., init_scale)`` does.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


class MLP(nn.Module):
    hidden: Sequence[int]
    out_dim: int
    out_scale: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for h in self.hidden:
            x = nn.Dense(h, kernel_init=nn.initializers.orthogonal(np.sqrt(2.0)), bias_init=nn.initializers.zeros)(x)
            x = jnp.tanh(x)
        return nn.Dense(self.out_dim, kernel_init=nn.initializers.orthogonal(self.out_scale), bias_init=nn.initializers.zeros)(x)
