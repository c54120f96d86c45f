"""TRPO's early-exit line search against evaluating every try, side by side (issue 12).

    python benchmarks/linesearch.py [--updates 20] [--out benchmarks/results/linesearch]

CartPole-v1 B at the paper's batch (1024 env-steps from one env, Table 3's TRPO), 1 seed and 16
seeds vmapped; each layout is timed early-exit, all tries, early-exit, all tries (one compiled
chunk of ``--updates`` each after a warm-up), and the better of each pair is reported. The two
choose the same step (tested), so the trained numbers are identical: only the time differs.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--out", default="benchmarks/results/linesearch")
    args = parser.parse_args(argv)
    rows = []
    for seeds in (1, 16):
        programs: dict = {}
        for early in (True, False):
            config = TrainConfig.create(env="CartPole-v1", scenario="B", linesearch_early_exit=early)
            trainer = build_trainer(config)
            state = jax.jit(jax.vmap(trainer.init))(jax.random.split(jax.random.PRNGKey(0), seeds))
            run = jax.jit(jax.vmap(lambda s, t=trainer: t.run(s, None, args.updates)))
            state, _ = jax.block_until_ready(run(state))  # compile and warm up
            programs[early] = (run, state)
        best: dict = {True: float("inf"), False: float("inf")}
        for early in (True, False, True, False):
            run, state = programs[early]
            t0 = time.perf_counter()
            _, metrics = jax.block_until_ready(run(state))
            best[early] = min(best[early], time.perf_counter() - t0)
        rate = {k: seeds * args.updates * 1024 / v for k, v in best.items()}
        rows.append(
            {"seeds": seeds, "early_exit": rate[True], "all_tries": rate[False], "ratio": rate[True] / rate[False]}
        )
        print(f"{seeds} seed(s): early exit {rate[True]:,.0f} env-steps/s, all tries {rate[False]:,.0f} "
              f"({rate[True] / rate[False]:.2f}x)", flush=True)  # fmt: skip
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {"machine": describe(), "date": time.strftime("%Y-%m-%d %H:%M"), "updates": args.updates, "rows": rows}
    (out / "linesearch.json").write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
