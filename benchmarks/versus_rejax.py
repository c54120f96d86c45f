"""obsjax's PPO against rejax's, a JAX peer, at identical settings, side by side in one run.

    python benchmarks/versus_rejax.py [--venv benchmarks/.venv-rejax] [--envs CartPole-v1 Pendulum-v1]
                                      [--steps 131072] [--seeds 16] [--rounds 3] [--repeats 1]
                                      [--out benchmarks/results/rejax] [--cpu-devices 1]
                                      [--obsjax-choices rejax|sb3]

rejax 0.1.3 unpacks gymnax's old five-value ``step`` and breaks on the gymnax 1.0 obsjax is built
on, so it runs in a virtual environment of its own (``--venv``: made on first use with
``pip install rejax==0.1.3 gymnax==0.0.9`` and this process's JAX version; if that cannot be made,
the comparison is skipped with a message). Both sides train each env's original task, with the
same settings: 16 envs x 128 steps per update, 10 epochs of 8 minibatches, Adam at 3e-4, gamma
0.99, GAE lambda 0.95, clip 0.2, no entropy term, value coefficient 0.5, gradients clipped
at 0.5, 64x64 tanh actor and critic, no observation or reward normalisation, and the same
env-step budget. For each: compile time, env-steps/s (compile excluded, after a warm-up) for 1 seed
and for ``--seeds`` seeds vmapped in one call, and the final return: each library's own evaluation
of its trained policy, 128 episodes with sampled actions (rejax's ``evaluate``; obsjax's
``make_evaluate``). The sides are timed in ``--rounds`` rounds per env, rejax's ``--repeats`` runs
and then obsjax's in each (obsjax's programs compiled once, rejax's process started anew each
round), since this shared host's speed drifts by a third over minutes: env-steps/s is each side's
fastest run of any round, and each round's ratio, of two runs minutes apart at most, is reported
beside it.

rejax's PPO makes three choices stable-baselines3's, obsjax's default, does not: its
``max_grad_norm`` clips each gradient component (``optax.clip``), not one norm over both networks;
it clips the value loss (PPO2's form, with a factor 1/2); and its networks start from flax's
default kernels (lecun_normal; stable-baselines3's are orthogonal, the policy's output at 0.01).
With ``--obsjax-choices rejax`` (the default) obsjax's side makes the same three through its own
settings (``grad_clip="elementwise"``, ``vf_clip`` = the clip range with ``vf_coef`` halved,
``weight_init="lecun"``), so the two compute the same update; with ``sb3`` it keeps its defaults,
under which the critic's gradient (unnormalised Pendulum returns in the hundreds) holds the
actor's back under the joint norm. What still differs: rejax's Adam eps is 1e-8 (obsjax 1e-5),
and obsjax trains through its costly-observation wrapper in scenario ``none`` (every observation
taken, free), rejax the bare gymnax env.
Writes ``rejax.json`` and ``rejax.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import time
from typing import Any

import jax

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import summary  # noqa: E402
from benchmarks.part import write  # noqa: E402

ENVS = ("CartPole-v1", "Pendulum-v1")
SETTINGS: dict[str, Any] = {"num_envs": 16, "num_steps": 128, "epochs": 10, "minibatches": 8, "lr": 3e-4, "gamma": 0.99,
            "lam": 0.95, "clip": 0.2, "ent": 0.0, "vf": 0.5, "max_grad_norm": 0.5, "hidden": (64, 64)}  # fmt: skip
EVAL_EPISODES = 128
# obsjax's settings for each --obsjax-choices: rejax's (elementwise gradient clip; value loss clipped
# PPO2's way, 0.5 * mean max(...), so vf_coef halved; flax's default kernels), or stable-baselines3's
# (obsjax's defaults)
CHOICES: dict[str, dict[str, Any]] = {
    "rejax": {
        "grad_clip": "elementwise",
        "vf_clip": SETTINGS["clip"],
        "vf_coef": SETTINGS["vf"] / 2,
        "weight_init": "lecun",
    },  # fmt: skip
    "sb3": {},
}

REJAX_SIDE = r"""
import json, sys, time
import jax, jax.numpy as jnp, numpy as np
from rejax import PPO
env_id, steps, seeds, s = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), json.loads(sys.argv[4])
repeats = int(sys.argv[5])
algo = PPO.create(env=env_id, num_envs=s["num_envs"], num_steps=s["num_steps"], num_epochs=s["epochs"],
                  num_minibatches=s["minibatches"], learning_rate=s["lr"], gamma=s["gamma"], gae_lambda=s["lam"],
                  clip_eps=s["clip"], ent_coef=s["ent"], vf_coef=s["vf"], max_grad_norm=s["max_grad_norm"],
                  total_timesteps=steps, eval_freq=steps, skip_initial_evaluation=True,
                  agent_kwargs={"activation": "tanh", "hidden_layer_sizes": s["hidden"]})
out = {"jax": jax.__version__, "devices": jax.local_device_count()}
for n in (1, seeds):
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    if jax.local_device_count() > 1 and n % jax.local_device_count() == 0:  # split over the devices, as obsjax's
        mesh = jax.sharding.Mesh(np.array(jax.devices()), ("batch",))
        keys = jax.device_put(keys, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")))
    fn = jax.jit(jax.vmap(algo.train))
    t0 = time.perf_counter(); compiled = fn.lower(keys).compile(); compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(keys))  # warm
    runs_s = []
    for _ in range(repeats):
        t0 = time.perf_counter(); ts, (lengths, returns) = jax.block_until_ready(compiled(keys))
        runs_s.append(time.perf_counter() - t0)
    out[str(n)] = {"compile_s": compile_s, "env_steps_per_s": n * steps / min(runs_s), "runs_s": runs_s,
                   "final_return": float(jnp.mean(returns[:, -1]))}
print("RESULT " + json.dumps(out))
"""


def ensure_venv(venv: pathlib.Path, log=print) -> pathlib.Path | None:
    """The rejax venv's python, made on first use; None (and why, logged) when it cannot be made."""
    python = venv / "bin" / "python"
    if python.exists():
        return python
    log(f"making {venv} for rejax (rejax 0.1.3, gymnax 0.0.9, jax {jax.__version__}); once")
    try:
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, timeout=300)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "rejax==0.1.3", "gymnax==0.0.9",
                        f"jax=={jax.__version__}"], check=True, capture_output=True, timeout=1800)  # fmt: skip
    except (subprocess.SubprocessError, OSError) as error:
        detail = getattr(error, "stderr", b"") or b""
        log(f"rejax is skipped: its environment could not be made ({error}; {detail.decode()[-300:]})")
        return None
    return python


def rejax_side(python: pathlib.Path, env_id: str, steps: int, seeds: int, repeats: int, devices: int = 1) -> dict:
    """rejax's run in its own venv; with ``devices`` > 1 its seeds are split over as many CPU devices
    (``JAX_NUM_CPU_DEVICES``), as obsjax's are, so that both sides use the cores alike."""
    argv = [str(python), "-c", REJAX_SIDE, env_id, str(steps), str(seeds), json.dumps(SETTINGS), str(repeats)]
    env = {"JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": str(devices)}
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=3600, env=env)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise RuntimeError(f"rejax on {env_id} failed: {proc.stderr[-2000:]}")
    return json.loads(lines[-1].removeprefix("RESULT "))


def obsjax_config(env_id: str, steps: int, choices: str = "rejax"):
    """obsjax's PPO ``TrainConfig`` at ``SETTINGS`` with ``CHOICES[choices]``, for ``steps`` env-steps,
    the original task (scenario ``none``)."""
    from obsjax.agents import TrainConfig

    s = SETTINGS
    batch = s["num_envs"] * s["num_steps"]
    config = TrainConfig.create(env=env_id, scenario="none", algo="ppo", num_envs=s["num_envs"],
                                timesteps_per_batch=batch, total_timesteps=steps, epochs=s["epochs"],
                                minibatch=batch // s["minibatches"], lr=s["lr"], gamma=s["gamma"], lam=s["lam"],
                                clip_eps=s["clip"], ent_coef=s["ent"], vf_coef=s["vf"],
                                max_grad_norm=s["max_grad_norm"], hidden=s["hidden"])  # fmt: skip
    return config.replace(**CHOICES[choices]).validate()


def obsjax_prepare(env_id: str, steps: int, seeds: int, choices: str = "rejax") -> dict:
    """obsjax's training for 1 and ``seeds`` seeds, each compiled and run once (the warm-up), kept
    for ``obsjax_time``'s timed runs: ``{n: (compiled, keys, compile_s, final state)}`` and the
    trainer."""
    from obsjax import processes
    from obsjax.experiment import build_trainer

    trainer = build_trainer(obsjax_config(env_id, steps, choices))
    programs = {}
    for n in (1, seeds):
        keys = processes.shard(jax.random.split(jax.random.PRNGKey(0), n), n)  # over the devices (--cpu-devices)
        fn = jax.jit(jax.vmap(lambda k: trainer.train(k)[0]))
        t0 = time.perf_counter()
        compiled = fn.lower(keys).compile()
        compile_s = time.perf_counter() - t0
        state = jax.block_until_ready(compiled(keys))  # warm
        programs[n] = (compiled, keys, compile_s, state)
    return {"trainer": trainer, "programs": programs}


def obsjax_time(prepared: dict, repeats: int) -> dict:
    """``repeats`` timed runs of each of ``prepared``'s programs: ``{str(n): [seconds, ...]}`` (keyed
    as ``rejax_side``'s result is)."""
    out = {}
    for n, (compiled, keys, _, _) in prepared["programs"].items():
        runs_s = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(keys))
            runs_s.append(time.perf_counter() - t0)
        out[str(n)] = runs_s
    return out


def obsjax_result(prepared: dict, steps: int, runs: list[dict]) -> dict:
    """rejax's result layout for obsjax's side: per seed count its compile time, env-steps/s from
    the fastest of every round's runs, those runs, and the trained policies' final return."""
    import numpy as np

    from obsjax.evaluation import make_evaluate

    trainer = prepared["trainer"]
    evaluate = make_evaluate(trainer.env, trainer.policy, EVAL_EPISODES)
    out = {}
    for n, (_, _, compile_s, state) in prepared["programs"].items():
        runs_s = [t for r in runs for t in r[str(n)]]
        eval_keys = jax.random.split(jax.random.PRNGKey(1), n)
        stats = jax.jit(jax.vmap(evaluate, in_axes=(0, 0, None)))(
            state.params["actor"], eval_keys, trainer.hyper.env_params
        )
        out[str(n)] = {"compile_s": compile_s, "env_steps_per_s": n * steps / min(runs_s), "runs_s": runs_s,
                       "final_return": float(np.mean(np.asarray(stats.task_return)))}  # fmt: skip
    return out


def merge_rounds(rounds: list[dict], steps: int) -> dict:
    """One side's rounds (``rejax_side`` results) as one: the first round's compile time and final
    return (every round trains the same keys), env-steps/s from the fastest run of any round."""
    out = {k: v for k, v in rounds[0].items() if not k.isdigit()}
    for n in (k for k in rounds[0] if k.isdigit()):
        runs_s = [t for r in rounds for t in r[n]["runs_s"]]
        out[n] = {**rounds[0][n], "env_steps_per_s": int(n) * steps / min(runs_s), "runs_s": runs_s}
    return out


def round_ratios(obsjax_runs: list[dict], rejax_rounds: list[dict]) -> dict:
    """obsjax's env-steps/s over rejax's within each round (each side's fastest run of that round,
    the two timed one after the other): ``{n: [ratio per round]}``."""
    return {n: [min(x[n]["runs_s"]) / min(o[n]) for o, x in zip(obsjax_runs, rejax_rounds)] for n in obsjax_runs[0]}


def markdown(results: dict) -> str:
    n = results["seeds"]
    choices = results.get("obsjax_choices", "sb3")
    lines = [f"PPO at identical settings ({results['settings']}; obsjax's choices: {choices}'s "
             f"{CHOICES[choices]}), {results['steps']:,} env-steps a seed; "
             f"machine: {results['machine']}; rejax {results.get('rejax_jax', '?')} JAX.", "",
             f"| env | library | compile s | env-steps/s, 1 seed | env-steps/s, {n} seeds | final return, 1 seed | "
             f"final return, {n} seeds (mean) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in results["rows"]:
        for lib in ("obsjax", "rejax"):
            r = row.get(lib)
            if r is None:
                continue
            lines.append(f"| {row['env']} | {lib} | {r['1']['compile_s']:.1f} | {r['1']['env_steps_per_s']:,.0f} | "
                         f"{r[str(n)]['env_steps_per_s']:,.0f} | {r['1']['final_return']:.1f} | "
                         f"{r[str(n)]['final_return']:.1f} |")  # fmt: skip
        if row.get("rejax"):
            o, x = row["obsjax"], row["rejax"]
            one = o["1"]["env_steps_per_s"] / x["1"]["env_steps_per_s"]
            many = o[str(n)]["env_steps_per_s"] / x[str(n)]["env_steps_per_s"]
            per = row.get("round_ratios")
            if per:  # and each round's ratio: the two sides timed one after the other
                one_r, many_r = (", ".join(f"{v:.2f}" for v in per[k]) for k in ("1", str(n)))
                lines.append(f"| {row['env']} | obsjax / rejax | | {one:.2f}x (rounds {one_r}) | "
                             f"{many:.2f}x (rounds {many_r}) | | |")  # fmt: skip
            else:
                lines.append(f"| {row['env']} | obsjax / rejax | | {one:.2f}x | {many:.2f}x | | |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--venv", default="benchmarks/.venv-rejax", help="rejax's own virtual environment")
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS))
    parser.add_argument("--steps", type=int, default=131_072, help="env-steps per seed")
    parser.add_argument("--seeds", type=int, default=16, help="seeds vmapped in one call")
    parser.add_argument(
        "--repeats", type=int, default=1, help="timed runs of each compiled call per round after a warm-up"
    )
    parser.add_argument(
        "--rounds", type=int, default=3,
        help="rounds per env, each rejax's timed runs then obsjax's, so both sides meet the host's same "
        "moments; env-steps/s from the fastest run of any round, and each round's ratio reported",
    )  # fmt: skip
    parser.add_argument("--out", default="benchmarks/results/rejax")
    parser.add_argument(
        "--cpu-devices", type=int, default=1, metavar="N",
        help="CPU devices to split each side's seeds over (both sides alike; default 1: one device)",
    )  # fmt: skip
    parser.add_argument(
        "--obsjax-choices", choices=sorted(CHOICES), default="rejax",
        help="obsjax's PPO choices: rejax's (elementwise gradient clip, clipped value loss, flax's default "
        "kernels; the default) or stable-baselines3's (obsjax's own defaults)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    batch = SETTINGS["num_envs"] * SETTINGS["num_steps"]
    if args.steps < batch or args.steps % batch or args.seeds < 2 or args.repeats < 1 or args.rounds < 1:
        parser.error(
            f"--steps must be a positive multiple of the batch ({batch}), --seeds >= 2, --repeats and --rounds >= 1"
        )
    if args.cpu_devices < 1:
        parser.error(f"--cpu-devices must be >= 1, got {args.cpu_devices}")
    from obsjax import processes

    processes.set_cpu_devices(str(args.cpu_devices), args.seeds)  # obsjax's side, before any JAX op
    python = ensure_venv(pathlib.Path(args.venv))
    rows = []
    rejax_jax = None
    for env_id in args.envs:
        # obsjax's programs compiled once and kept; then in each round rejax's process (its compile,
        # a warm-up, its timed runs) and right after it obsjax's timed runs, so that a host whose
        # speed drifts over minutes (a shared machine's) moves both sides of a round alike
        row: dict = {"env": env_id}
        prepared = obsjax_prepare(env_id, args.steps, args.seeds, args.obsjax_choices)
        rejax_rounds, obsjax_runs = [], []
        for r in range(args.rounds):
            if python is not None:
                x = rejax_side(python, env_id, args.steps, args.seeds, args.repeats, args.cpu_devices)
                rejax_jax = x.pop("jax")
                rejax_rounds.append(x)
            obsjax_runs.append(obsjax_time(prepared, args.repeats))
            print(f"{env_id} round {r + 1} of {args.rounds}: obsjax / rejax "
                  + (", ".join(f"{k} seed(s) {v[-1]:.2f}x" for k, v in round_ratios(obsjax_runs, rejax_rounds).items())
                     if rejax_rounds else "(no rejax)"), flush=True)  # fmt: skip
        if rejax_rounds:
            row["rejax"] = merge_rounds(rejax_rounds, args.steps)
            row["round_ratios"] = round_ratios(obsjax_runs, rejax_rounds)
        row["obsjax"] = obsjax_result(prepared, args.steps, obsjax_runs)
        rows.append(row)
        print(json.dumps(row), flush=True)
    results = {"machine": summary(), "steps": args.steps, "seeds": args.seeds, "repeats": args.repeats,
               "rounds": args.rounds,
               "cpu_devices": args.cpu_devices, "obsjax_choices": args.obsjax_choices,
               "settings": SETTINGS, "rejax_jax": rejax_jax, "rows": rows}  # fmt: skip
    write(pathlib.Path(args.out), "rejax", results, markdown)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
