"""The GRU replay's written-out derivative against JAX's own, side by side in one process.

    python benchmarks/gru_derivative.py [--updates 5] [--repeats 2] [--out benchmarks/results/memory]

``obsjax.agents.networks.gru_states`` (the recurrence of a GRU policy's replay) has its JVP written
out, and TRPO linearises a recurrent policy's KL gradient once per update
(``trpo.hessian_fvp(..., linearize_once=True)``). Here the same programs are built three ways:

- ``autodiff``: JAX differentiates the plain scan (``networks._gru_scan``), and TRPO takes each
  Fisher-vector product afresh, as before the change;
- ``custom-jvp``: the written-out derivative, each product afresh;
- ``custom-jvp + linearize once``: what the library does now.

Part 1 times the replay alone (a 64-unit GRU over 1024 steps of one env): forward, gradient,
one Hessian-vector product. Part 2 trains CartPole B at the paper's batch with ``--policy gru``
(TRPO and PPO; 1 and 16 seeds vmapped), ``--updates`` updates a timed chunk after a first one,
the variants alternated ``--repeats`` times and the best of each kept. Writes
``gru_derivative.json`` and ``gru_derivative.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe  # noqa: E402
from benchmarks.part import write  # noqa: E402
from obsjax.agents import TrainConfig, networks, trpo  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

VARIANTS = ("autodiff", "custom-jvp", "custom-jvp + linearize once")


@contextlib.contextmanager
def variant(name: str):
    """Build programs as ``name`` says (see the module docs); the library's own code is restored after."""
    states, fvp = networks.gru_states, trpo.hessian_fvp
    if name == "autodiff":
        networks.gru_states = networks._gru_scan  # type: ignore[assignment]
    if name != "custom-jvp + linearize once":
        trpo.hessian_fvp = lambda mean_kl, theta, damping, linearize_once=False: fvp(mean_kl, theta, damping)
    try:
        yield
    finally:
        networks.gru_states, trpo.hessian_fvp = states, fvp


def _best_ms(fn, *args, n: int = 20) -> float:
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            out = fn(*args)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / n * 1e3)
    return best


def replay_alone(steps: int = 1024) -> list[dict]:
    net = networks.RecurrentMLP((64, 64), 64, 3, 0.01)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((64,)), jnp.zeros((5,)))
    xs = jax.random.normal(jax.random.PRNGKey(1), (steps, 1, 5))
    starts = jnp.zeros((steps, 1), bool).at[::200].set(True)
    h0 = jnp.zeros((1, 64))

    def loss(p):
        return jnp.sum(networks.recurrent_mlp_sequence(net, p, h0, xs, starts) ** 2)

    rows = []
    for name in VARIANTS[:2]:
        with variant(name):
            ops = {  # each op with its arguments
                "forward": (jax.jit(loss), (params,)),
                "gradient": (jax.jit(jax.grad(loss)), (params,)),
                "Hessian-vector product": (
                    jax.jit(lambda p, v: jax.jvp(jax.grad(loss), (p,), (v,))[1]),
                    (params, params),
                ),
            }
            for op, (fn, args) in ops.items():
                ms = _best_ms(fn, *args)
                rows.append({"variant": name, "op": op, "ms": ms})
                print(f"replay | {name} | {op} | {ms:.2f} ms", flush=True)
    return rows


def training(updates: int, repeats: int) -> list[dict]:
    programs = {}
    for algo in ("trpo", "ppo"):
        for seeds in (1, 16):
            for name in VARIANTS if algo == "trpo" else VARIANTS[:2]:
                config = TrainConfig.create(env="CartPole-v1", scenario="B", algo=algo, policy="gru")
                with variant(name):
                    trainer = build_trainer(config)
                    state = jax.jit(jax.vmap(trainer.init))(jax.random.split(jax.random.PRNGKey(0), seeds))
                    run = jax.jit(jax.vmap(lambda s, trainer=trainer: trainer.run(s, None, updates)))
                    t0 = time.perf_counter()
                    state, _ = jax.block_until_ready(run(state))  # traced under the variant, compiled, a first chunk
                    first = time.perf_counter() - t0
                programs[(algo, seeds, name)] = (run, state, first, seeds * updates * config.timesteps_per_batch)
    best: dict = {}
    for _ in range(repeats):  # the variants alternate, so a slow spell of the machine hits each
        for key, (run, state, _, steps) in programs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(run(state))
            best[key] = max(best.get(key, 0.0), steps / (time.perf_counter() - t0))
    rows = []
    for (algo, seeds, name), (_, _, first, _) in programs.items():
        rows.append({"algo": algo, "seeds": seeds, "variant": name, "env_steps_per_s": best[(algo, seeds, name)],
                     "first_chunk_s": first})  # fmt: skip
        print(f"train | {algo} | {seeds} seed(s) | {name} | {best[(algo, seeds, name)]:,.0f} env-steps/s", flush=True)
    return rows


def markdown(result: dict) -> str:
    lines = [
        f"The GRU replay's derivative, measured {result['date']} on {result['machine']['cpu']} "
        f"({result['machine']['cores']} cores, JAX {result['machine']['jax']}).",
        "",
        "The replay alone (64 units, 1024 steps, one env), best of 3 x 20 calls:",
        "",
        "| op | JAX's autodiff of the scan, ms | written-out JVP, ms | ratio |",
        "|---|---|---|---|",
    ]
    by = {(r["variant"], r["op"]): r["ms"] for r in result["replay"]}
    for op in ("forward", "gradient", "Hessian-vector product"):
        a, c = by[("autodiff", op)], by[("custom-jvp", op)]
        lines.append(f"| {op} | {a:.2f} | {c:.2f} | {a / c:.2f}x |")
    lines += [
        "",
        f"Training, CartPole B at the paper's batch, `--policy gru`, {result['updates']} updates a timed chunk, "
        f"the best of {result['repeats']} alternating runs (env-steps/s; first chunk s, compile included):",
        "",
        "| algo | seeds | " + " | ".join(VARIANTS) + " | now / before |",
        "|---|---|---|---|---|---|",
    ]
    rates = {(r["algo"], r["seeds"], r["variant"]): r for r in result["training"]}
    for algo in ("trpo", "ppo"):
        for seeds in (1, 16):
            found = [rates.get((algo, seeds, name)) for name in VARIANTS]
            cells = ["" if r is None else f"{r['env_steps_per_s']:,.0f} ({r['first_chunk_s']:.1f} s)" for r in found]
            now = [r for r in found if r is not None][-1]  # the library's own variant for this algo
            before = rates[(algo, seeds, "autodiff")]["env_steps_per_s"]
            lines.append(f"| {algo} | {seeds} | " + " | ".join(cells) + f" | {now['env_steps_per_s'] / before:.2f}x |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", default="benchmarks/results/memory")
    args = parser.parse_args(argv)
    if args.updates < 1 or args.repeats < 1:
        parser.error(f"--updates and --repeats must be >= 1, got {args.updates} and {args.repeats}")
    result = {
        "machine": describe(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "updates": args.updates,
        "repeats": args.repeats,
    }
    result["replay"] = replay_alone()
    result["training"] = training(args.updates, args.repeats)
    write(pathlib.Path(args.out), "gru_derivative", result, markdown)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main()
