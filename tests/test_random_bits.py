"""The batch's random words (``obsjax.envs.random_bits``) are jax's own threefry words, faster."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32
from scipy import stats

from obsjax.envs import random_bits


@pytest.mark.parametrize("shape", [(1,), (7,), (8,), (3, 5), (4, 1024)])
def test_the_words_are_jaxs_own_threefry_words(shape):
    """Equal to ``jax.random.bits`` and ``jax.random.uniform`` in jax's original (non-partitionable)
    layout, for even and odd sizes, typed and raw keys; and the unrolled hash is jax's ``threefry_2x32``."""
    for seed in (0, 1, 2**31 + 5):
        key = jax.random.key(seed)
        with jax.threefry_partitionable(False):
            expected = jax.random.bits(key, shape)
            expected_uniform = jax.random.uniform(key, shape, minval=-1.0, maxval=1.0)
        np.testing.assert_array_equal(random_bits.bits(key, shape), expected)
        np.testing.assert_array_equal(random_bits.bits(jax.random.key_data(key), shape), expected)
        np.testing.assert_array_equal(random_bits.uniform(key, shape, -1.0, 1.0), expected_uniform)
    words = jnp.asarray([0x243F6A88, 0x85A308D3, 0xFFFFFFFF, 0, 7, 2**31], jnp.uint32)
    k = jnp.asarray([0x13198A2E, 0x03707344], jnp.uint32)
    x0, x1 = random_bits.threefry2x32(k[0], k[1], words[:3], words[3:])
    np.testing.assert_array_equal(jnp.concatenate([x0, x1]), threefry_2x32(k, words))


def test_uniforms_are_uniform_and_lanes_draw_as_alone():
    """200,000 numbers on [-1, 1) pass a KS test, neighbours are uncorrelated; vmapped over keys, each
    lane's words are the ones its key gives alone (nothing leaks between seeds)."""
    u = np.asarray(random_bits.uniform(jax.random.key(3), (200_000,), -1.0, 1.0))
    assert u.min() >= -1.0 and u.max() < 1.0
    assert stats.kstest(u, stats.uniform(-1, 2).cdf).pvalue > 1e-3
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01
    assert abs(np.corrcoef(u[:100_000], u[100_000:])[0, 1]) < 0.01  # a block's two words
    keys = jax.random.split(jax.random.key(4), 3)
    together = jax.jit(jax.vmap(lambda k: random_bits.bits(k, (5, 6))))(keys)
    for i in range(3):
        np.testing.assert_array_equal(together[i], random_bits.bits(keys[i], (5, 6)))


def test_keys_that_are_not_threefry_are_refused():
    with pytest.raises(ValueError, match="threefry"):
        random_bits.bits(jax.random.key(0, impl="rbg"), (4,))
    with pytest.raises(ValueError, match="two uint32 words"):
        random_bits.bits(jnp.zeros(3, jnp.uint32), (4,))
