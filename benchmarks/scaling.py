"""How training's cost grows with work: env-steps/s and XLA's peak memory against seeds and envs.

    python benchmarks/scaling.py [--seeds 1 4 16 64 256] [--envs 1 4 16 64 256 1024 4096] [--updates 3]
                                 [--cpu-devices 1]

CartPole-v1 in Scenario B, TRPO and PPO, stepped per env (training's default); against envs also
with ``--stepping batched`` (``obsjax.envs.batched``). Against seeds: the paper's batch (1024 steps from one
env) per seed, the seeds vmapped in one compiled call. Against envs (one seed): a batch of
max(1024, 16 x envs) env-steps, each env stepping batch / envs times, with the minibatches scaled
to keep their number (TRPO's value fit batch / 8, PPO's batch / 16: 128 and 64 at the paper's
batch), so that the work per env-step stays the same. Each point compiles ``Trainer.run`` for
``--updates`` updates (compile time apart), runs it once to warm up and once timed. Memory is
XLA's own ``memory_analysis`` of the compiled program: arguments + outputs + temporaries - aliased.
Writes ``scaling.json`` and ``scaling.md`` into ``--out`` and ``scaling.png`` beside them.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from obsjax import processes, runs  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.envs.batched import STEPPINGS  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402
from obsjax.runs import save_figure  # noqa: E402

ALGOS = ("trpo", "ppo")


def _config(algo: str, seeds: int, envs: int, updates: int, stepping: str = "per-env") -> TrainConfig:
    batch = max(1024, 16 * envs)
    sizes = {"vf_minibatch": batch // 8} if algo == "trpo" else {"minibatch": batch // 16}
    config = TrainConfig.create(env="CartPole-v1", scenario="B", algo=algo, seeds=seeds, num_envs=envs,
                                timesteps_per_batch=batch, total_timesteps=batch * updates, stepping=stepping,
                                **sizes)  # fmt: skip
    return config.validate()


def measure(algo: str, seeds: int, envs: int, updates: int, stepping: str = "per-env") -> dict:
    config = _config(algo, seeds, envs, updates, stepping)
    trainer = build_trainer(config)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    state = jax.jit(jax.vmap(trainer.init))(keys)
    # as the commands run it: the seeds split over the devices (--cpu-devices), or one seed of the
    # paper's TRPO pipelined over two (runs.chunk_run); with one device, Trainer.run_masked vmapped
    mesh = runs.pipeline_mesh(trainer, seeds)
    state = runs.placed(state, seeds, mesh)
    chunk = jax.jit(runs.chunk_run(trainer, None, mesh), static_argnums=2)
    active = np.int32(updates)
    t0 = time.perf_counter()
    compiled = chunk.lower(state, trainer.hyper, updates, active).compile()
    compile_s = time.perf_counter() - t0
    memory = compiled.memory_analysis()
    peak = None
    if memory is not None:
        peak = (memory.argument_size_in_bytes + memory.output_size_in_bytes + memory.temp_size_in_bytes
                - memory.alias_size_in_bytes)  # fmt: skip
    jax.block_until_ready(compiled(state, trainer.hyper, active))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(state, trainer.hyper, active))
    seconds = time.perf_counter() - t0
    return {"algo": algo, "seeds": seeds, "envs": envs, "batch": config.timesteps_per_batch,
            "pipelined": mesh is not None, "devices": jax.local_device_count(),
            "env_steps_per_s": config.timesteps_per_batch * seeds * updates / seconds,
            "compile_s": compile_s, "peak_bytes": peak, "stepping": stepping}  # fmt: skip


def markdown(results: dict) -> str:
    lines = [f"Training's cost against work (CartPole-v1 B; {results['updates']} updates a point, compile apart). "
             f"Machine: {results['machine']}.", "",
             "| algo | stepping | seeds | envs | batch per seed | env-steps/s | peak memory (MB) | compile s |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in results["rows"]:
        mb = "-" if r["peak_bytes"] is None else f"{r['peak_bytes'] / 2**20:.1f}"
        lines.append(f"| {r['algo']} | {r.get('stepping', 'per-env')} | {r['seeds']} | {r['envs']} | {r['batch']} | "
                     f"{r['env_steps_per_s']:,.0f} | "
                     f"{mb} | {r['compile_s']:.1f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot(results: dict, target: pathlib.Path) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    for col, (axis, label) in enumerate((("seeds", "seeds (vmapped, the paper's batch each)"),
                                          ("envs", "envs (one seed, batch max(1024, 16 x envs))"))):  # fmt: skip
        for algo in ALGOS:
            for stepping in STEPPINGS:
                rows = [r for r in results["rows"] if r["algo"] == algo and r["sweep"] == axis
                        and r.get("stepping", "per-env") == stepping]  # fmt: skip
                if not rows:
                    continue
                x = [r[axis] for r in rows]
                style, label = ("o-", algo) if stepping == "per-env" else ("s--", f"{algo}, {stepping} stepping")
                axes[0, col].plot(x, [r["env_steps_per_s"] for r in rows], style, label=label)
                axes[1, col].plot(x, [(r["peak_bytes"] or 0) / 2**20 for r in rows], style, label=label)
        for row, ylabel in enumerate(("env-steps/s", "peak memory (MB, XLA)")):
            ax = axes[row, col]
            ax.set_xscale("log", base=2)
            ax.set_yscale("log")
            ax.set_xlabel(label)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
    fig.suptitle("Training's cost against work (CartPole-v1, Scenario B)", fontsize=10)
    save_figure(fig, target, dpi=100)
    plt.close(fig)
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 4, 16, 64, 256])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 4, 16, 64, 256, 1024, 4096])
    parser.add_argument("--updates", type=int, default=3, help="updates per compiled call")
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--steppings", nargs="+", choices=STEPPINGS, default=list(STEPPINGS),
                        help="the envs sweep's stepping paths (the seeds sweep: per-env)")  # fmt: skip
    parser.add_argument("--out", default="benchmarks/results/scaling", help="folder for the JSON, markdown and plot")
    parser.add_argument(
        "--cpu-devices", type=int, default=1, metavar="N",
        help="CPU devices for every point, as --cpu-devices N of the commands: the seeds split over them, one "
        "seed of TRPO with one env pipelined over two (default 1; `auto` would give a one-seed point of "
        "several envs one device)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.cpu_devices < 1:
        parser.error(f"--cpu-devices must be >= 1, got {args.cpu_devices}")
    processes.set_cpu_devices(str(args.cpu_devices), None)  # before any JAX op
    if any(n < 1 for n in [*args.seeds, *args.envs, args.updates]):
        parser.error("--seeds, --envs and --updates must be positive")
    rows = []
    for algo in args.algos:
        for seeds in args.seeds:
            rows.append({**measure(algo, seeds, 1, args.updates), "sweep": "seeds"})
            print(f"{algo} seeds {seeds}: {rows[-1]['env_steps_per_s']:,.0f} env-steps/s", flush=True)
        for stepping in args.steppings:
            for envs in args.envs:
                rows.append({**measure(algo, 1, envs, args.updates, stepping), "sweep": "envs"})
                print(f"{algo} envs {envs} {stepping}: {rows[-1]['env_steps_per_s']:,.0f} env-steps/s", flush=True)
    results = {"machine": summary(), "updates": args.updates, "rows": rows}
    out = pathlib.Path(args.out)
    write(out, "scaling", results, markdown)
    plot(results, out / "scaling.png")
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
