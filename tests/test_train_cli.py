"""Layers 5 and 6: the training entry point — smoke runs, determinism, resume, errors, devices, sweeps."""

from __future__ import annotations

import csv
import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from obsjax import runs
from obsjax import train as cli
from obsjax.agents import TrainConfig
from obsjax.experiment import build_trainer
from tests import exact

COMMON = [
    "--env",
    "CartPole-v1",
    "--num-envs",
    "4",
    "--timesteps-per-batch",
    "64",
    "--eval-episodes",
    "8",
    "--chunk-updates",
    "2",
]
TINY = [*COMMON, "--vf-minibatch", "32"]
TINY_PPO = [*COMMON, "--algo", "ppo", "--minibatch", "32"]
VOLATILE = {"env_steps_per_s", "wall_s"}


def _rows(run: pathlib.Path):
    with open(run / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in VOLATILE} for r in csv.DictReader(f)]


@pytest.mark.slow
def test_smoke_run_writes_the_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    args = [*TINY, "--scenario", "B", "--total-timesteps", "256", "--seeds", "2", "--chunk-updates", "3"]
    args += ["--features", "last-action", "age"]  # memory features (observation.memory) ride along
    assert cli.main([*args, "--out", str(out), "--tensorboard"]) == 0
    printed = capsys.readouterr().out
    assert "env-steps/s" in printed and "obs fraction" in printed and "mean beta" not in printed  # B: no beta
    assert "elapsed," in printed and "to go" in printed
    assert printed.count("compiled a chunk") == 1  # 3 + 1 updates: the last chunk reuses the program, masked
    config = json.loads((out / "config.json").read_text())
    assert config["scenario"] == "B" and config["resolved"]["kappa"] == pytest.approx(0.04)
    assert config["resolved"]["eval_mode"] == "stochastic"  # what a resume evaluates in unless told
    assert config["features"] == ["age", "last-action"]  # in FEATURES order
    rows = _rows(out)
    assert len(rows) == 4 * 2  # updates x seeds
    assert {"task_return", "shaped_return", "obs_fraction", "kl", "entropy", "value_loss", "mean_beta_theta"} <= set(
        rows[0]
    )
    result = json.loads((out / "eval.json").read_text())
    assert result["episodes"] == 8 and len(result["seeds"]) == 2 and result["policy_mode"] == "stochastic"
    seeds = result["seeds"]  # the top level carries every per-seed key, over seeds
    for key in ("task_return_mean", "shaped_return_mean", "episode_length_mean", "observation_fraction"):
        assert result[key] == pytest.approx(np.mean([r[key] for r in seeds]))
    for key in ("observation_fraction_per_sensor", "mean_beta"):
        assert result[key] == pytest.approx({k: np.mean([r[key][k] for r in seeds]) for k in seeds[0][key]})
    pooled = np.mean([r["task_return_std"] ** 2 + r["task_return_mean"] ** 2 for r in seeds])
    assert result["task_return_std"] == pytest.approx(np.sqrt(pooled - result["task_return_mean"] ** 2))
    assert result["task_return_std"] >= min(r["task_return_std"] for r in seeds)
    assert (out / "checkpoint.msgpack").stat().st_size > 0
    assert not list(out.glob(".*.tmp"))  # no temporary checkpoint left behind
    # the TensorBoard event files hold metrics.csv's numbers, per seed and the mean over seeds
    events = _events(out / "tensorboard")
    for r in rows:
        step = int(r["env_steps"])
        assert events[("task_return/seed" + r["seed"], step)] == pytest.approx(float(r["task_return"]), nan_ok=True)
        assert events[("obs_fraction/seed" + r["seed"], step)] == pytest.approx(float(r["obs_fraction"]))
    last = [r for r in rows if int(r["update"]) == 4]
    mean = np.mean([float(r["obs_fraction"]) for r in last])
    assert events[("obs_fraction/mean", int(last[0]["env_steps"]))] == pytest.approx(mean)


def _events(logdir: pathlib.Path) -> dict:
    """(tag, step) -> value of every scalar in the TFRecord event files under ``logdir``."""
    import struct

    from tensorboardX.proto import event_pb2

    out = {}
    for path in logdir.glob("events.out.tfevents.*"):
        data, i = path.read_bytes(), 0
        while i < len(data):
            (length,) = struct.unpack("<Q", data[i : i + 8])
            event = event_pb2.Event()
            event.ParseFromString(data[i + 12 : i + 12 + length])  # (after the length and its CRC)
            i += 12 + length + 4
            for value in event.summary.value:
                out[(value.tag, event.step)] = value.simple_value
    return out


def test_tensorboard_without_its_package_is_refused_before_anything_is_written(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # `import tensorboardX` now raises ImportError
    with pytest.raises(SystemExit):
        cli.main([*TINY, "--out", str(tmp_path / "run"), "--tensorboard"])
    assert "pip install 'obsjax[tensorboard]'" in capsys.readouterr().err and not (tmp_path / "run").exists()


def test_help_lists_the_flags(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for flag in [
        "--env",
        "--scenario",
        "--algo",
        "--total-timesteps",
        "--num-envs",
        "--seeds",
        "--kappa",
        "--out",
        "--config",
        "--resume",
        "--max-kl",
    ]:
        assert flag in text


@pytest.mark.slow
def test_same_seed_same_metrics_and_resume_continues_exactly(tmp_path):
    args = [*TINY, "--scenario", "A", "--total-timesteps", "256"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main([*args, "--out", str(a)]) == 0

    # Interrupt run b right after its first chunk's checkpoint, then resume it.
    config = cli.resolve_config(cli.build_parser().parse_args(args))
    calls = []

    def log(line):
        calls.append(line)
        if line.startswith("update"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runs.train_run(config, b, log=log)
    assert len(_rows(b)) == 2 and not (b / "eval.json").exists()
    assert cli.main(["--resume", str(b)]) == 0
    assert _rows(a) == _rows(b)
    assert (a / "checkpoint.msgpack").read_bytes() == (b / "checkpoint.msgpack").read_bytes()
    ea, eb = json.loads((a / "eval.json").read_text()), json.loads((b / "eval.json").read_text())
    assert ea["task_return_mean"] == eb["task_return_mean"]


def test_a_resume_evaluates_in_the_runs_own_mode_unless_told_otherwise(tmp_path, monkeypatch):
    modes = []
    monkeypatch.setattr(cli, "train_run", lambda config, out, resume, eval_mode, **kw: modes.append(eval_mode) or {})
    run = tmp_path / "run"
    run.mkdir()
    (run / runs.CHECKPOINT).write_bytes(b"not read")
    flat = TrainConfig().to_dict()
    (run / runs.CONFIG).write_text(json.dumps({**flat, "resolved": {"eval_mode": "deterministic"}}))
    assert cli.main(["--resume", str(run)]) == 0
    assert cli.main(["--resume", str(run), "--eval-mode", "deterministic-control"]) == 0
    # a run written before config.json recorded it: its evaluation's mode
    (run / runs.CONFIG).write_text(json.dumps({**flat, "resolved": {}}))
    (run / runs.EVAL).write_text(json.dumps({"policy_mode": "deterministic-decision"}))
    assert cli.main(["--resume", str(run)]) == 0
    (run / runs.EVAL).unlink()  # nothing recorded: the default
    assert cli.main(["--resume", str(run)]) == 0
    assert cli.main(["--out", str(tmp_path / "new")]) == 0
    assert modes == ["deterministic", "deterministic-control", "deterministic-decision", "stochastic", "stochastic"]


@pytest.mark.parametrize(
    "bad, message",
    [
        (["--env", "Nope-v0"], "invalid choice"),
        (["--scenario", "C"], "invalid choice"),
        (["--algo", "sac"], "invalid choice"),
        (["--total-timesteps", "0"], "total_timesteps must be >= 1"),
        (["--timesteps-per-batch", "100", "--num-envs", "3"], "must be divisible by num_envs"),
        (["--total-timesteps", "10"], "at least one batch"),
        (["--kappa", "-1"], "kappa must be >= 0"),
    ],
)
def test_bad_input_fails_before_anything_is_written(tmp_path, capsys, bad, message):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*TINY, *bad, "--out", str(out)])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_config_file_and_refusal_to_overwrite(tmp_path, capsys):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(
        json.dumps(
            {
                "env": "Pendulum-v0",
                "scenario": "none",
                "total_timesteps": 128,
                "num_envs": 2,
                "timesteps_per_batch": 64,
                "vf_minibatch": 32,
                "eval_episodes": 2,
            }
        )
    )
    out = tmp_path / "run"
    assert cli.main(["--config", str(cfg), "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["env"] == "Pendulum-v0"
    with pytest.raises(SystemExit):
        cli.main(["--config", str(cfg), "--out", str(out)])
    assert "already holds a run" in capsys.readouterr().err


@pytest.mark.slow
def test_non_finite_parameters_stop_training_and_keep_the_last_checkpoint(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert cli.main([*TINY_PPO, "--scenario", "none", "--total-timesteps", "128", "--out", str(out)]) == 0
    good = (out / "checkpoint.msgpack").read_bytes()
    real = runs.build_trainer

    def overflowing(config):  # the same run, with a learning rate that must overflow from here on
        trainer = real(config)
        hyper = trainer.hyper
        return trainer._replace(hyper=hyper.replace(algo=hyper.algo.replace(lr=jnp.asarray(1e38, jnp.float32))))

    monkeypatch.setattr(runs, "build_trainer", overflowing)
    assert cli.main(["--resume", str(out), "--total-timesteps", "512"]) == 1
    err = capsys.readouterr().err
    assert "non-finite" in err and "is intact" in err
    assert (out / "checkpoint.msgpack").read_bytes() == good


def test_divergence_before_any_checkpoint_says_there_is_none(tmp_path, capsys):
    out = tmp_path / "run"
    args = [*TINY_PPO, "--scenario", "none", "--total-timesteps", "256", "--lr", "1e38", "--max-grad-norm", "1e38"]
    assert cli.main([*args, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "non-finite" in err and "No checkpoint was written" in err and "intact" not in err
    assert not (out / "checkpoint.msgpack").exists()


@pytest.mark.slow
def test_kappa_grid_times_seeds_in_one_compiled_call_equals_separate_runs():
    """A 3-kappa x 2-seed grid in one compiled call gives each lane its own separate run.

    Pendulum in Scenario A keeps every sample continuous in the parameters: a batch-6 program and a
    batch-1 program round differently in the last bits, and with discrete actions such a bit can
    flip a sampled action and legitimately change a run; here it can only move numbers slightly.
    """
    # cg_damping 0.1, not the paper's 2.35e-5: with almost no damping CG amplifies the last-bit
    # differences between differently batched programs into visibly different steps
    config = TrainConfig.create(
        env="Pendulum-v0",
        scenario="A",
        total_timesteps=192,
        num_envs=4,
        timesteps_per_batch=64,
        vf_minibatch=32,
        cg_damping=0.1,
    )
    trainer = build_trainer(config)
    kappas = jnp.array([0.0, 1.0, 20.0])
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    hyper = trainer.hyper

    def one(key, kappa):
        state, metrics = trainer.train(key, hyper.replace(env_params=hyper.env_params.replace(kappa=kappa)))
        return state.params["actor"], metrics

    grid_actor, grid = jax.jit(jax.vmap(jax.vmap(one, in_axes=(0, None)), in_axes=(None, 0)))(keys, kappas)
    assert grid.value_loss.shape == (3, 2, 3)  # kappas x seeds x updates
    single = jax.jit(one)
    for i, kappa in enumerate(kappas):
        for s in range(2):
            actor, m = single(keys[s], kappa)
            for name in ("value_loss", "entropy", "mean_beta"):
                np.testing.assert_allclose(
                    np.asarray(getattr(grid, name)[i, s]), np.asarray(getattr(m, name)), rtol=1e-3, atol=1e-6
                )
            for a, b in zip(jax.tree.leaves(grid_actor), jax.tree.leaves(actor)):
                np.testing.assert_allclose(np.asarray(a[i, s]), np.asarray(b), rtol=0, atol=2e-5)
    spread = max(float(jnp.abs(a[0, 0] - a[2, 0]).max()) for a in jax.tree.leaves(grid_actor))
    assert spread > 100 * 2e-5  # the kappas move the parameters far more than the tolerance
    # the cost really enters: kappa rewards inaccuracy, so the value targets (and losses) differ
    assert not np.allclose(np.asarray(grid.value_loss[0, 0]), np.asarray(grid.value_loss[2, 0]))


@pytest.mark.slow
def test_a_masked_chunk_equals_the_plain_run_and_a_shorter_one():
    """One compiled chunk length serves a shorter last chunk: the masked updates change nothing."""
    config = TrainConfig.create(env="CartPole-v1", scenario="B", num_envs=4, timesteps_per_batch=64,
                                vf_minibatch=32, total_timesteps=256)  # fmt: skip
    trainer = build_trainer(config)
    state = trainer.init(jax.random.PRNGKey(0))
    plain, m_plain = exact.jit(trainer.run, static_argnums=2)(state, None, 3)  # programs agreeing to the bit
    masked, m_masked = exact.jit(trainer.run_masked, static_argnums=2)(state, None, 3, jnp.int32(3))
    short, _ = exact.jit(trainer.run, static_argnums=2)(state, None, 2)
    cut, _ = exact.jit(trainer.run_masked, static_argnums=2)(state, None, 3, jnp.int32(2))
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(masked)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(short), jax.tree.leaves(cut)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(cut.update) == 2
    np.testing.assert_array_equal(np.asarray(m_plain.value_loss), np.asarray(m_masked.value_loss))


@pytest.mark.slow
def test_kappa_warmup_ramps_the_rollouts_kappa_from_zero():
    """kappa_warmup = 2 batches: the updates collect at kappa 0, kappa / 2, then kappa, exactly as
    a run whose kappa is set so by hand; the paper's constant kappa trains otherwise."""
    fields = dict(scenario="B", num_envs=4, timesteps_per_batch=64, vf_minibatch=32, total_timesteps=192, kappa=0.5)
    warm = build_trainer(TrainConfig.create(**fields, kappa_warmup=128))
    plain = build_trainer(TrainConfig.create(**fields))
    state = warm.init(jax.random.PRNGKey(0))
    warmed = by_hand = constant = state
    for kappa in (0.0, 0.25, 0.5):  # (hyper passed in each: a closed-over one is folded, rounding otherwise)
        warmed, _ = exact.jit(warm.update)(warmed, warm.hyper)  # two programs, agreeing to the bit
        hyper = plain.hyper.replace(env_params=plain.hyper.env_params.replace(kappa=jnp.float32(kappa)))
        by_hand, _ = exact.jit(plain.update)(by_hand, hyper)
        constant, _ = exact.jit(plain.update)(constant, plain.hyper)
    for a, b in zip(jax.tree.leaves(warmed), jax.tree.leaves(by_hand)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(warmed), jax.tree.leaves(constant)))
    with pytest.raises(ValueError, match="kappa_warmup must be >= 0"):
        TrainConfig.create(kappa_warmup=-1).validate()


@pytest.mark.slow
def test_the_persistent_compilation_cache_changes_nothing_but_compile_time(tmp_path):
    """The command's two caches: JAX's (compiled programs by their HLO) and obsjax's program cache
    (whole executables by config, code and machine, so a repeated run skips tracing too)."""
    cache = tmp_path / "cache"
    args = [sys.executable, "-m", "obsjax.train", *TINY, "--scenario", "A", "--total-timesteps", "128"]
    # the program cache on and jax.random's hash unrolled, as for a user (the suite turns off the one
    # and lowers the other JAX's way, conftest): the commands' own lowering, end to end
    env = {**os.environ, "OBSJAX_PROGRAM_CACHE": "", "OBSJAX_THREEFRY_LOWERING": "unrolled"}
    outs, printed = {}, {}
    # the cold run compiles as a run without a cache does (and fills both caches); the warm one loads
    for name, setting in (("cold", str(cache)), ("warm", str(cache))):
        outs[name] = tmp_path / name
        command = [*args, "--out", str(outs[name]), "--compilation-cache", setting]
        root = pathlib.Path(__file__).resolve().parent.parent
        proc = subprocess.run(command, capture_output=True, text=True, cwd=root, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        printed[name] = proc.stdout
    assert any(p.is_file() for p in cache.iterdir())  # the cold run filled JAX's cache
    assert len(list((cache / "programs").glob("*.bin"))) == 2  # and the program cache: the init and the chunk
    assert "compiled a chunk" in printed["cold"] and "loaded the compiled chunk" not in printed["cold"]
    assert "loaded the compiled chunk of 2 updates x 1 seed(s)" in printed["warm"], printed["warm"]
    for name in ("warm",):
        assert _rows(outs[name]) == _rows(outs["cold"])
        state = (outs[name] / "checkpoint.msgpack").read_bytes()
        assert state == (outs["cold"] / "checkpoint.msgpack").read_bytes()
        assert (
            json.loads((outs[name] / "eval.json").read_text())["seeds"]
            == json.loads((outs["cold"] / "eval.json").read_text())["seeds"]
        )


def test_the_progress_line_shows_what_the_scenario_chooses():
    import obsjax
    from obsjax.agents.trainer import Metrics

    one = np.ones((2, 1))  # 2 seeds, the chunk's last update
    m = Metrics(*[one] * len(Metrics._fields))._replace(mean_beta=np.full((2, 1, 2), 0.25), obs_fraction=0.5 * one)
    lines = {s: runs.progress_line(obsjax.make("Pendulum-v0", s)[0], m, 3, 9, 1000.0) for s in ("A", "B", "none")}
    assert "mean beta theta 0.250 theta_dot 0.250" in lines["A"] and "obs fraction" not in lines["A"]
    assert "obs fraction 0.500" in lines["B"] and "beta" not in lines["B"]
    assert "beta" not in lines["none"] and "fraction" not in lines["none"]
    assert all(
        line.startswith("update     3/9 |     1,000 env-steps/s | task return      1.00") for line in lines.values()
    )
