"""The batched stepping's random numbers: ``obsjax.envs.random_bits`` against ``jax.random``, side by side.

    python benchmarks/random_words.py [--env CartPole-v1] [--modes A levels B component-skip]
                                      [--sizes 8192 65536] [--out benchmarks/results]

Steps every mode with random actions (``benchmarks.random_policy``, as the stepping benchmark does)
twice in one process, alternating: once as obsjax steps (the numbers drawn ahead and the random
actions from ``random_bits``: every threefry block gives two words) and once with both drawn by
``jax.random`` (a block a word, jax's default), the generator swapped for that measurement alone.
Also the draw itself: (4, N) uniforms a step. Writes ``random_words.json`` and ``random_words.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import sys
import types

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import part, random_policy  # noqa: E402
from benchmarks.machine import describe  # noqa: E402
from obsjax.envs import batched, random_bits  # noqa: E402

VARIANTS = ("random_bits", "jax.random")
# every function of random_bits that the batched stepping and the random policy call, from jax.random
# (a word a number; ``packed_uniform``'s axis changes nothing there; tests/test_benchmarks.py checks the names)
JAX_RANDOM = types.SimpleNamespace(
    bits=lambda key, shape: jax.random.bits(key, shape, jnp.uint32),
    uniform=lambda key, shape, minval=0.0, maxval=1.0: jax.random.uniform(key, shape, minval=minval, maxval=maxval),
    packed_uniform=lambda key, shape, minval=0.0, maxval=1.0, axis=0: jax.random.uniform(
        key, shape, minval=minval, maxval=maxval
    ),
)


def _module(variant: str):
    return random_bits if variant == "random_bits" else JAX_RANDOM


@contextlib.contextmanager
def generator(variant: str):
    """The batched stepping and the random policy drawing from ``variant`` while inside."""
    chosen = _module(variant)
    saved = batched.random_bits, random_policy.random_bits
    batched.random_bits = random_policy.random_bits = chosen
    try:
        yield
    finally:
        batched.random_bits, random_policy.random_bits = saved


def step_rate(env_id: str, mode: str, n: int, variant: str, steps: int) -> float:
    env, params = obsjax.make(env_id, None if mode == "unwrapped" else mode)
    with generator(variant):  # the generator is read while tracing, so compiling inside is enough
        fn = random_policy.make_random_rollout(env, params, n, steps)
        _, _, run_s = random_policy.timed(fn, jax.random.PRNGKey(0), repeats=3)
    return n * steps / run_s


def draw_rate(n: int, variant: str, reps: int = 200) -> float:
    chosen = _module(variant)

    def body(c, key):
        return c + chosen.uniform(key, (4, n), -1.0, 1.0).sum(), None

    fn = jax.jit(lambda key: jax.lax.scan(body, jnp.zeros(()), jax.random.split(key, reps))[0])
    _, _, run_s = random_policy.timed(fn, jax.random.PRNGKey(0), repeats=3)
    return 4 * n * reps / run_s


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1", choices=obsjax.ENV_IDS)
    parser.add_argument("--modes", nargs="+", default=["unwrapped", "A", "levels", "B", "component-skip"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[8192, 65536])
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    valid = ("unwrapped", *obsjax.SCENARIOS)
    for mode in args.modes:
        if mode not in valid:
            parser.error(f"unknown mode {mode!r}; valid: {', '.join(valid)}")
    if any(n < 1 for n in args.sizes):
        parser.error("--sizes must be >= 1")
    rows = []
    for n in args.sizes:
        draws = {v: draw_rate(n, v) for v in VARIANTS}
        rows.append({"what": "draw (4, N) uniforms", "envs": n, **{v: draws[v] for v in VARIANTS}})
        print(f"draw, {n} envs: " + ", ".join(f"{v} {draws[v] / 1e6:.0f}M numbers/s" for v in VARIANTS), flush=True)
        for mode in args.modes:
            steps = max(20, 2_000_000 // n)
            rates = {v: step_rate(args.env, mode, n, v, steps) for v in VARIANTS}
            rows.append({"what": f"{args.env} {mode}", "envs": n, **rates})
            print(f"{args.env} {mode}, {n} envs: " + ", ".join(f"{v} {rates[v] / 1e6:.1f}M/s" for v in VARIANTS),
                  flush=True)  # fmt: skip
    lines = [
        f"Machine: {describe()}. Env-steps/s (draws: numbers/s), the two generators measured one after the "
        "other in one process, best of 3.",
        "",
        "| what | envs | random_bits | jax.random | ratio |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        a, b = r["random_bits"], r["jax.random"]
        lines.append(f"| {r['what']} | {r['envs']} | {a / 1e6:.1f}M | {b / 1e6:.1f}M | {a / b:.2f}x |")
    text = "\n".join(lines) + "\n"
    part.write(pathlib.Path(args.out), "random_words", {"machine": describe(), "rows": rows}, lambda _: text)
    print(text)


if __name__ == "__main__":
    main()
