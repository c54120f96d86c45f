"""What the benchmark parts share: their files (``write``) and a command line (``main``)."""

from __future__ import annotations

import argparse
import json
import pathlib


def write(out: pathlib.Path, stem: str, results: dict, markdown, plot=None, figure: str | None = None) -> None:
    """``out/<stem>.json``, ``out/<stem>.md`` (``markdown(results)``) and, given a ``plot``,
    ``out/figures/<figure>``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.json").write_text(json.dumps(results, indent=2))
    (out / f"{stem}.md").write_text(markdown(results))
    if plot is not None and figure is not None:
        plot(results, out / "figures" / figure)


def main(argv, doc: str, quick_help: str, envs, run, write_results, markdown) -> dict:
    """``--quick``, ``--out`` and ``--envs``; run the part, write its files, print its table."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--out", default="benchmarks/results", help="folder for JSON, markdown and the plot")
    parser.add_argument("--envs", nargs="*", choices=envs)
    args = parser.parse_args(argv)
    results = run(args.quick, args.envs, log=lambda s: print(s, flush=True))
    write_results(results, pathlib.Path(args.out))
    print(markdown(results))
    return results
