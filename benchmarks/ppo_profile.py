"""Where obsjax's PPO update spends its time at ``versus_rejax.py``'s settings, and how close its
matrix products run to the rate the same products reach alone (1 seed and 16 vmapped).

    python benchmarks/ppo_profile.py [--envs CartPole-v1 Pendulum-v1] [--seeds 1 16] [--updates 8] [--reps 3]

Each phase of an update is jitted on its own (vmapped over seeds) and timed after a warm-up, on one
state and batch, the rollouts and the epochs over ``--updates`` updates in one call (a scan), the
batch in a call of its own:

    rollout   ``acting.collect``: 16 envs x 128 steps with sampled actions
    batch     ``Trainer.make_batch``: the critic's values and GAE
    epochs    ``ppo.update``: 10 epochs of 8 minibatches, each a gradient of the clipped loss
              and an Adam step

and, for the epochs, the products alone: a scan of as many steps, each the dense layers' matrix
products of one minibatch step at the same shapes, in backpropagation's order (each network's
forward products layer after layer, then back from its last layer: to the layer below, g @ W^T,
and to the weight, x^T @ g), batched over the seeds as the vmapped update's are, and nothing else.
Their FLOPs are counted by hand (2 * in * out a sample for each product). The products' time
against the epochs' says how much of the update is matrix products, which a faster implementation
of the same algorithm must still compute; the rest (activations, the loss, gradient clipping,
Adam, the minibatch gathers) is what one could hope to cut.
Writes ``ppo_profile.json`` and ``ppo_profile.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from benchmarks.versus_rejax import ENVS, SETTINGS, obsjax_config  # noqa: E402
from obsjax.agents import ppo  # noqa: E402
from obsjax.agents.acting import collect  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

PHASES = ("rollout", "batch", "epochs")


def _seconds(f, *args, reps: int) -> float:
    """The best of ``reps`` timed calls of the compiled ``f``, after one warm-up call."""
    jax.block_until_ready(f(*args))
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def network_shapes(params) -> list[list[tuple[int, int]]]:
    """Each network's dense kernels, (in, out) in the order its layers apply (past any leading seeds
    axis): the actor's, then the critic's."""
    nets: dict[str, list] = {}
    for path, leaf in jax.tree_util.tree_leaves_with_path(params):
        keys = [str(getattr(p, "key", "")) for p in path]
        if keys[-1] == "kernel":
            nets.setdefault(keys[0], []).append((int(keys[-2].split("_")[-1]), tuple(leaf.shape[-2:])))
    return [[shape for _, shape in sorted(layers)] for _, layers in sorted(nets.items())]


def products_alone(networks, seeds: int, rows: int, steps: int):
    """A function of a key that runs ``steps`` minibatch steps' dense products and nothing else, in
    the order backpropagation needs them: each network's forward products layer after layer (x @ W),
    then its backward ones from the last layer back (g @ W^T to the layer below, x^T @ g to the
    weight), ``rows`` rows a seed, batched over ``seeds``. The networks are independent of each other,
    as the actor and the critic are in PPO's loss; each step's weights feed the next."""

    def run(key):
        ws = [[jax.random.normal(jax.random.fold_in(key, 10 * n + i), (seeds, a, b), jnp.float32) * 0.1
               for i, (a, b) in enumerate(net)] for n, net in enumerate(networks)]  # fmt: skip
        x0 = [jax.random.normal(jax.random.fold_in(key, 1000 + n), (seeds, rows, net[0][0]))
              for n, net in enumerate(networks)]  # fmt: skip

        def step(ws, _):
            new = []
            for x, net in zip(x0, ws, strict=True):
                acts = [x]
                for w in net:
                    acts.append(jnp.einsum("sbi,sio->sbo", acts[-1], w))
                g, grads = acts[-1], []
                for layer in reversed(range(len(net))):
                    grads.append(jnp.einsum("sbi,sbo->sio", acts[layer], g))
                    if layer > 0:
                        g = jnp.einsum("sbo,sio->sbi", g, net[layer])
                new.append([w - 1e-6 * dw for w, dw in zip(net, reversed(grads), strict=True)])
            return new, None

        ws, _ = jax.lax.scan(step, ws, None, length=steps)
        return sum(jnp.sum(w) for net in ws for w in net)

    # 2 * in * out a sample for each of a layer's three products, but the first layer's backward
    # product to its input (the observations), which backpropagation does not need
    flops = 2 * steps * seeds * rows * sum(3 * a * b for net in networks for a, b in net)
    flops -= 2 * steps * seeds * rows * sum(net[0][0] * net[0][1] for net in networks)
    return run, flops


def scanned_epochs(policy, hyper, updates: int):
    """``epochs(state, batch)``: ``updates`` PPO updates' epochs on the one batch, in a scan, each
    from the key the last left; returns ``(params, opt_state)``."""

    def epochs(state, batch):
        def one(carry, key):
            params, opt_state = carry
            params, opt_state, _ = ppo.update(policy, params, opt_state, batch, key, hyper.algo)
            return (params, opt_state), None

        return jax.lax.scan(one, (state.params, state.opt_state), jax.random.split(state.key, updates))[0]

    return epochs


def profile(env: str, seeds: int, updates: int, reps: int) -> dict:
    batch_size = SETTINGS["num_envs"] * SETTINGS["num_steps"]
    config = obsjax_config(env, batch_size * updates)  # rejax's update choices
    trainer = build_trainer(config)
    policy, hyper, algo = trainer.policy, trainer.hyper, config.algo_config
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    state = jax.jit(jax.vmap(trainer.init))(keys)

    def rollouts(state):  # ``updates`` rollouts, one after another
        def one(carry, key):
            return collect(policy, trainer.env, state.params["actor"], carry, key, hyper.env_params,
                           config.num_steps, config.stepping)  # fmt: skip

        runner, trajs = jax.lax.scan(one, state.runner, jax.random.split(state.key, updates))
        return runner, jax.tree.map(lambda x: x[-1], trajs)

    jrollouts, jepochs = jax.jit(jax.vmap(rollouts)), jax.jit(jax.vmap(scanned_epochs(policy, hyper, updates)))
    jbatch = jax.jit(jax.vmap(lambda st, tr: trainer.make_batch(st.params, tr, hyper)))
    _, traj = jrollouts(state)
    batch = jbatch(state, traj)
    per_update = {
        "rollout": _seconds(jrollouts, state, reps=reps) / updates,
        "batch": _seconds(jbatch, state, traj, reps=reps),  # one call: a scan of the same batch is hoisted
        "epochs": _seconds(jepochs, state, batch, reps=reps) / updates,
    }
    steps = algo.epochs * (batch_size // algo.minibatch)
    networks = network_shapes(state.params)
    run_products, flops = products_alone(networks, seeds, algo.minibatch, steps * updates)
    products_s = _seconds(jax.jit(run_products), jax.random.PRNGKey(1), reps=reps) / updates
    flops /= updates
    return {
        "env": env,
        "seeds": seeds,
        "layers": networks,
        "minibatch_steps": steps,
        "phase_ms": {k: 1e3 * v for k, v in per_update.items()},
        "products_ms": 1e3 * products_s,
        "products_gflop": flops / 1e9,
        "epochs_gflop_per_s": flops / per_update["epochs"] / 1e9,
        "products_gflop_per_s": flops / products_s / 1e9,
        "env_steps_per_s": seeds * batch_size / sum(per_update.values()),
    }


def markdown(results: dict) -> str:
    lines = [
        f"obsjax's PPO update at versus_rejax.py's settings ({SETTINGS['num_envs']} envs x {SETTINGS['num_steps']} "
        f"steps, {SETTINGS['epochs']} epochs of {SETTINGS['minibatches']} minibatches, 64x64 tanh actor and critic, "
        f"rejax's update choices); ms per update, each phase jitted on its own, best of the timed runs. "
        f"Machine: {results['machine']}.",
        "",
        "| env | seeds | " + " | ".join(PHASES) + " | epochs' products alone | products' share of the epochs "
        "| epochs' GFLOP/s (products counted) | products alone, GFLOP/s | env-steps/s (sum of phases) |",
        "|---|---|" + "---|" * (len(PHASES) + 5),
    ]  # fmt: skip
    for r in results["rows"]:
        total = sum(r["phase_ms"].values())
        cells = " | ".join(f"{r['phase_ms'][p]:.1f} ({100 * r['phase_ms'][p] / total:.0f}%)" for p in PHASES)
        share = r["products_ms"] / r["phase_ms"]["epochs"]
        lines.append(f"| {r['env']} | {r['seeds']} | {cells} | {r['products_ms']:.1f} | {100 * share:.0f}% | "
                     f"{r['epochs_gflop_per_s']:.1f} | {r['products_gflop_per_s']:.1f} | "
                     f"{r['env_steps_per_s']:,.0f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 16], help="seed counts to profile (vmapped)")
    parser.add_argument("--updates", type=int, default=8, help="updates' worth of calls in each timed run")
    parser.add_argument("--reps", type=int, default=3, help="timed runs per phase, after one warm-up; the best")
    parser.add_argument("--out", default="benchmarks/results/rejax", help="folder for ppo_profile.json and .md")
    args = parser.parse_args(argv)
    if any(s < 1 for s in args.seeds) or args.reps < 1 or args.updates < 1:
        parser.error("--seeds, --updates and --reps must be positive")
    rows = [profile(env, s, args.updates, args.reps) for env in args.envs for s in args.seeds]
    results = {"machine": summary(), "rows": rows}
    write(pathlib.Path(args.out), "ppo_profile", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
