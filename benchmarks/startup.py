"""How long the default ``python -m obsjax.train`` takes to start training, with an empty compilation
cache and then again with the same command (the cache holding its program).

    python benchmarks/startup.py [--repo DIR] [--runs 3] [--out benchmarks/results]

Runs the default command (no training flags) in a subprocess from ``--repo`` (this checkout by
default; another checkout of obsjax gives a side-by-side "before"), with its own run folder and a
fresh compilation cache folder, and stops it once the first chunk of updates has trained. Each run
reports, counted from the moment the process was started:

- ``imports_s``: to the first line the command prints (its run folder): the interpreter, the
  imports and the parsing of the flags;
- ``training_s``: to the line that says the chunk was compiled, when training starts;
- ``compile_s``: the compile time that line states (tracing, lowering and compiling, or loading
  the compiled program from the cache).

Also the time of ``python -c "import obsjax.train"`` alone, best of ``--runs``. Writes
``startup.json`` and ``startup.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe, summary  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent
COMPILED = re.compile(r"(?:compiled a chunk|loaded the compiled chunk) of .* in ([0-9.]+) s")


def _env(repo: pathlib.Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(repo) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def one_start(repo: pathlib.Path, cache: pathlib.Path, out: pathlib.Path) -> dict[str, float]:
    """Start the default command, read its lines as they come, stop it after the first chunk."""
    command = [sys.executable, "-m", "obsjax.train", "--out", str(out), "--compilation-cache", str(cache)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        command, cwd=repo, env=_env(repo), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
    )
    found: dict[str, float] = {}
    lines = []
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            now = time.perf_counter() - t0
            lines.append(line)
            if "imports_s" not in found:
                found["imports_s"] = now
            match = COMPILED.search(line)
            if match:
                found["training_s"], found["compile_s"] = now, float(match.group(1))
            elif "training_s" in found and line.lstrip().startswith("update"):
                break
    finally:
        proc.kill()
        proc.wait()
    if "training_s" not in found:
        raise RuntimeError("the command never reported a compiled chunk; its output:\n" + "".join(lines))
    return found


def import_time(repo: pathlib.Path, runs: int) -> float:
    best = float("inf")
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import obsjax.train"], cwd=repo, env=_env(repo), check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo", type=pathlib.Path, default=REPO, help="the obsjax checkout to start")
    parser.add_argument("--runs", type=int, default=3, help="pairs of starts (empty cache, then again)")
    parser.add_argument("--out", type=pathlib.Path, default=REPO / "benchmarks" / "results")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    repo = args.repo.resolve()
    if not (repo / "obsjax" / "train.py").is_file():
        parser.error(f"--repo {repo} is not an obsjax checkout (no obsjax/train.py)")
    starts: dict[str, list[dict[str, float]]] = {"empty cache": [], "again": []}
    for i in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            cache = pathlib.Path(tmp) / "cache"
            for which in starts:
                found = one_start(repo, cache, pathlib.Path(tmp) / f"run-{which.replace(' ', '-')}")
                starts[which].append(found)
                print(f"run {i + 1}/{args.runs}, {which}: " + ", ".join(f"{k} {v:.2f}" for k, v in found.items()))
    imports = import_time(repo, args.runs)
    print(f"import obsjax.train: {imports:.2f} s (best of {args.runs})")
    best = {which: {k: min(r[k] for r in rows) for k in rows[0]} for which, rows in starts.items()}
    record = {"machine": describe(), "repo": str(repo), "import_s": imports, "starts": starts, "best": best}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "startup.json").write_text(json.dumps(record, indent=2) + "\n")
    rows = [
        "| start | to the first line (imports, flags) s | to training s | compile s (as reported) |",
        "|---|---|---|---|",
    ]
    for which, b in best.items():
        rows.append(f"| {which} | {b['imports_s']:.2f} | {b['training_s']:.2f} | {b['compile_s']:.2f} |")
    text = (
        f"# Start-up of the default `python -m obsjax.train`\n\nMachine: {summary()}. Best of {args.runs} "
        f"runs, counted from the process start; `import obsjax.train` alone {imports:.2f} s.\n\n"
        + "\n".join(rows)
        + "\n"
    )
    (args.out / "startup.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
