"""The house's rules, read off the source: no import cycle, imports flow one way, nothing imports a
command, and no module outside the one that defines a scenario or algorithm compares its name."""

from __future__ import annotations

import ast
import pathlib

import pytest

from obsjax.agents.registry import ALGORITHMS
from obsjax.observation.scenarios import SCENARIOS

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "obsjax"
COMMANDS = {"obsjax.train", "obsjax.evaluate", "obsjax.plot", "obsjax.sweep", "obsjax.reproduce"}
# the picture in the README's layout: a module may import only modules of its rank or above
RANKS = {
    "obsjax.envs": 0,
    "obsjax.paper": 0,
    "obsjax.machine": 0,
    "obsjax.binning": 0,
    "obsjax.processes": 0,
    "obsjax.program_cache": 0,
    "obsjax.observation": 1,
    "obsjax.agents": 2,
    "obsjax.evaluation": 3,
    "obsjax.experiment": 3,
    "obsjax.runs": 4,
    "obsjax.figures": 5,
    "obsjax.frontier": 5,
    "obsjax.findings": 5,
    "obsjax.reproduction": 6,
    "obsjax.gymnasium": 6,  # an adapter to another ecosystem, beside the commands
    **dict.fromkeys(COMMANDS, 7),
}


def _modules() -> dict[str, pathlib.Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The obsjax module an import names (a submodule if there is one, else its package)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(module: str, source: str | None = None) -> set[str]:
    """Every obsjax module ``module`` imports, at the top or inside functions."""
    tree = ast.parse(source if source is not None else MODULES[module].read_text())
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            # ``from x import y``: the submodule x.y where there is one, else x itself
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        for name in names:
            if name.startswith("obsjax"):
                target = _resolve(name)
                if target and target != module:
                    found.add(target)
    return found


def _graph() -> dict[str, set[str]]:
    return {m: imports_of(m) for m in MODULES}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph``, or None. (The package ``obsjax`` itself is the public facade
    and imports its layers; a submodule importing ``obsjax.x`` goes to ``x``, not through it.)"""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if n == "obsjax":
                continue
            if state.get(n) == 1:
                return stack[stack.index(n) :] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def _rank(module: str) -> int:
    while module not in RANKS:
        module = module.rpartition(".")[0]
        if not module:
            raise AssertionError("every obsjax module needs a rank in RANKS")
    return RANKS[module]


def test_the_package_has_no_import_cycle():
    assert _cycle(_graph()) is None


def test_the_cycle_check_finds_a_cycle():
    graph = _graph()
    graph["obsjax.envs.registry"] = graph["obsjax.envs.registry"] | {"obsjax.runs"}  # runs -> ... -> envs
    assert _cycle(graph) is not None
    # and reads imports inside functions, as the old train <-> evaluate cycle had them
    source = "def f():\n    from obsjax.train import main\n"
    assert "obsjax.train" in imports_of("obsjax.evaluate", source)


def test_imports_flow_one_way_and_nothing_imports_a_command():
    bad = []
    for module, targets in _graph().items():
        if module == "obsjax":
            continue
        for target in targets:
            if target in COMMANDS or (target != "obsjax" and _rank(target) > _rank(module)):
                bad.append(f"{module} -> {target}")
    assert not bad, bad


def _name_comparisons(path: pathlib.Path, names: set[str]) -> list[str]:
    """Comparisons (==, !=, in, not in) of a string constant in ``names`` in ``path``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Compare):
            continue
        for operand in [node.left, *node.comparators]:
            constants = operand.elts if isinstance(operand, (ast.Tuple, ast.List, ast.Set)) else [operand]
            for c in constants:
                if isinstance(c, ast.Constant) and isinstance(c.value, str) and c.value in names:
                    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
                    found.append(f"{where}:{node.lineno} compares {c.value!r}")
    return found


def test_no_module_compares_a_scenario_or_algorithm_name_but_its_own():
    scenario_names = set(SCENARIOS)
    algorithm_names = set(ALGORITHMS)
    owners = {"obsjax.observation.scenarios"} | {f"obsjax.agents.{a}" for a in ALGORITHMS} | {"obsjax.agents.registry"}
    found = []
    for module, path in MODULES.items():
        if module not in owners:
            found += _name_comparisons(path, scenario_names | algorithm_names)
    assert not found, found


def test_the_name_check_sees_a_comparison(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text('def f(c):\n    return c.scenario in ("A", "fixed-beta") or c.algo == "trpo" or c.x == "other"\n')
    found = _name_comparisons(probe, set(SCENARIOS) | set(ALGORITHMS))
    assert [f.split(" compares ")[1] for f in found] == ["'A'", "'fixed-beta'", "'trpo'"]


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.count(".") == 1 or m in ("obsjax",)))
def test_every_top_level_module_says_what_it_is_for(module):
    doc = ast.get_docstring(ast.parse(MODULES[module].read_text()))
    assert doc and len(doc.splitlines()[0]) > 20, module
    if module in COMMANDS:
        assert doc.startswith("Command line: ``python -m " + module), module
