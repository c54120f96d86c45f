"""Random words for a whole batch at once: jax's threefry-2x32, faster on the CPU.

``jax.random`` on the CPU lowers threefry-2x32 as a rolled loop (five passes of four rounds, each
pass reading and writing the whole array), and under ``jax_threefry_partitionable`` (jax's default
since 0.5) ``jax.random.bits`` hashes one counter block per 32-bit word and keeps the xor of the
block's two output words, so each word costs a whole block. Here the 20 rounds are unrolled array
ops, which XLA compiles into one vectorised loop, and each block gives two words: 3-4x the
numbers per second of ``jax.random.uniform`` at 8192-65536 x 4 numbers (docs/benchmarks.md,
"Random words").

The words are exactly jax's: ``threefry2x32`` is jax's ``threefry_2x32`` hash, and ``bits(key,
shape)`` equals ``jax.random.bits(key, shape)`` under ``jax.threefry_partitionable(False)`` (jax's
original layout), ``uniform`` equals ``jax.random.uniform`` there (tested). A different key gives
an independent stream, as with ``jax.random``, and the words are a pure function of the key, so
vmapped over keys each lane gets what it would get alone. ``normals`` is several
``jax.random.normal`` draws, in jax's default (partitionable) layout, from one hash.

The words are computed inside a conditional XLA cannot resolve (``_written_once``). Left to itself XLA fuses
the unrolled hash into every reader of the words, and recomputes it in each: Scenario A's step,
whose noise is read in several places, ran 16% slower than with ``jax.random``, and two draws
summed 7x slower a word. XLA does not fuse across a conditional, and its CPU pipeline drops
``lax.optimization_barrier`` before fusion can see it.

Inside the conditional each block's two words leave the hash as one complex64 number
(``_paired``): XLA's CPU backend emits a fusion element by element, and written as the
concatenation of the blocks' first and second words each block was hashed twice, once for each
word. A draw of (3, 65536) words is 1.6x faster so (docs/benchmarks.md).
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

# threefry-2x32's rotation constants (Salmon et al. 2011, as jax's threefry2x32 has them)
_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)


def _rotate_left(x: jax.Array, d) -> jax.Array:
    """``x`` rotated left by ``d`` bits (a Python int, or a uint32 array inside a loop)."""
    return lax.shift_left(x, np.uint32(d) if isinstance(d, int) else d) | lax.shift_right_logical(x, np.uint32(32) - d)


def _round(x0: jax.Array, x1: jax.Array, r) -> tuple[jax.Array, jax.Array]:
    """One of threefry-2x32's rounds, rotating by ``r``."""
    x0 = x0 + x1
    return x0, x0 ^ _rotate_left(x1, r)


def threefry2x32(k0: jax.Array, k1: jax.Array, x0: jax.Array, x1: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The threefry-2x32 hash (20 rounds) of counter blocks (x0, x1) under the key (k0, k1), unrolled."""
    ks = (k0, k1, k0 ^ k1 ^ _PARITY)
    x0, x1 = x0 + ks[0], x1 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x0, x1 = _round(x0, x1, r)
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def key_words(key: jax.Array) -> jax.Array:
    """A key's two uint32 words: a typed threefry key's data, or a raw ``PRNGKey`` as it is."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        impl = str(jax.random.key_impl(key))
        if "threefry" not in impl:
            raise ValueError(f"random_bits draws with threefry keys; this key's implementation is {impl}")
        key = jax.random.key_data(key)
    if key.shape != (2,) or key.dtype != jnp.uint32:
        raise ValueError(f"expected a threefry key (two uint32 words), got shape {key.shape} and dtype {key.dtype}")
    return key


def bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Random uint32 words of ``shape``: with m = ceil(size / 2) blocks, word j < m is block j's first
    output and word m + j its second; block j's counter is (j, m + j), and (m - 1, 0) for the last
    block of an odd size (jax's original layout)."""
    shape = tuple(int(d) for d in shape)
    size = math.prod(shape)
    if size >= 2**32:
        raise ValueError(f"at most 2^32 - 1 words a draw, asked for {size}")
    half = -(-size // 2)

    def hashed(k: jax.Array) -> jax.Array:
        return _paired(*threefry2x32(k[0], k[1], *block_counters(size)))

    first, second = _unpaired(_written_once(hashed, key_words(key), (half,), jnp.complex64))
    return jnp.concatenate([first, second])[:size].reshape(shape)


def block_counters(size: int) -> tuple[jax.Array, jax.Array]:
    """The counter blocks (j, m + j) of ``bits``' m = ceil(size / 2) blocks, the last (m - 1, 0) for an odd size."""
    half = -(-size // 2)
    count = lax.iota(np.uint32, half)
    high = lax.iota(np.uint32, size - half) + np.uint32(half)
    if size % 2:
        high = jnp.concatenate([high, jnp.zeros((1,), jnp.uint32)])
    return count, high


def _paired(first: jax.Array, second: jax.Array) -> jax.Array:
    """A block's two words as one complex64 number, their bits as its real and imaginary parts.

    XLA's CPU backend emits a fusion element by element: asked for ``concatenate([first, second])``
    it computes word j from block j and word m + j from block j again, the whole 20 rounds each
    time, so each block was hashed twice. One number holding both words is one element, whose two
    parts come from one evaluation of the rounds: a draw of (3, 65536) words 1.6x faster, (3, 8192)
    1.6x (2026-12-24, AMD EPYC; docs/benchmarks.md). Only bits move (bitcasts, a complex number
    made and taken apart, no arithmetic), so every word, a NaN's bit pattern included, is kept
    (tested)."""
    as_float = lambda x: lax.bitcast_convert_type(x, jnp.float32)  # noqa: E731
    return lax.complex(as_float(first), as_float(second))


def _unpaired(pairs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The two words of each of ``_paired``'s numbers."""
    as_word = lambda x: lax.bitcast_convert_type(x, jnp.uint32)  # noqa: E731
    return as_word(lax.real(pairs)), as_word(lax.imag(pairs))


def _written_once(make, k: jax.Array, shape: tuple[int, ...], dtype=jnp.uint32) -> jax.Array:
    """``make(k)``, computed in one branch of a conditional whose predicate reads the key (true for
    every key, which XLA cannot know), so XLA cannot remove it, and does not fuse across it: the
    words are written to memory once and their readers load them. (Under vmap it is still computed
    once.) A while loop that ran once did the same, but its carried buffer was filled with zeros
    and copied on every draw: at 65536 envs, three more passes over a (4, 65536) array a step
    (CartPole A with a reset pool, 65536 envs: 36.5M -> 41.7M env-steps/s, docs/benchmarks.md)."""
    once = (k[0] | np.uint32(1)) != np.uint32(0)  # true for every key
    return lax.cond(once, make, lambda k: jnp.zeros(shape, dtype), k)


def _from_mantissas(mantissas: jax.Array, minval: float, maxval: float) -> jax.Array:
    """23-bit integers as float32 numbers on [minval, maxval), as ``jax.random.uniform`` maps them: the
    mantissa of a number in [1, 2), less 1, scaled."""
    one = np.array(1.0, np.float32).view(np.uint32)
    unit = lax.bitcast_convert_type(mantissas | one, jnp.float32) - np.float32(1.0)
    lo, hi = np.float32(minval), np.float32(maxval)
    return lax.max(lo, unit * (hi - lo) + lo)


def uniform(key: jax.Array, shape: tuple[int, ...], minval: float = 0.0, maxval: float = 1.0) -> jax.Array:
    """float32 numbers uniform on [minval, maxval) of ``shape``, mapped from ``bits`` as
    ``jax.random.uniform`` maps its words (the top 23 bits as the mantissa of a number in [1, 2))."""
    return _from_mantissas(lax.shift_right_logical(bits(key, shape), np.uint32(9)), minval, maxval)


def _is_threefry(key: jax.Array) -> bool:
    """Whether ``jax.random`` draws from ``key`` with threefry: a typed threefry key, or a raw one of two
    words while threefry is jax's default implementation."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return "threefry" in str(jax.random.key_impl(key))
    return key.shape == (2,) and key.dtype == jnp.uint32 and "threefry" in str(jax.config.jax_default_prng_impl)  # type: ignore[attr-defined]


def normals(keys, shapes) -> list[jax.Array]:
    """``[jax.random.normal(key, shape) for key, shape in zip(keys, shapes)]`` (float32), the same numbers
    from one threefry hash of every draw's counters, each under its own key.

    Under jax's default ``jax_threefry_partitionable`` a draw of n words hashes the counter blocks
    (0, i), i < n, under its key, and each word is the xor of its block's two outputs: a word
    depends on its key and index alone, so the draws concatenated are one elementwise hash, its key
    a per-element array. XLA compiles each ``jax.random`` draw of another shape as a program part of
    its own: seven draws of a policy's kernel shapes took 1.6 s of XLA's compile one by one and 0.7 s
    in one hash (2026-12-25, AMD EPYC; ``networks.init_drawing_once``). Without the partitionable
    layout (jax's older one), or with keys of another implementation than threefry, the draws are
    ``jax.random.normal``'s, one by one."""
    shapes = [tuple(int(d) for d in shape) for shape in shapes]
    if len(keys) != len(shapes):
        raise ValueError(f"one key a shape: {len(keys)} keys for {len(shapes)} shapes")
    if not jax.config.jax_threefry_partitionable or not all(_is_threefry(k) for k in keys):  # type: ignore[attr-defined]
        return [jax.random.normal(key, shape, jnp.float32) for key, shape in zip(keys, shapes)]
    sizes = [math.prod(shape) for shape in shapes]
    if max(sizes, default=0) >= 2**32:
        raise ValueError(f"at most 2^32 - 1 numbers a draw, asked for {max(sizes)}")
    words = [key_words(key) for key in keys]
    k0, k1 = (jnp.concatenate([jnp.broadcast_to(w[i], (n,)) for w, n in zip(words, sizes)]) for i in (0, 1))
    counts = jnp.asarray(np.concatenate([np.arange(n, dtype=np.uint32) for n in sizes]))
    first, second = threefry2x32(k0, k1, jnp.zeros_like(counts), counts)
    # jax.random.normal: sqrt(2) erfinv(u), u uniform on [nextafter(-1, 0), 1) from the word's top 23 bits
    lowest = float(np.nextafter(np.float32(-1.0), np.float32(0.0)))
    u = _from_mantissas(lax.shift_right_logical(first ^ second, np.uint32(9)), lowest, 1.0)
    z = np.float32(np.sqrt(2.0)) * lax.erf_inv(u)
    ends = np.cumsum(sizes)
    return [z[end - n : end].reshape(shape) for end, n, shape in zip(ends, sizes, shapes)]


def packed_uniform(
    key: jax.Array, shape: tuple[int, ...], minval: float = 0.0, maxval: float = 1.0, axis: int = 0
) -> jax.Array:
    """float32 numbers uniform on [minval, maxval) of ``shape`` = (k, ...), each from 23 random bits
    as ``uniform`` makes it, but four numbers from every three words along the first axis, where
    ``uniform`` spends a word a number and drops its low 9 bits. ``axis``: pack along that axis of
    ``shape`` instead (k its length; what follows reads "rows" as its slices): -1 draws (n, k)
    numbers for n envs without a transpose of (k, n) (the random policy's Box actions).

    With k = 4 q + r, the words are ``bits(key, (3 q + r, ...))``. In group g < q, rows 4g, 4g + 1
    and 4g + 2 are the top 23 bits of words 3g, 3g + 1 and 3g + 2, and row 4g + 3 is their low bits,
    9 + 9 + 5 of them, put together; the last r rows are the top 23 bits of a word each. No bit
    serves twice, so the numbers are independent, each uniform on the 2^23 values ``uniform``'s
    (and ``jax.random.uniform``'s) are. For k < 4 this is ``uniform``, number for number. The
    batched stepping draws its numbers so (``obsjax.envs.batched``): CartPole's four reset numbers
    and Scenario A's four noise numbers in three words, a quarter of its threefry work saved (side
    by side at 8192 / 65536 envs: CartPole A 1.05x / 1.19x, levels 1.12x / 0.95x, B 1.18x / 1.09x;
    docs/benchmarks.md)."""
    shape = tuple(int(d) for d in shape)
    if not shape:
        raise ValueError("packed_uniform needs a leading axis to pack along, got shape ()")
    if not -len(shape) <= axis < len(shape):
        raise ValueError(f"axis {axis} is not an axis of shape {shape}")
    axis %= len(shape)
    q, r = divmod(shape[axis], 4)
    if q == 0:
        return uniform(key, shape, minval, maxval)
    words = bits(key, (*shape[:axis], 3 * q + r, *shape[axis + 1 :]))
    top = lax.shift_right_logical(words, np.uint32(9))

    def row(x: jax.Array, i: int) -> jax.Array:
        return lax.index_in_dim(x, i, axis, keepdims=False)

    rows = []
    for g in range(q):
        w0, w1, w2 = row(words, 3 * g), row(words, 3 * g + 1), row(words, 3 * g + 2)
        low = (
            lax.shift_left(w0 & np.uint32(0x1FF), np.uint32(14))
            | lax.shift_left(w1 & np.uint32(0x1FF), np.uint32(5))
            | (w2 & np.uint32(0x1F))
        )
        rows += [row(top, 3 * g), row(top, 3 * g + 1), row(top, 3 * g + 2), low]
    rows += [row(top, 3 * q + i) for i in range(r)]
    return _from_mantissas(jnp.stack(rows, axis=axis), minval, maxval)


UNROLLED_UP_TO = 512  # blocks a hash: the draws of a step of a few envs (x seeds); larger ones loop
_unrolled = False  # whether unroll_jax_threefry_on_cpu has run in this process


def _threefry2x32_rolled(k0, k1, x0, x1):
    """The same hash as ``threefry2x32``, as JAX lowers it on the CPU: five passes of four rounds in a loop."""
    ks = (k0, k1, k0 ^ k1 ^ _PARITY)
    rotations = jnp.asarray(_ROTATIONS, jnp.uint32)

    def one_pass(i, carry):
        x0, x1, ks = carry
        r = rotations[i % 2]
        for j in range(4):
            x0, x1 = _round(x0, x1, r[j])
        x0 = x0 + ks[1]
        x1 = x1 + ks[2] + (i + 1).astype(jnp.uint32)
        return x0, x1, (ks[1], ks[2], ks[0])

    x0, x1, _ = lax.fori_loop(0, 5, one_pass, (x0 + ks[0], x1 + ks[1], ks))
    return x0, x1


def _threefry2x32_rule(k0, k1, x0, x1):
    """The lowering of ``threefry2x32_p`` (operands broadcast to one shape): unrolled for a small
    draw, where a loop's per-pass overhead is the cost; as a loop for a large one, where the
    unrolled hash, fused into its readers, compiled 1.5-2.5x slower (a 1000-episode evaluation)."""
    shape = jnp.broadcast_shapes(k0.shape, k1.shape, x0.shape, x1.shape)
    args = [jnp.broadcast_to(a, shape) for a in (k0, k1, x0, x1)]
    return (threefry2x32 if math.prod(shape) <= UNROLLED_UP_TO else _threefry2x32_rolled)(*args)


def unroll_jax_threefry_on_cpu() -> None:
    """Lower ``jax.random``'s threefry-2x32 hash as its 20 rounds written out, on the CPU, in the
    programs JAX lowers from now on in this process; the commands (train, sweep, reproduce, evaluate)
    and the benchmarks call it first.

    JAX lowers it on the CPU as a rolled loop of five passes. In a rollout that is one loop of
    several tiny ops a pass for each of a step's handful of draws, which dominates a step that does
    little else. Draws of more than ``UNROLLED_UP_TO`` blocks keep a loop (``_threefry2x32_rule``).
    Side by side in one process (``benchmarks/threefry_lowering.py``, 2026-12-14): the paper's TRPO
    with one seed 1.24-1.40x faster (CartPole B, Pendulum A, Mountain Car B), PPO 1.05x, and
    0.95-1.05x with 16 seeds vmapped; a Pendulum A evaluation compiled up to 0.9 s slower. The
    words are the same (the same hash, tested), but
    the programs around them fuse otherwise, so floating-point results can differ in the last bit
    from a program lowered without it (Pendulum A's did; CartPole's and Mountain Car's B were bit
    for bit the same). Not done on ``import obsjax``, which should not change the lowering of a
    user's own programs; a library user may call it too.

    Under the environment variable ``OBSJAX_THREEFRY_LOWERING=rolled`` it does nothing: JAX's own
    lowering stays, the same words, compiled faster (the test suite runs so, ``tests/conftest.py``:
    a sixth less CPU time for the whole suite); ``unrolled`` or unset unrolls."""
    from jax.extend.random import threefry2x32_p
    from jax.interpreters import mlir

    global _unrolled
    lowering = os.environ.get("OBSJAX_THREEFRY_LOWERING", "unrolled")
    if lowering not in ("unrolled", "rolled"):
        raise ValueError(f"OBSJAX_THREEFRY_LOWERING must be 'unrolled' or 'rolled', got {lowering!r}")
    if lowering == "rolled":
        return
    mlir.register_lowering(threefry2x32_p, mlir.lower_fun(_threefry2x32_rule, multiple_results=True), platform="cpu")
    _unrolled = True


def jax_threefry_unrolled() -> bool:
    """Whether this process lowers jax.random's hash unrolled (``unroll_jax_threefry_on_cpu``): a
    program's compiled code depends on it, so the program cache's key holds it."""
    return _unrolled
