"""Training throughput of TRPO and PPO: env-steps/s, compile time apart, and distance from the matmul limit.

    python benchmarks/train_speed.py [--quick] [--cpu-devices N] [--envs ENV ...] [--repeats 3]

Configurations: the paper's 1024-step batch from one env (1 seed, and 16 seeds vmapped in one
call) and the large-batch preset (2048 envs x 16 steps, 1 seed). Each runs a compiled chunk of
updates after a warm-up, the best of ``--repeats`` timed runs, as the commands run it (the seeds
split over the CPU devices, or one seed of TRPO pipelined over two: ``runs.chunk_run``). FLOPs
are counted from the network shapes (``flops_per_env_step``; XLA's cost analysis counts a loop
body once), and the machine's limit comes from jitted matmuls
measured in the same run. Goals (issue 3), on this 2-core CPU: at the
paper's batch TRPO >= 50k env-steps/s for one seed and >= 300k with 16 seeds; >= 200k at a large
batch. Reference: sb3-contrib TRPO with these settings trains at 1.3k-3.3k env-steps/s here.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe  # noqa: E402
from obsjax import processes, runs  # noqa: E402
from obsjax.agents import TrainConfig, apply_preset  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

ENVS = ("CartPole-v1", "Pendulum-v0", "MountainCarContinuous-v0")


def matmul_gflops(quick: bool = False) -> dict:
    """The machine's matmul rate for two shapes: the better of the product on one device and, with
    several, its rows split over all of them (the way training splits its seeds), so that a run
    over several devices is measured against all the cores' rate, not one's. ``quick``: a tenth of
    the repeats (a smoke run's rate, not one to quote)."""
    out = {}
    for m, k, n in [(16384, 64, 64), (2048, 2048, 2048)]:
        a = jax.random.normal(jax.random.PRNGKey(0), (m, k))
        b = jax.random.normal(jax.random.PRNGKey(1), (k, n))
        f = jax.jit(lambda a, b: jnp.tanh(a @ b))
        split = processes.sharding(m)
        rates = []
        for x in [a] if split is None else [a, jax.device_put(a, split)]:
            jax.block_until_ready(f(x, b))
            reps = 50 if m * k * n < 1e9 else 5
            if quick:
                reps = max(1, reps // 10)
            t0 = time.perf_counter()
            for _ in range(reps):
                jax.block_until_ready(f(x, b))
            rates.append(2 * m * k * n * reps / (time.perf_counter() - t0) / 1e9)
        out[f"{m}x{k}@{k}x{n}"] = max(rates)
    return out


def flops_per_env_step(config: TrainConfig, trainer) -> float:
    """Matmul FLOPs of one env-step of training, counted from the networks' shapes.

    f = 2 * sum(fan_in * fan_out) per sample per forward pass; a backward pass costs 2f and a
    Hessian-vector product about 4f. Per env-step (one sample of the batch):
      rollout: actor f_a; values of obs and final obs: 2 f_c;
      TRPO: old policy f_a, gradient 3 f_a, CG (cg_iters + 1) HVPs on 1/fvp_subsample of the batch
            4 f_a each, line search ``linesearch_tries`` f_a, value fitting vf_iters * 3 f_c;
      PPO: epochs * 3 (f_a + f_c).
    """
    obs_dim = int(trainer.env.observation_space(trainer.hyper.env_params).shape[0])
    dims = [obs_dim, *config.hidden]

    def f(out_dim):
        layers = [*dims, out_dim]
        return 2.0 * sum(a * b for a, b in zip(layers[:-1], layers[1:]))

    f_a, f_c = f(max(trainer.policy.dist.num_outputs, 1)), f(1)
    total = f_a + 2 * f_c
    if config.algo == "trpo":
        total += f_a + 3 * f_a + (config.cg_iters + 1) * 4 * f_a / config.fvp_subsample
        total += config.linesearch_tries * f_a + config.vf_iters * 3 * f_c
    else:
        total += config.epochs * 3 * (f_a + f_c)
    return total


def measure(env: str, algo: str, layout: str, seeds: int, updates: int, repeats: int = 1) -> dict:
    config = apply_preset(TrainConfig(env=env, scenario="A", algo=algo, seeds=seeds, total_timesteps=10**9), layout)
    trainer = build_trainer(config)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    state = jax.jit(jax.vmap(trainer.init))(keys)
    # as the commands run it (runs.train_run): the seeds split over the devices (--cpu-devices), or
    # one seed of TRPO pipelined over two (each value fit beside the next rollout)
    mesh = runs.pipeline_mesh(trainer, seeds)
    state = runs.placed(state, seeds, mesh)
    run = jax.jit(runs.chunk_run(trainer, None, mesh), static_argnums=2)
    active = np.int32(updates)
    t0 = time.perf_counter()
    compiled = run.lower(state, trainer.hyper, updates, active).compile()
    compile_s = time.perf_counter() - t0
    state, _ = jax.block_until_ready(compiled(state, trainer.hyper, active))  # warm-up
    runs_s = []
    for _ in range(repeats):  # the best of the timed runs: this host is shared and noisy
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(state, trainer.hyper, active))
        runs_s.append(time.perf_counter() - t0)
    run_s = min(runs_s)
    steps = config.timesteps_per_batch * updates * seeds
    flops = flops_per_env_step(config, trainer) * steps
    return {
        "env": env,
        "algo": algo,
        "layout": layout,
        "seeds": seeds,
        "pipelined": mesh is not None,
        "updates": updates,
        "compile_s": compile_s,
        "run_s": run_s,
        "runs_s": runs_s,
        "env_steps_per_s": steps / run_s,
        "flops_per_env_step": flops / steps,
        "achieved_gflops": flops / run_s / 1e9,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="benchmarks/results")
    parser.add_argument("--envs", nargs="+", choices=ENVS, help="envs to measure (default: all; --quick: CartPole)")
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed runs of each row after a warm-up; the best counts"
    )
    parser.add_argument(
        "--cpu-devices", default="1", metavar="N|auto",
        help="CPU devices to split the seeds over, as the commands' --cpu-devices (default 1: one device)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    problem = processes.check_cpu_devices(args.cpu_devices)
    if problem:
        parser.error(problem)
    # before any JAX op: the 16-seed rows divide over the devices, and a 1-seed TRPO row is pipelined over two
    processes.set_cpu_devices(args.cpu_devices, 16)
    machine = describe()
    print(machine, flush=True)
    limit = matmul_gflops()
    print("matmul GFLOP/s:", {k: round(v, 1) for k, v in limit.items()}, flush=True)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    envs = args.envs or (["CartPole-v1"] if args.quick else list(ENVS))
    rows = []
    for env in envs:
        for algo in ("trpo", "ppo"):
            for layout, seeds, updates in [("paper", 1, 20), ("paper", 16, 5), ("large-batch", 1, 3)]:
                if args.quick:
                    updates = 2
                r = measure(env, algo, layout, seeds, updates, 1 if args.quick else args.repeats)
                r["fraction_of_matmul_limit"] = r["achieved_gflops"] / limit["16384x64@64x64"]
                rows.append(r)
                print(
                    f"{env:26s} {algo:4s} {layout:11s} seeds={seeds:2d}{' pipelined' if r['pipelined'] else ''}: "
                    f"{r['env_steps_per_s']:10,.0f} env-steps/s "
                    f"(compile {r['compile_s']:.1f} s; {r['flops_per_env_step'] / 1e3:.0f} kFLOP/step, "
                    f"{r['achieved_gflops']:.1f} GFLOP/s = {r['fraction_of_matmul_limit']:.0%} of the 16384x64 "
                    "matmul rate)",
                    flush=True,
                )
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_speed.json").write_text(
        json.dumps({"machine": machine, "matmul_gflops": limit, "rows": rows}, indent=2)
    )
    lines = [
        f"Machine: {machine['cpu']}, {machine['cores']} cores, JAX {machine['jax']}, "
        f"{jax.local_device_count()} CPU device(s); matmul limit "
        + ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in limit.items())
        + ".",
        "",
        "| env | algo | batch | seeds | pipelined | env-steps/s | compile s | kFLOP/env-step | GFLOP/s "
        "| of matmul rate |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['env']} | {r['algo']} | {r['layout']} | {r['seeds']} | {'yes' if r['pipelined'] else 'no'} | "
            f"{r['env_steps_per_s']:,.0f} | "
            f"{r['compile_s']:.1f} | "
            f"{r['flops_per_env_step'] / 1e3:.0f} | {r['achieved_gflops']:.1f} | {r['fraction_of_matmul_limit']:.0%} |"
        )
    (out / "train_speed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
