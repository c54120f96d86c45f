"""``python -m obsjax.evaluate RUN_DIR``: evaluate a trained run, with binned observation statistics.

Loads the run's checkpoint and plays ``--episodes`` episodes per seed (default: the run's
``eval_episodes``, 1000 as in the paper) in one jitted call each. Writes

    eval.json   task return mean/std (Table 1), shaped return, observation fraction (overall and
                per sensor), mean beta per sensor, episode length, per seed and over seeds;
    bins.npz    mean beta and skip frequency per bin of each sensor reading (1-D) and pair of
                readings (2-D), binned by what the agent observed and by the true state
                (``obsjax.binning``; never-visited bins NaN), for ``python -m obsjax.plot``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax
import numpy as np

from obsjax import binning
from obsjax.evaluation import POLICY_MODES, make_evaluate, summarize
from obsjax.observation import PRESETS


def evaluation_key(seed: int, i: int) -> jax.Array:
    """The evaluation key of agent ``i`` of a run with base ``seed``: apart from every training key."""
    return jax.random.fold_in(jax.random.PRNGKey(seed + 1_000_003), i)


def default_spec(trainer, num_bins: int = 20) -> binning.BinSpec:
    """Bins over the paper's ranges of each sensor (``PRESETS``), else the finite observation bounds."""
    preset = PRESETS.get(trainer.config.env)
    if preset is not None:
        return binning.make_spec(preset.sensor_ranges, num_bins)
    space = trainer.env.observation_space(trainer.hyper.env_params)
    return binning.make_spec(list(zip(np.asarray(space.low), np.asarray(space.high))), num_bins)


def evaluate_run(trainer, state, out: pathlib.Path, mode: str = "stochastic", episodes: int | None = None,
                 num_bins: int = 20, log=print) -> dict:
    """Evaluate every seed of a trained state; write ``eval.json`` and ``bins.npz`` into ``out``."""
    config = trainer.config
    episodes = episodes or config.eval_episodes
    spec = default_spec(trainer, num_bins)
    names = list(trainer.env.sensors.names)
    evaluate = make_evaluate(trainer.env, trainer.policy, episodes, mode, bins=spec)
    per_seed, bins = [], {b: [] for b in ("observed", "true")}
    t0 = time.perf_counter()
    for s in range(config.seeds):
        actor = jax.tree.map(lambda x: x[s], state.params["actor"])
        key = evaluation_key(config.seed, s)
        result = evaluate(actor, key, trainer.hyper.env_params)
        per_seed.append(summarize(result.stats, names, mode, seed=s))
        bins["observed"].append(binning.means(result.observed_bins))
        bins["true"].append(binning.means(result.true_bins))
    means = np.array([r["task_return_mean"] for r in per_seed])
    summary = {
        "env": config.env,
        "scenario": config.scenario,
        "algo": config.algo,
        "episodes": episodes,
        "policy_mode": mode,
        "task_return_mean": float(means.mean()),
        "task_return_std_over_seeds": float(means.std()),
        "observation_fraction": float(np.mean([r["observation_fraction"] for r in per_seed])),
        "seeds": per_seed,
    }
    out = pathlib.Path(out)
    (out / "eval.json").write_text(json.dumps(summary, indent=2))
    arrays = {f"{basis}_{k}": np.stack([m[k] for m in ms]) for basis, ms in bins.items() for k in ms[0]}
    meta = {"env": config.env, "scenario": config.scenario, "sensors": names, "policy_mode": mode, "episodes": episodes,
            "edges": [spec.edges(i).tolist() for i in range(spec.n)], "pairs": [list(p) for p in spec.pairs]}
    np.savez_compressed(out / "bins.npz", meta=np.array(json.dumps(meta)), **arrays)
    spread = (f"+- {summary['task_return_std_over_seeds']:.2f} over seeds" if config.seeds > 1
              else f"(std {per_seed[0]['task_return_std']:.2f} over episodes)")
    log(
        f"evaluation ({episodes} episodes x {config.seeds} seed(s), {mode}, {time.perf_counter() - t0:.1f} s): "
        f"task return {summary['task_return_mean']:.2f} {spread}, "
        f"observation fraction {summary['observation_fraction']:.3f}"
    )
    return summary


def main(argv=None) -> int:
    from obsjax.train import load_run

    parser = argparse.ArgumentParser(prog="python -m obsjax.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="a run folder written by python -m obsjax.train")
    parser.add_argument("--episodes", type=int, help="episodes per seed (default: the run's eval_episodes)")
    parser.add_argument("--mode", choices=POLICY_MODES, default="stochastic",
                        help="stochastic (stable-baselines' predict default, the paper's) or deterministic")
    parser.add_argument("--bins", type=int, default=20, help="bins per observation variable")
    args = parser.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if args.bins < 1:
        parser.error("--bins must be >= 1")
    try:
        _, trainer, state = load_run(args.run_dir)
    except (FileNotFoundError, ValueError) as error:
        parser.error(str(error))
    evaluate_run(trainer, state, pathlib.Path(args.run_dir), args.mode, args.episodes, args.bins,
                 log=lambda s: print(s, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
