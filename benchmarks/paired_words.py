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

import argparse
import math
import pathlib
import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import env_throughput  # noqa: E402
from benchmarks.machine import summary  # noqa: E402
from obsjax.envs import random_bits  # noqa: E402

SIDES = ("paired", "concatenated")


def concatenated_bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """``random_bits.bits`` as it was: the hash's first and second words concatenated in the conditional."""
    shape = tuple(int(d) for d in shape)
    size = math.prod(shape)
    half = -(-size // 2)

    def hashed(k: jax.Array) -> jax.Array:
        count = lax.iota(np.uint32, half)
        high = lax.iota(np.uint32, size - half) + np.uint32(half)
        if size % 2:
            high = jnp.concatenate([high, jnp.zeros((1,), jnp.uint32)])
        first, second = random_bits.threefry2x32(k[0], k[1], count, high)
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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--modes", nargs="+", default=["A", "levels", "B"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[8192, 65536])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    random_bits.unroll_jax_threefry_on_cpu()
    gym = env_throughput._gym()
    print(f"{summary()}; {args.env}, random actions, sides timed in turn, best of {args.rounds} runs\n")
    print("| mode | envs | " + " | ".join(f"{side} (M env-steps/s, x gymnasium)" for side in SIDES) + " | ratio |")
    print("|---|---|---|---|---|")
    for n in args.sizes:
        timers: dict[str, Any] = {f"{m}/{s}": rollout(args.env, m, n, s) for m in args.modes for s in SIDES}
        vector = env_throughput.GymnasiumVector(gym, args.env, n, 500_000) if gym is not None else None
        if vector is not None and vector.env is not None:
            timers["gymnasium"] = vector
        rates = env_throughput.best_rates(timers, rounds=args.rounds)
        for mode in args.modes:
            cells = []
            for side in SIDES:
                r = rates[f"{mode}/{side}"]
                cells.append(f"{r / 1e6:.1f}" + (f" ({r / rates['gymnasium']:.2f}x)" if "gymnasium" in rates else ""))
            ratio = rates[f"{mode}/{SIDES[0]}"] / rates[f"{mode}/{SIDES[1]}"]
            print(f"| {mode} | {n} | {cells[0]} | {cells[1]} | {ratio:.2f}x |", flush=True)
        if vector is not None:
            vector.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
