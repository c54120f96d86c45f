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
