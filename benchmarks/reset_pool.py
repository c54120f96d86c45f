"""The batched stepping's resets at large batches, side by side: as the envs declare them (Scenario A:
a pool of one state per 16 envs from ``obsjax.envs.batched.LARGE_BATCH`` envs on) and with
``pooled_resets_from`` ignored (CartPole and Mountain Car: a reset state drawn for every env).

    python benchmarks/reset_pool.py [--env CartPole-v1] [--modes A levels] [--sizes 8192 65536] [--rounds 5]

Each mode is compiled both ways, and the rollouts are timed in turn, ``--rounds`` times, with
gymnasium's numpy-vectorised env beside them (``benchmarks.env_throughput.best_rates``: the best
run of each, so a slow spell of a shared host weighs on every side alike). Prints a markdown table of
env-steps/s and each side's ratio to gymnasium. Below ``LARGE_BATCH`` the two sides are one program.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Any

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import env_throughput  # noqa: E402
from benchmarks.machine import summary  # noqa: E402
from obsjax.envs import batched, random_bits  # noqa: E402

SIDES = ("declared", "a reset for every env")


def rollout(env_id: str, mode: str, n: int, side: str) -> env_throughput.ObsjaxRollout:
    """A compiled random-policy rollout of ``n`` envs, its resets as ``side`` says (read while tracing)."""
    env, params = obsjax.make(env_id, mode)
    declared = batched.pooled_resets_from
    if side == SIDES[1]:
        batched.pooled_resets_from = lambda env: None
    try:
        return env_throughput.ObsjaxRollout(env, params, n, 2_000_000, "batched")
    finally:
        batched.pooled_resets_from = declared


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--modes", nargs="+", default=["A", "levels"])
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
