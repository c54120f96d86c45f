"""Every benchmark side by side in one run: ``python -m benchmarks`` (or ``python benchmarks/run.py``).

    python -m benchmarks [--quick] [--out benchmarks/results] [--sections stepping training limit]
        [--envs CartPole-v1 ...] [--sizes 8192 ...]   (the stepping section: a partial rerun is quick)

1. stepping: obsjax against gymnasium's Python envs, plain and vectorised (``env_throughput``);
2. training and 3. evaluation: obsjax TRPO / PPO against sb3-contrib TRPO / stable-baselines3
   PPO at the same settings and budget, then 1000 evaluation episodes against ``evaluate_policy``
   (``versus_sb3``);
4. compile times, reported on their own;
5. how close to the machine's limit: the matmul rate measured in the same run, the FLOPs per
   env-step of training counted from the network shapes, and the fraction achieved.

Writes ``benchmarks.json`` and ``benchmarks.md`` (the README's tables) into ``--out``, plus each
part's own JSON / markdown and the plots ``figures/stepping.png`` and
``figures/learning_curves.png``. Comparison packages (stable-baselines3, sb3-contrib, torch,
gymnasium) come from the ``bench`` extra; a missing one is named and its side skipped.
Goals: stepping >= 100x gymnasium's loop at 8192 envs; training >= 50x sb3-contrib TRPO for one
seed and >= 200x with 16 seeds vmapped; equal or better return at the same budget; evaluation
>= 100x ``evaluate_policy``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import obsjax  # noqa: E402
from benchmarks import env_throughput, versus_sb3  # noqa: E402
from benchmarks.machine import describe  # noqa: E402
from benchmarks.train_speed import matmul_gflops  # noqa: E402

SECTIONS = ("stepping", "training", "limit")
GOALS = {
    "stepping_x_gym_loop_8192": 100,
    "training_x_sb3_1_seed": 50,
    "training_x_sb3_16_seeds": 200,
    "evaluation_x_evaluate_policy": 100,
}


def goals(results: dict) -> list[dict]:
    """Each goal with the measured value, met or missed (None where the baseline was not run)."""
    rows = []
    st = results.get("stepping")
    if st:
        big = 8192 if 8192 in st["sizes"] else max(st["sizes"])
        for r in st["rows"]:
            g = st["gymnasium"].get(r["env"])
            if g and g["loop"] and r["mode"] == "B":
                rows.append(
                    {
                        "goal": f"stepping {r['env']} (B) @{big} envs vs gymnasium loop",
                        "target": GOALS["stepping_x_gym_loop_8192"],
                        "value": r["rates"][big] / g["loop"],
                    }
                )
    tr = results.get("training")
    if tr:
        for r in tr["rows"]:
            if r["baseline"] is None:
                continue
            rows.append(
                {
                    "goal": f"training {r['env']} {r['algo']} 1 seed vs baseline",
                    "target": GOALS["training_x_sb3_1_seed"],
                    "value": r["speedup_1_seed"],
                }
            )
            if r["obsjax_many"]["seeds"] > 1:
                rows.append(
                    {
                        "goal": f"training {r['env']} {r['algo']} {r['obsjax_many']['seeds']} seeds vs baseline",
                        "target": GOALS["training_x_sb3_16_seeds"],
                        "value": r["speedup_many_seeds"],
                    }
                )
            rows.append(
                {
                    "goal": f"final return {r['env']} {r['algo']} (obsjax 1 seed / baseline)",
                    "target": r["baseline"]["final_return"],
                    "value": r["obsjax"]["final_return"],
                    "kind": "return",
                }
            )
        for e in tr["evaluation"]:
            if e["speedup"] is not None:
                rows.append(
                    {
                        "goal": f"evaluation {e['env']} 1000 episodes vs evaluate_policy",
                        "target": GOALS["evaluation_x_evaluate_policy"],
                        "value": e["speedup"],
                    }
                )
    for r in rows:
        r["met"] = bool(r["value"] >= r["target"])
    return rows


def limit_section(results: dict) -> dict:
    rates = matmul_gflops(quick=results["quick"])
    rows = []
    tr = results.get("training")
    for r in (tr or {}).get("rows", []):
        runs = [("1 seed", r["obsjax"])] + (
            [(f"{r['obsjax_many']['seeds']} seeds", r["obsjax_many"])] if r["obsjax_many"]["seeds"] > 1 else []
        )
        for label, s in runs:
            gflops = s["flops_per_env_step"] * s["env_steps_per_s"] / 1e9
            rows.append(
                {
                    "env": r["env"],
                    "algo": r["algo"],
                    "seeds": label,
                    "kflop_per_env_step": s["flops_per_env_step"] / 1e3,
                    "gflops": gflops,
                    "fraction": gflops / rates["16384x64@64x64"],
                }
            )
    return {"matmul_gflops": rates, "rows": rows}


def markdown(results: dict) -> str:
    m = results["machine"]
    out = [
        f"Measured {results['date']} on {m['cpu']}, {m['cores']} cores, JAX {m['jax']} ({m['backend']}); "
        f"{results['wall_s']:.0f} s in "
        f"all{' (--quick: smoke budgets, not the numbers to quote)' if results['quick'] else ''}.",
        "",
    ]
    if results.get("goals"):
        out += ["### Goals", "", "| goal | target | measured | met |", "|---|---|---|---|"]
        for g in results["goals"]:
            fmt = (lambda v: f"{v:.1f}") if g.get("kind") == "return" else env_throughput.ratio
            out.append(
                f"| {g['goal']} | {'>= ' + fmt(g['target'])} | {fmt(g['value'])} | {'yes' if g['met'] else 'no'} |"
            )
        out.append("")
    if results.get("stepping"):
        out += [f"### 1. Stepping{_when(results['stepping'])}", "", env_throughput.markdown(results["stepping"])]
    if results.get("training"):
        out += [
            f"### 2-3. Training and evaluation{_when(results['training'])}",
            "",
            versus_sb3.markdown(results["training"]),
        ]
    comp = compile_times(results)
    if comp:
        out += [
            "### 4. Compile time (obsjax; stable-baselines compiles nothing)",
            "",
            "| what | compile s |",
            "|---|---|",
        ]
        out += [f"| {k} | {v:.1f} |" for k, v in comp.items()] + [""]
    lim = results.get("limit")
    if lim:
        rates = ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in lim["matmul_gflops"].items())
        out += [
            f"### 5. Distance from the machine's limit{_when(lim)}",
            "",
            f"Jitted matmuls in this run: {rates}.",
            "",
            "| env | algo | seeds | kFLOP / env-step | achieved GFLOP/s | of the 16384x64 matmul rate |",
            "|---|---|---|---|---|---|",
        ]
        out += [
            f"| {r['env']} | {r['algo']} | {r['seeds']} | {r['kflop_per_env_step']:.0f} | {r['gflops']:.1f} | "
            f"{r['fraction']:.0%} |"
            for r in lim["rows"]
        ] + [""]
    return "\n".join(out)


def _when(section: dict) -> str:
    return f" (measured {section['date']})" if section.get("date") else ""


def compile_times(results: dict) -> dict:
    comp = {}
    st = results.get("stepping")
    if st:
        for r in st["rows"]:
            vals = list(r["compile_s"].values())
            comp[f"stepping {r['env']} {r['mode']} (mean over sizes)"] = sum(vals) / len(vals)
    tr = results.get("training")
    if tr:
        for r in tr["rows"]:
            comp[f"training {r['env']} {r['algo']} 1 seed (whole run, one program)"] = r["obsjax"]["compile_s"]
            if r["obsjax_many"]["seeds"] > 1:
                comp[f"training {r['env']} {r['algo']} {r['obsjax_many']['seeds']} seeds"] = r["obsjax_many"][
                    "compile_s"
                ]
        for e in tr["evaluation"]:
            comp[f"evaluation {e['env']} {e['obsjax']['episodes']} episodes"] = e["obsjax"]["compile_s"]
    return comp


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="smoke budgets: CartPole only, tiny sizes (about a minute)"
    )
    parser.add_argument("--out", default="benchmarks/results", help="folder for the JSON, markdown and plots")
    parser.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument(
        "--envs", nargs="+", choices=obsjax.ENV_IDS, help="stepping: only these envs (default: all; --quick CartPole)"
    )
    parser.add_argument(
        "--sizes", nargs="+", type=int, help=f"stepping: these numbers of envs (default {env_throughput.SIZES})"
    )
    args = parser.parse_args(argv)
    if args.sizes is not None and any(n < 1 for n in args.sizes):
        parser.error(f"--sizes must be positive, got {args.sizes}")
    log = lambda s: print(s, flush=True)  # noqa: E731
    out = pathlib.Path(args.out)
    t0 = time.perf_counter()
    results = {"machine": describe(), "quick": args.quick, "date": time.strftime("%Y-%m-%d")}
    previous = out / "benchmarks.json"
    if set(args.sections) != set(SECTIONS) and previous.exists():
        # a partial rerun keeps the other sections of the last run (their own dates say when)
        old = json.loads(previous.read_text())
        if old.get("quick") == args.quick and old.get("machine", {}).get("cpu") == results["machine"]["cpu"]:
            for name in ("stepping", "training", "limit"):
                if name in old and name not in args.sections:
                    results[name] = env_throughput.from_json(old[name]) if name == "stepping" else old[name]
    log(f"machine: {results['machine']}")
    if "stepping" in args.sections:
        log("== 1. stepping: obsjax vs gymnasium")
        stepping = env_throughput.run(args.quick, envs=args.envs, sizes=args.sizes, log=log)
        results["stepping"] = {**stepping, "date": time.strftime("%Y-%m-%d %H:%M")}
        env_throughput.write(results["stepping"], out)
    if "training" in args.sections:
        log("== 2-3. training and evaluation: obsjax vs stable-baselines")
        results["training"] = {**versus_sb3.run(args.quick, log=log), "date": time.strftime("%Y-%m-%d %H:%M")}
        versus_sb3.write(results["training"], out)
    if "limit" in args.sections:
        log("== 5. distance from the machine's limit")
        results["limit"] = {**limit_section(results), "date": time.strftime("%Y-%m-%d %H:%M")}
    results["goals"] = goals(results)
    results["compile_s"] = compile_times(results)
    results["wall_s"] = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "benchmarks.json").write_text(json.dumps(results, indent=2))
    (out / "benchmarks.md").write_text(markdown(results))
    log(markdown(results))
    log(f"wrote {out / 'benchmarks.json'} and {out / 'benchmarks.md'} ({results['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
