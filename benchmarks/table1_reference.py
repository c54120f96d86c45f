"""Table 1's cells, obsjax against sb3-contrib's TRPO on the same scenario, side by side.

    python benchmarks/table1_reference.py [--cells Pendulum-v0:A CartPole-v1:A] [--seeds 8]
        [--sb3-seeds 6] [--steps N] [--episodes 1000] [--seed 0] [--out benchmarks/results/reproduce_reference]

The reference is the paper's agent as closely as a maintained library has it: sb3-contrib's TRPO
(the successor of hill-a stable-baselines' TRPO, which the paper trained) with Table 3's settings
(``benchmarks.versus_sb3.PAPER_TRPO``; it has no entropy term), trained on obsjax's own scenario env
through ``obsjax.gymnasium.make(env, scenario, flatten=True)``, which gives it the one action space
the paper's agent had: a Box of the control and each sensor's beta, clipped to its bounds by
stable-baselines before the env sees it. It trains on the shaped reward, as the paper's did.

obsjax trains the same cell with Table 3 twice, with its entropy term (the paper's setting, what
Table 1's reproduction runs) and without (sb3-contrib's), every seed in one vmapped call. Both
sides are evaluated on ``--episodes`` episodes a seed, by their sampled policy (Table 1's mode,
stable-baselines' ``deterministic=False``) and by its mean: the task return, the mean beta per
sensor (A) and the observation fraction (B). The question it answers: where obsjax's cell
falls short of the paper, does the reference fall short too (the paper's number then needs
something neither library's agent does), or is it obsjax's agent?

sb3-contrib trains each seed in its own process, two at a time, one torch thread each: about 1,000
env-steps/s alone here and under half that two at a time, so a Pendulum seed at Table 1's 1M
env-steps takes over half an hour. Writes ``table1_reference.json`` and ``.md`` into ``--out``
after each side and each sb3-contrib seed; the same command run again continues there (what
finished is kept, not trained again). Without the bench extra (torch, stable-baselines3,
sb3-contrib) the sb3 side is skipped with a message.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import pathlib
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from benchmarks.versus_sb3 import comparison_packages, sb3_paper_trpo  # noqa: E402
from obsjax.paper import BUDGET, SUCCESS, TABLE1  # noqa: E402

MODES = ("stochastic", "deterministic")
CELLS = ("Pendulum-v0:A", "CartPole-v1:A")


def obsjax_side(env: str, scenario: str, seeds: int, steps: int, episodes: int, entcoeff, seed: int) -> dict:
    """Every seed of the cell trained in one call (Table 3; ``entcoeff`` None keeps its entropy
    term), then evaluated in each of ``MODES``: per mode, one ``summarize`` row per seed."""
    import jax

    from obsjax.agents import TrainConfig
    from obsjax.evaluation import make_evaluate, summarize
    from obsjax.experiment import build_trainer
    from obsjax.runs import evaluation_key, seed_keys

    config = TrainConfig.create(env=env, scenario=scenario, seeds=seeds, total_timesteps=steps, seed=seed)
    if entcoeff is not None:
        config = config.replace(entcoeff=entcoeff)
    config = config.validate()
    trainer = build_trainer(config)
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(jax.jit(jax.vmap(trainer.train))(seed_keys(config)))
    train_s = time.perf_counter() - t0
    names = list(trainer.env.sensors.names)
    keys = jax.numpy.stack([evaluation_key(seed, i) for i in range(seeds)])
    rows = {}
    for mode in MODES:
        evaluate = jax.jit(jax.vmap(make_evaluate(trainer.env, trainer.policy, episodes, mode), in_axes=(0, 0, None)))
        stats = evaluate(state.params["actor"], keys, trainer.hyper.env_params)
        rows[mode] = [summarize(jax.tree.map(lambda x, i=i: x[i], stats), names, mode, i) for i in range(seeds)]
    return {"train_s": train_s, "entcoeff": config.entcoeff, "sensors": names, "rows": rows}


def _sb3_one(args) -> dict:
    """One sb3-contrib seed: trained on the flattened scenario env, then evaluated in each mode."""
    env_id, scenario, seed, steps, episodes = args
    import torch

    import obsjax.gymnasium as og

    torch.set_num_threads(1)
    env = og.make(env_id, scenario, flatten=True)
    env.reset(seed=seed)
    model = sb3_paper_trpo(env, seed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    train_s = time.perf_counter() - t0
    rows = {mode: sb3_evaluate(model, env_id, scenario, episodes, mode, 10_000 + seed) for mode in MODES}
    return {"seed": seed, "train_s": train_s, "rows": rows}


def sb3_evaluate(model, env_id: str, scenario: str, episodes: int, mode: str, seed: int, num_envs: int = 100) -> dict:
    """``episodes`` episodes of ``model`` (anything with stable-baselines' ``predict``) on obsjax's
    vector env, each of ``num_envs`` envs playing a fixed share, so short episodes are not
    over-counted: the task return (``info``'s, not the shaped reward the model trained on), the
    shaped return, the mean beta of each sensor (by name) and the observation fraction over those episodes' steps."""
    import obsjax.gymnasium as og

    num_envs = min(num_envs, episodes)
    quota = np.full(num_envs, episodes // num_envs) + (np.arange(num_envs) < episodes % num_envs)
    vec = og.make_vec(env_id, scenario, num_envs=num_envs, flatten=True)
    obs, _ = vec.reset(seed=seed)
    task, shaped = np.zeros(num_envs), np.zeros(num_envs)
    done_count = np.zeros(num_envs, int)
    task_returns, shaped_returns = [], []
    beta_sum, sampled_sum, counted = 0.0, 0.0, 0
    while (done_count < quota).any():
        action, _ = model.predict(obs, deterministic=mode == "deterministic")
        obs, reward, terminated, truncated, info = vec.step(action)
        live = done_count < quota
        task += info["task_reward"]
        shaped += reward
        beta_sum = beta_sum + info["beta"][live].sum(0)
        sampled_sum = sampled_sum + info["sampled"][live].sum(0)
        counted += int(live.sum())
        for i in np.flatnonzero(terminated | truncated):
            if live[i]:
                task_returns.append(float(task[i]))
                shaped_returns.append(float(shaped[i]))
                done_count[i] += 1
            task[i] = shaped[i] = 0.0
    return {
        "episodes": len(task_returns),
        "policy_mode": mode,
        "task_return_mean": float(np.mean(task_returns)),
        "task_return_std": float(np.std(task_returns)),
        "shaped_return_mean": float(np.mean(shaped_returns)),
        "mean_beta": dict(zip(vec.single.jax_env.sensors.names, np.atleast_1d(beta_sum / counted).tolist())),
        "observation_fraction": float(np.mean(sampled_sum / counted)),
    }


def sb3_side(env, scenario, seeds: int, steps: int, episodes: int, first: int, side: dict, save, workers: int = 2):
    """sb3-contrib's seeds ``first`` .. ``first + seeds - 1`` into ``side`` (its ``per_seed``, and
    its ``rows`` once every seed is in), ``save()`` after each, so that an interrupted run keeps
    the seeds that finished; seeds already in ``per_seed`` are not trained again."""
    done = {r["seed"] for r in side.setdefault("per_seed", [])}
    todo = [s for s in range(first, first + seeds) if s not in done]
    if todo:
        # spawned, not forked: this process has started JAX's threads, and a fork of them can deadlock
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            jobs = [pool.submit(_sb3_one, (env, scenario, s, steps, episodes)) for s in todo]
            for job in as_completed(jobs):  # progress: each seed as it finishes
                r = job.result()
                side["per_seed"] = sorted([*side["per_seed"], r], key=lambda r: r["seed"])
                save()
                print(f"sb3-contrib {env} {scenario} seed {r['seed']}: trained in {r['train_s']:.0f} s, task return "
                      f"{r['rows']['stochastic']['task_return_mean']:.1f} (stochastic), "
                      f"{r['rows']['deterministic']['task_return_mean']:.1f} (deterministic)", flush=True)  # fmt: skip
    per_seed = side["per_seed"]
    side["rows"] = {mode: [{**r["rows"][mode], "seed": r["seed"]} for r in per_seed] for mode in MODES}
    side["train_s"] = float(sum(r["train_s"] for r in per_seed))  # seed-seconds, two seeds at a time
    save()


def _rows(side: dict, mode: str) -> list[dict]:
    """A side's evaluation rows in ``mode``, one a seed; sb3-contrib's from its finished seeds until all are in."""
    return side["rows"][mode] if "rows" in side else [r["rows"][mode] for r in side.get("per_seed", [])]


def _observed(rows: list[dict], scenario: str) -> str:
    """What the seeds observed, on average: B's observation fraction, or A's mean beta of each sensor."""
    if scenario == "B":
        return f"{np.mean([r['observation_fraction'] for r in rows]):.1%} of the samples"
    betas = np.mean([list(r["mean_beta"].values()) for r in rows], axis=0)
    return "mean beta " + " / ".join(f"{b:.2f}" for b in betas)


def markdown(results: dict) -> str:
    lines = [
        f"Table 1's cells, obsjax against sb3-contrib's TRPO on obsjax's scenario env (the paper's Box action), "
        f"Table 3's settings. Machine: {results['machine']}.",
        "",
        "| cell (paper) | agent | seeds | env-steps | mode | median task return | mean +- std over seeds | "
        "seeds at or above the paper | per seed | what it observed (mean over seeds) | train s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cell in results["cells"]:
        env, scenario = cell["env"], cell["scenario"]
        for name, side in cell["agents"].items():
            seconds = side.get("train_s", sum(r["train_s"] for r in side.get("per_seed", [])))
            for mode in MODES:
                rows = _rows(side, mode)
                if not rows:  # sb3-contrib's side before its first seed finished
                    continue
                ret = np.array([r["task_return_mean"] for r in rows])
                paper = TABLE1[(env, scenario)]
                reached = f"{int((np.round(ret) >= paper).sum())} of {len(ret)}"
                if env in SUCCESS:  # and the success rate, where the cell has a threshold
                    reached += f"; {int((ret >= SUCCESS[env]).sum())} succeed (>= {SUCCESS[env]:g})"
                lines.append(
                    f"| {env} {scenario} ({paper:g}) | {name} | {len(rows)} | {cell['steps']:,} | {mode} | "
                    f"{np.median(ret):.1f} | {ret.mean():.1f} +- {ret.std():.1f} | {reached} | "
                    f"{', '.join(f'{v:.1f}' for v in ret)} | {_observed(rows, scenario)} | {seconds:.0f} |"
                )
    return "\n".join(lines) + "\n"


def plot(results: dict, target: pathlib.Path) -> None:
    """One panel per cell: every seed's task return, each agent in each mode, the paper's as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = results["cells"]
    fig, axes = plt.subplots(1, len(cells), figsize=(5.5 * len(cells), 4.2), squeeze=False, constrained_layout=True)
    for ax, cell in zip(axes[0], cells):
        labels: list[str] = []
        for i, (name, side) in enumerate(cell["agents"].items()):
            for j, mode in enumerate(MODES):
                values = [r["task_return_mean"] for r in _rows(side, mode)]
                x = len(labels)
                ax.scatter(np.full(len(values), x) + np.linspace(-0.12, 0.12, len(values)), values, s=14,
                           color=f"C{i}", marker="o" if j == 0 else "s", alpha=0.8)  # fmt: skip
                if values:
                    ax.hlines(np.median(values), x - 0.25, x + 0.25, color=f"C{i}", lw=2)
                short = name.replace("obsjax, ", "obsjax\n").replace(" (", "\n(").replace(" TRPO", "\nTRPO")
                labels.append(short + "\n" + mode)
        paper = TABLE1[(cell["env"], cell["scenario"])]
        ax.axhline(paper, color="gray", ls="--", lw=1, label=f"the paper's Table 1 ({paper:g})")
        ax.set_xticks(range(len(labels)), labels, fontsize=6.5)
        ax.set_ylabel("task return per seed (bar: median)")
        ax.set_title(f"{cell['env']} {cell['scenario']}, {cell['steps']:,} env-steps", fontsize=10)
        ax.legend(fontsize=7, loc="best")
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", nargs="+", default=list(CELLS), help="ENV:SCENARIO cells of Table 1")
    parser.add_argument("--seeds", type=int, default=8, help="obsjax seeds (one vmapped call; 0: skip)")
    parser.add_argument("--sb3-seeds", type=int, default=6, help="sb3-contrib seeds (0: skip)")
    parser.add_argument("--steps", type=int, help="env-steps per seed (default: Table 1's budget, obsjax.paper.BUDGET)")
    parser.add_argument("--episodes", type=int, default=1000, help="evaluation episodes per seed and mode")
    parser.add_argument(
        "--seed", type=int, default=0, help="obsjax's base seed; sb3-contrib's seeds from SEED x sb3-seeds"
    )
    parser.add_argument("--out", default="benchmarks/results/reproduce_reference", help="folder for JSON and markdown")
    args = parser.parse_args(argv)
    cells = []
    for spec in args.cells:
        env, _, scenario = spec.partition(":")
        if (env, scenario) not in TABLE1 or scenario == "none":
            valid = ", ".join(f"{e}:{s}" for e, s in TABLE1 if s != "none")
            parser.error(f"{spec!r} is not a scenario cell of Table 1; valid: {valid}")
        cells.append((env, scenario))
    if args.seeds < 0 or args.sb3_seeds < 0 or args.episodes < 1:
        parser.error("--episodes must be >= 1, --seeds and --sb3-seeds >= 0")
    packages = comparison_packages()
    have_sb3 = args.sb3_seeds and all(packages[n] for n in ("torch", "stable_baselines3", "sb3_contrib"))
    if args.sb3_seeds and not have_sb3:
        print("sb3-contrib is not installed (pip install -e '.[bench]'): its side is skipped", flush=True)
    out = pathlib.Path(args.out)
    saved = out / "table1_reference.json"
    # a rerun into the same folder continues: sides already there (same cell, budget, episodes and
    # seed set) are kept, and sb3-contrib's seeds that finished are not trained again
    results: dict = json.loads(saved.read_text()) if saved.exists() else {"cells": []}
    results.update(machine=summary(), seed=args.seed)

    def save():
        write(out, "table1_reference", results, markdown, plot, "table1_reference.png")

    for env, scenario in cells:
        steps = args.steps or BUDGET[env]
        what = {"env": env, "scenario": scenario, "steps": steps, "episodes": args.episodes, "seed": args.seed}
        cell = next((c for c in results["cells"] if {k: c.get(k) for k in what} == what), None)
        if cell is None:
            cell = {**what, "agents": {}}
            results["cells"].append(cell)
        for label, entcoeff in (("obsjax, Table 3", None), ("obsjax, no entropy term (sb3-contrib's)", 0.0)):
            if args.seeds and len(cell["agents"].get(label, {}).get("rows", {}).get("stochastic", [])) != args.seeds:
                # one compiled call trains every seed, so it prints nothing until it returns: say so first
                modes = ", ".join(MODES)
                print(f"{label}: {env} {scenario}, {args.seeds} seeds x {steps:,} env-steps in one vmapped "
                      f"call, then {args.episodes} episodes a seed in each of {modes} ...", flush=True)  # fmt: skip
                side = cell["agents"][label] = obsjax_side(
                    env, scenario, args.seeds, steps, args.episodes, entcoeff, args.seed
                )
                save()
                medians = ", ".join(
                    f"{np.median([r['task_return_mean'] for r in side['rows'][m]]):.1f} ({m})" for m in MODES
                )
                print(f"{label}: trained in {side['train_s']:.0f} s, median task return {medians}", flush=True)
                print(markdown(results), flush=True)
        if have_sb3:
            side = cell["agents"].setdefault("sb3-contrib TRPO", {})
            sb3_side(env, scenario, args.sb3_seeds, steps, args.episodes, args.seed * args.sb3_seeds, side, save)
            print(markdown(results), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
