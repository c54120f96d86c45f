"""Random-policy env-steps/s of every environment and observation mode, beside gymnasium's Python loop.

    python benchmarks/env_throughput.py [--quick] [--out benchmarks/results]

For each env: the unwrapped obsjax env and every scenario of the wrapper, at 1, 64, 1024 and
8192 environments (jit-compiled ``lax.scan`` of vmapped steps, compile time apart), and
gymnasium's own env stepped in a Python loop. Writes ``env_throughput.json`` and a markdown table.
Goals (issue 2): at 8192 envs >= 5M env-steps/s for every env and mode, and >= half the unwrapped rate.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks.machine import describe  # noqa: E402
from obsjax.rollout import make_random_rollout, timed  # noqa: E402

GYM_IDS = {"Pendulum-v0": "Pendulum-v1", "MountainCarContinuousVertical-v0": "MountainCarContinuous-v0"}


def gymnasium_rate(env_id: str, steps: int) -> float | None:
    try:
        import gymnasium as gym
    except ImportError:
        print("  gymnasium not installed: skipping its Python loop", flush=True)
        return None
    env = gym.make(GYM_IDS.get(env_id, env_id))
    env.action_space.seed(0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and steps: a smoke run")
    parser.add_argument("--out", default="benchmarks/results", help="folder for JSON and markdown")
    parser.add_argument("--envs", nargs="*", default=list(obsjax.ENV_IDS))
    args = parser.parse_args(argv)
    sizes = [1, 64] if args.quick else [1, 64, 1024, 8192]
    modes = [None, *obsjax.SCENARIOS]
    total_steps = 20_000 if args.quick else 4_000_000  # per measurement, so small batches run longer
    results = {"machine": describe(), "sizes": sizes, "rows": []}
    print(results["machine"], flush=True)
    for env_id in args.envs:
        gym_rate = gymnasium_rate(env_id, 2_000 if args.quick else 50_000)
        for mode in modes:
            env, params = obsjax.make(env_id, mode)
            row = {"env": env_id, "mode": mode or "unwrapped", "gymnasium_loop": gym_rate, "rates": {}, "compile_s": {}}
            for n in sizes:
                steps = max(10, min(2000, total_steps // n))
                stats, compile_s, run_s = timed(make_random_rollout(env, params, n, steps), jax.random.PRNGKey(0), repeats=2)
                row["rates"][n] = int(stats.steps) / run_s
                row["compile_s"][n] = compile_s
            results["rows"].append(row)
            print(
                f"{env_id:34s} {row['mode']:15s} "
                + " ".join(f"{n}:{row['rates'][n] / 1e6:7.3f}M" for n in sizes)
                + f"  (compile {np.mean(list(row['compile_s'].values())):.2f} s)",
                flush=True,
            )
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "env_throughput.json").write_text(json.dumps(results, indent=2))
    (out / "env_throughput.md").write_text(markdown(results))
    print(markdown(results))
    return results


def markdown(results: dict) -> str:
    sizes = results["sizes"]
    big = sizes[-1]
    lines = [
        f"Machine: {results['machine']['cpu']}, {results['machine']['cores']} cores, JAX {results['machine']['jax']} ({results['machine']['backend']}).",
        "",
        "| env | mode | " + " | ".join(f"{n} envs" for n in sizes) + f" | vs unwrapped @{big} | gymnasium loop | x gymnasium @{big} |",
        "|---|---|" + "---|" * len(sizes) + "---|---|---|",
    ]
    unwrapped = {r["env"]: r["rates"][big] for r in results["rows"] if r["mode"] == "unwrapped"}
    for r in results["rows"]:
        gym_rate = r["gymnasium_loop"]
        cells = " | ".join(f"{r['rates'][n] / 1e6:.3f}M" for n in sizes)
        ratio = r["rates"][big] / unwrapped[r["env"]]
        gym = f"{gym_rate / 1e3:.0f}k" if gym_rate else "n/a"
        speedup = f"{r['rates'][big] / gym_rate:,.0f}x" if gym_rate else "n/a"
        lines.append(f"| {r['env']} | {r['mode']} | {cells} | {ratio:.2f} | {gym} | {speedup} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
