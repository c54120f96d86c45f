"""What N local processes on jax.distributed buy: one training run, 1 process against N, side by side.

    python benchmarks/processes.py [--processes 2] [--seeds 4] [--steps 65536] [--out benchmarks/results/processes]

Trains CartPole-v1 B (the paper's TRPO and batch, ``--seeds`` seeds of ``--steps`` env-steps
each) as one process, then as ``--processes`` processes meeting on 127.0.0.1 (each process one CPU
device, so the seeds are sharded over them), and reports each one's training env-steps/s (from
metrics.csv, compile excluded), its wall time (interpreter start to exit), and whether their
metrics agree. On one machine the processes share its cores: a single process already spreads XLA
over them, so what this shows there is the cost of the split; the gain is across hosts.
Writes ``processes.json`` and ``processes.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import os
import pathlib
import socket
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
VOLATILE = ("env_steps_per_s", "wall_s")


def _train(out: pathlib.Path, seeds: int, steps: int, processes: int) -> dict:
    args = ["--env", "CartPole-v1", "--scenario", "B", "--seeds", str(seeds), "--total-timesteps", str(steps),
            "--eval-episodes", "10", "--compilation-cache", "off", "--out", str(out)]  # fmt: skip
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    t0 = time.perf_counter()
    if processes == 1:
        procs = [subprocess.Popen([sys.executable, "-m", "obsjax.train", *args], env=env, cwd=ROOT,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)]  # fmt: skip
    else:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        flags = ["--coordinator", f"127.0.0.1:{port}", "--num-processes", str(processes)]
        procs = [subprocess.Popen([sys.executable, "-m", "obsjax.train", *args, *flags, "--process-id", str(i)],
                                  env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True)  # fmt: skip
                 for i in range(processes)]  # fmt: skip
    errors = [p.communicate(timeout=1800)[1] for p in procs]
    wall = time.perf_counter() - t0
    if any(p.returncode for p in procs):
        raise RuntimeError(f"{processes} process(es) failed: {errors[0][-2000:]}")
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    rates = [float(r["env_steps_per_s"]) for r in rows if r["seed"] == "0"]
    return {"processes": processes, "env_steps_per_s": sum(rates[1:]) / max(len(rates) - 1, 1), "wall_s": wall,
            "metrics": [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]}  # fmt: skip


def markdown(results: dict) -> str:
    lines = [f"One training run (CartPole-v1 B, the paper's TRPO, {results['seeds']} seeds x {results['steps']} "
             f"env-steps), as 1 process and as {results['n']} local processes. Machine: {results['machine']}.", "",
             "| processes | training env-steps/s | wall s (start to exit) | vs 1 process |",
             "|---|---|---|---|"]  # fmt: skip
    base = results["rows"][0]["env_steps_per_s"]
    for r in results["rows"]:
        lines.append(f"| {r['processes']} | {r['env_steps_per_s']:,.0f} | {r['wall_s']:.1f} | "
                     f"{r['env_steps_per_s'] / base:.2f}x |")  # fmt: skip
    lines += ["", f"Metrics equal to the last digit: {results['equal']}. One process compiles one program for all "
              "the seeds, N processes one each for their share, and XLA may round the two differently in the last "
              "bits (a sampled discrete action can then flip). tests/test_processes.py checks N processes against "
              "one process with N devices, the same programs: equal to the last bit."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=65536, help="env-steps per seed")
    parser.add_argument("--out", default="benchmarks/results/processes")
    args = parser.parse_args(argv)
    if args.processes < 2 or args.seeds % args.processes or args.steps < 2048:
        parser.error("--processes >= 2 dividing --seeds, and --steps >= 2048")
    with tempfile.TemporaryDirectory() as tmp:
        rows = [_train(pathlib.Path(tmp) / f"p{n}", args.seeds, args.steps, n) for n in (1, args.processes)]
    equal = rows[0]["metrics"] == rows[1]["metrics"]
    for r in rows:
        del r["metrics"]
    results = {"machine": summary(), "seeds": args.seeds, "steps": args.steps, "n": args.processes,
               "rows": rows, "equal": equal}  # fmt: skip
    write(pathlib.Path(args.out), "processes", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
