"""The paper's experiments in one call (the library of ``python -m obsjax.reproduce --out DIR``).

Trains every cell of Table 1 (3 environments x {original, A, B}) and A.4's vertical-position
Mountain Car in Scenario A with the paper's TRPO settings (Table 3) and kappas (Table 2), several
seeds a cell trained together in one vmapped call, evaluates each seed on 1000 episodes, and
writes

    DIR/results.md     our Table 1 beside the paper's, with the observation fraction (B) and mean
                       beta (A) beside each cell, and the figures
    DIR/results.json   every number: per-seed returns, fractions, betas, budgets, machine
    DIR/figures/       the paper's Figures 1-10 (``figNN_<env>_<scenario>_<1d|2d>.png``), binned by
                       what the agent observed as the paper does; ``figures/true/`` binned by
                       the true state
    DIR/cells/<env>_<scenario>/   each cell's run folder (``python -m obsjax.train``'s layout), and
                       its figures/learning_curves.png

A rerun with the same ``--out`` skips finished cells and resumes an interrupted one from its
checkpoint. ``--quick`` is a fast look (2 seeds, 30k env-steps, 100 episodes: a few minutes, far
from converged); the default is the full budget (``obsjax.paper.BUDGET``, 8 seeds, 1000 episodes), with the paper
agent's action parametrisation and, where it differs for a cell, the factored one beside it.

Figures show one seed per cell: the one with the highest evaluation task return (the paper shows
one trained agent per figure; with Mountain Car's seed-fragile exploration a seed that never
reached the goal would show nothing). The seed is named in each title.
"""

from __future__ import annotations

import pathlib
import time

import numpy as np

from obsjax.agents.config import PRESETS, TrainConfig, apply_preset
from obsjax.agents.policy import make_policy
from obsjax.figures import plot_run, refresh_learning_curves
from obsjax.findings import check_findings
from obsjax.findings import markdown as findings_markdown
from obsjax.machine import summary as machine
from obsjax.observation.presets import wrap
from obsjax.observation.scenarios import get_scenario
from obsjax.paper import BUDGET, CELLS, FIGURES, SCENARIO_TITLES, SUCCESS, TABLE1, TABLE1_COLUMNS
from obsjax.runs import (
    BINS,
    CHECKPOINT,
    EVAL,
    METRICS,
    FolderLock,
    RunFolderError,
    atomic_write,
    checkpoint_update,
    newer_than,
    read_json,
    read_run_config,
    train_run,
    write_json,
)

QUICK = {"seeds": 2, "total_timesteps": 30_000, "episodes": 100}
# named settings beyond the paper (``agents.config.PRESETS``) and the cells that train them too, each
# an env (all its cells) or ``env:scenario``, reported beside the paper's settings: Mountain Car's
# (README, "Mountain Car"); CartPole's agents beyond the paper, which reach its A and B numbers
# (docs/reproduction.md, "CartPole A and B"); the filter in Pendulum A
BEYOND_PAPER: dict[str, tuple[str, ...]] = {
    "sparse-reward": ("MountainCarContinuous-v0", "MountainCarContinuousVertical-v0"),
    "sparse-reward-warmup": ("MountainCarContinuous-v0", "MountainCarContinuousVertical-v0"),
    "ar1-exploration": ("MountainCarContinuous-v0", "MountainCarContinuousVertical-v0"),
    "memory": ("CartPole-v1:B",),
    "kalman-fill": ("CartPole-v1:A", "Pendulum-v0:A"),
}
PAPER_SETTINGS = "paper"  # the name of Table 3's settings, with no preset
FULL = {"seeds": 8, "episodes": 1000}  # seeds vmap: eight cost little more than one on a busy CPU


def cell_name(env: str, scenario: str, head: str = "paper", preset: str = PAPER_SETTINGS) -> str:
    name = f"{env}_{scenario}" if head == "paper" else f"{env}_{scenario}_{head}"
    return name if preset == PAPER_SETTINGS else f"{name}_{preset}"


def check_presets(presets) -> tuple[str, ...]:
    """Beyond-the-paper presets to run, checked against ``BEYOND_PAPER``."""
    unknown = [p for p in presets if p not in BEYOND_PAPER]
    if unknown:
        raise ValueError(f"unknown beyond-the-paper presets {unknown}; valid: {', '.join(BEYOND_PAPER)}")
    return tuple(dict.fromkeys(presets))


def preset_trains(preset: str, env: str, scenario: str) -> bool:
    """Whether the beyond-the-paper ``preset`` trains the cell (env, scenario): its ``BEYOND_PAPER``
    entries are read as ``--cells`` reads its words (``parse_cells``)."""
    return (env, scenario) in parse_cells(list(BEYOND_PAPER[preset]))


def parse_cells(specs: list[str] | None) -> list[tuple[str, str]]:
    """``env:scenario`` strings (or ``env`` for all its cells) -> cells of the paper, checked."""
    if not specs:
        return list(CELLS)
    chosen = []
    for spec in specs:
        env, _, scenario = spec.partition(":")
        matches = [c for c in CELLS if c[0] == env and (not scenario or c[1] == scenario)]
        if not matches:
            valid = ", ".join(f"{e}:{s}" for e, s in CELLS)
            raise ValueError(f"{spec!r} is not a cell of the paper's Table 1; valid: {valid}")
        chosen += [c for c in matches if c not in chosen]
    return chosen


def cell_config(
    env: str,
    scenario: str,
    seeds: int,
    total_timesteps: int,
    episodes: int,
    seed: int = 0,
    policy_head: str = "paper",
    preset: str = PAPER_SETTINGS,
) -> TrainConfig:
    """The paper's settings for one cell: TRPO with Table 3's hyperparameters, Table 2's kappa, and
    (by default) the paper agent's action parametrisation (``agents.policy.HEADS``); with ``preset``
    a named preset of ``agents.config.PRESETS`` on top."""
    config = TrainConfig(
        env=env,
        scenario=scenario,
        seeds=seeds,
        seed=seed,
        total_timesteps=total_timesteps,
        eval_episodes=episodes,
        chunk_updates=25,
        policy_head=policy_head,
    )
    if preset != PAPER_SETTINGS:
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; valid: {', '.join(PRESETS)}")
        config = apply_preset(config, preset)
    return config.validate()


def heads_differ(env: str, scenario: str, heads: tuple[str, ...]) -> list[str]:
    """The heads after the first whose action distribution differs from the first's for this cell
    (Scenario B's skip bit, CartPole's push in A); where they agree one run serves both."""
    wrapped, params = wrap(env, scenario)
    names = {h: make_policy(wrapped, params, (1,), head=h).dist for h in heads}
    first = (names[heads[0]].control.name, names[heads[0]].decision.name)
    return [h for h in heads[1:] if (names[h].control.name, names[h].decision.name) != first]


def plan_runs(
    cells: list[tuple[str, str]], heads: tuple[str, ...], presets: tuple[str, ...] = ()
) -> list[tuple[tuple[str, str], str, str]]:
    """Every (cell, policy head, settings) to train, in order: each cell with the first head and the
    paper's settings; each further head that differs for the cell; each beyond-the-paper preset in
    the cells it names (``BEYOND_PAPER``), with the first head."""
    runs = [(c, heads[0], PAPER_SETTINGS) for c in cells]
    runs += [(c, h, PAPER_SETTINGS) for c in cells for h in heads_differ(*c, heads)]
    runs += [(c, heads[0], p) for p in check_presets(presets) for c in cells if preset_trains(p, *c)]
    return runs


def run_cell(config: TrainConfig, folder: pathlib.Path, log=print) -> dict:
    """Train and evaluate one cell into ``folder`` unless it is finished; returns its eval summary.

    Finished means the checkpoint holds the last update and eval.json evaluated that update (an
    ``evaluate`` of a run killed mid-training does not make it finished)."""
    with FolderLock(folder):
        resume = (folder / CHECKPOINT).exists()
        if resume and read_run_config(folder) != config:
            raise RunFolderError(f"{folder} holds a run with other settings; use another --out or delete the folder")
        if resume and checkpoint_update(folder / CHECKPOINT) == config.num_updates and (folder / BINS).exists():
            done = read_json(folder / EVAL) if (folder / EVAL).exists() else {}
            if done.get("evaluated_update") == config.num_updates:
                log("   finished earlier: skipped")
                return done
        if resume:
            log("   resuming from its checkpoint")
        return train_run(config, folder, resume=resume, log=lambda s: log("   " + s))


def _train_wall_s(folder: pathlib.Path) -> float | None:
    """Training seconds of a run folder (its metrics.csv's last wall_s, compile included)."""
    import csv

    path = folder / METRICS
    if not path.exists():
        return None
    with open(path, newline="") as f:
        walls = [float(r["wall_s"]) for r in csv.DictReader(f)]
    return max(walls) if walls else None


def cell_summary(
    env: str,
    scenario: str,
    result: dict,
    folder: pathlib.Path | None = None,
    head: str = "paper",
    preset: str = PAPER_SETTINGS,
) -> dict:
    seeds = result["seeds"]
    per_seed = [s["task_return_mean"] for s in seeds]
    paper = TABLE1[(env, scenario)]
    sensors = list(seeds[0]["mean_beta"])
    return {
        "env": env,
        "scenario": scenario,
        "paper": paper,
        "task_return_mean": float(np.mean(per_seed)),
        "task_return_std_over_seeds": float(np.std(per_seed)),
        "task_return_median": float(np.median(per_seed)),
        "task_return_per_seed": per_seed,
        "seeds_at_least_paper": int(sum(round(v) >= paper for v in per_seed)),
        "success_threshold": SUCCESS.get(env),
        "success_rate": None if env not in SUCCESS else float(np.mean([v >= SUCCESS[env] for v in per_seed])),
        "best_seed": int(np.argmax(per_seed)),
        "observation_fraction": float(np.mean([s["observation_fraction"] for s in seeds])),
        "observation_fraction_per_seed": [s["observation_fraction"] for s in seeds],
        "mean_beta": {k: float(np.mean([s["mean_beta"][k] for s in seeds])) for k in sensors},
        "shaped_return_mean": float(np.mean([s["shaped_return_mean"] for s in seeds])),
        "episode_length_mean": float(np.mean([s["episode_length_mean"] for s in seeds])),
        "episodes": result["episodes"],
        "policy_mode": result["policy_mode"],
        "policy_head": head,
        "settings": preset,
        "train_wall_s": _train_wall_s(folder) if folder is not None else None,
    }


def _cell_figures(folder: pathlib.Path, seed: int, note: str) -> list[pathlib.Path]:
    """A cell's figures (``plot_run``), drawn again only when its bins.npz is newer than they are."""
    expected = [folder / "figures" / f"{basis}_{kind}.png" for basis in ("observed", "true") for kind in ("1d", "2d")]
    if newer_than(expected, folder / BINS):
        return expected
    return plot_run(folder, seed=seed, out=folder / "figures", note=note)


def draw_figures(cells: dict, out: pathlib.Path) -> dict[int, list[str]]:
    """The paper's Figures 1-10 from the finished cells' binned statistics; returns figure -> paths."""
    written: dict[int, list[str]] = {}
    drawn: dict[pathlib.Path, list[pathlib.Path]] = {}
    figures = out / "figures"
    for number, panels in FIGURES.items():
        for env, scenario, kind in panels:
            summary = cells.get((env, scenario))
            if summary is None:
                continue
            folder = out / "cells" / cell_name(env, scenario)
            if folder not in drawn:  # (one cell serves two figures: draw it once)
                seed, n = summary["best_seed"], len(summary["task_return_per_seed"])
                note = f"best of {n} by task return {summary['task_return_per_seed'][seed]:.1f}" if n > 1 else ""
                drawn[folder] = _cell_figures(folder, seed, note)
            for path in drawn[folder]:
                basis, k = path.stem.split("_")
                if k != kind:
                    continue
                target_dir = figures if basis == "observed" else figures / "true"
                target_dir.mkdir(parents=True, exist_ok=True)
                target = target_dir / f"fig{number:02d}_{env}_{scenario}_{kind}.png"
                atomic_write(target, path.read_bytes())
                if basis == "observed":
                    written.setdefault(number, []).append(str(target.relative_to(out)))
    return written


def _fmt_cell(c: dict | None) -> str:
    if c is None:
        return "-"
    median = f"median {c['task_return_median']:.1f}; " if "task_return_median" in c else ""
    return f"{median}{c['task_return_mean']:.1f} +- {c['task_return_std_over_seeds']:.1f}"


def _fmt_success(c: dict) -> str:
    if c.get("success_rate") is None:
        return "-"
    return f"{c['success_rate']:.0%} (>= {c['success_threshold']:g})"


def _fmt_observation(c: dict | None) -> str:
    """What the cell's scenario chooses: its mean beta per sensor, or its observation fraction."""
    if c is None:
        return "-"
    scenario = get_scenario(c["scenario"])
    if not scenario.chooses_accuracy:
        return "-"
    if scenario.shows == "beta":
        return "beta " + ", ".join(f"{k} {v:.2f}" for k, v in c["mean_beta"].items())
    return f"fraction {c['observation_fraction']:.2f}"


def table1(cells: dict, beyond: dict | None = None) -> list[str]:
    """Table 1's markdown rows, ours beside the paper's, from cell summaries keyed (env, scenario);
    then a row per env and beyond-the-paper preset in ``beyond`` (summaries keyed (env, scenario,
    preset)). results.md and the README's copy are both made by it (a test checks the README's)."""
    lines = [
        "| environment | original (ours) | original (paper) | A (ours) | A (paper) | A: mean beta | B (ours) | B "
        "(paper) | B: observation fraction |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [(env, None, {s: cells.get((env, s)) for s in TABLE1_COLUMNS}) for env in dict.fromkeys(e for e, _ in CELLS)]
    for env, preset in dict.fromkeys((e, p) for e, _, p in (beyond or {})):
        rows.append((env, preset, {s: (beyond or {}).get((env, s, preset)) for s in TABLE1_COLUMNS}))
    for env, preset, by_scenario in rows:
        row = [env if preset is None else f"{env} ({preset}, beyond the paper)"]
        for scenario in TABLE1_COLUMNS:
            c = by_scenario[scenario]
            paper = TABLE1.get((env, scenario))
            row += [_fmt_cell(c), "-" if paper is None else f"{paper:g}"]
            if get_scenario(scenario).chooses_accuracy:
                row.append(_fmt_observation(c))
        lines.append("| " + " | ".join(row) + " |")
    return lines


def beyond_paper_runs(runs, head: str = "paper") -> dict:
    """The runs of ``runs`` (summaries) with a beyond-the-paper preset and ``head``, keyed (env, scenario, preset)."""
    return {
        (c["env"], c["scenario"], c["settings"]): c
        for c in runs
        if c.get("settings", PAPER_SETTINGS) != PAPER_SETTINGS and c.get("policy_head", "paper") == head
    }


def table1_from_results(results: dict) -> list[str]:
    """``table1`` of a results.json (with its beyond-the-paper rows)."""
    head = results.get("meta", {}).get("policy_heads", ["paper"])[0]
    beyond = beyond_paper_runs(results.get("other_runs", []), head)
    return table1({(c["env"], c["scenario"]): c for c in results["cells"]}, beyond)


def markdown(
    cells: dict,
    figures: dict[int, list[str]],
    meta: dict,
    others: dict | None = None,
    findings: list | None = None,
    findings_beyond: dict[str, list] | None = None,
) -> str:
    """results.md: Table 1 of the first policy head, every (cell, head, settings) in the per-cell table, the figures."""
    lines = [
        "# Reproduction of *Learning to observe with reinforcement learning*",
        "",
        f"TRPO with the paper's Table 3 settings (1024-step batches from one environment) and Table 2's kappas; "
        f"{meta['seeds']} seeds per cell, {meta['episodes']} evaluation episodes per seed ({meta['policy_mode']} "
        "policy). "
        f"Env-steps per seed: {', '.join(f'{e} {b:,}' for e, b in meta['budget'].items())}. "
        f"Machine: {meta['machine']}. This invocation took {meta['wall_s']:.0f} s (cells finished earlier were "
        "skipped); "
        "each cell's training time is in the per-cell table.",
        "",
        f"## Table 1: average task return (ours, policy head {meta.get('policy_heads', ['paper'])[0]}: mean +- std "
        "over seeds; the paper: one number)",
        "",
        *table1(cells, beyond_paper_runs((others or {}).values(), meta.get("policy_heads", ["paper"])[0])),
    ]
    lines += [
        "",
        "Per cell:",
        "",
        "| env | scenario | policy head | settings | ours | paper | seeds >= paper | success | per seed | observation "
        "| shaped return | episode length | train s (all seeds) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in [*cells.values(), *(others or {}).values()]:
        env, scenario = c["env"], c["scenario"]
        lines.append(
            f"| {env} | {SCENARIO_TITLES[scenario]} | {c.get('policy_head', 'paper')} | "
            f"{c.get('settings', PAPER_SETTINGS)} | {_fmt_cell(c)} | "
            f"{c['paper']:g} | {c['seeds_at_least_paper']}/"
            f"{len(c['task_return_per_seed'])} | {_fmt_success(c)} | "
            f"{', '.join(f'{v:.1f}' for v in c['task_return_per_seed'])} | "
            f"{_fmt_observation(c)} | {c['shaped_return_mean']:.1f} | {c['episode_length_mean']:.0f} | "
            + ("-" if c["train_wall_s"] is None else f"{c['train_wall_s']:.0f}")
            + " |"
        )
    if findings:
        lines += [
            "",
            "## The paper's findings, checked",
            "",
            "Each finding of the paper's Section 4 and A.4 (the figures' story) measured on this reproduction "
            "(`obsjax.findings`): a region of the observation space against another (lower by more than 10% to "
            "count), from the binned statistics "
            "of every seed pooled (Mountain Car: the seeds that found the goal), by what the agent observed and "
            "by the true state.",
            "",
            *findings_markdown(findings),
        ]
    for preset, records in (findings_beyond or {}).items():
        if not records:  # no finding of the paper is about the cells this preset trains (CartPole's)
            continue
        lines += [
            "",
            f"The same findings on the runs with the `{preset}` preset (beyond the paper), in the cells it trains:",
            "",
            *findings_markdown(records),
        ]
    lines += [
        "",
        "## Figures 1-10",
        "",
        "Binned by what the agent observed, as in the paper (the same binned by the true state: `figures/true/`). "
        "Never-visited bins are pink. Each figure shows the cell's best seed by task return.",
    ]
    for number in sorted(figures):
        lines += ["", f"### Figure {number}", ""]
        lines += [f"![Figure {number}: {pathlib.Path(p).stem}]({p})" for p in figures[number]]
    return "\n".join(lines) + "\n"


def reproduce(
    out: pathlib.Path,
    cells: list[tuple[str, str]],
    seeds: int,
    episodes: int,
    total_timesteps: int | None = None,
    seed: int = 0,
    log=print,
    heads: tuple[str, ...] = ("paper",),
    presets: tuple[str, ...] = (),
) -> dict:
    """Train, evaluate and report ``cells`` into ``out`` (locked for the call: one writer at a time).

    Each cell trains with the first of ``heads`` and the paper's settings (Table 1 and the figures
    show it), again with each further head whose action distribution differs for that cell, and
    again with each of ``presets`` (``BEYOND_PAPER``) that names the cell or its env; the per-cell
    table lists every run."""
    presets = check_presets(presets)
    with FolderLock(out):
        return _reproduce_locked(out, cells, seeds, episodes, total_timesteps, seed, log, tuple(heads), presets)


def _reproduce_locked(
    out: pathlib.Path,
    cells: list[tuple[str, str]],
    seeds: int,
    episodes: int,
    total_timesteps: int | None,
    seed: int,
    log,
    heads: tuple[str, ...] = ("paper",),
    presets: tuple[str, ...] = (),
) -> dict:
    t0 = time.perf_counter()
    main_head = heads[0]
    configs = {
        (c, h, p): cell_config(
            *c, seeds, BUDGET[c[0]] if total_timesteps is None else total_timesteps, episodes, seed, h, p
        )
        for c, h, p in plan_runs(cells, heads, presets)
    }
    total_steps = sum(cfg.num_updates * cfg.timesteps_per_batch * seeds for cfg in configs.values())
    done_steps = 0
    summaries: dict = {}
    others: dict = {}
    for i, (((env, scenario), head, preset), config) in enumerate(configs.items(), 1):
        elapsed = time.perf_counter() - t0
        settings = "" if preset == PAPER_SETTINGS else f" / settings {preset}"
        log(
            f"[{i}/{len(configs)}] {env} / {SCENARIO_TITLES[scenario]} / policy head {head}{settings}: {seeds} seeds x "
            f"{config.num_updates * config.timesteps_per_batch:,} "
            f"env-steps (elapsed {elapsed:.0f} s, {100 * done_steps / total_steps:.0f}% of all env-steps done)"
        )
        folder = out / "cells" / cell_name(env, scenario, head, preset)
        result = run_cell(config, folder, log)
        refresh_learning_curves(folder)
        c = cell_summary(env, scenario, result, folder, head, preset)
        if head == main_head and preset == PAPER_SETTINGS:
            summaries[(env, scenario)] = c
        else:
            others[(env, scenario, head, preset)] = c
        done_steps += config.num_updates * config.timesteps_per_batch * seeds
        log(f"   task return {_fmt_cell(c)} (paper {c['paper']:g}); {_fmt_observation(c)}")
    figures = draw_figures(summaries, out)
    findings = check_findings(summaries, lambda env, scenario: out / "cells" / cell_name(env, scenario, main_head))
    findings_beyond = {}
    for preset in presets:  # the findings again on each preset's runs, for the cells it trained
        runs = {k[:2]: c for k, c in others.items() if k[2:] == (main_head, preset)}

        def preset_folder(env: str, scenario: str, preset: str = preset) -> pathlib.Path:
            return out / "cells" / cell_name(env, scenario, main_head, preset)

        if runs:
            records = check_findings(runs, preset_folder)
            findings_beyond[preset] = [r for r in records if preset_trains(preset, *r["cell"].split())]
    meta = {
        "seeds": seeds,
        "episodes": episodes,
        "policy_mode": "stochastic",
        "seed": seed,
        "budget": {c[0]: cfg.num_updates * cfg.timesteps_per_batch for (c, _, _), cfg in configs.items()},
        "policy_heads": list(heads),
        "beyond_paper": list(presets),
        "machine": machine(),
        "wall_s": time.perf_counter() - t0,
        "algo": "trpo (Table 3)",
    }
    result = {"meta": meta, "cells": list(summaries.values()), "other_runs": list(others.values()), "figures": figures}
    result["findings"] = findings
    result["findings_beyond_paper"] = findings_beyond
    write_json(out / "results.json", result)
    atomic_write(out / "results.md", markdown(summaries, figures, meta, others, findings, findings_beyond))
    log(
        f"wrote {out / 'results.md'}, {out / 'results.json'} and {sum(len(v) for v in figures.values())} figures "
        f"in {out / 'figures'} ({meta['wall_s']:.0f} s)"
    )
    return result
