"""A narrow layer's weight gradient vmapped over seeds two ways, side by side: a sum over the rows
(``networks.NARROW_OUTPUT``, now) or a batched matrix product (before 2026-12-24).

    python benchmarks/narrow_gradient.py [--envs CartPole-v1 Pendulum-v1] [--seeds 1 4 16] [--reps 11]
                                         [--out benchmarks/results/rejax_amd_narrow]

Two tables. The weight gradient alone, ``x.T @ g`` for 16 seeds x 256 rows x 64 inputs and n outputs,
one call a step of a scan, each way. And obsjax's PPO epochs at ``versus_rejax.py``'s settings (10
epochs of 8 minibatches of 256 rows, 64x64 tanh actor and critic, rejax's update choices): one
update's epochs, vmapped over the seeds, compiled with ``NARROW_OUTPUT`` at 0 (every weight
gradient a product) and at its value, timed in turn, the median of ``--reps`` rounds; and the
largest difference between the two sides' parameters after 4 updates (0 with one seed, which keeps
the product).
Writes ``narrow_gradient.json`` and ``narrow_gradient.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from benchmarks.ppo_profile import scanned_epochs  # noqa: E402
from benchmarks.versus_rejax import ENVS, SETTINGS, obsjax_config  # noqa: E402
from obsjax.agents import networks  # noqa: E402
from obsjax.agents.acting import collect  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

UPDATES = 4
WIDTHS = (1, 2, 3, 4, 6, 8, 16, 64)


def _alternated(calls: dict, reps: int) -> dict:
    """Each compiled call (after a warm-up) timed in turn ``reps`` times: the median seconds of each."""
    for f in calls.values():
        jax.block_until_ready(f())
    times: dict = {name: [] for name in calls}
    for _ in range(reps):
        for name, f in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f())
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def weight_gradient_alone(reps: int, seeds: int = 16, rows: int = 256, inputs: int = 64, steps: int = 200) -> list:
    rows_out = []
    for n in WIDTHS:
        x = jax.random.normal(jax.random.PRNGKey(0), (seeds, rows, inputs))
        g = jax.random.normal(jax.random.PRNGKey(1), (seeds, rows, n))
        calls = {}
        for name, f in (("product", networks._weight_gradient_product), ("sum", networks._weight_gradient_sum)):

            def run(x, g, f=f):
                def step(acc, _):  # each step's input moved by the last result, so none is hoisted
                    return acc + jax.vmap(f)(x + 1e-9 * acc[:, :1, :1], g), None

                return jax.lax.scan(step, jnp.zeros((seeds, inputs, g.shape[-1])), None, length=steps)[0]

            compiled = jax.jit(run).lower(x, g).compile()
            calls[name] = lambda compiled=compiled, x=x, g=g: compiled(x, g)
        t = _alternated(calls, reps)
        rows_out.append({"n": n, "product_us": 1e6 * t["product"] / steps, "sum_us": 1e6 * t["sum"] / steps})
    return rows_out


def _epochs(env: str, seeds: int, narrow: int):
    """One side's compiled epochs (``UPDATES`` updates' worth in a scan) and its arguments."""
    networks.NARROW_OUTPUT = narrow  # read when the update is traced
    batch_size = SETTINGS["num_envs"] * SETTINGS["num_steps"]
    config = obsjax_config(env, batch_size * UPDATES)
    trainer = build_trainer(config)
    policy, hyper = trainer.policy, trainer.hyper
    state = jax.jit(jax.vmap(trainer.init))(jax.random.split(jax.random.PRNGKey(0), seeds))

    def rollout(state):
        return collect(policy, trainer.env, state.params["actor"], state.runner, state.key, hyper.env_params,
                       config.num_steps, config.stepping)[1]  # fmt: skip

    traj = jax.jit(jax.vmap(rollout))(state)
    batch = jax.jit(jax.vmap(lambda st, tr: trainer.make_batch(st.params, tr, hyper)))(state, traj)

    epochs = scanned_epochs(policy, hyper, UPDATES)
    return jax.jit(jax.vmap(lambda st, b: epochs(st, b)[0])).lower(state, batch).compile(), state, batch


def ppo_epochs(env: str, seeds: int, reps: int) -> dict:
    default = networks.NARROW_OUTPUT
    try:
        sides = {"product": _epochs(env, seeds, 0), "sum": _epochs(env, seeds, default)}
    finally:
        networks.NARROW_OUTPUT = default
    params = {name: f(s, b) for name, (f, s, b) in sides.items()}
    diff = max(
        float(jnp.max(jnp.abs(a - b)))
        for a, b in zip(jax.tree.leaves(params["product"]), jax.tree.leaves(params["sum"]))
        if a.size
    )
    t = _alternated({name: (lambda f=f, s=s, b=b: f(s, b)) for name, (f, s, b) in sides.items()}, reps)
    return {"env": env, "seeds": seeds, "product_ms": 1e3 * t["product"] / UPDATES, "sum_ms": 1e3 * t["sum"] / UPDATES,
            "max_param_diff": diff}  # fmt: skip


def markdown(results: dict) -> str:
    lines = [
        f"A narrow layer's weight gradient vmapped over seeds, as a batched product or a sum over the rows "
        f"(`networks.NARROW_OUTPUT` = {results['narrow_output']}); medians of {results['reps']} rounds timed in turn. "
        f"Machine: {results['machine']}.",
        "",
        "The weight gradient alone, 16 seeds x 256 rows x 64 inputs, one call a scan step:",
        "",
        "| outputs n | product, us | sum, us | product / sum |",
        "|---|---|---|---|",
    ]
    for r in results["alone"]:
        lines.append(f"| {r['n']} | {r['product_us']:.1f} | {r['sum_us']:.1f} | {r['product_us'] / r['sum_us']:.2f}x |")
    lines += [
        "",
        f"obsjax's PPO epochs at versus_rejax.py's settings, ms an update's epochs ({UPDATES} updates a call):",
        "",
        "| env | seeds | every weight gradient a product | narrow ones a sum | speed-up "
        "| largest parameter difference |",
        "|---|---|---|---|---|---|",
    ]
    for r in results["epochs"]:
        lines.append(f"| {r['env']} | {r['seeds']} | {r['product_ms']:.1f} | {r['sum_ms']:.1f} | "
                     f"{r['product_ms'] / r['sum_ms']:.2f}x | {r['max_param_diff']:.1e} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 4, 16], help="seed counts (vmapped)")
    parser.add_argument("--reps", type=int, default=11, help="rounds of the two sides timed in turn; the median")
    parser.add_argument("--out", default="benchmarks/results/rejax_amd_narrow", help="folder for the JSON and markdown")
    args = parser.parse_args(argv)
    if any(s < 1 for s in args.seeds) or args.reps < 1:
        parser.error("--seeds and --reps must be positive")
    results = {"machine": summary(), "narrow_output": networks.NARROW_OUTPUT, "reps": args.reps,
               "alone": weight_gradient_alone(args.reps),
               "epochs": [ppo_epochs(env, s, args.reps) for env in args.envs for s in args.seeds]}  # fmt: skip
    write(pathlib.Path(args.out), "narrow_gradient", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
