"""The cost/benefit frontier of observing, beyond the paper's one kappa (the library of ``python -m obsjax.sweep``).

The paper picks one kappa per environment by hand. This trains a grid of kappa values x seeds in
one compiled, vmapped call, evaluates every trained agent, and plots task return against what it
observed: the observation fraction for Scenario B, the mean beta for Scenario A. The agents
trained at the paper's kappa are marked on that frontier.

Baselines, on the same axes, show what *learning* to observe buys. Each is an agent trained with
the same algorithm and budget whose observations follow a fixed schedule instead of a decision
(``obsjax.observation.SCHEDULES``), set to match the learned points. The scenario declares its
axis (``Scenario.frontier_axis``) and its baselines (``Scenario.baselines``); each schedule
declares how it matches a learned point (``Scenario.matched_schedules``):

- ``random-skip`` (B): skip each step with probability 1 - f, f the learned observation fraction
  at each kappa (mean over seeds);
- ``periodic`` (B): an exact sample every k-th step, k = round(1 / f), and k = 1-4 besides;
- ``fixed-beta`` (A): every sensor at the learned mean beta at each kappa.

``send-on-delta``, the fourth schedule, is no scenario's baseline (no threshold follows from a
learned rate); it trains with ``python -m obsjax.train``.

Baselines are trained with kappa = 0: their cost does not depend on anything they choose, so it
would only add noise to their returns. Every family (learned and each baseline) is one compiled
call over its grid x seeds. Output in ``--out``:

    sweep.json     every trained point: family, kappa, schedule, seed, task return, observation
                   fraction, mean beta (1000 evaluation episodes each by default)
    sweep.md       the same as a table, mean +- std over seeds
    frontier.png   the plot
    <family>/      checkpoint.msgpack and grid.json of each family (a rerun resumes or skips)
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from obsjax import processes
from obsjax.agents.config import TrainConfig
from obsjax.evaluation import make_evaluate, summarize
from obsjax.experiment import build_trainer
from obsjax.figures import refresh_learning_curves
from obsjax.machine import summary as machine
from obsjax.observation import PRESETS
from obsjax.observation.scenarios import get_scenario
from obsjax.paper import TABLE1
from obsjax.runs import (
    CHECKPOINT,
    METRICS,
    TENSORBOARD,
    FolderLock,
    MetricsWriter,
    RunFolderError,
    atomic_write,
    checkpoint_update,
    chunk_run,
    differences,
    evaluation_key,
    load_checkpoint,
    metrics_rows,
    pipeline_mesh,
    pipelined_note,
    read_json,
    run_in_chunks,
    save_checkpoint,
    save_figure,
    seed_keys,
    write_json,
)
from obsjax.runs import TensorBoardWriter as _TensorBoardWriter  # (a name of its own: not re-exported)

KAPPA_MULTIPLES = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)  # x the paper's kappa: the default grid
QUICK_KAPPA_MULTIPLES = (0.0, 0.5, 1.0, 4.0)
PAPER_RETURN = TABLE1  # task return at the paper's kappa, drawn as a reference line
# each axis a scenario may declare: the points' key, its label, and whether a higher value observes less
AXES = {
    "mean_beta": ("mean_beta_all", "mean noise level beta (over sensors and steps)", True),
    "observation_fraction": ("observation_fraction", "observation fraction (fresh samples / steps)", False),
}


def default_kappas(env: str, scenario: str, multiples=KAPPA_MULTIPLES) -> list[float]:
    paper = PRESETS[env].kappa(scenario)
    return [paper * m for m in multiples]


def _stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


class Family:
    """One scenario trained over a grid of settings x seeds as a single vmapped batch."""

    def __init__(self, name: str, config: TrainConfig, settings: list[dict[str, Any]]):
        self.name, self.config, self.settings = name, config, settings
        self.trainer = build_trainer(config)
        base = self.trainer.hyper
        hypers, keys = [], []
        for s in settings:
            params = base.env_params.replace(
                kappa=jnp.asarray(s["kappa"], jnp.float32),
                schedule=(
                    jnp.asarray(s["schedule"], jnp.float32)
                    if s.get("schedule") is not None
                    else base.env_params.schedule
                ),
            )
            for k in seed_keys(config):
                hypers.append(dataclasses.replace(base, env_params=params))
                keys.append(k)
        self.hyper = _stack(hypers)  # (points x seeds, ...)
        self.keys = jnp.stack(keys)
        self.size = len(keys)

    def describe(self) -> dict:
        return {"family": self.name, "config": self.config.to_dict(), "settings": self.settings}

    def check_folder(self, folder: pathlib.Path) -> None:
        """Refuse a folder whose grid.json records other settings than this family's."""
        grid = folder / "grid.json"
        saved = json.loads(grid.read_text()) if grid.exists() else None
        if saved is not None and isinstance(saved.get("config"), dict):
            # a setting added to obsjax after the folder was written is absent from its record: the
            # family was trained with that setting's default (as runs.check_trained_with reads a checkpoint)
            defaults = TrainConfig.create(algo=saved["config"].get("algo", self.config.algo)).to_dict()
            saved["config"] = {**json.loads(json.dumps(defaults)), **saved["config"]}
        now = json.loads(json.dumps(self.describe()))  # (through JSON: tuples become lists)
        if saved != now:
            said = "no grid.json" if saved is None else "; ".join(differences(_record(now), _record(saved), "folder"))
            raise ValueError(f"{folder} holds a sweep with other settings ({said}); use another --out or delete it")

    def initial_state(self):
        return jax.jit(jax.vmap(self.trainer.init))(self.keys, self.hyper)


def _record(described: dict) -> dict:
    """A family's record (``Family.describe``, or a folder's grid.json) as one flat dict: its config's
    settings beside its name and its points."""
    return {**(described.get("config") or {}), "family": described.get("family"), "settings": described.get("settings")}


def family_rows(family: Family, rows: list[dict]) -> list[dict]:
    """metrics.csv rows of a family: each agent's row names its setting (kappa, schedule) and its
    seed within that setting; ``agent`` is its index in the batch."""
    seeds = family.config.seeds
    out = []
    for row in rows:
        agent = row["seed"]
        setting = family.settings[agent // seeds]
        schedule = setting.get("schedule")
        schedule = float("nan") if schedule is None else schedule  # (a CSV cell is never empty: see read_metrics)
        named = {"seed": agent % seeds, "agent": agent, "kappa": setting["kappa"], "schedule": schedule}
        out.append({**named, **{k: v for k, v in row.items() if k != "seed"}})
    return out


def setting_label(row: dict) -> str:
    """``kappa0.04`` or ``kappa0.04_schedule0.5``: an agent's setting in a family, for labels."""
    schedule = float(row.get("schedule", "nan"))
    label = f"kappa{float(row['kappa']):g}"
    return label if np.isnan(schedule) else f"{label}_schedule{schedule:g}"


def train_family(family: Family, folder: pathlib.Path, log=print, tensorboard: bool = False):
    """Train (or resume) every point of ``family`` in ``folder``; returns the final batched state.

    Writes ``metrics.csv`` (a row per agent and update, ``family_rows``) and, with ``tensorboard``,
    event files into ``folder/tensorboard``."""
    with FolderLock(folder):
        return _train_family_locked(family, folder, log, tensorboard)


def _train_family_locked(family: Family, folder: pathlib.Path, log, tensorboard: bool = False):
    grid_path, ckpt_path = folder / "grid.json", folder / CHECKPOINT
    state = family.initial_state()
    resume = ckpt_path.exists()
    if resume:
        family.check_folder(folder)
        state = load_checkpoint(ckpt_path, state)
    else:
        write_json(grid_path, family.describe())
    config = family.config
    done, total = int(np.asarray(state.update)[0]), config.num_updates
    if done:
        log(f"[{family.name}] resuming at update {done}/{total}")
    writer = MetricsWriter(folder / METRICS, keep_until_update=done if resume else None)
    board = None
    if tensorboard and done < total:
        steps_done = done * config.timesteps_per_batch
        board = _TensorBoardWriter(
            folder / TENSORBOARD,
            resume_after_steps=steps_done if resume else None,
            name=lambda r: f"{setting_label(r)}_seed{r['seed']}",
            group=lambda r: f"{setting_label(r)}_mean",
        )
    sensor_names = list(family.trainer.env.sensors.names)
    t_start = time.perf_counter()
    mesh = pipeline_mesh(family.trainer, family.size)  # agents one process's devices do not divide: pipelined
    run = chunk_run(family.trainer, 0, mesh)

    def on_compile(n, s, loaded):
        log(f"[{family.name}] compiled {n} updates x {family.size} agents{pipelined_note(mesh)} in {s:.1f} s")

    chunks = run_in_chunks(  # agents the devices do not divide: every process runs them all
        run, state, family.hyper, total, config.chunk_updates, ckpt_path, "agents", on_compile, shard_required=False,
        mesh=mesh,
    )  # fmt: skip
    for c in chunks:
        state, metrics = c.state, c.metrics
        rate = family.size * config.timesteps_per_batch * c.n / c.seconds
        rows = family_rows(family, metrics_rows(metrics, sensor_names, rate, c.started - t_start, c.seconds))
        writer.append(rows)
        if board is not None:
            board.append(rows)
        save_checkpoint(ckpt_path, state, {"family": family.describe(), "update": c.done})
        ret = np.asarray(metrics.task_return[:, -1]).reshape(len(family.settings), -1)
        per_point = " ".join("nan" if not np.isfinite(r).any() else f"{np.nanmean(r):.0f}" for r in ret)
        log(
            f"[{family.name}] update {c.done}/{total} | "
            f"{rate:,.0f} env-steps/s "
            f"| task return per setting [{per_point}] | obs fraction {float(np.mean(metrics.obs_fraction[:, -1])):.2f}"
        )
    if board is not None:
        board.close()
    return processes.to_host(state)  # gathered: evaluation is then local to each process


def evaluate_family(family: Family, state, episodes: int, mode: str) -> list[dict]:
    """Evaluate every agent of the family on ``episodes`` episodes, in one vmapped call."""
    trainer = family.trainer
    evaluate = make_evaluate(trainer.env, trainer.policy, episodes, mode)
    keys = jnp.stack([evaluation_key(family.config.seed, i) for i in range(family.size)])
    stats = jax.jit(jax.vmap(evaluate))(state.params["actor"], keys, family.hyper.env_params)
    names = list(trainer.env.sensors.names)
    points = []
    for i in range(family.size):
        setting = family.settings[i // family.config.seeds]
        row = summarize(jax.tree.map(lambda x, i=i: x[i], stats), names, mode, seed=i % family.config.seeds)
        mean_beta = float(np.mean(list(row["mean_beta"].values())))
        points.append(
            {"family": family.name, "scenario": family.config.scenario, **setting, **row, "mean_beta_all": mean_beta}
        )
    return points


def evaluate_folder(out: pathlib.Path, episodes: int, mode: str, log=print) -> dict[str, list[dict]]:
    """Every finished family of the sweep folder ``out``, evaluated again from its checkpoint in
    ``mode`` (``POLICY_MODES``): ``{family name: points}``. Nothing in ``out`` is written; the
    clock's schedules stay those it was trained on (a sweep rerun with another ``--mode`` is refused,
    since it would match new schedules to the new learned points). Each family is rebuilt from
    its ``grid.json``; a family not trained to its last update is refused, naming it."""
    out = pathlib.Path(out)
    folders = sorted(p.parent for p in out.glob("*/grid.json"))
    if not folders:
        raise RunFolderError(f"{out}: no family folders (*/grid.json) there; not a sweep folder")
    result = {}
    for folder in folders:
        grid = read_json(folder / "grid.json")
        family = Family(grid["family"], TrainConfig.from_dict(grid["config"]), grid["settings"])
        ckpt = folder / CHECKPOINT
        with FolderLock(folder):  # not while a sweep trains it
            if not ckpt.exists() or checkpoint_update(ckpt) != family.config.num_updates:
                raise RunFolderError(f"{folder}: the family is not trained to its last update; finish the sweep first")
            state = processes.to_host(load_checkpoint(ckpt, family.initial_state()))
        t0 = time.perf_counter()
        result[family.name] = evaluate_family(family, state, episodes, mode)
        log(f"[{family.name}] evaluated ({episodes} episodes, {mode}) in {time.perf_counter() - t0:.1f} s")
    return result


def run_family(
    family: Family, out: pathlib.Path, episodes: int, mode: str, log=print, tensorboard: bool = False
) -> list[dict]:
    """Train and evaluate ``family`` in ``out/<name>`` unless that is done; returns its points.
    Its learning curves go to ``out/<name>/figures/learning_curves.png``.

    Done means the checkpoint holds the last update and points.json was evaluated with this
    ``mode`` and episode count; points of a finished family evaluated otherwise are re-evaluated
    from its checkpoint, never relabelled."""
    folder = out / family.name
    result = folder / "points.json"
    with FolderLock(folder):
        total = family.config.num_updates
        ckpt = folder / CHECKPOINT
        trained = ckpt.exists() and checkpoint_update(ckpt) == total
        if trained and result.exists():
            family.check_folder(folder)
            points = read_json(result)
            if all(p.get("policy_mode") == mode and p.get("episodes") == episodes for p in points):
                log(f"[{family.name}] finished earlier: skipped")
                return points
            log(
                f"[{family.name}] trained earlier; its points were evaluated otherwise: evaluating again "
                f"({episodes} episodes, {mode})"
            )
        else:
            log(
                f"[{family.name}] training {len(family.settings)} settings x {family.config.seeds} seeds "
                f"= {family.size} agents, {total} updates each, in one compiled call"
            )
        t0 = time.perf_counter()
        state = train_family(family, folder, log, tensorboard)
        if (folder / METRICS).exists() and processes.is_writer():
            refresh_learning_curves(folder)
        if not trained:
            log(
                f"[{family.name}] trained in {time.perf_counter() - t0:.0f} s; evaluating {episodes} episodes per agent"
            )
        t0 = time.perf_counter()
        points = evaluate_family(family, state, episodes, mode)
        log(f"[{family.name}] evaluated in {time.perf_counter() - t0:.1f} s")
        write_json(result, points)
        return points


def by_setting(points: list[dict]) -> dict[tuple, list[dict]]:
    """Points grouped by setting, (family, kappa, schedule, run) -> its seeds' points, in order: the
    settings the figures draw and the goals check (``benchmarks/memory.py``) counts. A sweep's
    points name no run (None); train runs' points each name theirs, so two runs of one family and
    kappa that differ in another setting (a warmup, a start) stay apart."""
    groups: dict[tuple, list[dict]] = {}
    for p in points:  # (points of several families: grouped per family too)
        groups.setdefault((p.get("family"), p["kappa"], p.get("schedule"), p.get("run")), []).append(p)
    return groups


def _group(points: list[dict], key: str) -> list[dict]:
    """Mean +- std over seeds for each setting of each family (``by_setting``), in grid order."""
    groups = by_setting(points)
    out = []
    for (_, kappa, schedule, _), ps in groups.items():
        ret = np.array([p["task_return_mean"] for p in ps])
        x = np.array([p[key] for p in ps])
        out.append(
            {
                "kappa": kappa,
                "schedule": schedule,
                "return": float(ret.mean()),
                "return_std": float(ret.std()),
                "x": float(x.mean()),
                "x_std": float(x.std()),
                "seeds": len(ps),
                "observation_fraction": float(np.mean([p["observation_fraction"] for p in ps])),
                "mean_beta": float(np.mean([p["mean_beta_all"] for p in ps])),
            }
        )
    return out


def axis(scenario: str) -> tuple[str, str, bool]:
    """The frontier's x-axis of ``scenario`` (it declares it): points' key, label, whether higher observes less."""
    return AXES[get_scenario(scenario).frontier_axis]


def pareto(xs, ys, cheaper_is_higher_x: bool) -> list[int]:
    """Indices of the non-dominated points: none observes less and earns at least as much.

    For B observing less is a lower fraction; for A it is a higher beta."""
    order = sorted(range(len(xs)), key=lambda i: (-xs[i], -ys[i]) if cheaper_is_higher_x else (xs[i], -ys[i]))
    front, best = [], -np.inf
    for i in order:
        if ys[i] > best:
            front.append(i)
            best = ys[i]
    return front


def plot_frontier(
    points: list[dict], env: str, scenario: str, paper_kappa: float, target: pathlib.Path
) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, xlabel, higher_is_cheaper = axis(scenario)
    fig, ax = plt.subplots(figsize=(7.5, 5.0), constrained_layout=True)
    learned_families = [f for f in dict.fromkeys(p["family"] for p in points) if base_family(f) == "learned"]
    for color, family in zip(("C0", "C4", "C1", "C5"), learned_families):
        _plot_learned(ax, [p for p in points if p["family"] == family], family, key, color, higher_is_cheaper)
    at_paper = [g for g in _group([p for p in points if p["family"] == "learned"], key)]
    at_paper = [g for g in at_paper if np.isclose(g["kappa"], paper_kappa)]
    if at_paper:
        g = at_paper[0]
        ax.plot(
            [g["x"]],
            [g["return"]],
            marker="*",
            ms=18,
            color="gold",
            mec="k",
            ls="none",
            label=f"the paper's agent at its kappa ({paper_kappa:g})",
        )
    paper = PAPER_RETURN.get((env, scenario))
    if paper is not None:
        ax.axhline(paper, color="gray", ls="--", lw=1, label=f"the paper's Table 1 return ({paper})")
    styles = {
        "random-skip": ("C3", "s", "random skipping at the learned rate"),
        "periodic": ("C2", "^", "periodic: a sample every k steps"),
        "fixed-beta": ("C3", "s", "fixed beta for every sensor, at the learned mean"),
    }
    for name in dict.fromkeys(p["family"] for p in points):
        if base_family(name) not in styles:
            continue
        color, marker, label = styles[base_family(name)]
        if name != base_family(name):
            label += " (with " + ", ".join(name.split("+")[1:]) + ")"
        fam = [p for p in points if p["family"] == name]
        gs = sorted(_group(fam, key), key=lambda g: g["x"])
        ax.errorbar(
            [g["x"] for g in gs],
            [g["return"] for g in gs],
            yerr=[g["return_std"] for g in gs],
            fmt=marker + "--",
            color=color,
            capsize=3,
            alpha=0.85,
            label=f"baseline: {label}",
        )
        labelled = get_scenario(base_family(name)).schedule_label  # the clock's period, beside each point
        for g in gs:
            if labelled is not None and g["schedule"] is not None:
                where = (g["x"], g["return"])
                ax.annotate(labelled.format(g["schedule"]), where, textcoords="offset points", xytext=(5, -10),
                            fontsize=7, color=color)  # fmt: skip
    ax.set_xlabel(xlabel + ("  (right: observes less)" if higher_is_cheaper else "  (left: observes less)"))
    ax.set_ylabel("task return (1000-episode mean)" if points and points[0]["episodes"] == 1000 else "task return")
    ax.set_title(f"{env}, scenario {scenario}: what observing buys (kappa values labelled)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    target.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, target, dpi=110)
    plt.close(fig)
    return target


def _plot_learned(ax, learned: list[dict], family: str, key: str, color: str, higher_is_cheaper: bool) -> None:
    """One learned family: each seed, the mean +- std per kappa (labelled) and its Pareto frontier."""
    who = "learned (the paper's agent)" if family == "learned" else "learned with " + ", ".join(family.split("+")[1:])
    groups = _group(learned, key)
    ax.scatter([p[key] for p in learned], [p["task_return_mean"] for p in learned], s=10, color=color, alpha=0.3)
    xs, ys = [g["x"] for g in groups], [g["return"] for g in groups]
    ax.errorbar(
        xs,
        ys,
        xerr=[g["x_std"] for g in groups],
        yerr=[g["return_std"] for g in groups],
        fmt="o",
        color=color,
        capsize=3,
        label=f"{who}: mean +- std over seeds (dots: each seed), one per kappa",
    )
    for g in groups:
        where = (g["x"], g["return"])
        ax.annotate(f"{g['kappa']:.3g}", where, textcoords="offset points", xytext=(5, 4), fontsize=7, color=color)
    front = sorted(pareto(xs, ys, cheaper_is_higher_x=higher_is_cheaper), key=lambda i: xs[i])
    ax.plot([xs[i] for i in front], [ys[i] for i in front], "-", color=color, lw=1.5, label=f"{who}: Pareto frontier")


def markdown(points: list[dict], env: str, scenario: str, meta: dict) -> str:
    lines = [
        f"{env}, scenario {scenario}: {meta['seeds']} seeds x {meta['total_timesteps']:,} env-steps per agent, "
        f"{meta['episodes']} evaluation episodes ({meta['mode']} policy). Machine: {meta['machine']}.",
        "",
        "| family | kappa | schedule | task return | observation fraction | mean beta | seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    key = axis(scenario)[0]
    for family in dict.fromkeys(p["family"] for p in points):
        for g in _group([p for p in points if p["family"] == family], key):
            sched = "-" if g["schedule"] is None else f"{g['schedule']:.3g}"
            lines.append(
                f"| {family} | {g['kappa']:.3g} | {sched} | {g['return']:.1f} +- {g['return_std']:.1f} | "
                f"{g['observation_fraction']:.3f} | {g['mean_beta']:.3f} | {g['seeds']} |"
            )
    return "\n".join(lines) + "\n"


def baseline_settings(name: str, learned: list[dict]) -> list[dict]:
    """The baseline's schedule at each learned kappa's observation rate (or mean beta), as the
    schedule ``name`` declares it (``Scenario.matched_schedules``); baselines train at kappa 0."""
    scenario = get_scenario(name)
    if scenario.matched_schedules is None:
        raise ValueError(f"{name!r} is not a fixed schedule; baselines are schedules")
    groups = _group(learned, "observation_fraction")
    values = scenario.matched_schedules([(g["observation_fraction"], g["mean_beta"]) for g in groups])
    return [{"kappa": 0.0, "schedule": v} for v in values]


def family_name(base: str, config: TrainConfig) -> str:
    """A family's name (and folder): ``learned`` or a schedule's name, then ``+`` each memory
    feature, the network if not the MLP, the fill if not hold (``learned+age+gru+predict``) and a
    clock prior's period (``learned+age+clock-prior23``, a train run's)."""
    parts = [base, *config.features]
    if config.policy != "mlp":
        parts.append(config.policy)
    if config.fill != "hold":
        parts.append(config.fill)
    if config.clock_prior:
        parts.append(f"clock-prior{config.clock_prior}")
    return "+".join(parts)


def base_family(name: str) -> str:
    """``learned`` or the schedule's name of a family name (``periodic+age`` -> ``periodic``)."""
    return name.split("+")[0]


def sweep(
    config: TrainConfig,
    kappas,
    out: pathlib.Path,
    baselines=None,
    episodes: int = 1000,
    mode: str = "stochastic",
    log=print,
    memory: dict[str, Any] | None = None,
    tensorboard: bool = False,
    paper_agent: bool = True,
) -> dict:
    """Train and evaluate the learned family over ``kappas`` and each baseline; write the outputs.
    Each family's folder gets metrics.csv, its learning curves and, with ``tensorboard``, event files.

    ``memory`` (config changes among ``MEMORY_SETTINGS``: ``features``, ``policy``, ``fill``) adds
    an agent with memory, trained over the same kappas beside the paper's memoryless one (family
    ``learned+age``, ``learned+gru``, ...); the baselines then get the same memory (``periodic+age``,
    ...), matched to both learned families' observation rates, so that learned and fixed schedules
    see the same inputs. ``paper_agent=False`` (with ``memory``) leaves the paper's agent out: the
    agent with memory alone, and the baselines matched to its rates only. ``out`` is locked for the
    call (one writer at a time)."""
    memory = agent_memory(memory)
    defaults = TrainConfig()
    if any(getattr(config, k) != getattr(defaults, k) for k in MEMORY_SETTINGS):
        raise ValueError("sweep's config is the paper's memoryless agent; pass an agent's memory as memory=")
    if not paper_agent and not memory:
        raise ValueError(
            "without the paper's agent a sweep needs an agent with memory to train: give features, a policy "
            "other than mlp or a fill other than hold"
        )
    with FolderLock(out):
        return _sweep_locked(config, kappas, out, baselines, episodes, mode, log, memory, tensorboard, paper_agent)


MEMORY_SETTINGS = ("features", "age_max", "policy", "gru_size", "fill")


def agent_memory(memory: dict[str, Any] | None) -> dict[str, Any]:
    """The settings of ``memory`` (among ``MEMORY_SETTINGS``) that make an agent with memory: those
    off their defaults, or none at all where only ``age_max`` or ``gru_size`` is, since they
    change no agent alone. ``ValueError`` for a name that is not a memory setting."""
    unknown = sorted(set(memory or {}) - set(MEMORY_SETTINGS))
    if unknown:
        raise ValueError(f"unknown memory settings {unknown}; valid: {', '.join(MEMORY_SETTINGS)}")
    defaults = TrainConfig()
    memory = {k: v for k, v in (memory or {}).items() if v != getattr(defaults, k)}
    return memory if {"features", "policy", "fill"} & set(memory) else {}


def _sweep_locked(
    config, kappas, out, baselines, episodes, mode, log, memory, tensorboard=False, paper_agent=True
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    baselines = get_scenario(config.scenario).baselines if baselines is None else tuple(baselines)
    t0 = time.perf_counter()
    learned: list[dict[str, Any]] = [{"kappa": float(k), "schedule": None} for k in kappas]
    families = [Family("learned", config, learned)] if paper_agent else []
    if memory:  # the agent with memory, on the same kappa grid (beside the paper's)
        remembering = config.replace(**memory).validate()
        families.append(Family(family_name("learned", remembering), remembering, learned))
        config = remembering  # the baselines get the same inputs: only the observing decision differs
    for family in families:  # before anything trains: the baselines are matched to these points as evaluated
        prior = out / family.name / "points.json"
        evaluated = {(p.get("policy_mode"), p.get("episodes")) for p in read_json(prior)} if prior.exists() else set()
        if evaluated and evaluated != {(mode, episodes)}:
            was = ", ".join(f"--mode {m} --episodes {e}" for m, e in sorted(evaluated, key=str))
            raise RunFolderError(
                f"{out} was evaluated with {was}; its baselines are matched to the learned points as evaluated, "
                f"so rerun it with those, or use another --out"
            )
    points: list[dict[str, Any]] = []
    for family in families:
        points += run_family(family, out, episodes, mode, log, tensorboard)
    learned_points = list(points)
    for name in baselines:
        settings = baseline_settings(name, learned_points)
        base_config = config.replace(scenario=name, schedule=settings[0]["schedule"], kappa=0.0)
        family = Family(family_name(name, base_config), base_config, settings)
        points += run_family(family, out, episodes, mode, log, tensorboard)
    meta = {
        "memory": {k: list(v) if isinstance(v, tuple) else v for k, v in memory.items()},
        "paper_agent": paper_agent,
        "env": config.env,
        "scenario": config.scenario,
        "seeds": config.seeds,
        "total_timesteps": config.total_timesteps,
        "episodes": episodes,
        "mode": mode,
        "machine": machine(),
        "paper_kappa": PRESETS[config.env].kappa(config.scenario),
        "paper_return": PAPER_RETURN.get((config.env, config.scenario)),
        "config": config.to_dict(),
    }
    result = {"meta": meta, "points": points}
    write_json(out / "sweep.json", result)
    atomic_write(out / "sweep.md", markdown(points, config.env, config.scenario, meta))
    figure = plot_frontier(
        points, config.env, config.scenario, PRESETS[config.env].kappa(config.scenario), out / "frontier.png"
    )
    log(markdown(points, config.env, config.scenario, meta))
    log(f"wrote {out / 'sweep.json'}, {out / 'sweep.md'}, {figure} ({time.perf_counter() - t0:.0f} s)")
    return result
