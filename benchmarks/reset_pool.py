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

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import env_throughput  # noqa: E402
from obsjax.envs import batched  # noqa: E402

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
    return env_throughput.side_by_side_main(__doc__.splitlines()[0], SIDES, rollout, ["A", "levels"], argv)


if __name__ == "__main__":
    raise SystemExit(main())
