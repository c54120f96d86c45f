"""The paper's qualitative findings (Section 4 and A.4), checked on a reproduction's numbers.

Each finding is a sentence of the paper and a measurement that decides it: a region of the
observation space against another (lower by more than ``MARGIN``, 10%, to count), read from a
cell's binned statistics (``bins.npz``: per-bin mean beta or skip frequency and visits, per seed),
or a cell's summary. ``check_findings(cells, folder)`` measures every finding whose cells were
reproduced, by what the agent observed and by the true state, and returns one record per finding:
the claim, the numbers, whether it holds.
``obsjax.reproduction`` writes them into results.md and results.json.

Which seeds: every seed of the cell, pooled (visits add, means are weighted by visits); for a
cell with a success threshold (Mountain Car) the seeds that succeeded, since a seed that never
reaches the goal never visits the region the paper describes. *Choice*: the paper shows one agent
per figure; pooling over seeds makes the check a property of the agent, not of one seed.
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Callable
from typing import Any

import numpy as np

from obsjax.runs import BINS

BASES = ("observed", "true")
# a region "has the lower value" only by this relative margin: a difference of a few percent is no
# structure (Mountain Car A's kappa of 5e-6 leaves beta nearly uniform, e.g. 0.382 against 0.386)
MARGIN = 0.1


def lower(first: float, second: float) -> bool:
    """``first`` below ``second`` by more than ``MARGIN`` of ``second``."""
    return first < (1.0 - MARGIN) * second


def pooled(data: dict[str, np.ndarray], basis: str, seeds: list[int], kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(visits (n, B), mean (n, B, m)) of the 1-D bins of ``seeds`` pooled; ``kind`` is beta or skip."""
    visits = data[f"{basis}_visits1"][seeds]  # (S, n, B)
    means = np.nan_to_num(data[f"{basis}_{kind}1"][seeds])  # (S, n, B, m)
    total = visits.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total, (visits[..., None] * means).sum(0) / total[..., None]


def region_mean(visits: np.ndarray, mean: np.ndarray, edges: np.ndarray, inside: Callable, sensors: list[int]) -> float:
    """The visit-weighted mean over the bins of one variable whose centres satisfy ``inside``,
    averaged over ``sensors``; NaN where the region was never visited."""
    centres = (edges[:-1] + edges[1:]) / 2
    chosen = inside(centres) & (visits > 0)
    if not chosen.any():
        return float("nan")
    values = mean[chosen][:, sensors].mean(axis=1)
    return float(np.sum(values * visits[chosen]) / np.sum(visits[chosen]))


def _load(folder: pathlib.Path) -> tuple[dict[str, np.ndarray], dict] | None:
    path = folder / BINS
    if not path.exists():
        return None
    data = dict(np.load(path, allow_pickle=False))
    return data, json.loads(str(data["meta"]))


def _seeds(cell: dict) -> list[int]:
    per_seed = cell["task_return_per_seed"]
    if cell.get("success_threshold") is None:
        return list(range(len(per_seed)))
    return [i for i, r in enumerate(per_seed) if r >= cell["success_threshold"]]


def _compare(
    cell: dict | None, bins, variable: str, kind: str, sensors, low_region, high_region, lower_in_first: bool
) -> dict[str, Any]:
    """Measure ``kind`` (beta or skip) in two regions of ``variable``, on both bases: does the first
    region have the lower (``lower_in_first``) or the higher value?"""
    if cell is None:
        return {"holds": None, "why": "cell not reproduced"}
    seeds = _seeds(cell)
    if not seeds:
        return {"holds": None, "why": "no seed succeeded, so no agent reaches the region"}
    if bins is None:
        return {"holds": None, "why": "the cell has no binned statistics"}
    data, meta = bins
    names = meta["sensors"]
    v = names.index(variable)
    idx = [names.index(s) for s in sensors] if sensors else [0]
    measured: dict[str, Any] = {"seeds": len(seeds)}
    holds = True
    for basis in BASES:
        visits, mean = pooled(data, basis, seeds, kind)
        edges = np.asarray(meta["edges"][v])
        first = region_mean(visits[v], mean[v], edges, low_region, idx)
        second = region_mean(visits[v], mean[v], edges, high_region, idx)
        if np.isnan(first) or np.isnan(second):
            return {"holds": None, "why": f"a region was never visited ({basis} state)"}
        measured[basis] = [first, second]
        holds = holds and bool(lower(first, second) if lower_in_first else lower(second, first))
    measured["holds"] = holds
    return measured


def _mean_beta(cell: dict, bins) -> float:
    """The mean beta over sensors and steps of a cell's pooled seeds (``_seeds``): from its 1-D bins
    of the first variable (every in-range step once), else its summary's mean over all seeds."""
    if bins is None:
        return float(np.mean(list(cell["mean_beta"].values())))
    visits, mean = pooled(bins[0], "observed", _seeds(cell), "beta")
    seen = visits[0] > 0
    return float(np.sum(mean[0][seen].mean(axis=1) * visits[0][seen]) / np.sum(visits[0][seen]))


def _pendulum_angle(meta: dict) -> tuple[str, list[str], Callable, Callable]:
    """(binning variable, the angle's sensors, upright region, far region) of Pendulum's sensor reading."""
    if "theta" in meta["sensors"]:
        return "theta", ["theta"], lambda t: np.abs(t) < 0.5, lambda t: np.abs(t) > 1.5
    # the components reading: upright is cos theta near 1 (abs(theta) < 0.5), far is cos theta < cos 1.5
    return "cos_theta", ["cos_theta", "sin_theta"], lambda c: c > np.cos(0.5), lambda c: c < np.cos(1.5)


def check_findings(cells: dict, folder: Callable[[str, str], pathlib.Path]) -> list[dict[str, Any]]:
    """Every finding of the paper measured on the reproduced ``cells`` ((env, scenario) -> summary);
    ``folder(env, scenario)`` is a cell's run folder."""

    def cell(env, scenario):
        return cells.get((env, scenario))

    loaded: dict[tuple[str, str], Any] = {}

    def bins(env, scenario):  # each cell's bins.npz read once (Mountain Car A's serves three findings)
        if (env, scenario) not in loaded:
            loaded[env, scenario] = _load(folder(env, scenario)) if cell(env, scenario) is not None else None
        return loaded[env, scenario]

    records = []
    mc = "MountainCarContinuous-v0"
    c = cell(mc, "B")
    if c is None:
        measured: dict[str, Any] = {"holds": None, "why": "cell not reproduced"}
    elif not _seeds(c):
        measured = {"holds": None, "why": "no seed succeeded, so no agent reaches the region"}
    else:
        fractions = c.get("observation_fraction_per_seed") or [c["observation_fraction"]] * len(_seeds(c))
        skip = 1.0 - float(np.mean([fractions[i] for i in _seeds(c)]))
        measured = {"skip_fraction": skip, "seeds": len(_seeds(c)), "holds": bool(0.35 <= skip <= 0.65)}
    records.append({"cell": f"{mc} B", "claim": "Mountain Car B skips about half of the samples (35-65%)", **measured})

    near_wall = _compare(
        cell(mc, "A"), bins(mc, "A"), "position", "beta", ["position", "velocity"],
        lambda x: x < -1.0, lambda x: x >= -1.0, True,
    )  # fmt: skip
    fast = _compare(
        cell(mc, "A"), bins(mc, "A"), "velocity", "beta", ["position", "velocity"],
        lambda v: v > 0.035, lambda v: v <= 0.035, True,
    )  # fmt: skip
    records.append({"cell": f"{mc} A", "claim": "Mountain Car A is most accurate near x = -1.2: mean beta at x < -1.0 "
                    "below that at x >= -1.0", **near_wall})  # fmt: skip
    records.append({"cell": f"{mc} A", "claim": "Mountain Car A is most accurate at high positive velocity: mean beta "
                    "at v > 0.035 below that at v <= 0.035", **fast})  # fmt: skip

    pend = "Pendulum-v0"
    b = bins(pend, "A")
    if b is not None:
        variable, angle, upright, far = _pendulum_angle(b[1])
        measured = _compare(cell(pend, "A"), b, variable, "beta", angle, upright, far, True)
    else:
        measured = {"holds": None, "why": "cell not reproduced"}
    records.append({"cell": f"{pend} A", "claim": "Pendulum A wants low angle noise near upright: the angle's beta at "
                    "abs(theta) < 0.5 below that at abs(theta) > 1.5", **measured})  # fmt: skip
    b = bins(pend, "B")
    if b is not None:
        variable, _, upright, far = _pendulum_angle(b[1])
        measured = _compare(cell(pend, "B"), b, variable, "skip", [], upright, far, False)
    else:
        measured = {"holds": None, "why": "cell not reproduced"}
    records.append({"cell": f"{pend} B", "claim": "Pendulum B skips most near upright: the skip frequency at "
                    "abs(theta) < 0.5 above that at abs(theta) > 1.5", **measured})  # fmt: skip

    vert = "MountainCarContinuousVertical-v0"
    vertical, horizontal = cell(vert, "A"), cell(mc, "A")
    if vertical is None or horizontal is None:
        measured = {"holds": None, "why": "cell not reproduced"}
    elif not _seeds(vertical) or not _seeds(horizontal):
        measured = {"holds": None, "why": "no seed succeeded, so no agent reaches the region"}
    else:
        v_beta, h_beta = _mean_beta(vertical, bins(vert, "A")), _mean_beta(horizontal, bins(mc, "A"))
        measured = {"vertical_beta": v_beta, "horizontal_beta": h_beta, "holds": lower(v_beta, h_beta)}
    claim = (
        "The vertical-position Mountain Car prefers lower noise than the horizontal one: its mean beta (over "
        "sensors and steps) below Mountain Car A's"
    )
    records.append({"cell": "MountainCarContinuousVertical-v0 A", "claim": claim, **measured})
    return records


def _fmt_pair(pair) -> str:
    return " vs ".join(f"{x:.3f}" for x in pair)


def markdown(records: list[dict[str, Any]]) -> list[str]:
    """results.md's findings section: a line per finding, its verdict and the numbers behind it."""
    lines = [
        "| finding (the paper) | holds | measured (first region vs second; by observed / by true state) |",
        "|---|---|---|",
    ]
    for r in records:
        verdict = {True: "yes", False: "**no**", None: "not checked"}[r["holds"]]
        if "why" in r:
            numbers = r["why"]
        elif "skip_fraction" in r:
            numbers = f"skip fraction {r['skip_fraction']:.2f}"
        elif "vertical_beta" in r:
            numbers = f"mean beta {r['vertical_beta']:.3f} (vertical) vs {r['horizontal_beta']:.3f} (horizontal)"
        else:
            numbers = f"{_fmt_pair(r['observed'])} / {_fmt_pair(r['true'])} ({r['seeds']} seeds pooled)"
        lines.append(f"| {r['claim']} | {verdict} | {numbers} |")
    return lines
