"""The sensor's trigger with a clock's bound, against the clock alone, on CartPole B (issue 11).

    python benchmarks/trigger.py [--settings 1e9:32 2:40 3:36] [--seeds 5]
        [--total-timesteps 4000000] [--out benchmarks/results/memory]

Each ``DELTA:K`` trains the agent of ``send_on_delta_cartpole_4M.md`` (age to 64, flag, last
action, control-sum; no entropy term, gamma 0.999, GAE lambda 0.99; Table 3 otherwise) with its
observations timed by ``send_on_delta(DELTA, max_gap=K)``: a sample on the K-th step after the
last at the latest, and earlier whenever some component of the true observation has moved more
than DELTA times its sensor's Q from the held one. ``1e9:K`` never triggers early, so it is a clock
every K-th step (counted from the last sample, as ``periodic`` counts within an episode). The
train command has no flag for the bound, so the runs are built here: one vmapped call a setting,
``--seeds`` seeds from ``PRNGKey(0)``, 1000 deterministic evaluation episodes a seed. Writes
``trigger.json`` and ``trigger.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402

FEATURES = ("age", "flag", "last-action", "control-sum")


def parse_setting(text: str) -> tuple[float, int]:
    """``DELTA:K`` as (delta, max gap)."""
    delta, _, gap = text.partition(":")
    try:
        return float(delta), int(gap)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a setting is DELTA:K (a number and a whole number), got {text!r}") from None


def train_and_evaluate(delta: float, max_gap: int, seeds: int, steps: int, episodes: int = 1000) -> list[dict]:
    """One point per seed: its deterministic task return and observation fraction."""
    import jax

    from obsjax.agents import TrainConfig, make_trainer
    from obsjax.envs import random_bits
    from obsjax.evaluation import make_evaluate, summarize
    from obsjax.observation import send_on_delta
    from obsjax.observation.presets import wrap

    random_bits.unroll_jax_threefry_on_cpu()  # as the commands lower jax.random's hash
    config = TrainConfig.create(
        env="CartPole-v1", scenario="send-on-delta", schedule=delta, kappa=0.0, features=FEATURES, age_max=64,
        entcoeff=0.0, gamma=0.999, lam=0.99, seeds=seeds, total_timesteps=steps, chunk_updates=50,
    )  # fmt: skip
    env, params = wrap("CartPole-v1", send_on_delta(delta, max_gap), features=FEATURES, age_max=64, kappa=0.0)
    trainer = make_trainer(config, env, params)
    state = jax.jit(jax.vmap(trainer.init))(jax.random.split(jax.random.PRNGKey(0), seeds))
    chunk = jax.jit(jax.vmap(lambda s: trainer.run(s, None, config.chunk_updates)))
    for _ in range(config.num_updates // config.chunk_updates):
        state = chunk(state)[0]
    evaluate = make_evaluate(env, trainer.policy, episodes, "deterministic")
    points = []
    for s in range(seeds):
        actor = jax.tree.map(lambda x, s=s: x[s], state.params["actor"])
        stats = evaluate(actor, jax.random.PRNGKey(100 + s), trainer.hyper.env_params)
        got = summarize(stats, list(env.sensors.names), "deterministic", seed=s)
        points.append({"delta": delta, "max_gap": max_gap, "seed": s, "task_return_mean": got["task_return_mean"],
                       "observation_fraction": got["observation_fraction"]})  # fmt: skip
    return points


def markdown(results: dict) -> str:
    lines = [
        "# The sensor's trigger with a clock's bound, against the clock alone (CartPole-v1 B)",
        "",
        f"{results['machine']}; {results['total_timesteps']:,} env-steps, {results['seeds']} seeds, 1000 "
        "deterministic evaluation episodes a seed (`python benchmarks/trigger.py`).",
        "",
        "| delta | max gap K | task return (mean +- std over seeds) | observation fraction | per seed |",
        "|---|---|---|---|---|",
    ]
    for delta, gap in dict.fromkeys((p["delta"], p["max_gap"]) for p in results["points"]):
        ps = [p for p in results["points"] if (p["delta"], p["max_gap"]) == (delta, gap)]
        r = np.array([p["task_return_mean"] for p in ps])
        f = np.mean([p["observation_fraction"] for p in ps])
        name = "- (the clock)" if delta >= 1e9 else f"{delta:g}"
        seeds = ", ".join(f"{p['task_return_mean']:.1f} at {p['observation_fraction']:.2%}" for p in ps)
        lines.append(f"| {name} | {gap} | {r.mean():.1f} +- {r.std():.1f} | {f:.2%} | {seeds} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settings", nargs="+", type=parse_setting, default=[(1e9, 32), (2.0, 40), (3.0, 36)])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--total-timesteps", type=int, default=4_000_000)
    parser.add_argument("--out", default="benchmarks/results/memory")
    args = parser.parse_args(argv)
    bad = [k for _, k in args.settings if k < 1]
    if bad or args.seeds < 1 or args.total_timesteps < 1:
        parser.error(f"K, --seeds and --total-timesteps must be >= 1 (K: {[k for _, k in args.settings]})")
    points = []
    for delta, gap in args.settings:
        t0 = time.perf_counter()
        points += train_and_evaluate(delta, gap, args.seeds, args.total_timesteps)
        print(f"delta {delta:g}, K {gap}: {time.perf_counter() - t0:.0f} s", flush=True)
    results = {"machine": summary(), "seeds": args.seeds, "total_timesteps": args.total_timesteps, "points": points}
    write(pathlib.Path(args.out), "trigger", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
