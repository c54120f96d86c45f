"""The paper's figures: chosen noise level or skip frequency over the observation space.

``python -m obsjax.plot RUN_DIR`` reads ``RUN_DIR/bins.npz`` (written by ``python -m
obsjax.evaluate``) and writes PNGs to ``RUN_DIR/figures/``:

- ``*_1d.png`` (Figures 1, 3, 5, 7, 8): mean beta per sensor (Scenario A), or skip frequency
  (B and the other skip scenarios), against each single observation variable;
- ``*_2d.png`` (Figures 2, 4, 6, 9, 10): heat maps over every pair of variables, one row per
  sensor's beta (A) or one row of skip frequency, never-visited cells in pink as in the paper.

Both are drawn binned by what the agent observed (the paper's choice) and by the true state.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

UNITS = {"theta": "rad", "theta_dot": "rad/s", "x": "m", "x_dot": "m/s", "velocity": "per step", "position": "",
         "height": "", "sign": ""}
BASES = ("observed", "true")


def _label(name: str) -> str:
    unit = UNITS.get(name, "")
    return f"{name} [{unit}]" if unit else name


def _quantity(scenario: str) -> tuple[str, str]:
    return ("beta", "mean noise level beta") if scenario in ("A", "fixed-beta") else ("skip", "skip frequency")


def plot_1d(means: dict, edges: list[np.ndarray], names, scenario: str, title: str):
    import matplotlib.pyplot as plt

    key, ylabel = _quantity(scenario)
    n = len(names)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), constrained_layout=True, squeeze=False)
    data = means[f"{key}1"]  # (n_vars, B, n_sensors)
    sensors = range(data.shape[-1]) if scenario in ("A", "component-skip") else [0]
    for v, ax in enumerate(axes[0]):
        centers = 0.5 * (edges[v][1:] + edges[v][:-1])
        for j in sensors:
            label = f"{key} of {names[j]}" if len(sensors) > 1 else ylabel
            ax.plot(centers, data[v, :, j], marker="o", ms=3, label=label)
        ax.set_xlabel(_label(names[v]))
        ax.set_ylabel(ylabel)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def plot_2d(means: dict, edges: list[np.ndarray], names, pairs, scenario: str, title: str):
    import matplotlib.pyplot as plt

    key, label = _quantity(scenario)
    data = means[f"{key}2"]  # (P, B, B, n_sensors)
    rows = list(range(data.shape[-1])) if scenario in ("A", "component-skip") else [0]
    cmap = plt.get_cmap("viridis").with_extremes(bad="pink")  # never visited, as in the paper
    fig, axes = plt.subplots(len(rows), len(pairs), figsize=(max(3.8 * len(pairs), 5.0), 3.3 * len(rows) + 0.6),
                             constrained_layout=True, squeeze=False)
    for r, j in enumerate(rows):
        for p, (a, b) in enumerate(pairs):
            ax = axes[r][p]
            grid = np.ma.masked_invalid(data[p, :, :, j].T)  # rows: variable b, columns: variable a
            im = ax.pcolormesh(edges[a], edges[b], grid, cmap=cmap, vmin=0.0, vmax=1.0)
            ax.set_xlabel(_label(names[a]))
            ax.set_ylabel(_label(names[b]))
            ax.set_facecolor("pink")
            if len(rows) > 1:
                ax.set_title(f"{key} of {names[j]}", fontsize=9)
        fig.colorbar(im, ax=axes[r][-1], label=label)
    fig.suptitle(title + " (pink: never visited)", fontsize=10)
    return fig


def plot_run(run_dir: str | pathlib.Path, seed: int = 0, out: str | pathlib.Path | None = None,
             note: str = "") -> list[pathlib.Path]:
    """Write the run's figures (to ``out``, default ``RUN_DIR/figures``); returns their paths.

    ``note`` is added to the titles after the seed (e.g. "best of 5 by task return")."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = pathlib.Path(run_dir)
    path = run_dir / "bins.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: run `python -m obsjax.evaluate {run_dir}` first")
    data = np.load(path, allow_pickle=False)
    meta = json.loads(str(data["meta"]))
    names, scenario, env = meta["sensors"], meta["scenario"], meta["env"]
    if scenario == "none":
        raise ValueError("scenario 'none' chooses no observation accuracy: there is nothing to plot")
    edges = [np.asarray(e) for e in meta["edges"]]
    pairs = [tuple(p) for p in meta["pairs"]]
    seeds = data["observed_beta1"].shape[0]
    if not 0 <= seed < seeds:
        raise IndexError(f"seed {seed} out of range: the run has seeds 0-{seeds - 1}")
    out = pathlib.Path(out) if out is not None else run_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for basis in BASES:
        means = {k: data[f"{basis}_{k}"][seed] for k in ("beta1", "skip1", "beta2", "skip2")}
        by = "what the agent observed" if basis == "observed" else "the true state"
        title = f"{env}, scenario {scenario}, seed {seed}{f' ({note})' if note else ''}\nbinned by {by}"
        for kind, fig in (("1d", plot_1d(means, edges, names, scenario, title)),
                          ("2d", plot_2d(means, edges, names, pairs, scenario, title))):
            target = out / f"{basis}_{kind}.png"
            fig.savefig(target, dpi=100)
            plt.close(fig)
            written.append(target)
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m obsjax.plot", description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="a run folder evaluated by python -m obsjax.evaluate")
    parser.add_argument("--seed", type=int, default=0, help="which seed's statistics to draw")
    args = parser.parse_args(argv)
    try:
        for path in plot_run(args.run_dir, args.seed):
            print(path)
    except (FileNotFoundError, ValueError, IndexError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
