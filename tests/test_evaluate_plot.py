"""Smoke runs of python -m obsjax.evaluate and python -m obsjax.plot on a tiny trained run."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from obsjax import evaluate as evaluate_cli
from obsjax import plot as plot_cli
from obsjax import train as train_cli

pytestmark = pytest.mark.slow  # end-to-end: trains and runs entry points


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "cartpole-b"
    args = [
        "--env",
        "CartPole-v1",
        "--scenario",
        "B",
        "--num-envs",
        "4",
        "--timesteps-per-batch",
        "64",
        "--vf-minibatch",
        "32",
        "--total-timesteps",
        "128",
        "--eval-episodes",
        "8",
        "--seeds",
        "2",
        "--out",
        str(out),
    ]
    assert train_cli.main(args) == 0
    return out


def test_evaluate_writes_eval_json_and_bins(run_dir):
    assert evaluate_cli.main([str(run_dir), "--episodes", "12", "--bins", "5"]) == 0
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["episodes"] == 12 and len(result["seeds"]) == 2
    for key in (
        "task_return_mean",
        "task_return_std",
        "shaped_return_mean",
        "observation_fraction",
        "mean_beta",
        "episode_length_mean",
        "seed",
        "policy_mode",
    ):
        assert key in result["seeds"][0]
    seed0 = result["seeds"][0]
    # B: every sensor is taken or skipped together, and beta reports 1 for a skip
    assert seed0["mean_beta"]["x"] == pytest.approx(1 - seed0["observation_fraction"], abs=1e-5)
    bins = np.load(run_dir / "bins.npz")
    assert bins["observed_skip1"].shape == (2, 4, 5, 4)  # seeds x variables x bins x sensors
    assert bins["true_visits2"].shape == (2, 6, 5, 5)  # seeds x pairs x bins x bins
    visited = bins["observed_visits1"][0] > 0
    assert (
        np.isnan(bins["observed_skip1"][0][~visited]).all() and not np.isnan(bins["observed_skip1"][0][visited]).any()
    )


def test_plot_writes_png_figures(run_dir):
    if not (run_dir / "bins.npz").exists():
        assert evaluate_cli.main([str(run_dir), "--episodes", "8"]) == 0
    assert plot_cli.main([str(run_dir)]) == 0
    figures = sorted((run_dir / "figures").glob("*.png"))
    names = ["learning_curves.png", "observed_1d.png", "observed_2d.png", "true_1d.png", "true_2d.png"]
    assert [f.name for f in figures] == names
    for f in figures:
        w, h = _png_size(f)
        assert w >= 400 and h >= 300 and f.stat().st_size > 10_000
    w, h = _png_size(run_dir / "figures" / "learning_curves.png")
    assert w >= 3 * h  # four panels side by side


def test_learning_curves_need_recorded_updates(tmp_path):
    from obsjax.figures import plot_learning_curves

    with pytest.raises(FileNotFoundError, match="metrics.csv missing"):
        plot_learning_curves(tmp_path)
    (tmp_path / "metrics.csv").write_text("seed,update,env_steps,task_return\n")
    with pytest.raises(ValueError, match="no updates recorded yet"):
        plot_learning_curves(tmp_path)


def test_evaluate_and_plot_refuse_what_is_not_a_run(tmp_path, capsys):
    with pytest.raises(SystemExit):
        evaluate_cli.main([str(tmp_path)])
    assert "not a run folder" in capsys.readouterr().err
    assert plot_cli.main([str(tmp_path)]) == 2
    assert "python -m obsjax.evaluate" in capsys.readouterr().err
