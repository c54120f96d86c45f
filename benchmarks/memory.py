"""What memory costs and what it buys (issue 11): training speed side by side, then the frontiers.

    python benchmarks/memory.py speed [--out benchmarks/results/memory]
    python benchmarks/memory.py frontier --env CartPole-v1 [--seeds 5] [--total-timesteps N] [--features ...]
        [any flag of python -m obsjax.sweep: --kappas ..., --baselines periodic, --set entcoeff=0, ...]
    python benchmarks/memory.py goals SWEEP_FOLDER [--env ENV]   (default: the sweep's own env)
    python benchmarks/memory.py goals RUN_FOLDER RUN_FOLDER ... [--out FILE.md]   (python -m obsjax.train runs,
        or the FILE.json of runs an earlier call wrote)
    python benchmarks/memory.py modes SWEEP_FOLDER [--modes stochastic deterministic-control ...] --out FILE.md
    python benchmarks/memory.py clocked RUN_FOLDER ... --every 19 20 ... [--out FILE.md]

``speed``: env-steps/s of TRPO and PPO at the paper's batch (1024 steps from one env, 1 seed and
16 seeds vmapped) on CartPole B for the paper's MLP, the MLP with every memory feature, and the
GRU, measured one after another in one process (a compiled chunk after a warm-up; compile
apart). The goal: the MLP with memory features at >= 90% of the plain MLP's rate.

``frontier``: ``python -m obsjax.sweep`` for the env's Scenario B with the paper's agent, an agent
with memory (``--features``, default every feature on the MLP; any other flag is the sweep's) and
the baselines given the same memory, over the kappas x ``--seeds`` seeds with 1000 evaluation
episodes each; then the goals of issue 11 checked on the points (``goals.md``): the return goals at
their observation fractions, and whether each learned family beats the periodic schedule at every
fraction (each periodic point dominated by a learned one). ``goals`` checks a finished sweep, of
Scenario B or, for Pendulum-v0, of Scenario A with a filter: the paper's return or better at a
higher mean beta than the paper's agent reaches anywhere in the same sweep; or the same goals on
finished ``python -m obsjax.train`` runs, each run one setting of a family named as the sweep
names it (``learned+age+flag+last-action`` for a B or timer run with those features,
``periodic+...`` for a periodic one), with a table of the runs (and, with ``--out``, their points
as ``.json``, which a later call takes in place of the run folders). ``modes`` evaluates
every family of a finished sweep again from its checkpoints in each policy mode (the clock on the
schedules it was trained on), and writes one table, ``FILE.md``, and its points, ``FILE.json``.
``clocked`` evaluates a learned B run's deterministic control with its decision replaced by a
fixed clock (a sample every k-th step, read off the age feature), beside the run's own decisions:
whether the learned agent trails a clock for its timing or for its control.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import sys
import time
from typing import Any

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.agents.acting import POLICY_MODES  # noqa: E402
from obsjax.agents.config import PRESETS  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402
from obsjax.frontier import by_setting  # noqa: E402
from obsjax.observation.memory import FEATURES  # noqa: E402

MEMORY = PRESETS["memory"]["features"]  # the memory agent's features: age, flag, last-action

AGENTS: dict[str, dict[str, Any]] = {
    "mlp (the paper's)": {},
    "mlp + age, flag, last-action": {"features": MEMORY},
    "gru (64 units)": {"policy": "gru"},
    "gru (64 units), --fisher gauss-newton": {"policy": "gru", "fisher": "gauss-newton"},  # TRPO's setting
}
# issue 11's goals on Scenario B: (task return at least, at an observation fraction at most)
GOALS = {
    "CartPole-v1": [(497.0, 0.25), (480.0, 0.15)],
    "Pendulum-v0": [(-160.0, 0.30)],
    "MountainCarContinuous-v0": [(94.0, 0.10)],
}
# issue 11's goal on Scenario A with a filter: the paper's task return or better, at a higher mean
# beta (cheaper observations) than the paper's memoryless agent ("learned")
GOALS_A = {"Pendulum-v0": -158.0}


def goals_a(points: list[dict], env: str) -> list[str]:
    """Scenario A: each family that believes a model (``learned+<fill>``) at its best setting at or
    above the target, against the highest mean beta of the paper's agent's settings in the sweep."""
    if env not in GOALS_A:
        return []
    target = GOALS_A[env]
    means = _setting_means(points, "task_return_mean", "mean_beta_all")  # (family, kappa, schedule, return, beta)
    paper = [m for m in means if m[0] == "learned"]
    if not paper:
        return ["- no points of the paper's agent (learned) to compare mean beta with"]
    top = max(paper, key=lambda m: m[4])
    lines = []
    for family in dict.fromkeys(m[0] for m in means if m[0].startswith("learned+")):
        reaching = [m for m in means if m[0] == family and m[3] >= target]
        goal = f">= {target:g} at a mean beta above the paper's agent's highest ({top[4]:.3f}, kappa {top[1]:g})"
        if not reaching:
            best = max((m for m in means if m[0] == family), key=lambda m: m[3])
            lines.append(f"- {goal}: {family} best {best[3]:.1f} at mean beta {best[4]:.3f}: missed")
            continue
        best = max(reaching, key=lambda m: m[4])
        verdict = "met" if best[4] > top[4] else "missed"
        lines.append(f"- {goal}: {family} {best[3]:.1f} at mean beta {best[4]:.3f} (kappa {best[1]:g}): {verdict}")
    return lines


def speed(out: pathlib.Path, updates: int = 10) -> dict:
    rows: list[dict[str, Any]] = []
    for algo in ("trpo", "ppo"):
        for name, changes in AGENTS.items():
            if "fisher" in changes and algo != "trpo":
                continue
            for seeds in (1, 16):
                config = TrainConfig.create(env="CartPole-v1", scenario="B", algo=algo, **changes)
                trainer = build_trainer(config)
                keys = jax.random.split(jax.random.PRNGKey(0), seeds)
                state = jax.jit(jax.vmap(trainer.init))(keys)
                run = jax.jit(jax.vmap(lambda s, trainer=trainer: trainer.run(s, None, updates)))
                t0 = time.perf_counter()
                state, _ = jax.block_until_ready(run(state))  # compile, and a first chunk
                compile_s = time.perf_counter() - t0
                t0 = time.perf_counter()
                jax.block_until_ready(run(state))
                rate = seeds * updates * config.timesteps_per_batch / (time.perf_counter() - t0)
                rows.append(
                    {"algo": algo, "agent": name, "seeds": seeds, "env_steps_per_s": rate, "compile_s": compile_s}
                )
                print(
                    f"{algo} | {name} | {seeds} seed(s) | {rate:,.0f} env-steps/s | first chunk {compile_s:.1f} s",
                    flush=True,
                )
    result: dict[str, Any] = {
        "machine": describe(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "updates": updates,
        "rows": rows,
    }
    lines = [
        f"Training speed on CartPole-v1 B at the paper's batch (1024 env-steps per update, one env), {updates} updates "
        f"per timed chunk, measured {result['date']} on {result['machine']['cpu']}.",
        "",
        "| algo | agent | seeds | env-steps/s | x the paper's MLP | first chunk s (compile included) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        base = next(
            b for b in rows if b["algo"] == r["algo"] and b["seeds"] == r["seeds"] and b["agent"] == "mlp (the paper's)"
        )
        lines.append(
            f"| {r['algo']} | {r['agent']} | {r['seeds']} | {r['env_steps_per_s']:,.0f} | "
            f"{r['env_steps_per_s'] / base['env_steps_per_s']:.2f} | {r['compile_s']:.1f} |"
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / "speed.json").write_text(json.dumps(result, indent=1))
    (out / "speed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return result


def _setting_means(points: list[dict], *fields: str) -> list[tuple]:
    """(family, kappa, schedule, the mean of each of ``fields`` over the setting's seeds, run) per setting."""
    return [
        (fam, kappa, sched, *(sum(q[f] for q in ps) / len(ps) for f in fields), run)
        for (fam, kappa, sched, run), ps in by_setting(points).items()
    ]


def _standard_errors(points: list[dict]) -> dict[tuple, float]:
    """(family, kappa, schedule, run) -> the standard error of the setting's mean task return over its
    seeds (their sample standard deviation / sqrt(n); 0 for one seed)."""
    errors = {}
    for setting, ps in by_setting(points).items():
        returns = np.array([q["task_return_mean"] for q in ps])
        errors[setting] = float(returns.std(ddof=1) / np.sqrt(len(returns))) if len(returns) > 1 else 0.0
    return errors


def _margin(c: tuple, learned: list[tuple], errors: dict[tuple, float]) -> str:
    """How far a clock point ``c`` is from being dominated: the best learned return with no more
    observations, how far behind it is, and that gap in standard errors of the difference of the
    two means (so a reader sees whether five seeds can tell the two apart)."""
    eligible = [m for m in learned if m[4] <= c[4] + 1e-9]
    if not eligible:
        return "no learned point at or below its fraction"
    best = max(eligible, key=lambda m: m[3])
    gap = c[3] - best[3]
    error = (errors[_key(c)] ** 2 + errors[_key(best)] ** 2) ** 0.5
    spread = f"{gap / error:.1f} standard errors" if error > 0 else "no spread over seeds"
    where = f"kappa {best[1]:g}" + (f", {best[-1]}" if best[-1] else "")
    return f"best learned at or below it {best[3]:.1f} at {best[4]:.1%} ({where}), {gap:.1f} behind: {spread}"


def _key(m: tuple) -> tuple:
    """The ``by_setting`` key of a ``_setting_means`` tuple."""
    return (m[0], m[1], m[2], m[-1])


def goals(points: list[dict], env: str) -> list[str]:
    """Each goal of ``env``: the best learned point meeting the fraction limit, and whether it meets
    the return; then the headline, whether each family of learned agents beats the periodic
    schedule at every fraction: every periodic point (given the same memory) dominated by one of the
    family's points, with no more observations and at least its return. Each clock point not
    dominated is named with the learned point nearest to dominating it and the gap in standard
    errors of the difference of the two means over seeds."""
    lines = []
    means = _setting_means(points, "task_return_mean", "observation_fraction")  # (..., return, fraction)
    errors = _standard_errors(points)
    for target, fraction in GOALS.get(env, []):
        for family in dict.fromkeys(m[0] for m in means):
            eligible = [m for m in means if m[0] == family and m[4] <= fraction]
            if not eligible:
                lines.append(f"- {family}: no setting at <= {fraction:.0%} observations")
                continue
            best = max(eligible, key=lambda m: m[3])
            where = f"kappa {best[1]:g}" if best[2] is None else f"schedule {best[2]:g}"
            verdict = "met" if best[3] >= target else "missed"
            goal = f">= {target:g} at <= {fraction:.0%}"
            lines.append(f"- {goal}: {family} best {best[3]:.1f} at {best[4]:.1%} ({where}): {verdict}")
    families = list(dict.fromkeys(m[0] for m in means if m[0].startswith("learned")))
    for family in families:
        lines += _beats_clock(family, [m for m in means if m[0] == family], means, errors)
    # a clock prior is the policy's, not memory: its families are checked against the clock with
    # their memory alone, and then together with the same memory's other learned families
    for memory in dict.fromkeys(_memory_of(f) for f in families):
        together = [f for f in families if _memory_of(f) == memory]
        if len(together) > 1:
            who = "every learned family with this memory (" + ", ".join(together) + ") together"
            lines += _beats_clock(who, [m for m in means if m[0] in together], means, errors, memory)
    return lines


def _memory_of(family: str) -> str:
    """A learned family's memory, as its clock's family names it: ``+age+flag`` of
    ``learned+age+flag+clock-prior23`` (the clock prior is of the policy, the clock has none)."""
    return "".join(f"+{p}" for p in family.split("+")[1:] if not p.startswith("clock-prior"))


def _beats_clock(who: str, learned: list, means: list, errors: dict, memory: str | None = None) -> list[str]:
    """The headline's line for the learned points ``learned`` (named ``who``) against the clock of
    their memory: every periodic point dominated, or those that are not, with the nearest learned
    point and the gap (``_margin``). Nothing if there is no clock of that memory."""
    memory = _memory_of(learned[0][0]) if memory is None else memory
    clock = [m for m in means if m[0] == f"periodic{memory}"]
    if not clock:
        return []
    beaten = [c for c in clock if any(m[4] <= c[4] + 1e-9 and m[3] >= c[3] for m in learned)]
    unbeaten = "; ".join(
        f"k = {c[2]:g} ({c[3]:.1f} at {c[4]:.1%}; {_margin(c, learned, errors)})" for c in clock if c not in beaten
    )
    verdict = "met" if not unbeaten else f"missed (not beaten: {unbeaten})"
    return [f"- {who} beats periodic{memory} at every fraction: {len(beaten)} of {len(clock)}: {verdict}"]


def _earlier_points(path: pathlib.Path) -> list[dict]:
    """The points ``check_runs`` wrote beside an earlier table, as they are."""
    from obsjax import runs

    earlier = runs.read_json(path)
    if not isinstance(earlier, list) or not all(isinstance(p, dict) and "run" in p for p in earlier):
        raise SystemExit(f"{path}: not the points of an earlier goals table (a list of points with 'run')")
    return earlier


# the fixed schedules whose train runs the goals take beside the learned ones: the clock, and the
# sensor's own trigger (its schedule column is its delta)
RUN_SCHEDULES = ("periodic", "send-on-delta")


def _points_of_run(folder: pathlib.Path) -> list[dict]:
    """One point per seed of a finished train run's evaluation."""
    from obsjax import runs
    from obsjax.frontier import family_name

    config = runs.read_run_config(folder)
    if config.scenario not in ("B", "timer", *RUN_SCHEDULES):
        raise SystemExit(
            f"{folder}: a {config.scenario} run; the goals of runs take B, timer, {' and '.join(RUN_SCHEDULES)} ones"
        )
    result = runs.read_json(folder / "eval.json")
    base = config.scenario if config.scenario in RUN_SCHEDULES else "learned"
    settings = _settings_of(config)  # the run's, the same for each of its seeds
    return [{
        "family": family_name(base, config), "kappa": config.kappa if base == "learned" else 0.0,
        "schedule": config.schedule if base != "learned" else None, "env": config.env,
        "scenario": config.scenario, "task_return_mean": seed["task_return_mean"],
        "observation_fraction": seed["observation_fraction"], "run": folder.name,
        "episodes": seed.get("episodes", result.get("episodes")),
        "mean_beta_all": float(np.mean(list(seed.get("mean_beta", {}).values()) or [0.0])),
        "seed_set": config.seed, "settings": settings,
    } for seed in result["seeds"]]  # fmt: skip


# what may differ between runs pooled into one setting: the seed set, and how the run was cut into
# compiled chunks (which changes nothing that is computed: tests/test_train_cli.py)
POOLED_APART = ("seed", "chunk_updates")


def _settings_of(config) -> str:
    """A run's settings but its seed set (what ``pool_seed_sets`` compares): the SHA-256 of their
    canonical JSON, short enough to sit in every point of a table's .json."""
    settings = json.dumps({k: v for k, v in config.to_dict().items() if k not in POOLED_APART}, sort_keys=True)
    return hashlib.sha256(settings.encode()).hexdigest()


def pool_seed_sets(points: list[dict]) -> list[dict]:
    """Runs whose settings are the same but for their seed set (``--seed``) pooled into one setting:
    each of their points named by the runs together (``a + b``), so a setting's mean and standard
    error are over all its seeds. Runs of one setting that share a seed set are refused (their seeds
    would count twice). Points from an earlier table written before runs recorded their settings
    stay their own run's."""
    names: dict[str, list[str]] = {}  # settings -> its runs, in order
    seed_sets: dict[tuple[str, int], str] = {}  # (settings, seed set) -> the run that holds it
    for p in points:
        if p.get("settings") is None:
            continue
        runs_of = names.setdefault(p["settings"], [])
        if p["run"] not in runs_of:
            runs_of.append(p["run"])
        holder = seed_sets.setdefault((p["settings"], p["seed_set"]), p["run"])
        if holder != p["run"]:
            raise SystemExit(
                f"runs {holder} and {p['run']} have the same settings and the same seed set (--seed "
                f"{p['seed_set']}): pooled, their seeds would count twice; give one of them"
            )
    return [{**p, "run": " + ".join(names[p["settings"]])} if p.get("settings") is not None else p for p in points]


def run_points(paths: list[pathlib.Path]) -> list[dict]:
    """A sweep's points from finished ``python -m obsjax.train`` runs: one per seed of each run's
    evaluation, the run's scenario its family (B and timer: ``learned``; periodic: ``periodic``,
    its kappa 0), as ``family_name`` names it with the run's memory. A path may also be the
    ``.json`` that ``check_runs`` wrote beside an earlier table: its points come in as they are, so
    runs whose folders are gone are still checked beside new ones."""
    points: list[dict] = []
    for path in paths:
        new = _earlier_points(path) if path.suffix == ".json" and path.is_file() else _points_of_run(path)
        given = {p["run"] for p in points} & {p["run"] for p in new}
        if given:
            raise SystemExit(f"{path}: run(s) {', '.join(sorted(given))} given twice; give each run once")
        points += new
    return points


def _write_table(out: pathlib.Path, lines: list[str], points: Any) -> None:
    """A table's lines to ``out`` (.md) and its points beside it (.json, as ``goals`` reads them back)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(points, indent=1))


def check_runs(paths: list[pathlib.Path], out: pathlib.Path | None = None, pool: bool = False) -> None:
    """The goals on finished train runs (``run_points``), with a table of the runs, printed and, with
    ``out``, written there, the runs' points beside it (.json, which a later call takes back in place
    of the folders) and drawn on the frontier (.png). With ``pool``, runs that differ only in their
    seed set are one setting (``pool_seed_sets``)."""
    points = run_points(paths)
    if pool:
        points = pool_seed_sets(points)
    envs = sorted({p["env"] for p in points})
    if len(envs) != 1:
        raise SystemExit(f"the runs are of several envs ({', '.join(envs)}); give runs of one")
    names = list(dict.fromkeys(p["run"] for p in points))
    lines = [f"{envs[0]}, {len(names)} runs:", "", "| run | family | kappa | k | task return (mean over seeds) "
             "| observation fraction | per seed (return at fraction) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in names:
        ps = [p for p in points if p["run"] == name]
        returns = np.array([p["task_return_mean"] for p in ps])
        fraction = np.mean([p["observation_fraction"] for p in ps])
        each = ", ".join(f"{p['task_return_mean']:.1f} at {p['observation_fraction']:.2%}" for p in ps)
        kappa, k = ("-", f"{ps[0]['schedule']:g}") if ps[0]["schedule"] is not None else (f"{ps[0]['kappa']:g}", "-")
        lines.append(f"| {name} | {ps[0]['family']} | {kappa} | {k} | {returns.mean():.1f} +- "
                     f"{returns.std():.1f} | {fraction:.2%} | {each} |")  # fmt: skip
    lines += ["", *goals(points, envs[0])]
    if out is not None:  # and the runs on the sweep's frontier figure, beside the table
        from obsjax.frontier import plot_frontier

        scenario = next((p["scenario"] for p in points if p["schedule"] is None), points[0]["scenario"])
        figure = plot_frontier(points, envs[0], scenario, float("nan"), out.with_suffix(".png"))
        lines += ["", f"![the runs on the frontier]({figure.name})"]
    print("\n".join(lines))
    if out is not None:
        _write_table(out, lines, points)


def frontier(args, sweep_flags: list[str]) -> None:
    from obsjax import sweep as sweep_cli

    out = pathlib.Path(args.out) / f"frontier_{args.env}"
    argv = ["--env", args.env, "--scenario", args.scenario, "--seeds", str(args.seeds), "--total-timesteps",
            str(args.total_timesteps), "--out", str(out), *sweep_flags]  # fmt: skip
    if args.features:
        argv += ["--features", *args.features]
    if sweep_cli.main(argv) != 0:
        raise SystemExit(f"the sweep failed: python -m obsjax.sweep {' '.join(argv)}")
    check(out, args.env)


def check(out: pathlib.Path, env: str | None = None) -> None:
    """The goals, checked on a finished sweep's ``sweep.json``, written to ``goals.md`` beside it."""
    result = json.loads((out / "sweep.json").read_text())
    env = env or result["meta"]["env"]
    scenario = result["points"][0]["scenario"] if result["points"] else ""
    lines = [f"{env} {scenario}, the sweep in {out}:", ""]
    lines += goals_a(result["points"], env) if scenario == "A" else goals(result["points"], env)
    (out / "goals.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def modes(folder: pathlib.Path, policy_modes: list[str], episodes: int, out: pathlib.Path) -> list[str]:
    """Every family of the finished sweep in ``folder`` evaluated in each of ``policy_modes``; the
    table (a row per mode and setting, mean +- std over seeds) goes to ``out`` (.md) and the points
    beside it (.json)."""
    from obsjax.frontier import evaluate_folder
    from obsjax.machine import summary

    points = {m: evaluate_folder(folder, episodes, m) for m in policy_modes}
    lines = [
        f"`python benchmarks/memory.py modes {folder} --modes {' '.join(policy_modes)} --episodes {episodes}` "
        f"({time.strftime('%Y-%m-%d')}; {summary()}): every family of the sweep evaluated again from its "
        "checkpoints, the clock on the schedules it was trained on.",
        "",
        "| mode | family | kappa | schedule | task return | observation fraction | mean beta | seeds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, families in points.items():
        for (fam, kappa, sched, _), ps in by_setting([p for family in families.values() for p in family]).items():
            rets = np.array([p["task_return_mean"] for p in ps])
            frac = np.mean([p["observation_fraction"] for p in ps])
            beta = np.mean([p["mean_beta_all"] for p in ps])
            schedule = "-" if sched is None else f"{sched:g}"
            row = f"{rets.mean():.1f} +- {rets.std():.1f} | {frac:.3f} | {beta:.3f} | {len(ps)}"
            lines.append(f"| {m} | {fam} | {kappa:g} | {schedule} | {row} |")
    _write_table(out, lines, points)
    print("\n".join(lines))
    return lines


def clocked_actor(actor, age_index: int, age_max: int, every: int):
    """A B policy's ``actor`` with its decision made by a fixed clock: it takes a sample when the
    held reading's age (feature ``age_index``, scaled by ``age_max``) reaches ``every`` - 1, so a
    reading is fresh every ``every``-th step from an episode's start, as ``periodic`` samples; the
    control's distribution is the policy's own."""
    import jax.numpy as jnp

    def clocked(params, carry, obs):
        carry, (control, _) = actor(params, carry, obs)
        age = jnp.round(obs[..., age_index] * age_max)
        take = age >= every - 1
        logits = jnp.stack([jnp.where(take, 30.0, -30.0), jnp.where(take, -30.0, 30.0)], axis=-1)  # 1 = skip
        return carry, (control, logits)

    return clocked


def sample_gaps(skipped: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """The steps between consecutive fresh readings in each episode of a ``StepRecord`` (its
    ``skipped`` of the first sensor and ``alive``, (T, E)), all episodes together."""
    gaps = [np.diff(np.flatnonzero(alive[:, e] & (skipped[:, e] == 0))) for e in range(skipped.shape[1])]
    return np.concatenate(gaps) if gaps else np.zeros(0, int)


def clocked(run: pathlib.Path, periods: list[int], episodes: int) -> list[dict]:
    """The learned run's control, deterministic, with its decision replaced by a clock of each of
    ``periods``, beside the run's own deterministic policy: whether what the clock buys a clock's
    agent is its timing or its control. One point per seed and setting (``every`` None: the run's
    own decision), with the 0th, 5th, 50th, 95th and 100th percentiles of the steps between samples."""
    from obsjax import runs
    from obsjax.agents.policy import age_input
    from obsjax.evaluation import make_evaluate, summarize

    config = runs.read_run_config(run)
    if config.scenario != "B" or "age" not in config.features or config.policy != "mlp":
        raise SystemExit(
            f"{run}: clocked needs a Scenario B run of the MLP with the age feature (it has scenario "
            f"{config.scenario!r}, features {list(config.features)}, policy {config.policy!r})"
        )
    wrong = [k for k in periods if k < 1 or k > config.age_max]
    if wrong:
        raise SystemExit(f"--every must be in 1..{config.age_max} (the run's age counts to --age-max): got {wrong}")
    config, trainer, state = runs.load_run(run, config)
    env, policy = trainer.env, trainer.policy
    age_index, _ = age_input(env)  # B samples every sensor at once: the first sensor's age is every one's
    names = list(env.sensors.names)
    points = []
    for every in [None, *periods]:
        shim = policy if every is None else policy._replace(
            actor=clocked_actor(policy.actor, age_index, config.age_max, every))  # fmt: skip
        evaluate = make_evaluate(env, shim, episodes, "deterministic", record=True)
        for s in range(config.seeds):
            actor = jax.tree.map(lambda x, s=s: x[s], state.params["actor"])
            result = evaluate(actor, runs.evaluation_key(config.seed, s), trainer.hyper.env_params)
            summary = summarize(result.stats, names, "deterministic", seed=s)
            gaps = sample_gaps(np.asarray(result.record.skipped)[..., 0], np.asarray(result.record.alive))
            points.append(
                {
                    "run": run.name,
                    "kappa": config.kappa,
                    "every": every,
                    "seed": s,
                    "task_return_mean": summary["task_return_mean"],
                    "observation_fraction": summary["observation_fraction"],
                    "gap_percentiles": np.percentile(gaps, [0, 5, 50, 95, 100]).tolist() if gaps.size else None,
                }
            )
    return points


def clocked_table(points: list[dict]) -> list[str]:
    """A row per run and decision: the mean task return +- std over seeds, the fraction, each seed's return."""
    lines = [
        "| run | decision | task return | observation fraction | steps between samples (5th / 50th / 95th "
        "percentile, the seeds' medians) | per seed |",
        "|---|---|---|---|---|---|",
    ]
    for key in dict.fromkeys((p["run"], p["every"]) for p in points):
        ps = [p for p in points if (p["run"], p["every"]) == key]
        rets = np.array([p["task_return_mean"] for p in ps])
        frac = np.mean([p["observation_fraction"] for p in ps])
        decision = "its own" if key[1] is None else f"a clock every {key[1]} steps"
        seeds = ", ".join(f"{r:.1f}" for r in rets)
        known = [p["gap_percentiles"] for p in ps if p["gap_percentiles"] is not None]
        gaps = " / ".join(f"{g:g}" for g in np.median(known, axis=0)[1:4]) if known else "-"  # 5th, 50th, 95th
        lines.append(
            f"| {key[0]} | {decision} | {rets.mean():.1f} +- {rets.std():.1f} | {frac:.2%} | {gaps} | {seeds} |"
        )
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="part", required=True)
    sp = sub.add_parser("speed", help="training speed of the paper's MLP, the MLP with memory features and the GRU")
    sp.add_argument("--out", default="benchmarks/results/memory")
    fp = sub.add_parser(
        "frontier",
        help="the frontier with an agent with memory, and the goals; any other flag goes to python -m obsjax.sweep "
        "(--kappas, --baselines, --policy, --fill, --set FIELD=VALUE, ...)",
    )
    fp.add_argument("--env", default="CartPole-v1", choices=sorted(GOALS))
    fp.add_argument("--scenario", default="B", choices=("B", "timer"))
    fp.add_argument("--seeds", type=int, default=5)
    fp.add_argument("--total-timesteps", type=int, default=1_000_000)
    fp.add_argument("--features", nargs="*", default=list(MEMORY), choices=FEATURES)
    fp.add_argument("--out", default="benchmarks/results/memory")
    gp = sub.add_parser(
        "goals", help="the goals checked on a finished sweep's folder (its sweep.json), or on finished train runs"
    )
    gp.add_argument(
        "folder",
        nargs="+",
        help="a sweep's folder, or the folders of python -m obsjax.train runs "
        "(or the .json of runs an earlier --out wrote beside its table)",
    )
    gp.add_argument("--env", choices=sorted(GOALS), help="whose goals (default: the sweep's own env)")
    gp.add_argument(
        "--out",
        help="train runs: also write the table and the goals to this file (.md), the points "
        "beside it (.json) and the frontier figure (.png)",
    )
    gp.add_argument(
        "--pool",
        action="store_true",
        help="train runs: runs whose settings differ only in --seed are one setting, its mean and "
        "standard error over all their seeds (each setting is otherwise its own run's)",
    )
    mp = sub.add_parser("modes", help="a finished sweep's families evaluated again in each policy mode")
    mp.add_argument("folder")
    mp.add_argument("--modes", nargs="+", default=["stochastic", "deterministic-control", "deterministic"],
                    choices=POLICY_MODES)  # fmt: skip
    mp.add_argument("--episodes", type=int, default=1000)
    mp.add_argument("--out", required=True, help="the table's path (.md); the points go beside it (.json)")
    cp = sub.add_parser(
        "clocked", help="a learned B run's control with its decision replaced by a fixed clock, beside its own"
    )
    cp.add_argument("run", nargs="+", help="folders of python -m obsjax.train runs (Scenario B, the age feature)")
    cp.add_argument("--every", nargs="+", type=int, required=True, help="the clocks' periods, in steps")
    cp.add_argument("--episodes", type=int, default=1000)
    cp.add_argument("--out", help="also write the table to this file (.md) and the points beside it (.json)")
    args, rest = parser.parse_known_args(argv)
    if rest and args.part != "frontier":
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    if args.part == "speed":
        speed(pathlib.Path(args.out))
    elif args.part == "goals":
        folders = [pathlib.Path(f) for f in args.folder]
        if len(folders) == 1 and (folders[0] / "sweep.json").exists():
            if args.pool:
                parser.error("--pool is for train runs; a sweep's seeds are one set already")
            check(folders[0], args.env)
        else:
            check_runs(folders, pathlib.Path(args.out) if args.out else None, pool=args.pool)
    elif args.part == "modes":
        if args.episodes < 1:
            parser.error("--episodes must be >= 1")
        modes(pathlib.Path(args.folder), args.modes, args.episodes, pathlib.Path(args.out))
    elif args.part == "clocked":
        if args.episodes < 1:
            parser.error("--episodes must be >= 1")
        points = [p for run in args.run for p in clocked(pathlib.Path(run), args.every, args.episodes)]
        lines = clocked_table(points)
        print("\n".join(lines))
        if args.out:
            _write_table(pathlib.Path(args.out), lines, points)
    else:
        frontier(args, rest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
