"""jax.random's hash lowered unrolled (as the commands lower it) against JAX's own rolled loop, side by side.

    python benchmarks/threefry_lowering.py [--updates 4] [--repeats 5] [--out benchmarks/results/threefry]

``obsjax.envs.random_bits.unroll_jax_threefry_on_cpu`` (which train, sweep, reproduce, evaluate and
the benchmarks package turn on) lowers ``threefry2x32_p`` on the CPU as its rounds written out for a
draw of up to ``UNROLLED_UP_TO`` blocks. Here each workload (the paper's settings, 1 and 16 seeds
vmapped) is compiled twice in one process, once under JAX's own CPU rule (a loop of five passes;
JAX's private ``_threefry2x32_cpu_lowering_rule``, registered back for the measurement) and once
under obsjax's, and the two are timed alternately, ``--repeats`` rounds, the median each. Also
whether the two trained to the same bits, and a 1000-episode evaluation's compile and run time
under each. Writes ``threefry.json`` and ``threefry.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe  # noqa: E402
from benchmarks.part import write  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.envs.random_bits import unroll_jax_threefry_on_cpu  # noqa: E402
from obsjax.evaluation import make_evaluate  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

WORKLOADS = (("CartPole-v1", "trpo", "B"), ("Pendulum-v0", "trpo", "A"), ("MountainCarContinuous-v0", "trpo", "B"),
             ("CartPole-v1", "ppo", "B"))  # fmt: skip
EVALUATIONS = (("CartPole-v1", "B"), ("Pendulum-v0", "A"))
LOWERINGS = ("rolled", "unrolled")


def use(lowering: str) -> None:
    """Lower threefry from now on as JAX does on the CPU (``rolled``) or as obsjax's commands do."""
    if lowering == "unrolled":
        unroll_jax_threefry_on_cpu()
        return
    from jax._src.random import threefry2x32 as jax_threefry  # JAX's own rule: private, for the comparison
    from jax.extend.random import threefry2x32_p
    from jax.interpreters import mlir

    mlir.register_lowering(threefry2x32_p, jax_threefry._threefry2x32_cpu_lowering_rule, platform="cpu")


def training(env: str, algo: str, scenario: str, updates: int, repeats: int) -> list[dict]:
    config = TrainConfig.create(env=env, scenario=scenario, algo=algo).validate()
    config = TrainConfig.create(
        env=env, scenario=scenario, algo=algo, total_timesteps=config.timesteps_per_batch * updates
    ).validate()
    compiled = {}
    for lowering in LOWERINGS:
        use(lowering)
        trainer = build_trainer(config)  # new functions: lowered now, under this rule
        for n in (1, 16):
            keys = jax.random.split(jax.random.PRNGKey(0), n)
            t0 = time.perf_counter()
            program = jax.jit(jax.vmap(lambda k, t=trainer: t.train(k)[0])).lower(keys).compile()
            compile_s = time.perf_counter() - t0
            state = jax.block_until_ready(program(keys))
            compiled[lowering, n] = (program, keys, jax.tree.map(np.asarray, state), compile_s)
    unroll_jax_threefry_on_cpu()
    times: dict = {key: [] for key in compiled}
    for _ in range(repeats):
        for key, (program, keys, _, _) in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(program(keys))
            times[key].append(time.perf_counter() - t0)
    rows = []
    for n in (1, 16):
        steps = n * config.timesteps_per_batch * updates
        rolled, unrolled = (compiled[lowering, n] for lowering in LOWERINGS)
        same = all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(rolled[2]), jax.tree.leaves(unrolled[2])))
        rate = {lowering: steps / float(np.median(times[lowering, n])) for lowering in LOWERINGS}
        rows.append({"env": env, "algo": algo, "scenario": scenario, "seeds": n, "env_steps_per_s": rate,
                     "ratio": rate["unrolled"] / rate["rolled"], "same_bits": same,
                     "compile_s": {"rolled": rolled[3], "unrolled": unrolled[3]}})  # fmt: skip
    return rows


def evaluation(env: str, scenario: str, repeats: int) -> dict:
    config = TrainConfig.create(env=env, scenario=scenario).validate()
    out: dict = {"env": env, "scenario": scenario}
    for lowering in LOWERINGS:
        use(lowering)
        trainer = build_trainer(config)
        args = (trainer.init(jax.random.PRNGKey(0)).params["actor"], jax.random.PRNGKey(1), trainer.hyper.env_params)
        t0 = time.perf_counter()
        program = jax.jit(make_evaluate(trainer.env, trainer.policy, 1000)).lower(*args).compile()
        compile_s = time.perf_counter() - t0
        jax.block_until_ready(program(*args))
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(program(*args))
            runs.append(time.perf_counter() - t0)
        out[lowering] = {"compile_s": compile_s, "run_s": min(runs)}
    unroll_jax_threefry_on_cpu()
    return out


def markdown(results: dict) -> str:
    lines = [f"jax.random's hash unrolled (obsjax's commands) against JAX's rolled CPU loop, {results['updates']} "
             f"updates a run, the median of {results['repeats']} alternating rounds; {results['machine']}.", "",
             "| env | algo | scenario | seeds | rolled env-steps/s | unrolled env-steps/s | ratio | same bits | "
             "compile s, rolled / unrolled |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in results["training"]:
        rate, c = r["env_steps_per_s"], r["compile_s"]
        lines.append(f"| {r['env']} | {r['algo']} | {r['scenario']} | {r['seeds']} | {rate['rolled']:,.0f} | "
                     f"{rate['unrolled']:,.0f} | {r['ratio']:.2f}x | {'yes' if r['same_bits'] else 'no'} | "
                     f"{c['rolled']:.1f} / {c['unrolled']:.1f} |")  # fmt: skip
    lines += [
        "",
        "| 1000-episode evaluation | compile s, rolled / unrolled | run s, rolled / unrolled |",
        "|---|---|---|",
    ]
    for e in results["evaluation"]:
        r, u = e["rolled"], e["unrolled"]
        lines.append(f"| {e['env']} {e['scenario']} | {r['compile_s']:.2f} / {u['compile_s']:.2f} | "
                     f"{r['run_s']:.3f} / {u['run_s']:.3f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=4, help="updates per timed training run")
    parser.add_argument("--repeats", type=int, default=5, help="alternating timed rounds")
    parser.add_argument("--out", default="benchmarks/results/threefry")
    args = parser.parse_args(argv)
    if args.updates < 1 or args.repeats < 1:
        parser.error("--updates and --repeats must be >= 1")
    results = {"machine": describe(), "updates": args.updates, "repeats": args.repeats, "training": [],
               "evaluation": []}  # fmt: skip
    for workload in WORKLOADS:
        results["training"] += training(*workload, args.updates, args.repeats)
        print(results["training"][-2:], flush=True)
    for env, scenario in EVALUATIONS:
        results["evaluation"].append(evaluation(env, scenario, args.repeats))
    write(pathlib.Path(args.out), "threefry", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
