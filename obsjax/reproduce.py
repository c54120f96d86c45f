"""Command line: ``python -m obsjax.reproduce --out DIR`` runs the paper's experiments in one command.

A thin entry point over ``obsjax.reproduction.reproduce`` (which describes the outputs): every
cell of Table 1 and A.4 with the paper's settings, Figures 1-10, resumable.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from obsjax import processes
from obsjax.agents.policy import HEADS
from obsjax.envs.random_bits import unroll_jax_threefry_on_cpu
from obsjax.paper import BUDGET
from obsjax.reproduction import BEYOND_PAPER, FULL, QUICK, cell_config, check_presets, parse_cells, reproduce
from obsjax.runs import RunFolderError, add_compilation_cache_flag, check_folder_path, enable_compilation_cache


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m obsjax.reproduce", description=__doc__.split("\n\n")[0].removeprefix("Command line: ")
    )
    parser.add_argument("--out", required=True, help="output folder (a rerun with the same folder resumes)")
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"a fast look: {QUICK['seeds']} seeds, {QUICK['total_timesteps']:,} env-steps, "
        f"{QUICK['episodes']} episodes",
    )
    parser.add_argument(
        "--cells", nargs="+", metavar="ENV[:SCENARIO]", help="only these cells (default: all of Table 1 and A.4)"
    )
    parser.add_argument("--seeds", type=int, help=f"seeds per cell (default {FULL['seeds']}; --quick {QUICK['seeds']})")
    parser.add_argument("--total-timesteps", type=int, help=f"env-steps per seed (default: per env, {BUDGET})")
    parser.add_argument("--episodes", type=int, help=f"evaluation episodes per seed (default {FULL['episodes']})")
    parser.add_argument("--seed", type=int, default=0, help="base seed")
    parser.add_argument(
        "--policy-heads",
        nargs="+",
        choices=HEADS,
        default=list(HEADS),
        help="action parametrisations: the first fills Table 1 and the figures; each other is trained too where it "
        "differs for a cell, and reported beside it (default: paper factored)",
    )
    parser.add_argument(
        "--beyond-paper",
        nargs="*",
        choices=list(BEYOND_PAPER),
        default=list(BEYOND_PAPER),
        metavar="PRESET",
        help="named presets beyond the paper, each also trained in the cells it names and reported beside the "
        "paper's settings: "
        + "; ".join(f"{p} ({', '.join(cells)})" for p, cells in BEYOND_PAPER.items())
        + " (default: all; none: give the flag alone)",
    )
    add_compilation_cache_flag(parser)
    processes.add_cpu_devices_flag(parser)
    args = parser.parse_args(argv)
    base = QUICK if args.quick else FULL
    seeds = args.seeds if args.seeds is not None else base["seeds"]
    problem = processes.check_cpu_devices(args.cpu_devices)
    if problem:
        parser.error(problem)
    try:  # before anything starts JAX's backend: every cell's seeds split over the devices
        processes.set_cpu_devices(args.cpu_devices, seeds, pipelines=True)  # the paper's TRPO: its update splits
    except RuntimeError as error:
        parser.error(str(error))
    episodes = args.episodes if args.episodes is not None else base["episodes"]
    steps = args.total_timesteps if args.total_timesteps is not None else base.get("total_timesteps")
    try:
        check_folder_path(args.out)
        cells = parse_cells(args.cells)
        presets = check_presets(args.beyond_paper)
        for c in cells:  # every bad setting fails here, before anything is compiled or written
            for head in args.policy_heads:
                for preset in ("paper", *presets):
                    cell_config(*c, seeds, BUDGET[c[0]] if steps is None else steps, episodes, args.seed, head, preset)
    except ValueError as error:
        parser.error(str(error))
    if processes.note():
        print(f"each cell's seeds split over{processes.note().removeprefix(',')} (--cpu-devices)", flush=True)
    enable_compilation_cache(args.compilation_cache, programs=True)  # a command: the code is what is on disk
    unroll_jax_threefry_on_cpu()  # a command: jax.random's hash unrolled (envs.random_bits)
    try:
        reproduce(
            pathlib.Path(args.out),
            cells,
            seeds,
            episodes,
            steps,
            args.seed,
            log=lambda s: print(s, flush=True),
            heads=tuple(dict.fromkeys(args.policy_heads)),
            presets=presets,
        )
    except KeyboardInterrupt:
        print(
            "\ninterrupted; finished cells and chunks are saved. Rerun the same command to continue.", file=sys.stderr
        )
        return 130
    except RunFolderError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
