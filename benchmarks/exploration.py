"""How often a freshly initialised policy's episodes reach Mountain Car's goal, per exploration.

    python benchmarks/exploration.py [--scenarios none A B] [--rhos 0.5 0.8 0.9 0.95 0.98 0.99]
        [--inits 8] [--episodes 1000]

Each row is the paper's agent (its head, Table 3's network) at initialisation, before any update,
evaluated stochastically as it explores in training's first batch: with white noise (the paper's)
and with AR(1) noise of each ``--rhos`` (``--exploration ar1``, the control's draws correlated).
An initialised actor's mean is near 0 (its output layer is scaled by 0.01), so what reaches the
goal is the exploration noise alone. Each of ``--inits`` initialisations runs ``--episodes``
episodes; an episode reaches the goal when it ends before the time limit. Writes
``exploration.json`` and ``exploration.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.experiment import check_buildable  # noqa: E402

ENV = "MountainCarContinuous-v0"


def goal_rates(scenario: str, changes: dict, inits: int, episodes: int, env: str = ENV) -> list[float]:
    """The share of ``episodes`` that reach the goal, for each of ``inits`` fresh policies."""
    import jax

    from obsjax.evaluation import make_evaluate
    from obsjax.experiment import build_trainer

    config = TrainConfig.create(env=env, scenario=scenario, policy_head="paper", **changes).validate()
    trainer = build_trainer(config)
    evaluate = jax.jit(make_evaluate(trainer.env, trainer.policy, episodes))
    limit = trainer.env.default_params.env_params.max_steps_in_episode
    rates = []
    for i in range(inits):
        params = trainer.policy.init(jax.random.fold_in(jax.random.PRNGKey(100), i))
        stats = evaluate(params["actor"], jax.random.PRNGKey(i), trainer.hyper.env_params)
        rates.append(float((np.asarray(stats.length) < limit).mean()))
    return rates


def markdown(results: dict) -> str:
    lines = [
        f"Episodes of a fresh policy that reach {results['env']}'s goal ({results['inits']} initialisations x "
        f"{results['episodes']} episodes each; the paper's agent, stochastic). Machine: {results['machine']}.",
        "",
        "| scenario | exploration | reach the goal (mean) | per initialisation |",
        "|---|---|---|---|",
    ]
    for row in results["rows"]:
        per = " ".join(f"{r:.3f}" for r in row["rates"])
        lines.append(f"| {row['scenario']} | {row['exploration']} | {np.mean(row['rates']):.1%} | {per} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["none", "A", "B"], help="Mountain Car scenarios")
    parser.add_argument("--rhos", nargs="*", type=float, default=[0.5, 0.8, 0.9, 0.95, 0.98, 0.99],
                        help="AR(1) correlations measured beside white noise")  # fmt: skip
    parser.add_argument("--inits", type=int, default=8, help="fresh policies per row")
    parser.add_argument("--episodes", type=int, default=1000, help="episodes per fresh policy")
    parser.add_argument("--out", default="benchmarks/results/mountain_car", help="folder for the JSON and markdown")
    args = parser.parse_args(argv)
    for scenario in args.scenarios:  # bad input fails before anything runs (the policy's own checks)
        for rho in [None, *args.rhos]:
            changes = {} if rho is None else {"exploration": "ar1", "ar1_rho": rho}
            try:
                check_buildable(TrainConfig.create(env=ENV, scenario=scenario, policy_head="paper", **changes))
            except ValueError as error:
                parser.error(f"--scenarios {scenario}{'' if rho is None else f' --rhos {rho}'}: {error}")
    rows = []
    t0 = time.perf_counter()
    for scenario in args.scenarios:
        for rho in [None, *args.rhos]:
            changes = {} if rho is None else {"exploration": "ar1", "ar1_rho": rho}
            name = "white (the paper)" if rho is None else f"ar1, rho {rho:g}"
            rates = goal_rates(scenario, changes, args.inits, args.episodes)
            rows.append({"scenario": scenario, "exploration": name, "rates": rates})
            print(f"{scenario:5s} {name:18s} {np.mean(rates):6.1%}", flush=True)
    results = {"machine": summary(), "env": ENV, "inits": args.inits, "episodes": args.episodes, "rows": rows,
               "seconds": time.perf_counter() - t0}  # fmt: skip
    write(pathlib.Path(args.out), "exploration", results, markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
