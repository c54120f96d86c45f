"""Command line: ``python -m obsjax.plot RUN_DIR`` draws the paper-style figures of an evaluated run.

A thin entry point over ``obsjax.figures.plot_run``: reads ``RUN_DIR/bins.npz`` (written by
``python -m obsjax.evaluate`` or at the end of training) and writes ``RUN_DIR/figures/*.png``,
binned by what the agent observed and by the true state.
"""

from __future__ import annotations

import argparse
import sys

from obsjax.figures import plot_run


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m obsjax.plot", description=__doc__.split("\n\n")[0].removeprefix("Command line: ")
    )
    parser.add_argument("run_dir", help="a run folder evaluated by python -m obsjax.evaluate")
    parser.add_argument("--seed", type=int, default=0, help="which seed's statistics to draw")
    args = parser.parse_args(argv)
    try:
        for path in plot_run(args.run_dir, args.seed):
            print(path)
    except (FileNotFoundError, ValueError, IndexError) as error:  # RunFolderError is a ValueError
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
