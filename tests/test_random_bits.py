"""The batch's random words (``obsjax.envs.random_bits``) are jax's own threefry words, faster."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32
from scipy import stats

from obsjax.envs import random_bits
from tests import exact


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


def test_a_blocks_two_words_keep_every_bit_through_their_complex_pair():
    """``bits`` carries each block's two words as one complex64 number (so XLA hashes a block once):
    every word comes back bit for bit, NaN patterns (signalling and quiet, either sign), infinities,
    subnormals and zeros included, eagerly, under jit and behind the draw's conditional; and a
    whole step's draw of (3, 65536) words, jitted as the batched stepping draws it, is jax's."""
    special = [0x7F800001, 0x7FBFFFFF, 0xFF800001, 0xFFBFFFFF, 0x7FC00000, 0xFFC00001, 0x7FFFFFFF, 0xFFFFFFFF,
               0x7F800000, 0xFF800000, 0x00000001, 0x807FFFFF, 0x00000000, 0x80000000, 0x3F800000]  # fmt: skip
    rng = np.random.default_rng(0)
    words = np.concatenate([special, rng.integers(0, 2**32, 4096, dtype=np.uint64)]).astype(np.uint32)
    first, second = jnp.asarray(words), jnp.asarray(words[::-1].copy())

    def round_trip(a, b):
        return random_bits._unpaired(random_bits._paired(a, b))

    def behind_the_conditional(a, b):
        pairs = random_bits._written_once(lambda k: random_bits._paired(a, b), jnp.ones(2, jnp.uint32), a.shape,
                                          jnp.complex64)  # fmt: skip
        return random_bits._unpaired(pairs)

    for f in (round_trip, jax.jit(round_trip), jax.jit(behind_the_conditional)):
        got_first, got_second = f(first, second)
        np.testing.assert_array_equal(np.asarray(got_first), words)
        np.testing.assert_array_equal(np.asarray(got_second), words[::-1])
    key = jax.random.key(11)
    with jax.threefry_partitionable(False):
        expected = jax.random.bits(key, (3, 65536))
    np.testing.assert_array_equal(jax.jit(lambda k: random_bits.bits(k, (3, 65536)))(key), expected)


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


def test_packed_uniforms_take_every_bit_once_and_are_independent_and_uniform():
    """``packed_uniform``: four numbers from three words, made from exactly the bits the formula
    names (checked against numpy on the same words), each row uniform on ``uniform``'s 2^23 values
    (KS, and every one of a number's 23 bits set half the time), the rows uncorrelated; fewer than
    four rows are ``uniform``'s numbers exactly; a shape without a leading axis is refused."""
    key = jax.random.key(7)
    n = 100_000
    u = np.asarray(random_bits.packed_uniform(key, (6, n)))  # one group of four, then two rows of a word each
    words = np.asarray(random_bits.bits(key, (5, n)))
    top = words >> 9
    low = ((words[0] & 0x1FF) << 14) | ((words[1] & 0x1FF) << 5) | (words[2] & 0x1F)
    mantissas = np.stack([top[0], top[1], top[2], low, top[3], top[4]])
    np.testing.assert_array_equal(u, (mantissas | 0x3F800000).view(np.float32) - np.float32(1.0))
    assert u.min() >= 0.0 and u.max() < 1.0
    ints = (u * 2**23).astype(np.int64)
    for row in range(6):
        assert stats.kstest(u[row], stats.uniform(0, 1).cdf).pvalue > 1e-3
        share = ((ints[row][:, None] >> np.arange(23)) & 1).mean(0)  # each bit of the number
        assert np.all(np.abs(share - 0.5) < 5 * 0.5 / np.sqrt(n)), (row, share)
    corr = np.corrcoef(u)
    assert np.all(np.abs(corr[np.triu_indices(6, 1)]) < 0.01)
    for shape in [(1, 7), (3, 5), (2,), (0, 4)]:
        np.testing.assert_array_equal(random_bits.packed_uniform(key, shape, -1.0, 1.0),
                                      random_bits.uniform(key, shape, -1.0, 1.0))  # fmt: skip
    with pytest.raises(ValueError, match="leading axis"):
        random_bits.packed_uniform(key, ())
    # packed along another axis: the same formula on that axis's slices of bits(key, ...) drawn so
    across = np.asarray(random_bits.packed_uniform(key, (n, 6), axis=-1))
    words = np.asarray(random_bits.bits(key, (n, 5))).T
    low = ((words[0] & 0x1FF) << 14) | ((words[1] & 0x1FF) << 5) | (words[2] & 0x1F)
    mantissas = np.stack([words[0] >> 9, words[1] >> 9, words[2] >> 9, low, words[3] >> 9, words[4] >> 9], axis=-1)
    np.testing.assert_array_equal(across, (mantissas | 0x3F800000).view(np.float32) - np.float32(1.0))
    assert stats.kstest(across[:, 3], stats.uniform(0, 1).cdf).pvalue > 1e-3
    np.testing.assert_array_equal(
        random_bits.packed_uniform(key, (5, 6), axis=0), random_bits.packed_uniform(key, (5, 6))
    )
    with pytest.raises(ValueError, match="axis 2 is not an axis of shape"):
        random_bits.packed_uniform(key, (4, 4), axis=2)


def test_keys_that_are_not_threefry_are_refused():
    with pytest.raises(ValueError, match="threefry"):
        random_bits.bits(jax.random.key(0, impl="rbg"), (4,))
    with pytest.raises(ValueError, match="two uint32 words"):
        random_bits.bits(jnp.zeros(3, jnp.uint32), (4,))


def test_jax_random_lowered_unrolled_draws_what_the_rolled_loop_draws(monkeypatch):
    """``unroll_jax_threefry_on_cpu`` (which the commands call; the other tests run JAX's own rolled
    lowering, conftest) changes how jax.random's hash is lowered, not what it draws: keys, words,
    uniforms and normals equal those of JAX's own rolled CPU lowering, in both of JAX's layouts,
    small draws (unrolled: no loop left) and large ones (its own loop). Under
    ``OBSJAX_THREEFRY_LOWERING=rolled`` the call leaves JAX's lowering alone."""
    from jax._src.random import threefry2x32 as jax_threefry  # JAX's own CPU rule, to compare with
    from jax.extend.random import threefry2x32_p
    from jax.interpreters import mlir

    def draws(key):
        a, b = jax.random.split(key)
        return (jax.random.split(b, 3), jax.random.bits(a, (5, 7)), jax.random.uniform(b, (1001,)),
                jax.random.normal(a, (3, 4)), jax.random.randint(b, (9,), 0, 100))  # fmt: skip

    def roll():  # JAX's own CPU rule back, and the module told so
        mlir.register_lowering(threefry2x32_p, jax_threefry._threefry2x32_cpu_lowering_rule, platform="cpu")
        random_bits._unrolled = False

    key = jax.random.PRNGKey(11)
    out, loops = {}, {}
    session = random_bits.jax_threefry_unrolled()
    try:
        for lowering in ("rolled", "unrolled"):
            if lowering == "rolled":
                roll()
            else:
                monkeypatch.setenv("OBSJAX_THREEFRY_LOWERING", "rolled")
                random_bits.unroll_jax_threefry_on_cpu()  # a no-op under the variable
                assert not random_bits.jax_threefry_unrolled()
                monkeypatch.setenv("OBSJAX_THREEFRY_LOWERING", "loop")
                with pytest.raises(ValueError, match="must be 'unrolled' or 'rolled', got 'loop'"):
                    random_bits.unroll_jax_threefry_on_cpu()
                monkeypatch.setenv("OBSJAX_THREEFRY_LOWERING", "unrolled")
                random_bits.unroll_jax_threefry_on_cpu()
                assert random_bits.jax_threefry_unrolled()
            for partitionable in (True, False):
                with jax.threefry_partitionable(partitionable):
                    fn = jax.jit(lambda k: draws(k))  # a new function: lowered now, under this rule
                    out[lowering, partitionable] = jax.tree.map(np.asarray, fn(key))
                    small = jax.jit(lambda k: jax.random.normal(jax.random.split(k)[1], (2, 3)))
                    big = jax.jit(lambda k: jax.random.bits(k, (4 * random_bits.UNROLLED_UP_TO,)))
                    loops[lowering, partitionable] = ["while" in f.lower(key).as_text() for f in (small, big)]
    finally:  # the session's lowering back
        if session:
            random_bits.unroll_jax_threefry_on_cpu()
        else:
            roll()
    for partitionable in (True, False):
        for a, b in zip(jax.tree.leaves(out["rolled", partitionable]), jax.tree.leaves(out["unrolled", partitionable])):
            np.testing.assert_array_equal(a, b)
        assert loops["rolled", partitionable] == [True, True] and loops["unrolled", partitionable] == [False, True]


def test_normals_drawn_together_are_jax_random_normals_each_under_its_key():
    """``normals`` hashes every draw's counters in one call; each draw equals ``jax.random.normal`` of
    its key and shape (odd and even sizes, one number, typed and raw keys, vmapped), to the bit under
    XLA's default emitters (``tests/exact.py``)."""
    shapes = ((64, 3), (1,), (7, 5), (64, 64), (3,))
    keys = jax.random.split(jax.random.key(11), len(shapes))
    expected = exact.jit(lambda ks: [jax.random.normal(k, s) for k, s in zip(ks, shapes)])(keys)
    together = exact.jit(lambda ks: random_bits.normals(ks, shapes))
    for got in (together(keys), together(jax.vmap(jax.random.key_data)(keys))):
        for e, g in zip(expected, got, strict=True):
            np.testing.assert_array_equal(g, e)
    lanes = jax.random.split(jax.random.key(12), 3)
    split = lambda k: jax.random.split(k, 2)  # noqa: E731
    drawn = exact.jit(jax.vmap(lambda k: random_bits.normals(split(k), [(5,), (2, 3)])))(lanes)
    alone = exact.jit(
        jax.vmap(lambda k: [jax.random.normal(split(k)[0], (5,)), jax.random.normal(split(k)[1], (2, 3))])
    )
    for d, a in zip(drawn, alone(lanes), strict=True):
        np.testing.assert_array_equal(d, a)
    rbg = jax.random.split(jax.random.key(13, impl="rbg"), 2)  # another implementation: jax's own draws
    for got, k, shape in zip(random_bits.normals(rbg, [(4,), (2, 3)]), rbg, [(4,), (2, 3)], strict=True):
        np.testing.assert_array_equal(got, jax.random.normal(k, shape))
    with pytest.raises(ValueError, match="one key a shape"):
        random_bits.normals(keys[:2], shapes)
