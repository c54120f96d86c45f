"""The paper's findings are decided by the binned numbers: hand-made bins where each holds, then fails."""

from __future__ import annotations

import json

import numpy as np
import pytest

from obsjax.findings import check_findings, markdown, pooled

# theta bins with centres -2.1, -1, 0, 1, 2.1: upright (abs(theta) < 0.5) is the middle one, far (> 1.5) the ends
EDGES = [[-2.6, -1.6, -0.4, 0.4, 1.6, 2.6], list(np.linspace(-8, 8, 6))]


def _write_bins(folder, beta_theta_by_bin, skip_by_bin, seeds=2):
    """Pendulum-like bins: sensors (theta, theta_dot), 5 bins per variable, the same in every seed."""
    folder.mkdir(parents=True)
    n, B, m = 2, 5, 2
    beta = np.full((seeds, n, B, m), 0.5)
    beta[:, 0, :, 0] = beta_theta_by_bin  # the angle sensor's beta, binned over theta
    skip = np.zeros((seeds, n, B, m))
    skip[:, 0, :, :] = np.asarray(skip_by_bin)[:, None]
    meta = {"env": "Pendulum-v0", "scenario": "A", "sensors": ["theta", "theta_dot"], "edges": EDGES, "pairs": [[0, 1]]}
    arrays = {}
    for basis in ("observed", "true"):
        arrays.update(
            {f"{basis}_visits1": np.full((seeds, n, B), 10.0), f"{basis}_beta1": beta, f"{basis}_skip1": skip}
        )
    np.savez(folder / "bins.npz", meta=json.dumps(meta), **arrays)


def _cell(env, scenario, **extra):
    return {"env": env, "scenario": scenario, "task_return_per_seed": [1.0, 2.0], "success_threshold": None, **extra}


def _by_claim(records, start):
    (r,) = [r for r in records if r["claim"].startswith(start)]
    return r


@pytest.mark.parametrize("upright_low", [True, False])
def test_pendulum_findings_follow_the_bins(tmp_path, upright_low):
    beta = [0.9, 0.5, 0.1, 0.5, 0.9] if upright_low else [0.1, 0.5, 0.9, 0.5, 0.1]
    skip = [0.05, 0.3, 0.6, 0.3, 0.05] if upright_low else [0.6, 0.3, 0.05, 0.3, 0.6]
    for scenario in ("A", "B"):
        _write_bins(tmp_path / scenario, beta, skip)
    cells = {("Pendulum-v0", s): _cell("Pendulum-v0", s) for s in ("A", "B")}
    records = check_findings(cells, lambda env, scenario: tmp_path / scenario)
    a, b = _by_claim(records, "Pendulum A"), _by_claim(records, "Pendulum B")
    assert a["holds"] is upright_low and b["holds"] is upright_low
    assert a["seeds"] == 2 and a["observed"] == a["true"] == pytest.approx([0.1, 0.9] if upright_low else [0.9, 0.1])
    # cells not reproduced are named, not guessed
    assert _by_claim(records, "Mountain Car B")["holds"] is None
    lines = markdown(records)
    assert "not checked" in _line(lines, "Mountain Car B")
    assert ("| yes |" if upright_low else "| **no** |") in _line(lines, "Pendulum A")


def _line(lines, start):
    (line,) = [x for x in lines if x.startswith("| " + start)]
    return line


def test_pooling_weighs_seeds_by_visits():
    data = {
        "observed_visits1": np.array([[[1.0, 0.0]], [[3.0, 2.0]]]),  # 2 seeds, 1 variable, 2 bins
        "observed_beta1": np.array([[[[0.0], [np.nan]]], [[[1.0], [0.5]]]]),
    }
    visits, mean = pooled(data, "observed", [0, 1], "beta")
    np.testing.assert_allclose(visits, [[4.0, 2.0]])
    np.testing.assert_allclose(mean[..., 0], [[0.75, 0.5]])  # (1 x 0 + 3 x 1) / 4; the unvisited NaN ignored


def test_mountain_car_findings_use_only_successful_seeds_and_the_summaries(tmp_path):
    mc, vertical = "MountainCarContinuous-v0", "MountainCarContinuousVertical-v0"
    succeeded = {"task_return_per_seed": [93.0, 92.0, -0.5], "success_threshold": 90.0}
    cells = {
        (mc, "A"): _cell(mc, "A", mean_beta={"position": 0.4, "velocity": 0.4}, **succeeded),
        (mc, "B"): _cell(mc, "B", observation_fraction_per_seed=[0.5, 0.46, 0.01], **succeeded),
        (vertical, "A"): _cell(vertical, "A", mean_beta={"height": 0.2, "velocity": 0.3}, **succeeded),
    }
    no_bins = lambda env, scenario: tmp_path / "none"  # noqa: E731
    records = check_findings(cells, no_bins)
    b = _by_claim(records, "Mountain Car B")
    assert b["holds"] is True and b["skip_fraction"] == pytest.approx(0.52) and b["seeds"] == 2  # not the third
    assert "no binned statistics" in _by_claim(records, "Mountain Car A is most accurate near")["why"]
    assert _by_claim(records, "The vertical-position")["holds"] is True  # 0.25 < 0.4 (the summaries: no bins)
    cells[(mc, "B")]["observation_fraction_per_seed"] = [0.1, 0.08, 0.5]
    assert _by_claim(check_findings(cells, no_bins), "Mountain Car B")["holds"] is False
    for key in cells:  # no seed found the goal: nothing is decided
        cells[key]["task_return_per_seed"] = [-0.5, 1.0, 0.0]
    records = check_findings(cells, no_bins)
    assert all("no seed succeeded" in r["why"] for r in records if r["cell"].startswith("MountainCar"))


def test_mountain_car_a_pools_only_the_seeds_that_found_the_goal(tmp_path):
    mc = "MountainCarContinuous-v0"
    folder = tmp_path / "mc"
    folder.mkdir()
    edges = [[-1.2, -1.0, 0.6], [-0.07, 0.035, 0.07]]  # position: near the wall / the rest; velocity: slow / fast
    beta = np.empty((2, 2, 2, 2))  # (seed, variable, bin, sensor)
    beta[0, :, 0], beta[0, :, 1] = 0.9, 0.1  # seed 0: noisy near the wall (and when slow)
    beta[1, 0, 0], beta[1, 0, 1] = 0.2, 0.6  # seed 1: accurate near the wall
    beta[1, 1, 0], beta[1, 1, 1] = 0.6, 0.2  # ... and when fast
    meta = {"env": mc, "scenario": "A", "sensors": ["position", "velocity"], "edges": edges, "pairs": [[0, 1]]}
    arrays = {}
    for basis in ("observed", "true"):
        arrays.update({f"{basis}_visits1": np.full((2, 2, 2), 5.0), f"{basis}_beta1": beta, f"{basis}_skip1": beta * 0})
    np.savez(folder / "bins.npz", meta=json.dumps(meta), **arrays)
    cell = _cell(mc, "A", task_return_per_seed=[-0.4, 93.0], success_threshold=90.0)
    records = check_findings({(mc, "A"): cell}, lambda env, scenario: folder)
    near, fast = (
        _by_claim(records, "Mountain Car A is most accurate near"),
        _by_claim(records, "Mountain Car A is most accurate at"),
    )
    assert near["holds"] is True and near["seeds"] == 1 and near["observed"] == pytest.approx([0.2, 0.6])
    assert fast["holds"] is True and fast["observed"] == pytest.approx([0.2, 0.6])
    cell["task_return_per_seed"] = [93.0, -0.4]  # now only seed 0, whose agent is noisy where seed 1 was accurate
    near = _by_claim(
        check_findings({(mc, "A"): cell}, lambda env, scenario: folder), "Mountain Car A is most accurate near"
    )
    assert near["holds"] is False


def test_a_difference_within_the_margin_is_no_finding(tmp_path):
    mc, vertical = "MountainCarContinuous-v0", "MountainCarContinuousVertical-v0"
    cells = {
        (mc, "A"): _cell(mc, "A", mean_beta={"position": 0.386, "velocity": 0.386}),
        (vertical, "A"): _cell(vertical, "A", mean_beta={"height": 0.372, "velocity": 0.372}),  # 3.6% lower
    }
    assert _by_claim(check_findings(cells, lambda e, s: tmp_path), "The vertical-position")["holds"] is False
    cells[(vertical, "A")]["mean_beta"] = {"height": 0.3, "velocity": 0.3}  # 22% lower
    assert _by_claim(check_findings(cells, lambda e, s: tmp_path), "The vertical-position")["holds"] is True
