"""Where a TRPO update's time goes, phase by phase, at the paper's batch (1 seed and 16 vmapped).

    python benchmarks/update_profile.py [--env CartPole-v1] [--scenario B] [--seeds 1 16] [--reps 20]

One update of ``obsjax.agents.trainer`` is four phases; each is jitted on its own (vmapped over
seeds) and timed after a warm-up, on the same state and batch:

    rollout      ``acting.collect``: timesteps_per_batch env-steps with sampled actions
    batch        ``Trainer.make_batch``: the critic's values and GAE
    policy step  ``trpo.policy_step``: gradient, conjugate gradient on Fisher-vector products, line search
    value fit    ``trpo.value_step``: Adam over minibatches for vf_iters epochs

and the whole update (one jitted ``Trainer.update``) beside them: the phases' sum against it
says how much XLA gains by fusing them. Writes ``profile.json`` and ``profile.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.agents.acting import collect  # noqa: E402
from obsjax.agents.trpo import policy_step, value_step  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

PHASES = ("rollout", "batch", "policy step", "value fit")


def _time(f, *args, reps: int) -> float:
    """Seconds per call of the jitted ``f`` after one warm-up call."""
    jax.block_until_ready(f(*args))
    t0 = time.perf_counter()
    for _ in range(reps):
        jax.block_until_ready(f(*args))
    return (time.perf_counter() - t0) / reps


def profile(env: str, scenario: str, seeds: int, reps: int) -> dict:
    config = TrainConfig.create(env=env, scenario=scenario, seeds=seeds).validate()
    trainer = build_trainer(config)
    policy, hyper, algo = trainer.policy, trainer.hyper, config.algo_config
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    state = jax.jit(jax.vmap(trainer.init))(keys)

    def rollout(state):
        return collect(policy, trainer.env, state.params["actor"], state.runner, state.key, hyper.env_params,
                       config.num_steps)  # fmt: skip

    def batch_of(state, traj):
        return trainer.make_batch(state.params, traj, hyper)

    def policy_update(state, batch):
        return policy_step(policy, state.params["actor"], batch, hyper.algo, cg_iters=algo.cg_iters,
                           fvp_subsample=algo.fvp_subsample, tries=algo.linesearch_tries,
                           early_exit=algo.linesearch_early_exit)[0]  # fmt: skip

    def value_fit(state, batch):
        return value_step(policy, state.params["critic"], state.opt_state, batch, state.key, hyper.algo.vf_stepsize,
                          epochs=algo.vf_iters, minibatch=algo.vf_minibatch)[0]  # fmt: skip

    jrollout, jbatch = jax.jit(jax.vmap(rollout)), jax.jit(jax.vmap(batch_of))
    jpolicy, jvalue = jax.jit(jax.vmap(policy_update)), jax.jit(jax.vmap(value_fit))
    jupdate = jax.jit(jax.vmap(lambda s: trainer.update(s)[0]))
    _, traj = jrollout(state)
    batch = jbatch(state, traj)
    seconds = {
        "rollout": _time(jrollout, state, reps=reps),
        "batch": _time(jbatch, state, traj, reps=reps),
        "policy step": _time(jpolicy, state, batch, reps=reps),
        "value fit": _time(jvalue, state, batch, reps=reps),
    }
    update_s = _time(jupdate, state, reps=reps)
    steps = config.timesteps_per_batch * seeds
    return {
        "env": env,
        "scenario": scenario,
        "seeds": seeds,
        "timesteps_per_batch": config.timesteps_per_batch,
        "phase_ms": {k: 1e3 * v for k, v in seconds.items()},
        "update_ms": 1e3 * update_s,
        "env_steps_per_s": steps / update_s,
    }


def markdown(results: dict) -> str:
    lines = [
        f"Where a TRPO update's time goes (Table 3, {results['rows'][0]['timesteps_per_batch']}-step batch; "
        f"ms per update, each phase jitted on its own). Machine: {results['machine']}.",
        "",
        "| env | scenario | seeds | "
        + " | ".join(PHASES)
        + " | sum of phases | whole update (one jit) | env-steps/s |",
        "|---|---|---|" + "---|" * (len(PHASES) + 3),
    ]
    for r in results["rows"]:
        total = sum(r["phase_ms"].values())
        cells = " | ".join(f"{r['phase_ms'][p]:.1f} ({100 * r['phase_ms'][p] / total:.0f}%)" for p in PHASES)
        lines.append(f"| {r['env']} | {r['scenario']} | {r['seeds']} | {cells} | {total:.1f} | {r['update_ms']:.1f} | "
                     f"{r['env_steps_per_s']:,.0f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--scenario", default="B")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 16], help="seed counts to profile (vmapped)")
    parser.add_argument("--reps", type=int, default=20, help="timed calls per phase, after one warm-up")
    parser.add_argument("--out", default="benchmarks/results", help="folder for profile.json and profile.md")
    args = parser.parse_args(argv)
    if any(s < 1 for s in args.seeds) or args.reps < 1:
        parser.error("--seeds and --reps must be positive")
    rows = [profile(args.env, args.scenario, s, args.reps) for s in args.seeds]
    results = {"machine": summary(), "rows": rows}
    out = pathlib.Path(args.out)
    write(out, "profile", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
