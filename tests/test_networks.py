"""The networks' initialisation: orthogonal, and free of LAPACK calls when vmapped over seeds."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import obsjax
from obsjax.agents.networks import orthogonal
from obsjax.agents.policy import make_policy


@pytest.mark.parametrize("shape", [(4, 64), (64, 64), (64, 6), (64, 1)])
def test_orthogonal_init_is_orthogonal(shape):
    w = np.asarray(orthogonal(np.sqrt(2.0))(jax.random.PRNGKey(0), shape), np.float64)
    gram = w.T @ w if shape[0] >= shape[1] else w @ w.T
    np.testing.assert_allclose(gram, 2.0 * np.eye(gram.shape[0]), atol=1e-5)


def test_vmapped_policy_init_uses_no_lapack_qr():
    """A batched LAPACK QR (flax's orthogonal init under vmap) deadlocked jaxlib's 2-thread CPU pool."""
    env, params = obsjax.make("CartPole-v1", "A")
    policy = make_policy(env, params)
    hlo = jax.jit(jax.vmap(policy.init)).lower(jax.random.split(jax.random.PRNGKey(0), 4)).as_text()
    assert "geqrf" not in hlo and "lapack" not in hlo.lower()
    p = jax.vmap(policy.init)(jax.random.split(jax.random.PRNGKey(0), 2))
    k = p["actor"]["net"]["params"]["Dense_1"]["kernel"]
    assert float(abs(k[0] - k[1]).max()) > 0.1  # seeds differ
