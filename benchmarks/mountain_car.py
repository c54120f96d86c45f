"""Mountain Car success rate, obsjax against sb3-contrib's TRPO at the paper's settings, side by side,
and obsjax with a named preset beyond the paper, in every Mountain Car cell.

    python benchmarks/mountain_car.py [--seeds 32] [--sb3-seeds 16] [--steps 200000] [--seed 0]
        [--cells MountainCarContinuous-v0:none ...] [--presets sparse-reward sparse-reward-warmup ar1-exploration]
        [--variant input_scaling=bounds --variant input_scaling=bounds,gamma=0.999 ...]

A seed *succeeds* when its 100-episode mean task return is >= 90 (``obsjax.paper.SUCCESS``).
obsjax trains every seed of a cell in one vmapped call (1024-step batches from one env), with
Table 3's settings, with each ``--presets`` entry (``obsjax.agents.PRESETS``) on top of them, and
with each ``--variant`` (config fields by name, ``key=value,...``: an ablation, one change at a
time).

The comparison with the reference is on the original task: sb3-contrib trains its seeds one by
one (two processes at a time) with the same settings where sb3-contrib has them; it has no
entropy term, so obsjax runs once more there with ``entcoeff`` 0 (the row "sb3's settings"); the
line search halves the step as hill-a's does. Writes ``mountain_car.json`` and
``mountain_car.md`` into ``--out``. Without the bench extra (torch, stable-baselines3,
sb3-contrib) the sb3 side is skipped with a message.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import pathlib
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from benchmarks.versus_sb3 import comparison_packages, sb3_paper_trpo  # noqa: E402
from obsjax.agents import PRESETS, TrainConfig, apply_preset  # noqa: E402
from obsjax.paper import SUCCESS  # noqa: E402

ENV = "MountainCarContinuous-v0"
THRESHOLD = SUCCESS[ENV]
CELLS = ("MountainCarContinuous-v0:none", "MountainCarContinuous-v0:A", "MountainCarContinuous-v0:B",
         "MountainCarContinuousVertical-v0:A")  # fmt: skip


def obsjax_returns(
    seeds: int,
    steps: int,
    scenario: str,
    episodes: int,
    head: str,
    env: str = ENV,
    preset: str | None = None,
    entcoeff: float | None = None,
    changes: dict | None = None,
    seed: int = 0,
) -> dict:
    """Train ``seeds`` seeds of a cell in one call and evaluate each; Table 3's settings (the
    entropy term included unless ``entcoeff`` says otherwise) and ``preset`` on top."""
    import jax

    from obsjax.evaluation import make_evaluate
    from obsjax.experiment import build_trainer
    from obsjax.runs import evaluation_key, seed_keys

    config = TrainConfig.create(
        env=env, scenario=scenario, seeds=seeds, total_timesteps=steps, policy_head=head, seed=seed
    )
    if entcoeff is not None:
        config = config.replace(entcoeff=entcoeff)
    if changes:
        config = config.replace(**changes)
    config = (apply_preset(config, preset) if preset else config).validate()
    trainer = build_trainer(config)
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(jax.jit(jax.vmap(trainer.train))(seed_keys(config)))
    train_s = time.perf_counter() - t0
    evaluate = jax.jit(jax.vmap(make_evaluate(trainer.env, trainer.policy, episodes), in_axes=(0, 0, None)))
    keys = jax.numpy.stack([evaluation_key(config.seed, i) for i in range(seeds)])
    stats = evaluate(state.params["actor"], keys, trainer.hyper.env_params)
    returns = np.asarray(stats.task_return).mean(axis=1).tolist()
    settings = preset or ("sb3's settings (no entropy term)" if entcoeff == 0 else "paper (Table 3)")
    if changes:
        settings = ", ".join(f"{k}={v}" for k, v in changes.items())
    return {"returns": returns, "train_s": train_s, "policy_head": head, "env": env, "scenario": scenario,
            "settings": settings}  # fmt: skip


def _sb3_one(args) -> float:
    seed, steps, episodes = args
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    torch.set_num_threads(1)
    model = sb3_paper_trpo(make_vec_env(ENV, n_envs=1, seed=seed), seed)
    model.learn(total_timesteps=steps)
    returns, _ = evaluate_policy(model, make_vec_env(ENV, n_envs=1, seed=10_000 + seed), n_eval_episodes=episodes,
                                 deterministic=False, return_episode_rewards=True)  # fmt: skip
    return float(np.mean(returns))


def sb3_returns(seeds: int, steps: int, episodes: int, workers: int = 2, first: int = 0) -> dict:
    """sb3-contrib's seeds ``first`` .. ``first + seeds - 1``, each trained and evaluated in its own process."""
    t0 = time.perf_counter()
    # spawned, not forked: this process has started JAX's threads, and a fork of them can deadlock
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        returns = list(pool.map(_sb3_one, [(s, steps, episodes) for s in range(first, first + seeds)]))
    return {"returns": returns, "train_s": time.perf_counter() - t0}


def parse_changes(text: str) -> dict:
    """``"input_scaling=bounds,gamma=0.999"`` -> ``{"input_scaling": "bounds", "gamma": 0.999}``."""
    changes = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise argparse.ArgumentTypeError(f"{item!r} is not KEY=VALUE")
        try:
            changes[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            changes[key.strip()] = value
    return changes


def rate(returns) -> float:
    return float(np.mean([r >= THRESHOLD for r in returns]))


def markdown(results: dict) -> str:
    lines = [f"Mountain Car success rate (100-episode mean >= {THRESHOLD:g}) at {results['steps']:,} env-steps, "
             f"TRPO, seed set {results.get('seed', 0)}. Machine: {results['machine']}.", "",
             "| agent | cell | settings | seeds | successes | rate | median return | train s |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, r in results["agents"].items():
        if r is None:
            continue
        ret = r["returns"]
        cell = f"{r.get('env', ENV)} {r.get('scenario', 'none')}"
        lines.append(f"| {r.get('agent', name)} | {cell} | {r.get('settings', 'paper')} | {len(ret)} | "
                     f"{sum(v >= THRESHOLD for v in ret)} | {rate(ret):.0%} | {np.median(ret):.1f} | "
                     f"{r['train_s']:.0f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=32, help="obsjax seeds (one vmapped call)")
    parser.add_argument("--sb3-seeds", type=int, default=16, help="sb3-contrib seeds (0: skip)")
    parser.add_argument("--steps", type=int, default=200_000, help="env-steps per seed")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes per seed")
    parser.add_argument("--seed", type=int, default=0, help="seed set: obsjax's base seed, and sb3-contrib's seeds "
                        "SEED x sb3-seeds onwards (another set draws other seeds on both sides)")  # fmt: skip
    parser.add_argument("--cells", nargs="+", default=list(CELLS), help="ENV:SCENARIO cells of the obsjax agents")
    parser.add_argument("--heads", nargs="+", default=["paper"], help="obsjax policy heads to measure")
    parser.add_argument("--presets", nargs="*", default=["sparse-reward", "sparse-reward-warmup", "ar1-exploration"],
                        choices=sorted(PRESETS),
                        help="named presets beyond the paper, measured beside the paper's settings")  # fmt: skip
    parser.add_argument("--variant", action="append", default=[], type=parse_changes, metavar="KEY=VALUE,...",
                        help="config changes measured beside the paper's settings (repeat for more)")  # fmt: skip
    parser.add_argument("--out", default="benchmarks/results/mountain_car", help="folder for the JSON and markdown")
    args = parser.parse_args(argv)
    for changes in args.variant:
        try:
            TrainConfig.create(**changes).validate()
        except (ValueError, TypeError) as error:
            parser.error(f"--variant {changes}: {error}")
    cells = []
    for spec in args.cells:
        env, _, scenario = spec.partition(":")
        if env not in SUCCESS or not scenario:
            parser.error(f"{spec!r}: a cell is ENV:SCENARIO with ENV one of {', '.join(SUCCESS)}")
        cells.append((env, scenario))
    agents: dict = {}
    packages = comparison_packages()
    sb3 = args.sb3_seeds and all(packages[n] for n in ("torch", "stable_baselines3", "sb3_contrib"))
    if args.sb3_seeds:  # obsjax as sb3-contrib has it, beside the reference
        name = f"obsjax ({args.heads[0]} head) {ENV} none sb3"
        agents[name] = obsjax_returns(
            args.seeds, args.steps, "none", args.episodes, args.heads[0], entcoeff=0.0, seed=args.seed
        )
        agents[name]["agent"] = f"obsjax ({args.heads[0]} head)"
        print(f"{name}: {rate(agents[name]['returns']):.0%}", flush=True)
    for env, scenario in cells:
        for head in args.heads:
            runs = [(None, None)] + [(p, None) for p in args.presets] + [(None, c) for c in args.variant]
            for preset, changes in runs:
                label = preset or ("" if not changes else ",".join(f"{k}={v}" for k, v in changes.items()))
                name = f"obsjax ({head} head) {env} {scenario} {label}".rstrip()
                agents[name] = obsjax_returns(
                    args.seeds, args.steps, scenario, args.episodes, head, env, preset, changes=changes, seed=args.seed
                )
                agents[name]["agent"] = f"obsjax ({head} head)"
                print(f"{name}: {rate(agents[name]['returns']):.0%}", flush=True)
    if sb3:
        agents["sb3-contrib TRPO (original task)"] = sb3_returns(
            args.sb3_seeds, args.steps, args.episodes, first=args.seed * args.sb3_seeds
        )
        agents["sb3-contrib TRPO (original task)"]["settings"] = "sb3's settings (no entropy term)"
    elif args.sb3_seeds:
        print("sb3-contrib is not installed (pip install -e '.[bench]'): its side is skipped", flush=True)
    results = {"machine": summary(), "steps": args.steps, "seed": args.seed, "cells": args.cells, "agents": agents}
    out = pathlib.Path(args.out)
    write(out, "mountain_car", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
