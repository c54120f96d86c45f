"""The README's Table 1 is generated from the committed reproduction (benchmarks/results/reproduce)."""

from __future__ import annotations

import functools
import json
import os
import pathlib
import re
import subprocess

import pytest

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


LINK = re.compile(r"\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """A heading's anchor as GitHub makes it: lower case, punctuation but hyphens dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@functools.cache  # a page many others link into (the README) is read once
def _anchors(path: pathlib.Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # a comment in a code block is no heading
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, flags=re.M)}


def test_every_relative_link_in_the_docs_names_a_file_in_the_checkout_and_a_heading_there():
    """The README, docs/ and the committed benchmark results link to each other and to results and
    figures by relative path; each must be a tracked file (not one ignored, which a clone lacks), and
    an ``#anchor`` must name a heading of its file."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: which files a clone holds is git's list")
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True)
    tracked = set(filter(None, listed.stdout.split("\0")))
    pages = [p for p in map(pathlib.PurePosixPath, sorted(tracked)) if p.suffix == ".md"]
    assert pathlib.PurePosixPath("README.md") in pages and pathlib.PurePosixPath("docs/memory.md") in pages
    broken = []
    for page in pages:
        for target in LINK.findall((ROOT / page).read_text()):
            if re.match(r"[a-z]+:", target):  # a web address
                continue
            path, _, anchor = target.partition("#")
            resolved = pathlib.PurePosixPath(os.path.normpath(page.parent / path)) if path else page
            if str(resolved) not in tracked and not any(t.startswith(f"{resolved}/") for t in tracked):
                broken.append(f"{page}: {target} (no such tracked file)")
            elif anchor and resolved.suffix == ".md" and anchor not in _anchors(ROOT / resolved):
                broken.append(f"{page}: {target} (no such heading)")
    assert not broken, "\n".join(broken)
