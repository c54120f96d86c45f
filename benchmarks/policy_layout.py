"""The random policy's Box actions drawn two ways, side by side: as (d, n) moved to (n, d) (before
2026-12-22) and as (n, d) packed along the last axis (``benchmarks.random_policy.batch_sample`` now).

    python benchmarks/policy_layout.py [--env CartPole-v1] [--modes A levels] [--sizes 8192 65536] [--rounds 3]

Steps each mode with random actions, alternating the two layouts, ``--rounds`` times each, and
prints the env-steps/s of each (best of three runs per compile) as a markdown table.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import random_policy  # noqa: E402
from benchmarks.machine import summary  # noqa: E402
from obsjax.envs import random_bits  # noqa: E402

LAYOUTS = ("(d, n) moved", "(n, d) packed")


def _moved(plain):
    """``batch_sample`` with a Box drawn (d, n) and moved to (n, d), as before; every other space
    (and a Tuple's parts, which ``batch_sample`` draws through the module's name, so through this) as ``plain``."""
    from gymnax.environments import spaces

    def sample(space, key, n):
        if isinstance(space, spaces.Box) and space.shape:
            unit = jnp.moveaxis(random_bits.packed_uniform(key, (*space.shape, n)), -1, 0)
            return (space.low + unit * (jnp.asarray(space.high) - space.low)).astype(space.dtype)
        return plain(space, key, n)

    return sample


def rate(env_id: str, mode: str, n: int, layout: str, steps: int) -> float:
    env, params = obsjax.make(env_id, mode)
    plain = random_policy.batch_sample
    if layout == LAYOUTS[0]:
        random_policy.batch_sample = _moved(plain)  # read while tracing: compiling inside is enough
    try:
        fn = random_policy.make_random_rollout(env, params, n, steps)
        _, _, run_s = random_policy.timed(fn, jax.random.PRNGKey(0), repeats=3)
    finally:
        random_policy.batch_sample = plain
    return n * steps / run_s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--modes", nargs="+", default=["A", "levels"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[8192, 65536])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args(argv)
    random_bits.unroll_jax_threefry_on_cpu()
    print(f"{summary()}; {args.env}, {args.steps} steps, best of 3 runs a compile, layouts alternated\n")
    print("| mode | envs | " + " | ".join(f"{layout} (M env-steps/s)" for layout in LAYOUTS) + " | ratio |")
    print("|---|---|---|---|---|")
    for mode in args.modes:
        for n in args.sizes:
            got: dict[str, list[float]] = {layout: [] for layout in LAYOUTS}
            for _ in range(args.rounds):
                for layout in LAYOUTS:
                    got[layout].append(rate(args.env, mode, n, layout, args.steps) / 1e6)
            cells = [", ".join(f"{r:.1f}" for r in got[layout]) for layout in LAYOUTS]
            ratios = [b / a for a, b in zip(got[LAYOUTS[0]], got[LAYOUTS[1]])]
            print(f"| {mode} | {n} | {cells[0]} | {cells[1]} | {min(ratios):.2f}-{max(ratios):.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
