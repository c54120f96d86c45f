"""Command line: ``python -m obsjax.evaluate RUN_DIR`` evaluates a trained run, with binned statistics.

A thin entry point over ``obsjax.runs.load_run`` and ``obsjax.runs.evaluate_run``: loads the
run's checkpoint and plays ``--episodes`` episodes per seed (default: the run's ``eval_episodes``,
1000 as in the paper) in one jitted call each (``obsjax.evaluation``). Writes

    eval.json   task return mean/std (Table 1), shaped return, observation fraction (overall and
                per sensor), mean beta per sensor, episode length, per seed and over seeds;
    bins.npz    mean beta and skip frequency per bin of each sensor reading (1-D) and pair of
                readings (2-D), binned by what the agent observed and by the true state
                (``obsjax.binning``; never-visited bins NaN), for ``python -m obsjax.plot``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from obsjax.agents.acting import POLICY_MODES
from obsjax.envs.random_bits import unroll_jax_threefry_on_cpu
from obsjax.runs import (
    FolderLock,
    RunFolderError,
    add_compilation_cache_flag,
    enable_compilation_cache,
    evaluate_run,
    is_run,
    load_run,
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m obsjax.evaluate", description=__doc__.split("\n\n")[0].removeprefix("Command line: ")
    )
    parser.add_argument("run_dir", help="a run folder written by python -m obsjax.train")
    parser.add_argument("--episodes", type=int, help="episodes per seed (default: the run's eval_episodes)")
    parser.add_argument(
        "--mode",
        choices=POLICY_MODES,
        default="stochastic",
        help="stochastic (stable-baselines' predict default, the paper's), deterministic (each part's mode), "
        "deterministic-control (the control's mode, the decision sampled) or deterministic-decision",
    )
    parser.add_argument("--bins", type=int, default=20, help="bins per observation variable")
    add_compilation_cache_flag(parser)
    args = parser.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if args.bins < 1:
        parser.error("--bins must be >= 1")
    run_dir = pathlib.Path(args.run_dir)
    if not is_run(run_dir):
        parser.error(f"{run_dir}: no config.json and checkpoint.msgpack there (not a run folder)")
    enable_compilation_cache(args.compilation_cache)
    unroll_jax_threefry_on_cpu()  # a command: jax.random's hash unrolled (envs.random_bits)
    try:
        with FolderLock(run_dir):  # not while a training process writes it
            _, trainer, state = load_run(run_dir)
            evaluate_run(
                trainer, state, run_dir, args.mode, args.episodes, args.bins, log=lambda s: print(s, flush=True)
            )
    except RunFolderError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
