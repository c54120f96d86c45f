"""Training and evaluation: obsjax against stable-baselines3 / sb3-contrib, side by side in one run.

    python benchmarks/versus_sb3.py [--quick] [--out benchmarks/results]

On each environment's original task (gymnasium's ``CartPole-v1``, ``Pendulum-v1`` and
``MountainCarContinuous-v0``; obsjax's are checked step for step against them):

- **TRPO**: obsjax against sb3-contrib's ``TRPO`` with the paper's Table 3 hyperparameters and
  the same env-step budget: 1024-step batches from one env, gamma 0.98, GAE 0.9, max KL 0.000193,
  damping 2.35e-5, 10 CG iterations, value function 10 epochs of Adam at 0.00428 over minibatches
  of 128, Fisher products on every 5th sample, halving line search of 10 tries, separate 64x64
  tanh actor and critic. sb3-contrib's TRPO has no entropy term, so obsjax runs with
  ``entcoeff 0`` here (the paper's 0.01118 elsewhere).
- **PPO**: obsjax against stable-baselines3's ``PPO``, both with 1024-step batches, 10 epochs of
  minibatches of 64, lr 3e-4, clip 0.2, gamma 0.98, GAE 0.9, no entropy, value coefficient 0.5,
  gradient norm 0.5.
- obsjax also trains **16 seeds vmapped in one call**; stable-baselines trains one seed per
  process, so its 16-seed time is 16 times its one-seed time.
- **Evaluation**: the trained TRPO agents play 1000 episodes each (stochastic policies, as
  ``evaluate_policy(deterministic=False)``), obsjax in one jitted call, stable-baselines3 through
  ``evaluate_policy``. On the envs with long episodes stable-baselines3 plays fewer episodes
  (``SB3_EVAL_EPISODES``) and its time is scaled to 1000, as the table says.

Times: obsjax's compile time is reported on its own; its wall-clock curve is the run alone.
Ratios come from the same run, obsjax timed before and after each stable-baselines run (the
mean of the two). Learning curves: task return (mean of the last 100 training episodes, as both
libraries log it) against env-steps and against wall-clock seconds.
"""

from __future__ import annotations

import pathlib
import sys
import time
from typing import Any

import jax
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks import part  # noqa: E402
from benchmarks.env_throughput import ratio  # noqa: E402
from benchmarks.machine import describe  # noqa: E402
from benchmarks.train_speed import flops_per_env_step  # noqa: E402
from obsjax.agents import TrainConfig  # noqa: E402
from obsjax.evaluation import make_evaluate  # noqa: E402
from obsjax.experiment import build_trainer  # noqa: E402

ENVS = ("CartPole-v1", "Pendulum-v1", "MountainCarContinuous-v0")
BUDGET = {"CartPole-v1": 100_352, "Pendulum-v1": 200_704, "MountainCarContinuous-v0": 100_352}  # 98 and 196 batches
SB3_EVAL_EPISODES = {"CartPole-v1": 1000, "Pendulum-v1": 200, "MountainCarContinuous-v0": 100}
PAPER_TRPO: dict[str, Any] = dict(
    gamma=0.98,
    lam=0.9,
    max_kl=0.000193,
    cg_damping=2.35e-5,
    cg_iters=10,
    vf_iters=10,
    vf_stepsize=0.00428,
    vf_minibatch=128,
    fvp_subsample=5,
    linesearch_tries=10,
    entcoeff=0.0,
)
PPO: dict[str, Any] = dict(
    gamma=0.98, lam=0.9, lr=3e-4, epochs=10, minibatch=64, clip_eps=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5
)


def sb3_common(seed: int) -> dict[str, Any]:
    """What every stable-baselines side here shares: separate 64x64 tanh actor and critic (the
    paper's network, and obsjax's), the seed, the CPU, no printing."""
    import torch

    return dict(
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh),
        seed=seed,
        device="cpu",
        verbose=0,
    )


def sb3_paper_trpo(env, seed: int):
    """sb3-contrib's ``TRPO`` with Table 3's settings (``PAPER_TRPO``) where it has them: 1024-step
    batches, the critic's Adam and minibatches, CG, damping, the halving line search, Fisher products
    on every 5th sample, separate 64x64 tanh actor and critic; no entropy term (it has none)."""
    from sb3_contrib import TRPO

    p = PAPER_TRPO
    return TRPO(
        "MlpPolicy",
        env,
        learning_rate=p["vf_stepsize"], n_steps=1024, batch_size=p["vf_minibatch"], gamma=p["gamma"],
        cg_max_steps=p["cg_iters"], cg_damping=p["cg_damping"], line_search_shrinking_factor=0.5,
        line_search_max_iter=p["linesearch_tries"], n_critic_updates=p["vf_iters"], gae_lambda=p["lam"],
        normalize_advantage=True, target_kl=p["max_kl"], sub_sampling_factor=p["fvp_subsample"],
        **sb3_common(seed),
    )  # fmt: skip


def comparison_packages() -> dict:
    """Which comparison packages import; each missing one is named, and its side is skipped."""
    found = {}
    for name in ("torch", "stable_baselines3", "sb3_contrib", "gymnasium"):
        try:
            module = __import__(name)
            found[name] = getattr(module, "__version__", "?")
        except ImportError:
            found[name] = None
    return found


# ------------------------------------------------------------------ obsjax
def obsjax_train(env: str, algo: str, budget: int, seeds: int) -> dict:
    settings = PAPER_TRPO if algo == "trpo" else PPO
    config = TrainConfig.create(
        env=env, scenario="none", algo=algo, seeds=seeds, total_timesteps=budget, **settings
    ).validate()
    trainer = build_trainer(config)
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    train = jax.jit(jax.vmap(trainer.train))
    t0 = time.perf_counter()
    compiled = train.lower(keys).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, metrics = jax.block_until_ready(compiled(keys))
    run_s = time.perf_counter() - t0
    ret = np.asarray(metrics.task_return)  # (seeds, updates)
    steps = np.asarray(metrics.env_steps)[0]
    updates = ret.shape[1]
    curve = np.nanmean(np.where(np.isfinite(ret), ret, np.nan), axis=0)
    return {
        "seeds": seeds,
        "compile_s": compile_s,
        "run_s": run_s,
        "env_steps_per_s": seeds * int(steps[-1]) / run_s,
        "flops_per_env_step": flops_per_env_step(config, trainer),
        "final_return": float(curve[-1]),
        "final_return_per_seed": ret[:, -1].tolist(),
        "curve": {
            "env_steps": steps.tolist(),
            "wall_s": (run_s * (np.arange(updates) + 1) / updates).tolist(),
            "task_return": curve.tolist(),
        },
        "_trainer": trainer,
        "_state": state,
    }


def obsjax_evaluate(trainer, state, episodes: int) -> dict:
    evaluate = make_evaluate(trainer.env, trainer.policy, episodes, "stochastic")
    actor = jax.tree.map(lambda x: x[0], state.params["actor"])
    key = jax.random.PRNGKey(7)
    t0 = time.perf_counter()
    compiled = evaluate.lower(actor, key, trainer.hyper.env_params).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for i in range(2):
        t0 = time.perf_counter()
        stats = jax.block_until_ready(compiled(actor, jax.random.fold_in(key, i), trainer.hyper.env_params))
        times.append(time.perf_counter() - t0)
    return {
        "episodes": episodes,
        "compile_s": compile_s,
        "run_s": times,
        "return": float(np.mean(stats.task_return)),
        "episode_length": float(np.mean(stats.length)),
    }


# ------------------------------------------------------------------ stable-baselines
def sb3_train(env: str, algo: str, budget: int) -> dict:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    class Curve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.rows, self.t0 = [], None

        def _on_training_start(self):
            self.t0 = time.perf_counter()

        def _on_step(self):
            return True

        def _on_rollout_end(self):
            buf = [e["r"] for e in self.model.ep_info_buffer]
            self.rows.append(
                (self.num_timesteps, time.perf_counter() - self.t0, float(np.mean(buf)) if buf else float("nan"))
            )

    vec = make_vec_env(env, n_envs=1, seed=0)
    if algo == "trpo":
        model: Any = sb3_paper_trpo(vec, seed=0)
    else:
        from stable_baselines3 import PPO as SB3PPO

        p = PPO
        model = SB3PPO(
            "MlpPolicy",
            vec,
            learning_rate=p["lr"],
            n_steps=1024,
            batch_size=p["minibatch"],
            n_epochs=p["epochs"],
            gamma=p["gamma"],
            gae_lambda=p["lam"],
            clip_range=p["clip_eps"],
            ent_coef=p["ent_coef"],
            vf_coef=p["vf_coef"],
            max_grad_norm=p["max_grad_norm"],
            **sb3_common(0),
        )
    curve = Curve()
    t0 = time.perf_counter()
    model.learn(total_timesteps=budget, callback=curve)
    run_s = time.perf_counter() - t0
    steps, wall, ret = (list(x) for x in zip(*curve.rows))
    return {
        "seeds": 1,
        "run_s": run_s,
        "env_steps_per_s": model.num_timesteps / run_s,
        "final_return": ret[-1],
        "curve": {"env_steps": steps, "wall_s": wall, "task_return": ret},
        "torch_threads": torch.get_num_threads(),
        "_model": model,
    }


def sb3_evaluate(model, env: str, episodes: int) -> dict:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    vec = make_vec_env(env, n_envs=1, seed=123)
    t0 = time.perf_counter()
    returns, lengths = evaluate_policy(
        model, vec, n_eval_episodes=episodes, deterministic=False, return_episode_rewards=True
    )
    run_s = time.perf_counter() - t0
    return {
        "episodes": episodes,
        "run_s": run_s,
        "run_s_per_1000": run_s * 1000 / episodes,
        "return": float(np.mean(returns)),
        "episode_length": float(np.mean(lengths)),
    }


# ------------------------------------------------------------------ the comparison
def run(quick: bool = False, envs=None, log=print) -> dict:
    packages = comparison_packages()
    have_sb3 = all(packages[p] for p in ("torch", "stable_baselines3", "gymnasium"))
    have_contrib = have_sb3 and packages["sb3_contrib"] is not None
    missing = [p for p, v in packages.items() if v is None]
    if missing:
        log(
            f"comparison packages missing: {', '.join(missing)}; their side is skipped "
            "(pip install -e '.[bench]' installs them; torch==2.13.0 is the CPU build)"
        )
    envs = list(envs or (["CartPole-v1"] if quick else ENVS))
    results: dict[str, Any] = {"machine": describe(), "packages": packages, "rows": [], "evaluation": []}
    for env in envs:
        budget = 2048 if quick else BUDGET[env]
        for algo in ("trpo", "ppo"):
            baseline_ok = have_contrib if algo == "trpo" else have_sb3
            first = obsjax_train(env, algo, budget, 1)
            log(
                f"{env} {algo}: obsjax 1 seed {first['env_steps_per_s']:,.0f} env-steps/s (compile "
                f"{first['compile_s']:.1f} s), "
                f"return {first['final_return']:.1f}"
            )
            sb3 = sb3_train(env, algo, budget) if baseline_ok else None
            if sb3:
                log(
                    f"{env} {algo}: {'sb3-contrib' if algo == 'trpo' else 'stable-baselines3'} "
                    f"{sb3['env_steps_per_s']:,.0f} env-steps/s, return {sb3['final_return']:.1f}"
                )
            # after the baseline, so the pair brackets it (a smoke run without a baseline skips both)
            second = obsjax_train(env, algo, budget, 1) if sb3 or not quick else first
            many = obsjax_train(env, algo, budget, 16) if not quick else first
            log(
                f"{env} {algo}: obsjax {many['seeds']} seeds {many['env_steps_per_s']:,.0f} env-steps/s, "
                f"return {many['final_return']:.1f}"
            )
            rate1 = 0.5 * (first["env_steps_per_s"] + second["env_steps_per_s"])
            row = {
                "env": env,
                "algo": algo,
                "budget": budget,
                "obsjax": _public(first),
                "obsjax_again": _public(second),
                "obsjax_many": _public(many),
                "baseline": _public(sb3) if sb3 else None,
                "speedup_1_seed": rate1 / sb3["env_steps_per_s"] if sb3 else None,
                "speedup_many_seeds": many["env_steps_per_s"] / sb3["env_steps_per_s"] if sb3 else None,
            }
            results["rows"].append(row)
            if algo == "trpo":
                n_sb3 = 10 if quick else SB3_EVAL_EPISODES[env]
                n_ours = 10 if quick else 1000
                ours = obsjax_evaluate(first["_trainer"], first["_state"], n_ours)
                theirs = sb3_evaluate(sb3["_model"], env, n_sb3) if sb3 else None
                ours_after = obsjax_evaluate(first["_trainer"], first["_state"], n_ours) if sb3 else None
                ours_s = float(np.mean(ours["run_s"] + (ours_after["run_s"] if ours_after else [])))
                ev = {
                    "env": env,
                    "obsjax": ours,
                    "obsjax_run_s": ours_s,
                    "baseline": theirs,
                    "speedup": theirs["run_s_per_1000"] / (ours_s * 1000 / n_ours) if theirs else None,
                }
                results["evaluation"].append(ev)
                log(
                    f"{env} evaluation: obsjax {n_ours} episodes {ours_s:.3f} s (compile {ours['compile_s']:.1f} s)"
                    + (
                        f"; evaluate_policy {n_sb3} episodes {theirs['run_s']:.1f} s -> {ev['speedup']:,.0f}x"
                        if theirs
                        else ""
                    )
                )
    return results


def _public(r: dict | None) -> dict | None:
    return None if r is None else {k: v for k, v in r.items() if not k.startswith("_")}


def markdown(results: dict) -> str:
    m = results["machine"]
    pk = results["packages"]
    lines = [
        f"Machine: {m['cpu']}, {m['cores']} cores; JAX {m['jax']} ({m['backend']}); torch {pk['torch']}, "
        f"stable-baselines3 {pk['stable_baselines3']}, sb3-contrib {pk['sb3_contrib']}. Original tasks, one env, "
        "1024-step batches, same hyperparameters and env-step budget on both sides.",
        "",
        "| env | algo | env-steps | obsjax 1 seed env-steps/s | obsjax N seeds vmapped: N, env-steps/s | baseline "
        "env-steps/s | "
        "x baseline (1 seed) | x baseline (N seeds) | obsjax compile s | final return obsjax (1 / N seeds) | final "
        "return baseline |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["rows"]:
        b = r["baseline"]
        one = 0.5 * (r["obsjax"]["env_steps_per_s"] + r["obsjax_again"]["env_steps_per_s"])
        lines.append(
            f"| {r['env']} | {r['algo']} | {r['budget']:,} | {one:,.0f} | {r['obsjax_many']['seeds']}, "
            f"{r['obsjax_many']['env_steps_per_s']:,.0f} | "
            + (
                f"{b['env_steps_per_s']:,.0f} | {ratio(r['speedup_1_seed'])} | {ratio(r['speedup_many_seeds'])} | "
                if b
                else "n/a | n/a | n/a | "
            )
            + f"{r['obsjax']['compile_s']:.1f} | {r['obsjax']['final_return']:.1f} / "
            f"{r['obsjax_many']['final_return']:.1f} | " + (f"{b['final_return']:.1f} |" if b else "n/a |")
        )
    if results["evaluation"]:
        lines += [
            "",
            "Evaluation of the trained TRPO agents (stochastic policy):",
            "",
            "| env | obsjax episodes | obsjax s | obsjax compile s | evaluate_policy episodes | evaluate_policy s | "
            "s per 1000 episodes | x evaluate_policy | return obsjax / sb3 | episode length obsjax / sb3 |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for e in results["evaluation"]:
            o, b = e["obsjax"], e["baseline"]
            lines.append(
                f"| {e['env']} | {o['episodes']} | {e['obsjax_run_s']:.3f} | {o['compile_s']:.1f} | "
                + (
                    f"{b['episodes']} | {b['run_s']:.1f} | {b['run_s_per_1000']:.1f} | {ratio(e['speedup'])} | "
                    f"{o['return']:.1f} / {b['return']:.1f} | {o['episode_length']:.0f} / {b['episode_length']:.0f} |"
                    if b
                    else f"n/a | n/a | n/a | n/a | {o['return']:.1f} / n/a | {o['episode_length']:.0f} / n/a |"
                )
            )
    return "\n".join(lines) + "\n"


def plot(results: dict, target: pathlib.Path) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["rows"]
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 2.8 * len(rows)), constrained_layout=True, squeeze=False)
    for (ax_s, ax_w), r in zip(axes, rows):
        name = "sb3-contrib TRPO" if r["algo"] == "trpo" else "stable-baselines3 PPO"
        series = [
            ("obsjax, 1 seed", r["obsjax"], "C0"),
            (f"obsjax, {r['obsjax_many']['seeds']} seeds vmapped (mean)", r["obsjax_many"], "C1"),
        ]
        if r["baseline"]:
            series.append((name, r["baseline"], "C3"))
        for label, s, color in series:
            c = s["curve"]
            ax_s.plot(c["env_steps"], c["task_return"], color=color, label=label)
            ax_w.plot(c["wall_s"], c["task_return"], color=color, label=label)
        ax_s.set_xlabel("env-steps (per seed)")
        ax_w.set_xlabel("wall-clock seconds (obsjax: after compile)")
        ax_w.set_xscale("log")
        for ax in (ax_s, ax_w):
            ax.set_ylabel("task return (last 100 ep.)")
            ax.set_title(f"{r['env']}, {r['algo'].upper()}", fontsize=9)
            ax.grid(alpha=0.3)
        ax_w.legend(fontsize=7)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=90)
    plt.close(fig)
    return target


def write(results: dict, out: pathlib.Path) -> None:
    part.write(out, "versus_sb3", results, markdown, plot, "learning_curves.png")


def main(argv=None) -> dict:
    return part.main(argv, __doc__, "CartPole, 2048 env-steps, 10 episodes: a smoke run", ENVS, run, write, markdown)


if __name__ == "__main__":
    main()
