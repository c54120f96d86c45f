"""Wall time of a 1000-episode evaluation after compile, per environment (issue 4's measure).

    python benchmarks/eval_speed.py [--episodes 1000]

A freshly initialised policy (the cost of an evaluation does not depend on its weights, only on
episode lengths: CartPole episodes are timed at their full 500 steps by the scan, whatever the
policy), one jitted call of ``make_evaluate`` with and without the binned statistics. Goal: <= 0.5 s
for CartPole's 1000 episodes (up to 500k steps). Reference: stable-baselines3's evaluate_policy
took 11 s for 100 CartPole episodes on this machine (measured when the project was set up).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks.machine import describe  # noqa: E402
from obsjax import binning  # noqa: E402
from obsjax.agents.policy import make_policy  # noqa: E402
from obsjax.evaluation import make_evaluate  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    args = parser.parse_args(argv)
    machine = describe()
    print(f"Machine: {machine['cpu']}, {machine['cores']} cores, JAX {machine['jax']}\n")
    print("| env | scenario | episodes | steps scanned | compile s | run s | run s with bins |")
    print("|---|---|---|---|---|---|---|")
    for env_id, scenario in [
        ("CartPole-v1", "B"),
        ("Pendulum-v0", "A"),
        ("MountainCarContinuous-v0", "A"),
        ("MountainCarContinuousVertical-v0", "A"),
    ]:
        env, params = obsjax.make(env_id, scenario)
        policy = make_policy(env, params)
        actor = policy.init(jax.random.PRNGKey(0))["actor"]
        times = {}
        for label, spec in (("plain", None), ("bins", binning.make_spec(obsjax.PRESETS[env_id].sensor_ranges, 20))):
            evaluate = make_evaluate(env, policy, args.episodes, bins=spec)
            t0 = time.perf_counter()
            compiled = evaluate.lower(actor, jax.random.PRNGKey(1), params).compile()
            compile_s = time.perf_counter() - t0
            jax.block_until_ready(compiled(actor, jax.random.PRNGKey(1), params))
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(actor, jax.random.PRNGKey(2), params))
            times[label] = (compile_s, time.perf_counter() - t0)
        horizon = int(params.env_params.max_steps_in_episode)
        print(
            f"| {env_id} | {scenario} | {args.episodes} | {args.episodes * horizon:,} | {times['plain'][0]:.1f} | "
            f"{times['plain'][1]:.3f} | {times['bins'][1]:.3f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
