"""The networks: orthogonal initialisation, free of LAPACK calls when vmapped over seeds, and input scaling."""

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


def test_bounds_input_scaling_maps_finite_bounds_to_unit_range():
    """Mountain Car's bounds to [-1, 1] by hand; CartPole's unbounded velocities (gym's float max) untouched."""
    from obsjax.agents.policy import input_scaler

    env, params = obsjax.make("MountainCarContinuous-v0", "none")
    scale = input_scaler(env.observation_space(params), "bounds")
    obs = np.array([[-1.2, -0.07], [0.6, 0.07], [-0.3, 0.0], [-0.525, 0.035]], np.float32)
    np.testing.assert_allclose(scale(obs), [[-1, -1], [1, 1], [0, 0], [-0.25, 0.5]], atol=1e-6)
    env, params = obsjax.make("CartPole-v1", "B")
    scale = input_scaler(env.observation_space(params), "bounds")
    np.testing.assert_allclose(
        scale(np.array([2.4, 3.0, -0.2094395, -5.0], np.float32)), [0.5, 3.0, -0.5, -5.0], atol=1e-5
    )
    assert input_scaler(env.observation_space(params), "raw")(obs) is obs
    with pytest.raises(ValueError, match="valid: raw, bounds"):
        input_scaler(env.observation_space(params), "running")


def test_bounds_input_scaling_reaches_both_networks():
    """The scaled policy on obs equals the unscaled one's networks on the scaled obs (same parameters)."""
    env, params = obsjax.make("MountainCarContinuous-v0", "B")
    plain, scaled = make_policy(env, params, (8,)), make_policy(env, params, (8,), input_scaling="bounds")
    p = plain.init(jax.random.PRNGKey(0))
    obs = np.array([0.5, 0.07], np.float32)
    unit = np.array([(0.5 + 0.3) / 0.9, 1.0], np.float32)
    np.testing.assert_allclose(scaled.critic(p["critic"], obs), plain.critic(p["critic"], unit), rtol=1e-6)
    np.testing.assert_allclose(scaled.actor(p["actor"], (), obs)[1][0][0], plain.actor(p["actor"], (), unit)[1][0][0])
    assert not np.allclose(plain.critic(p["critic"], obs), plain.critic(p["critic"], unit))
