"""XLA's compile time of a training state's init, its policy's kernels drawn in one hash
(``networks.init_drawing_once``, now) or each by its own ``jax.random.normal`` (before 2026-12-25).

    python benchmarks/init_compile.py [--rounds 3] [--out benchmarks/results/startup]

For CartPole B and Pendulum A at the default config (one seed, the commands' threefry lowering,
``random_bits.unroll_jax_threefry_on_cpu``), ``Trainer.init`` is lowered and compiled both ways in
turn, ``--rounds`` times (each time a config of another budget, so nothing is reused), and the
initial states of the two ways compared (equal to the bit under XLA's default emitters). Writes
``init_compile.json`` and ``init_compile.md``.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.agents import policy as policy_module  # noqa: E402
from obsjax.envs import random_bits  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

CASES = (("CartPole-v1", "B"), ("Pendulum-v0", "A"))
WAYS = {"one hash": policy_module.init_drawing_once, "kernel by kernel": lambda init: init()}


def measure(rounds: int) -> dict:
    random_bits.unroll_jax_threefry_on_cpu()
    seconds: dict = {f"{env} {scenario}": {way: [] for way in WAYS} for env, scenario in CASES}
    equal = True
    for r in range(rounds):
        for env, scenario in CASES:
            states = []
            for way, drawing in WAYS.items():
                policy_module.init_drawing_once = drawing  # read when the policy's init is traced
                config = TrainConfig.create(env=env, scenario=scenario, total_timesteps=2048 * (r + 1)).validate()
                lowered = jax.jit(build_trainer(config).init).lower(jax.random.PRNGKey(r))
                t0 = time.perf_counter()
                compiled = lowered.compile()
                seconds[f"{env} {scenario}"][way].append(time.perf_counter() - t0)
                states.append(compiled(jax.random.PRNGKey(r)).params)
            equal &= all(np.array_equal(a, b) for a, b in zip(*(jax.tree.leaves(s) for s in states), strict=True))
    policy_module.init_drawing_once = WAYS["one hash"]
    return {"machine": summary(), "rounds": rounds, "seconds": seconds, "params_equal": bool(equal)}


def markdown(results: dict) -> str:
    lines = [
        f"XLA's compile of `Trainer.init` (one seed, default config), the policy's kernels drawn in one hash "
        f"or kernel by kernel, {results['rounds']} compiles a way, in turn. Machine: {results['machine']}. "
        f"Parameters equal both ways: {results['params_equal']}.",
        "",
        "| case | " + " | ".join(f"{way}, median s (all)" for way in WAYS) + " | ratio |",
        "|---|" + "---|" * (len(WAYS) + 1),
    ]
    for case, by_way in results["seconds"].items():
        med = {w: statistics.median(t) for w, t in by_way.items()}
        cells = " | ".join(f"{med[w]:.2f} ({', '.join(f'{x:.2f}' for x in t)})" for w, t in by_way.items())
        lines.append(f"| {case} | {cells} | {med['kernel by kernel'] / med['one hash']:.2f}x |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="compiles of each way per case")
    parser.add_argument("--out", default="benchmarks/results/startup", help="folder for init_compile.json and .md")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds must be positive")
    results = measure(args.rounds)
    write(pathlib.Path(args.out), "init_compile", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
