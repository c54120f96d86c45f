"""The paper's figures: chosen noise level or skip frequency over the observation space.

``plot_run(RUN_DIR)`` (the library behind ``python -m obsjax.plot``) reads ``RUN_DIR/bins.npz``
(written by ``obsjax.runs.evaluate_run``) and writes PNGs to ``RUN_DIR/figures/``:

- ``*_1d.png`` (Figures 1, 3, 5, 7, 8): what the scenario declares it shows (``Scenario.shows``):
  mean beta (Scenario A, fixed-beta) or skip frequency (B and the other skip scenarios), per
  sensor where it declares ``per_sensor``, against each single observation variable;
- ``*_2d.png`` (Figures 2, 4, 6, 9, 10): heat maps over every pair of variables, one row per
  sensor (``per_sensor``) or one row, never-visited cells in pink as in the paper.

Both are drawn binned by what the agent observed (the paper's choice) and by the true state.

``plot_learning_curves(RUN_DIR)`` draws ``RUN_DIR/metrics.csv`` into ``learning_curves.png``: task
return, shaped return, what the scenario chooses (observation fraction, or mean beta over
sensors) and the KL of each update against env-steps, each seed thin and the mean over seeds thick.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from obsjax.observation.scenarios import get_scenario
from obsjax.runs import BINS, METRICS, RunFolderError, newer_than, read_metrics, save_figure

UNITS = {
    "theta": "rad",
    "theta_dot": "rad/s",
    "x": "m",
    "x_dot": "m/s",
    "velocity": "per step",
    "position": "",
    "height": "",
    "sign": "",
}
BASES = ("observed", "true")


def _label(name: str) -> str:
    unit = UNITS.get(name, "")
    return f"{name} [{unit}]" if unit else name


QUANTITIES = {"beta": "mean noise level beta", "skip": "skip frequency"}


class NothingToPlot(ValueError):
    """The run's scenario chooses no observation accuracy, so there is no map of it to draw."""


def plot_1d(means: dict, edges: list[np.ndarray], names, shows: str, per_sensor: bool, title: str):
    """Mean beta or skip frequency (``shows``) against each single variable; a curve per sensor if ``per_sensor``."""
    import matplotlib.pyplot as plt

    key, ylabel = shows, QUANTITIES[shows]
    n = len(names)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), constrained_layout=True, squeeze=False)
    data = means[f"{key}1"]  # (n_vars, B, n_sensors)
    sensors = range(data.shape[-1]) if per_sensor else [0]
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


def plot_2d(means: dict, edges: list[np.ndarray], names, pairs, shows: str, per_sensor: bool, title: str):
    """Heat maps of ``shows`` over every pair of variables; a row per sensor if ``per_sensor``."""
    import matplotlib.pyplot as plt

    key, label = shows, QUANTITIES[shows]
    data = means[f"{key}2"]  # (P, B, B, n_sensors)
    rows = list(range(data.shape[-1])) if per_sensor else [0]
    cmap = plt.get_cmap("viridis").with_extremes(bad="pink")  # never visited, as in the paper
    fig, axes = plt.subplots(
        len(rows),
        len(pairs),
        figsize=(max(3.8 * len(pairs), 5.0), 3.3 * len(rows) + 0.6),
        constrained_layout=True,
        squeeze=False,
    )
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


def plot_run(
    run_dir: str | pathlib.Path, seed: int = 0, out: str | pathlib.Path | None = None, note: str = ""
) -> list[pathlib.Path]:
    """Write the run's figures (to ``out``, default ``RUN_DIR/figures``); returns their paths.

    ``note`` is added to the titles after the seed (e.g. "best of 5 by task return")."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = pathlib.Path(run_dir)
    path = run_dir / BINS
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: run `python -m obsjax.evaluate {run_dir}` first")
    try:
        data = dict(np.load(path, allow_pickle=False))
        meta = json.loads(str(data["meta"]))
        names, scenario, env = meta["sensors"], meta["scenario"], meta["env"]
        edges = [np.asarray(e) for e in meta["edges"]]
        pairs = [tuple(p) for p in meta["pairs"]]
        seeds = data["observed_beta1"].shape[0]
    except Exception as error:  # numpy and zipfile raise many kinds on truncated or garbage files
        raise RunFolderError(f"{path}: corrupt or incomplete ({type(error).__name__})") from None
    if "shows" not in meta:  # written before scenarios declared it: ask the scenario of that name
        declared = get_scenario(scenario)
        meta.update(shows=declared.shows, per_sensor=declared.per_sensor, chooses_accuracy=declared.chooses_accuracy)
    if not meta["chooses_accuracy"]:
        raise NothingToPlot(f"scenario {scenario!r} chooses no observation accuracy: there is nothing to plot")
    shows, per_sensor = meta["shows"], meta["per_sensor"]
    if not 0 <= seed < seeds:
        raise IndexError(f"seed {seed} out of range: the run has seeds 0-{seeds - 1}")
    out = pathlib.Path(out) if out is not None else run_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for basis in BASES:
        means = {k: data[f"{basis}_{k}"][seed] for k in ("beta1", "skip1", "beta2", "skip2")}
        by = "what the agent observed" if basis == "observed" else "the true state"
        title = f"{env}, scenario {scenario}, seed {seed}{f' ({note})' if note else ''}\nbinned by {by}"
        for kind, fig in (
            ("1d", plot_1d(means, edges, names, shows, per_sensor, title)),
            ("2d", plot_2d(means, edges, names, pairs, shows, per_sensor, title)),
        ):
            target = out / f"{basis}_{kind}.png"
            save_figure(fig, target, dpi=100)
            plt.close(fig)
            written.append(target)
    return written


def plot_learning_curves(run_dir: str | pathlib.Path, out: str | pathlib.Path | None = None) -> pathlib.Path:
    """``learning_curves.png`` (in ``out``, default ``RUN_DIR/figures``) from ``RUN_DIR/metrics.csv``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = pathlib.Path(run_dir)
    path = run_dir / METRICS
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: nothing was trained in {run_dir}")
    rows = read_metrics(path)
    if not rows:
        raise RunFolderError(f"{path}: no updates recorded yet")
    betas = [k for k in rows[0] if k.startswith("mean_beta_")]
    try:  # what the scenario chooses: a noise level (mean beta) or whether to sample (observation fraction)
        if (run_dir / "config.json").exists():
            scenario = json.loads((run_dir / "config.json").read_text())["scenario"]
        else:  # a sweep family's folder
            scenario = json.loads((run_dir / "grid.json").read_text())["config"]["scenario"]
        shows = get_scenario(scenario).shows
    except (OSError, ValueError, KeyError):
        shows = "skip"
    choice = ("mean_beta", "mean beta (over sensors)") if shows == "beta" else ("obs_fraction", "observation fraction")
    panels = [
        ("task_return", "task return (last 100 episodes)"),
        ("shaped_return", "shaped return (task return - observation cost)"),
        choice,
        ("kl", "KL of the update"),
    ]

    # a sweep family's rows name each agent's setting (kappa, schedule): a colour and a mean per setting
    def setting(r):
        if "kappa" not in r:
            return ""
        schedule = float(r.get("schedule", "nan"))
        return f"kappa {float(r['kappa']):g}" + (f", schedule {schedule:g}" if not np.isnan(schedule) else "")

    groups: dict[str, dict[int, list[dict]]] = {}
    for r in rows:
        groups.setdefault(setting(r), {}).setdefault(int(r["seed"]), []).append(r)
    for by_seed in groups.values():
        for seed in by_seed:
            by_seed[seed].sort(key=lambda r: int(r["update"]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.0 * len(panels), 3.3), constrained_layout=True)
    for ax, (key, label) in zip(axes, panels):
        for colour, (name, by_seed) in enumerate(groups.items()):
            curves = []
            for mine in by_seed.values():
                x = np.array([float(r["env_steps"]) for r in mine])
                if key == "mean_beta":
                    y = np.array([np.mean([float(r[b]) for b in betas]) if betas else np.nan for r in mine])
                else:
                    y = np.array([float(r[key]) for r in mine])
                ax.plot(x, y, lw=0.6, alpha=0.45, color=f"C{colour % 10}")
                curves.append((x, y))
            length = min(len(x) for x, _ in curves)
            if length:
                with np.errstate(all="ignore"):  # (NaN before a seed's first finished episode)
                    mean = np.nanmean(np.stack([y[:length] for _, y in curves]), axis=0)
                what = f"mean of {len(by_seed)} seed(s)"
                ax.plot(curves[0][0][:length], mean, lw=2.2, color=f"C{colour % 10}",
                        label=f"{name}: {what}" if name else what)  # fmt: skip
        ax.set_xlabel("env-steps")
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
        if key == "kl":
            ax.set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{run_dir.name}: learning curves (each seed thin, the mean thick)", fontsize=10)
    target = (pathlib.Path(out) if out is not None else run_dir / "figures") / "learning_curves.png"
    target.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, target, dpi=100)
    plt.close(fig)
    return target


def refresh_learning_curves(run_dir: str | pathlib.Path) -> pathlib.Path:
    """``plot_learning_curves(run_dir)`` unless its figure is already newer than metrics.csv (a rerun
    that trained nothing draws nothing)."""
    target = pathlib.Path(run_dir) / "figures" / "learning_curves.png"
    if newer_than([target], pathlib.Path(run_dir) / METRICS):
        return target
    return plot_learning_curves(run_dir)
