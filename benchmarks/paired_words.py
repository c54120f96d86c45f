"""``random_bits.bits`` two ways, side by side in whole steps: each block's two words leaving the hash
as one complex64 number (``random_bits._paired``, now) or concatenated, first words then second words
(before 2026-12-24, which XLA's CPU backend computed by hashing each block once per word).

    python benchmarks/paired_words.py [--env CartPole-v1] [--modes A levels B] [--sizes 8192 65536] [--rounds 5]

Each mode is compiled both ways and the rollouts (random actions, batched stepping) are timed in
turn with gymnasium's numpy-vectorised env beside them (``benchmarks.env_throughput.best_rates``).
Both ways draw the same words. Prints a markdown table of env-steps/s, each side's ratio to
gymnasium, and the two sides' ratio.
"""

from __future__ import annotations

import math
import pathlib
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import env_throughput  # noqa: E402
from obsjax.envs import random_bits  # noqa: E402

SIDES = ("paired", "concatenated")


def concatenated_bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """``random_bits.bits`` as it was: the hash's first and second words concatenated in the conditional."""
    shape = tuple(int(d) for d in shape)
    size = math.prod(shape)

    def hashed(k: jax.Array) -> jax.Array:
        first, second = random_bits.threefry2x32(k[0], k[1], *random_bits.block_counters(size))
        return jnp.concatenate([first, second])[:size].reshape(shape)

    return random_bits._written_once(hashed, random_bits.key_words(key), shape)


def rollout(env_id: str, mode: str, n: int, side: str) -> env_throughput.ObsjaxRollout:
    """A compiled random-policy rollout of ``n`` envs, its words drawn as ``side`` says (read while tracing)."""
    env, params = obsjax.make(env_id, None if mode == "unwrapped" else mode)
    paired = random_bits.bits
    if side == SIDES[1]:
        random_bits.bits = concatenated_bits
    try:
        return env_throughput.ObsjaxRollout(env, params, n, 2_000_000, "batched")
    finally:
        random_bits.bits = paired


def main(argv: list[str] | None = None) -> int:
    return env_throughput.side_by_side_main(__doc__.splitlines()[0], SIDES, rollout, ["A", "levels", "B"], argv)


if __name__ == "__main__":
    raise SystemExit(main())
