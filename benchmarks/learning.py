"""Learning benchmark: the paper's Table 1 with the paper's TRPO settings, 5 seeds a cell.

(``python -m obsjax.reproduce`` is the user-facing reproduction with the figures; this script adds
the env-steps each seed needed to reach the paper and the batch-layout comparison.)

    python benchmarks/learning.py [--quick] [--out benchmarks/results/learning] [--seeds 5]

Each cell (env x scenario) is a ``python -m obsjax.train`` run folder under ``--out``, trained with
the Table 3 hyperparameters (1024-step batches from one env) and evaluated on 1000 episodes per
seed. Reruns skip finished cells and resume unfinished ones. Writes ``learning.json`` and
``learning.md``: per-seed task returns, mean +- std over seeds, the paper's number, the
observation fraction (B) and mean beta per sensor (A), and the env-steps each seed needed to first
reach the paper's return (window mean of the last 100 training episodes). ``--presets`` also runs
the large-batch preset on CartPole for return against env-steps and wall-clock.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe  # noqa: E402
from obsjax import reproduction  # noqa: E402
from obsjax.agents import TrainConfig, apply_preset  # noqa: E402
from obsjax.paper import BUDGET, TABLE1  # noqa: E402

PAPER = TABLE1  # Table 1 (and A.4 for the vertical-position Mountain Car)


def cell_dir(out: pathlib.Path, env: str, scenario: str, preset: str) -> pathlib.Path:
    return out / f"{env}_{scenario}_{preset}"


def run_cell(out, env, scenario, preset, seeds, budget, eval_episodes, log):
    folder = cell_dir(out, env, scenario, preset)
    config = apply_preset(
        TrainConfig(
            env=env,
            scenario=scenario,
            seeds=seeds,
            total_timesteps=budget,
            eval_episodes=eval_episodes,
            chunk_updates=25,
        ),
        preset,
    ).validate()
    log(f"[cell] {folder.name}: {seeds} seeds x {budget:,} env-steps")
    reproduction.run_cell(config, folder, log)  # skips a finished cell, resumes an interrupted one
    return folder


def summarize_cell(folder: pathlib.Path, env: str, scenario: str) -> dict:
    result = json.loads((folder / "eval.json").read_text())
    with open(folder / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    target = PAPER.get((env, scenario))
    needed = {}
    for r in rows:
        s = int(r["seed"])
        if target is not None and s not in needed and float(r["task_return"]) >= target - 0.5:
            needed[s] = int(r["env_steps"])
    per_seed = [s["task_return_mean"] for s in result["seeds"]]
    wall = max(float(r["wall_s"]) for r in rows)
    return {
        "env": env,
        "scenario": scenario,
        "paper": target,
        "per_seed": per_seed,
        "mean": float(np.mean(per_seed)),
        "std": float(np.std(per_seed)),
        # the paper reports whole numbers: a seed "reaches" 94 from 93.5 on
        "at_least_paper": int(sum(v >= target - 0.5 for v in per_seed)) if target is not None else None,
        "observation_fraction": result["observation_fraction"],
        "mean_beta": {
            k: float(np.mean([s["mean_beta"][k] for s in result["seeds"]])) for k in result["seeds"][0]["mean_beta"]
        },
        "env_steps_to_paper": [needed.get(s) for s in range(len(per_seed))],
        "train_wall_s": wall,
        "env_steps_per_seed": int(rows[-1]["env_steps"]),
    }


def markdown(summary: list[dict], machine: dict) -> str:
    lines = [
        f"Machine: {machine['cpu']}, {machine['cores']} cores, JAX {machine['jax']}. TRPO, Table 3 settings; "
        "task return over 1000 evaluation episodes per seed (stochastic policy), mean +- std over seeds.",
        "",
        "| env | scenario | batch | env-steps/seed | ours | paper | seeds >= paper | per seed | obs fraction | mean "
        "beta | env-steps to paper (per seed) | train wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary:
        beta = ", ".join(f"{k} {v:.2f}" for k, v in c["mean_beta"].items()) if c["scenario"] == "A" else "-"
        frac = f"{c['observation_fraction']:.2f}" if c["scenario"] != "A" else "1"
        steps = ", ".join("-" if v is None else f"{v // 1000}k" for v in c["env_steps_to_paper"])
        lines.append(
            f"| {c['env']} | {c['scenario']} | {c.get('preset', 'paper')} | {c['env_steps_per_seed'] // 1000}k | "
            f"{c['mean']:.1f} +- {c['std']:.1f} | {c['paper']} | "
            f"{c['at_least_paper']}/{len(c['per_seed'])} | {', '.join(f'{v:.0f}' for v in c['per_seed'])} | {frac} | "
            f"{beta} | {steps} | {c['train_wall_s']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def plot_presets(out: pathlib.Path, figure: pathlib.Path, env: str = "CartPole-v1", scenario: str = "none") -> None:
    """Task return against env-steps and against wall-clock, paper batch vs large batch (mean over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for preset, color in [("paper", "C0"), ("large-batch", "C1")]:
        folder = cell_dir(out, env, scenario, preset)
        if not (folder / "metrics.csv").exists():
            continue
        with open(folder / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        updates = sorted({int(r["update"]) for r in rows})
        by_update = {u: [float(r["task_return"]) for r in rows if int(r["update"]) == u] for u in updates}
        steps = [next(int(r["env_steps"]) for r in rows if int(r["update"]) == u) for u in updates]
        wall = [max(float(r["wall_s"]) for r in rows if int(r["update"]) == u) for u in updates]
        mean = [np.nanmean(by_update[u]) if np.isfinite(by_update[u]).any() else np.nan for u in updates]
        seeds = len(by_update[updates[0]])
        label = f"{preset} ({'1 env x 1024' if preset == 'paper' else '2048 envs x 16'} steps/update, {seeds} seeds)"
        axes[0].plot(steps, mean, color=color, label=label)
        axes[1].plot(wall, mean, color=color, label=label)
    axes[0].set_xlabel("env-steps per seed")
    axes[1].set_xlabel("wall-clock seconds (all seeds trained together)")
    for ax in axes:
        ax.set_ylabel("task return (last 100 episodes)")
        ax.grid(alpha=0.3)
    axes[1].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"{env}, scenario {scenario}: TRPO (Table 3) with the paper's batch and a large batch")
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny budgets: a smoke run")
    parser.add_argument("--out", default="benchmarks/results/learning")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--cells", nargs="*", help="env:scenario pairs (default: all of Table 1 and A.4)")
    parser.add_argument("--presets", action="store_true", help="also CartPole none with the large-batch preset")
    parser.add_argument(
        "--total-timesteps", type=int, help="env-steps per seed for every cell (default: per env, BUDGET)"
    )
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    cells = [tuple(c.split(":")) for c in args.cells] if args.cells else list(PAPER)
    log = lambda s: print(s, flush=True)  # noqa: E731
    machine = describe()
    summary = []
    t0 = time.time()
    jobs = [(env, sc, "paper") for env, sc in cells]
    if args.presets:
        jobs.append(("CartPole-v1", "none", "large-batch"))
    for env, scenario, preset in jobs:
        budget = 2048 if args.quick else (args.total_timesteps or BUDGET[env])
        if preset == "large-batch":
            budget = 32768 * (2 if args.quick else 40)
        folder = run_cell(out, env, scenario, preset, args.seeds, budget, 10 if args.quick else 1000, log)
        summary.append({**summarize_cell(folder, env, scenario), "preset": preset})
        (out / "learning.json").write_text(json.dumps({"machine": machine, "cells": summary}, indent=2))
        (out / "learning.md").write_text(markdown(summary, machine))
    if args.presets:
        plot_presets(out, out / "presets.png")
    log(markdown(summary, machine))
    log(f"total {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
