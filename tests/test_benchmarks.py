"""Smoke run of the benchmark entry point (``python -m benchmarks --quick``) with the comparison
packages absent: it must say so, run obsjax's side, and write its JSON, markdown and plots."""

from __future__ import annotations

import json
import sys

import pytest

from benchmarks import run as bench

pytestmark = pytest.mark.slow  # end-to-end: trains and runs entry points


def test_benchmarks_quick_without_comparison_packages(tmp_path, monkeypatch, capsys):
    for name in ("torch", "stable_baselines3", "sb3_contrib", "gymnasium"):
        monkeypatch.setitem(sys.modules, name, None)  # `import name` now raises ImportError
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "gymnasium is not installed" in printed
    assert "comparison packages missing: torch, stable_baselines3, sb3_contrib, gymnasium" in printed
    results = json.loads((tmp_path / "benchmarks.json").read_text())
    assert results["quick"] and results["stepping"]["gymnasium"] == {}
    rows = results["training"]["rows"]
    assert [(r["algo"], r["baseline"]) for r in rows] == [("trpo", None), ("ppo", None)]
    assert all(r["obsjax"]["env_steps_per_s"] > 0 and r["obsjax"]["compile_s"] > 0 for r in rows)
    assert results["limit"]["matmul_gflops"]["16384x64@64x64"] > 0
    assert all(0 < r["fraction"] for r in results["limit"]["rows"])
    assert results["goals"] == []  # nothing to compare against
    md = (tmp_path / "benchmarks.md").read_text()
    assert "### 1. Stepping (measured " in md and "### 5. Distance from the machine's limit" in md and "n/a" in md
    for name in ("stepping.png", "learning_curves.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 5_000


def test_stepping_flags_are_checked_before_anything_runs(tmp_path, capsys):
    for bad in (["--sizes", "0"], ["--envs", "Acrobot-v1"]):
        with pytest.raises(SystemExit):
            bench.main(["--sections", "stepping", "--out", str(tmp_path), *bad])
    assert "--sizes must be positive" in capsys.readouterr().err and not any(tmp_path.iterdir())


@pytest.mark.parametrize("n", [2, 4, 3, 10, 70_000])
def test_random_actions_are_uniform(n):
    """The random policy's integers (packed log2(n) bits each, multiply-shift for other n, randint past
    2^16) are uniform on [0, n)."""
    import jax
    import numpy as np
    from scipy import stats

    from benchmarks.random_policy import uniform_ints

    draws = np.asarray(uniform_ints(jax.random.PRNGKey(0), (5000, 3), n))
    assert draws.shape == (5000, 3) and draws.min() >= 0 and draws.max() <= n - 1
    if n > 1000:  # too many values to see each: the mean and spread of a uniform on [0, n)
        assert abs(draws.mean() / (n - 1) - 0.5) < 0.01 and abs(draws.std() / n - 12**-0.5) < 0.01
        return
    assert draws.min() == 0 and draws.max() == n - 1
    counts = np.bincount(draws.ravel(), minlength=n)
    assert stats.chisquare(counts).pvalue > 1e-3
    flat = draws.ravel()
    assert abs(np.corrcoef(flat[:-1], flat[1:])[0, 1]) < 0.05  # neighbours in a word are independent
