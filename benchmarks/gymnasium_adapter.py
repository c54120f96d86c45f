"""The gymnasium adapter (``obsjax.gymnasium``): its vector env against gymnasium's SyncVectorEnv,
and stable-baselines3 learning an obsjax costly-observation env through it.

    python benchmarks/gymnasium_adapter.py [--envs 1024] [--sb3-steps 100000] [--out benchmarks/results/gymnasium]

1. Stepping CartPole-v1 in Scenario B with random actions, ``--envs`` at once: ``make_vec`` (one
   jitted call per batch step) against ``gymnasium.vector.SyncVectorEnv`` over the same obsjax
   envs (``make``, one jitted call per env per step), env-steps/s after a warm-up. Goal: >= 10x.
2. stable-baselines3's PPO (its defaults, bench extra) on ``make("CartPole-v1", "B", flatten=True)``
   (MultiDiscrete([2, 2]): push, skip) for ``--sb3-steps``, then 100 episodes: task return and
   observation fraction, against a random policy's. Skipped with a message without the package.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe  # noqa: E402


def stepping(num_envs: int, steps: int = 20) -> dict:
    import gymnasium

    import obsjax.gymnasium as og

    rng = np.random.default_rng(0)
    out = {}
    vec = og.make_vec("CartPole-v1", "B", num_envs=num_envs)
    sync = gymnasium.vector.SyncVectorEnv(
        [lambda: og.make("CartPole-v1", "B") for _ in range(num_envs)],
        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP,
    )
    for name, env in (("make_vec", vec), ("SyncVectorEnv over make", sync)):
        env.reset(seed=0)
        actions = [(rng.integers(0, 2, num_envs), rng.integers(0, 2, num_envs)) for _ in range(steps + 2)]
        env.step(actions[0])  # warm-up (compiles)
        env.step(actions[1])
        n = steps if name == "make_vec" else max(2, steps // 10)
        t0 = time.perf_counter()
        for a in actions[2 : 2 + n]:
            env.step(a)
        out[name] = num_envs * n / (time.perf_counter() - t0)
        print(f"{name}: {out[name]:,.0f} env-steps/s ({num_envs} envs)", flush=True)
    out["ratio"] = out["make_vec"] / out["SyncVectorEnv over make"]
    return out


def sb3_learning(total_steps: int) -> dict | None:
    try:
        from stable_baselines3 import PPO
    except ImportError:
        print("stable-baselines3 is not installed (pip install -e '.[bench]'): the learning part is skipped")
        return None
    import obsjax.gymnasium as og

    def episodes(policy, n=100):
        env = og.make("CartPole-v1", "B", flatten=True)
        returns, fractions = [], []
        for i in range(n):
            obs, _ = env.reset(seed=1000 + i)
            done, ret, taken, length = False, 0.0, 0, 0
            while not done:
                obs, _, term, trunc, info = env.step(policy(obs))
                ret += float(info["task_reward"])
                taken += int(info["sampled"].all())
                length += 1
                done = term or trunc
            returns.append(ret)
            fractions.append(taken / length)
        return float(np.mean(returns)), float(np.mean(fractions))

    env = og.make("CartPole-v1", "B", flatten=True)
    t0 = time.perf_counter()
    model = PPO("MlpPolicy", env, seed=0, verbose=0).learn(total_steps)
    train_s = time.perf_counter() - t0
    learned = episodes(lambda o: model.predict(o, deterministic=False)[0])
    space = env.action_space
    random = episodes(lambda o: space.sample())
    result = {
        "total_steps": total_steps,
        "train_s": train_s,
        "ppo_task_return": learned[0],
        "ppo_observation_fraction": learned[1],
        "random_task_return": random[0],
        "random_observation_fraction": random[1],
    }
    print(json.dumps(result, indent=1))
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--sb3-steps", type=int, default=100_000)
    parser.add_argument("--out", default="benchmarks/results/gymnasium")
    args = parser.parse_args(argv)
    result: dict = {"machine": describe(), "date": time.strftime("%Y-%m-%d %H:%M"), "stepping": stepping(args.envs)}
    result["sb3"] = sb3_learning(args.sb3_steps)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "adapter.json").write_text(json.dumps(result, indent=1))
    print(f"wrote {out / 'adapter.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
