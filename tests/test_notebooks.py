"""The notebooks run, with tiny budgets (OBSJAX_QUICK=1), so they cannot rot."""

from __future__ import annotations

import json
import pathlib

import pytest

pytestmark = pytest.mark.slow  # end-to-end: trains and runs entry points

NOTEBOOKS = sorted((pathlib.Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, monkeypatch, capsys):
    monkeypatch.setenv("OBSJAX_QUICK", "1")
    cells = json.loads(path.read_text())["cells"]
    namespace: dict = {"__name__": "__notebook__"}
    for cell in cells:
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{path.name}", "exec"), namespace)  # noqa: S102
    assert "task return" in capsys.readouterr().out


def test_there_is_a_notebook():
    assert NOTEBOOKS, "notebooks/ holds no notebook"
