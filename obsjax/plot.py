"""Command line: ``python -m obsjax.plot RUN_DIR`` draws the paper-style figures of an evaluated run.

A thin entry point over ``obsjax.figures``: ``plot_learning_curves`` draws ``RUN_DIR/metrics.csv``
(``figures/learning_curves.png``), and ``plot_run`` reads ``RUN_DIR/bins.npz`` (written by
``python -m obsjax.evaluate`` or at the end of training) and writes ``RUN_DIR/figures/*.png``,
binned by what the agent observed and by the true state (for a scenario that chooses accuracy).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from obsjax.figures import NothingToPlot, plot_learning_curves, plot_run
from obsjax.runs import METRICS


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m obsjax.plot", description=__doc__.split("\n\n")[0].removeprefix("Command line: ")
    )
    parser.add_argument("run_dir", help="a run folder evaluated by python -m obsjax.evaluate")
    parser.add_argument("--seed", type=int, default=0, help="which seed's statistics to draw")
    args = parser.parse_args(argv)
    curves = (pathlib.Path(args.run_dir) / METRICS).exists()
    try:  # the binned figures first: a corrupt bins.npz is refused before anything is written
        for path in plot_run(args.run_dir, args.seed):
            print(path)
    except (NothingToPlot, FileNotFoundError) as error:  # nothing to map, or not evaluated yet: the curves still
        print(f"{'note' if curves else 'error'}: {error}", file=sys.stderr)
        if not curves:
            return 2
    except (ValueError, IndexError) as error:  # RunFolderError is a ValueError
        print(f"error: {error}", file=sys.stderr)
        return 2
    if curves:
        try:
            print(plot_learning_curves(args.run_dir))
        except ValueError as error:  # a metrics.csv that cannot be read
            print(f"error: {error}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
