"""Environment stepping: obsjax against gymnasium's Python envs, plain and through its vector API.

    python benchmarks/env_throughput.py [--quick] [--out benchmarks/results]

Random actions throughout (integers from as few random words as serve: ``uniform_ints``). For
each env, the unwrapped obsjax env and every learned observation mode of the wrapper run at 1,
64, 1024, 8192 and 65536 environments (one jit-compiled ``lax.scan`` of vmapped steps, compile time apart),
stepped by ``obsjax.envs.batched`` (randomness drawn per batch, as training's ``--stepping
batched`` and evaluation step); the unwrapped env also through gymnax's API (a key per env per
step, ``per-env keys``, training's default); beside them, in the same run, gymnasium's env in a
plain Python loop and ``gymnasium.make_vec`` (its own vectorised env where it has one,
CartPole's; else ``SyncVectorEnv``) at the same sizes. gymnasium has no observation modes: its
numbers are the original env's, the cost of the modes is ours alone.

At each size every mode is compiled and run once untimed, then all of them and gymnasium's vector
env are timed in turn, ``REPEATS`` rounds, and each rate is its best run (``best_rates``): on a
shared host the same program's rate moves by half within seconds, and timing each side in a
burst of its own made the ratios a matter of which side caught a slow spell.

Peak memory: for obsjax, XLA's own account of the compiled program (arguments + outputs +
temporaries, ``compiled.memory_analysis()``); for gymnasium, ``tracemalloc``'s peak while making
and stepping the envs (a separate, untimed pass). ``SyncVectorEnv`` stops at 8192 envs (making
65536 Python envs takes minutes); the native vector env runs every size.

Writes ``env_throughput.json``, ``env_throughput.md`` and ``figures/stepping.png`` (throughput
against the number of envs). Goals: at 8192 envs >= 100x gymnasium's Python loop (issue 5) and
>= 5M env-steps/s, >= half the unwrapped rate in every mode (issue 2); at 8192 and 65536 envs
unwrapped >= 2x gymnasium's numpy-vectorised CartPole and every mode >= 1.5x it, Pendulum and
Mountain Car unwrapped >= 1.5x their per-env-keys rate (issue 12; ``goals`` below).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import part  # noqa: E402
from benchmarks.machine import describe, summary  # noqa: E402
from benchmarks.random_policy import make_random_rollout  # noqa: E402
from obsjax.envs import random_bits  # noqa: E402
from obsjax.observation import LEARNED  # noqa: E402

GYM_IDS = {"Pendulum-v0": "Pendulum-v1", "MountainCarContinuousVertical-v0": "MountainCarContinuous-v0"}
SIZES = (1, 64, 1024, 8192, 65536)
SYNC_MAX = 8192
REPEATS = 5  # each rate, obsjax's and gymnasium's vector env's, is the best of this many timed runs, after a warm-up
PER_ENV = "per-env"  # the gymnax API's stepping (a key per env per step), measured beside the batched path


def _gym():
    try:
        import gymnasium
    except ImportError:
        return None
    return gymnasium


def gymnasium_loop_rate(env_id: str, steps: int) -> float | None:
    gym = _gym()
    if gym is None:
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


def _make_vec(gym, env_id: str, n: int):
    gid = GYM_IDS.get(env_id, env_id)
    try:
        return gym.make_vec(gid, num_envs=n, vectorization_mode="vector_entry_point"), "native"
    except Exception:  # gymnasium raises its own Error when an env has no vector entry point
        if n > SYNC_MAX:
            return None, "sync"
        return gym.make_vec(gid, num_envs=n, vectorization_mode="sync"), "sync"


def gymnasium_vector_peak(env_id: str, n: int) -> int | None:
    """Peak memory (bytes, ``tracemalloc``) of making ``gymnasium.make_vec`` at ``n`` envs and stepping
    it 10 times: an untimed pass of its own, since tracemalloc slows every allocation."""
    gym = _gym()
    if gym is None:
        return None
    tracemalloc.start()
    try:
        env, _ = _make_vec(gym, env_id, n)
        if env is None:
            return None
        env.action_space.seed(0)
        env.reset(seed=0)
        for _ in range(10):
            env.step(env.action_space.sample())
        env.close()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


class GymnasiumVector:
    """``gymnasium.make_vec`` at ``n`` envs (auto-reset inside), made and warmed up, timed a run at a
    time (``once``: ``steps`` steps, >= 20, actions sampled inside the timing, as obsjax samples inside
    its scan). ``env`` is None where it cannot be made (``SyncVectorEnv`` stops at ``SYNC_MAX``)."""

    def __init__(self, gym, env_id: str, n: int, total_steps: int):
        self.env, self.kind = _make_vec(gym, env_id, n)
        self.steps = max(20, min(2000, total_steps // n))
        self.work = n * self.steps
        if self.env is not None:
            self.env.action_space.seed(0)
            self.env.reset(seed=0)
            for _ in range(2):  # numpy's first steps allocate
                self.env.step(self.env.action_space.sample())

    def once(self) -> float:
        t0 = time.perf_counter()
        for _ in range(self.steps):
            self.env.step(self.env.action_space.sample())
        return time.perf_counter() - t0

    def close(self) -> None:
        if self.env is not None:
            self.env.close()


class ObsjaxRollout:
    """A random-policy rollout of ``n`` envs, compiled (compile time and XLA's memory account kept),
    run once untimed, then timed a run at a time (``once``)."""

    def __init__(self, env, params, n: int, total_steps: int, stepping: str = "batched"):
        steps = max(10, min(2000, total_steps // n))
        fn = make_random_rollout(env, params, n, steps, stepping)
        self.key = jax.random.PRNGKey(0)
        t0 = time.perf_counter()
        self.compiled = fn.lower(self.key).compile()
        self.compile_s = time.perf_counter() - t0
        mem = self.compiled.memory_analysis()
        self.peak_bytes = None
        if mem is not None:
            self.peak_bytes = int(mem.argument_size_in_bytes + mem.output_size_in_bytes + mem.temp_size_in_bytes)
        self.work = int(jax.block_until_ready(self.compiled(self.key)).steps)  # the warm-up run
        self.runs = 0

    def once(self) -> float:
        self.runs += 1
        t0 = time.perf_counter()
        jax.block_until_ready(self.compiled(jax.random.fold_in(self.key, self.runs)))
        return time.perf_counter() - t0


def best_rates(timers: dict[str, Any], rounds: int = REPEATS) -> dict[str, float]:
    """Work per second of each timer's best run, the timers run in turn, ``rounds`` times over: each
    rate's runs are spread over the whole measurement, so a slow spell of a shared host (here the
    same run of a mode read 24M and 38M env-steps/s a few seconds apart) weighs on every side alike."""
    best = dict.fromkeys(timers, float("inf"))
    for _ in range(rounds):
        for name, timer in timers.items():
            best[name] = min(best[name], timer.once())
    return {name: timers[name].work / best[name] for name in timers}


def side_by_side(env_id: str, modes, sizes, sides, rollout: Callable[..., Any], rounds: int = REPEATS, log=print):
    """Two (or more) ways of stepping each mode, side by side: for each size, ``rollout(env_id, mode,
    n, side)`` compiled for every mode and side, then all of them and gymnasium's vector env timed in
    turn (``best_rates``), logged as a markdown table of env-steps/s, each side's ratio to gymnasium
    and the first side's to the second (``benchmarks/reset_pool.py``, ``benchmarks/paired_words.py``)."""
    gym = _gym()
    log(f"{summary()}; {env_id}, random actions, sides timed in turn, best of {rounds} runs\n")
    log("| mode | envs | " + " | ".join(f"{side} (M env-steps/s, x gymnasium)" for side in sides) + " | ratio |")
    log("|---|---|" + "---|" * len(sides) + "---|")
    for n in sizes:
        timers: dict[str, Any] = {f"{m}/{s}": rollout(env_id, m, n, s) for m in modes for s in sides}
        vector = GymnasiumVector(gym, env_id, n, 500_000) if gym is not None else None
        if vector is not None and vector.env is not None:
            timers["gymnasium"] = vector
        rates = best_rates(timers, rounds=rounds)
        for mode in modes:
            cells = []
            for side in sides:
                r = rates[f"{mode}/{side}"]
                cells.append(f"{r / 1e6:.1f}" + (f" ({r / rates['gymnasium']:.2f}x)" if "gymnasium" in rates else ""))
            ratio = rates[f"{mode}/{sides[0]}"] / rates[f"{mode}/{sides[1]}"]
            log(f"| {mode} | {n} | " + " | ".join(cells) + f" | {ratio:.2f}x |")
        if vector is not None:
            vector.close()


def side_by_side_main(description: str, sides, rollout: Callable[..., Any], modes, argv=None) -> int:
    """The command line of a side-by-side script: ``--env``, ``--modes`` (default ``modes``), ``--sizes``,
    ``--rounds``; jax.random's hash lowered as the commands lower it; then ``side_by_side``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--modes", nargs="+", default=list(modes))
    parser.add_argument("--sizes", nargs="+", type=int, default=[8192, 65536])
    parser.add_argument("--rounds", type=int, default=REPEATS)
    args = parser.parse_args(argv)
    random_bits.unroll_jax_threefry_on_cpu()
    side_by_side(args.env, args.modes, args.sizes, sides, rollout, args.rounds)
    return 0


def run(quick: bool = False, envs=None, sizes=None, modes=None, log=print) -> dict:
    envs = list(envs or (["CartPole-v1"] if quick else obsjax.ENV_IDS))
    sizes = list(sizes or ((1, 64) if quick else SIZES))
    modes = list(modes or ((None, "B") if quick else (None, *LEARNED)))
    total = 20_000 if quick else 2_000_000  # env-steps per measurement; small batches run longer
    gym = _gym()
    if gym is None:
        log("gymnasium is not installed: its side of the stepping comparison is skipped (pip install -e '.[bench]')")
    results = {"machine": describe(), "sizes": sizes, "rows": [], "gymnasium": {}}
    kinds = [(m, "batched") for m in modes] + ([(None, PER_ENV)] if None in modes else [])
    for env_id in envs:
        gym_row: dict[str, Any] = {"loop": None, "vector": {}}
        if gym is not None:
            gym_row["loop"] = gymnasium_loop_rate(env_id, 2_000 if quick else 50_000)
        rows = {}
        for mode, stepping in kinds:
            name = (mode or "unwrapped") + (" (per-env keys)" if stepping == PER_ENV else "")
            rows[name] = {"env": env_id, "mode": name, "rates": {}, "compile_s": {}, "peak_bytes": {}}
        for n in sizes:  # every mode at this size, and gymnasium's vector env, timed in turn
            timers: dict[str, Any] = {}
            for (mode, stepping), name in zip(kinds, rows, strict=True):
                env, params = obsjax.make(env_id, mode)
                timers[name] = ObsjaxRollout(env, params, n, total, stepping)
                rows[name]["compile_s"][n], rows[name]["peak_bytes"][n] = (
                    timers[name].compile_s,
                    timers[name].peak_bytes,
                )
            vector = GymnasiumVector(gym, env_id, n, total // 4) if gym is not None else None
            if vector is not None and vector.env is not None:
                timers["gymnasium"] = vector
            rates = best_rates(timers)
            for name in rows:
                rows[name]["rates"][n] = rates[name]
            if vector is not None:
                vector.close()
                gym_row["vector"][n] = None
                if vector.env is not None:
                    peak = gymnasium_vector_peak(env_id, n)
                    gym_row["vector"][n] = {"rate": rates["gymnasium"], "kind": vector.kind, "peak_bytes": peak}
            del timers
        for row in rows.values():
            results["rows"].append(row)
            log(
                f"{env_id:34s} {row['mode']:28s} "
                + " ".join(f"{n}:{row['rates'][n] / 1e6:7.3f}M" for n in sizes)
                + f"  (compile {np.mean(list(row['compile_s'].values())):.2f} s)"
            )
        if gym is not None:
            results["gymnasium"][env_id] = gym_row
            vec = gym_row["vector"]
            cells = [f"{n}:" + ("-" if vec.get(n) is None else f"{vec[n]['rate'] / 1e3:.0f}k") for n in sizes]
            log(f"{env_id:34s} {'gymnasium':15s} loop {gym_row['loop'] / 1e3:.0f}k; vector " + " ".join(cells))
    return results


def from_json(results: dict) -> dict:
    """Results read back from JSON, with the env counts as ints again (JSON keys are strings)."""
    ints = lambda d: {int(k): v for k, v in d.items()}  # noqa: E731
    for r in results["rows"]:
        for key in ("rates", "compile_s", "peak_bytes"):
            r[key] = ints(r[key])
    for g in results["gymnasium"].values():
        g["vector"] = ints(g["vector"])
    return results


def ratio(x: float) -> str:
    """A speed ratio: whole numbers from 10x up, two significant digits below (0.36x)."""
    return f"{x:,.0f}x" if x >= 10 else f"{x:.2g}x"


def _mb(b):
    return "-" if b is None else f"{b / 2**20:.3g}"


def markdown(results: dict) -> str:
    sizes = results["sizes"]
    big = 8192 if 8192 in sizes else sizes[-1]
    m = results["machine"]
    lines = [
        f"Machine: {m['cpu']}, {m['cores']} cores, JAX {m['jax']} ({m['backend']}). Env-steps/s with random actions; "
        "obsjax compile time apart.",
        "",
        "| env | mode | "
        + " | ".join(f"{n} envs" for n in sizes)
        + f" | vs unwrapped @{big} | x gymnasium loop @{big} | x gymnasium vector @{big} |",
        "|---|---|" + "---|" * len(sizes) + "---|---|---|",
    ]
    unwrapped = {r["env"]: r["rates"][big] for r in results["rows"] if r["mode"] == "unwrapped"}
    for r in results["rows"]:
        g = results["gymnasium"].get(r["env"])
        cells = " | ".join(f"{r['rates'][n] / 1e6:.3f}M" for n in sizes)
        vs_unwrapped = r["rates"][big] / unwrapped[r["env"]] if r["env"] in unwrapped else float("nan")
        loop = ratio(r["rates"][big] / g["loop"]) if g and g["loop"] else "n/a"
        vec = g["vector"].get(big) if g else None
        vx = ratio(r["rates"][big] / vec["rate"]) if vec else "n/a"
        lines.append(f"| {r['env']} | {r['mode']} | {cells} | {vs_unwrapped:.2f} | {loop} | {vx} |")
    lines += goals(results)
    if results["gymnasium"]:
        lines += [
            "",
            "gymnasium, the same envs (original task): env-steps/s and peak memory (MB); obsjax unwrapped beside it.",
            "",
            "| env | loop (1 env) | "
            + " | ".join(f"vector {n}" for n in sizes)
            + " | "
            + " | ".join(f"MB gym/obsjax @{n}" for n in sizes)
            + " |",
            "|---|---|" + "---|" * (2 * len(sizes)),
        ]
        for env_id, g in results["gymnasium"].items():
            ours = next(r for r in results["rows"] if r["env"] == env_id and r["mode"] == "unwrapped")
            vec = g["vector"]
            rates = " | ".join(
                "-" if vec.get(n) is None else f"{vec[n]['rate'] / 1e3:,.0f}k ({vec[n]['kind']})" for n in sizes
            )
            mem = " | ".join(
                f"{_mb(vec[n]['peak_bytes']) if vec.get(n) else '-'} / {_mb(ours['peak_bytes'][n])}" for n in sizes
            )
            lines.append(f"| {env_id} | {g['loop'] / 1e3:.0f}k | {rates} | {mem} |")
    return "\n".join(lines) + "\n"


def goals(results: dict) -> list[str]:
    """Issue 12's stepping goals at 8192 and 65536 envs, as ratios measured in this run."""
    sizes = [n for n in (8192, 65536) if n in results["sizes"]]
    rows = {(r["env"], r["mode"]): r["rates"] for r in results["rows"]}
    native = results["gymnasium"].get("CartPole-v1", {}).get("vector", {})
    checks = []  # (what, target, {n: ratio})
    for (env_id, mode), rates in rows.items():
        if mode.endswith("(per-env keys)"):
            continue
        if env_id == "CartPole-v1" and native:
            target = 2.0 if mode == "unwrapped" else 1.5
            got = {n: rates[n] / native[n]["rate"] for n in sizes if native.get(n)}
            checks.append((f"CartPole-v1 {mode} vs gymnasium's numpy-vectorised CartPole", target, got))
        elif mode == "unwrapped" and env_id != "CartPole-v1" and (env_id, f"{mode} (per-env keys)") in rows:
            before = rows[(env_id, f"{mode} (per-env keys)")]
            checks.append((f"{env_id} unwrapped vs its per-env keys", 1.5, {n: rates[n] / before[n] for n in sizes}))
    if not checks or not sizes:
        return []
    lines = ["", "Goals (issue 12), ratios measured in this run:", ""]
    lines.append("| goal | target | " + " | ".join(f"@{n}" for n in sizes) + " | met |")
    lines.append("|---|---|" + "---|" * len(sizes) + "---|")
    for what, target, got in checks:
        cells = " | ".join(ratio(got[n]) if n in got else "n/a" for n in sizes)
        met = "yes" if got and all(v >= target for v in got.values()) else "no"
        lines.append(f"| {what} | {target:g}x | {cells} | {met} |")
    return lines


def plot(results: dict, target: pathlib.Path) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(r["env"] for r in results["rows"]))
    fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.8), constrained_layout=True, squeeze=False)
    for ax, env_id in zip(axes[0], envs):
        for r in results["rows"]:
            if r["env"] != env_id:
                continue
            ns = sorted(int(n) for n in r["rates"])
            style = "-" if r["mode"] in ("unwrapped", "B") else "--" if "per-env" in r["mode"] else ":"
            ax.plot(ns, [r["rates"][n] for n in ns], style, marker="o", ms=3, label=f"obsjax {r['mode']}")
        g = results["gymnasium"].get(env_id)
        if g:
            vec = {int(n): v for n, v in g["vector"].items() if v}
            if vec:
                ns = sorted(vec)
                ax.plot(ns, [vec[n]["rate"] for n in ns], "k--", marker="s", ms=3, label="gymnasium vector")
            if g["loop"]:
                ax.axhline(g["loop"], color="gray", ls="-.", label="gymnasium loop (1 env)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("number of environments")
        ax.set_ylabel("env-steps/s")
        ax.set_title(env_id, fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=6)
    m = results["machine"]
    fig.suptitle(
        f"Stepping with random actions: obsjax against gymnasium ({m['cpu']}, {m['cores']} cores)", fontsize=10
    )
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=100)
    plt.close(fig)
    return target


def write(results: dict, out: pathlib.Path) -> None:
    part.write(out, "env_throughput", results, markdown, plot, "stepping.png")


def main(argv=None) -> dict:
    return part.main(
        argv, __doc__, "CartPole, 1 and 64 envs, two modes: a smoke run", obsjax.ENV_IDS, run, write, markdown
    )


if __name__ == "__main__":
    main()
