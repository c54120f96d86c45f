"""A pipelined run: one seed of TRPO on two CPU devices, each update's value fit beside the next
rollout (``Trainer.run_pipelined``, ``runs.pipeline_mesh``). The same training as ``run_masked``:
the same keys, batches and updates, rounding apart; deterministic; and a resumed run continues
exactly. Two devices need their own process, so these run in subprocesses."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from obsjax import processes

ROOT = pathlib.Path(__file__).resolve().parent.parent

SIDE_BY_SIDE = r"""
import json, sys
import jax, jax.numpy as jnp, numpy as np
from obsjax import runs
from obsjax.agents import TrainConfig
from obsjax.experiment import build_trainer

assert jax.local_device_count() == 2
out = {}
config = TrainConfig.create(env="CartPole-v1", scenario="B", num_envs=1, timesteps_per_batch=64, vf_minibatch=32,
                            cg_damping=0.1, seeds=1).validate()
trainer = build_trainer(config)
mesh = runs.pipeline_mesh(trainer, 1)
out["mesh"] = None if mesh is None else len(mesh.devices.flat)
out["mesh_for_2_seeds"] = runs.pipeline_mesh(trainer, 2) is not None  # two seeds split over the devices instead
# several envs a seed: a short rollout, nothing to gain (runs.splits)
out["mesh_for_4_envs"] = runs.pipeline_mesh(build_trainer(config.replace(num_envs=4)), 1) is not None
out["mesh_for_gru"] = runs.pipeline_mesh(build_trainer(config.replace(policy="gru")), 1) is not None
state = jax.vmap(trainer.init)(jax.random.split(jax.random.PRNGKey(0), 1))
plain = jax.jit(runs.chunk_run(trainer, None), static_argnums=2)
piped = jax.jit(runs.chunk_run(trainer, None, mesh), static_argnums=2)

def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]

def same(a, b):
    return all(np.array_equal(x, y, equal_nan=True) for x, y in zip(leaves(a), leaves(b), strict=True))

def close(a, b):
    pairs = zip(leaves(a), leaves(b), strict=True)
    return all(np.allclose(x, y, rtol=1e-3, atol=1e-5, equal_nan=True) for x, y in pairs)

(s3, m3), (p3, q3) = plain(state, trainer.hyper, 3, np.int32(3)), piped(state, trainer.hyper, 3, np.int32(3))
# the same keys and counts; the floats agree but for rounding (XLA compiles the same computation
# otherwise in another program: fused otherwise, on another device)
out["same"] = {k: same(getattr(s3, k), getattr(p3, k)) for k in ("key", "update")}
out["same"]["first_batch_episodes"] = same(m3.episodes[:, 0], q3.episodes[:, 0])
out["close"] = {"runner": close(s3.runner, p3.runner), "params": close(s3.params, p3.params),
                "opt_state": close(s3.opt_state, p3.opt_state), "metrics": close(m3, q3)}
out["three_updates_counted"] = int(p3.update[0]) == 3 and bool(q3.params_finite.all())
again = piped(state, trainer.hyper, 3, np.int32(3))
out["deterministic"] = same((p3, q3), again)
(p2, _) = piped(state, trainer.hyper, 3, np.int32(2))  # a masked chunk: only the first two take effect
(r2, _) = plain(state, trainer.hyper, 3, np.int32(2))
out["masked"] = int(p2.update[0]) == 2 and close(p2, r2)
try:
    ppo = build_trainer(config.replace(algo="ppo", minibatch=32))
    out["ppo_mesh"] = runs.pipeline_mesh(ppo, 1) is not None
    ppo_state = jax.vmap(ppo.init)(jax.random.split(jax.random.PRNGKey(0), 1))
    jax.jit(runs.chunk_run(ppo, None, mesh), static_argnums=2).lower(ppo_state, ppo.hyper, 1, np.int32(1))
    out["ppo_refused"] = False
except ValueError as error:
    out["ppo_refused"] = "does not split" in str(error)
print("RESULT " + json.dumps(out))
"""

# JAX's compilation cache stays on (the session's, $OBSJAX_COMPILATION_CACHE): the three runs share programs
TRAIN = [
    "--env", "CartPole-v1", "--scenario", "B", "--num-envs", "1", "--timesteps-per-batch", "64",
    "--vf-minibatch", "32", "--eval-episodes", "8", "--chunk-updates", "2", "--cg-damping", "0.1",
]  # fmt: skip


def _env() -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    env.pop("JAX_NUM_CPU_DEVICES", None)
    return env


def _python(args: list[str], devices: int | None = None, timeout: int = 240) -> subprocess.CompletedProcess:
    env = _env()
    if devices is not None:
        env["JAX_NUM_CPU_DEVICES"] = str(devices)
    return subprocess.run([sys.executable, *args], env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_the_pipelined_run_is_run_masked_on_two_devices():
    proc = _python(["-c", SIDE_BY_SIDE], devices=2)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(
        next(line for line in proc.stdout.splitlines() if line.startswith("RESULT ")).removeprefix("RESULT ")
    )
    assert out["mesh"] == 2 and not out["mesh_for_2_seeds"] and not out["mesh_for_4_envs"] and not out["mesh_for_gru"]
    assert out["same"] == dict.fromkeys(out["same"], True), out["same"]
    assert out["close"] == dict.fromkeys(out["close"], True), out["close"]
    assert out["three_updates_counted"], out
    assert out["deterministic"] and out["masked"]
    assert not out["ppo_mesh"] and out["ppo_refused"]  # PPO's update is joint: it does not pipeline


CLI_RUNS = r"""
import contextlib, io, json, sys
from obsjax import train

out = {}
for name, argv in json.loads(sys.argv[1]):
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = train.main(argv)
    out[name] = {"code": code, "printed": printed.getvalue()}
print("RESULT " + json.dumps(out))
"""


@pytest.mark.slow
def test_cpu_devices_auto_pipelines_one_seed_of_trpo_and_a_resume_continues_exactly(tmp_path):
    """One seed under ``auto``, on a machine of two cores or more: two devices, pipelined. Stopped
    after 2 updates and resumed to 4, the run is the one trained to 4 straight, to the last byte.
    The three commands run in one process, one after the other (the first starts JAX's backend, as
    ``python -m obsjax.train`` would; the others keep its devices under ``auto``)."""
    if processes.cores() < 2:
        pytest.skip("one core: auto gives one device")
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    commands = [
        ("straight", [*TRAIN, "--total-timesteps", "256", "--out", str(straight)]),
        ("first", [*TRAIN, "--total-timesteps", "128", "--out", str(resumed)]),
        ("resume", ["--resume", str(resumed), "--total-timesteps", "256"]),
    ]
    proc = _python(["-c", CLI_RUNS, json.dumps(commands)])
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(line for line in proc.stdout.splitlines() if line.startswith("RESULT "))
    out = json.loads(line.removeprefix("RESULT "))
    assert [out[name]["code"] for name, _ in commands] == [0, 0, 0], out
    printed = out["straight"]["printed"]
    assert "2 CPU devices" in printed and "each value fit beside the next rollout" in printed
    assert "goes on on" not in out["resume"]["printed"]  # the two devices the run recorded
    assert (straight / "checkpoint.msgpack").read_bytes() == (resumed / "checkpoint.msgpack").read_bytes()
    assert (straight / "eval.json").read_text() == (resumed / "eval.json").read_text()
