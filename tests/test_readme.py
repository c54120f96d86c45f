"""The README's Table 1 is generated from the committed reproduction (benchmarks/results/reproduce)."""

from __future__ import annotations

import json
import pathlib

from obsjax.reproduction import table1_from_results

ROOT = pathlib.Path(__file__).resolve().parent.parent
START, END = "<!-- table1: generated from benchmarks/results/reproduce/results.json -->", "<!-- /table1 -->"


def readme_table() -> list[str]:
    text = (ROOT / "README.md").read_text()
    assert START in text and END in text, "the README's Table 1 markers are missing"
    block = text.split(START, 1)[1].split(END, 1)[0]
    return [line for line in block.strip().splitlines() if line.strip()]


def test_readme_table1_equals_the_committed_results():
    results = json.loads((ROOT / "benchmarks" / "results" / "reproduce" / "results.json").read_text())
    assert readme_table() == table1_from_results(results)
