"""No silent wrong results: bad input is a clear error before anything is written, a run folder has
one writer, a checkpoint knows what it was trained with, corrupt files are named, and invalid
decisions under jit are never cheaper than valid ones. Each class is tested on several instances."""

from __future__ import annotations

import csv
import json
import pathlib
import re
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental import checkify

import obsjax
from obsjax import evaluate as evaluate_cli
from obsjax import plot as plot_cli
from obsjax import reproduce as reproduce_cli
from obsjax import runs
from obsjax import sweep as sweep_cli
from obsjax import train as train_cli
from obsjax.agents import TrainConfig
from obsjax.observation import CostlyObservation

ROOT = pathlib.Path(__file__).resolve().parent.parent
TINY = ["--env", "CartPole-v1", "--num-envs", "4", "--timesteps-per-batch", "64", "--vf-minibatch", "32",
        "--eval-episodes", "4", "--chunk-updates", "1"]  # fmt: skip


def _call(main, argv, capsys) -> tuple[int, str]:
    """Run an entry point; return its exit code and the first line of what it wrote to stderr."""
    try:
        code = main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    return code, (lines[-1] if lines else "")


def _files(folder: pathlib.Path) -> list[str]:
    """The folder's files, but for ``.lock`` (the lock file a writer takes, not data)."""
    if not folder.exists():
        return []
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.name != ".lock")


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> pathlib.Path:
    """A finished 2-update CartPole B run (chunks of 1 update), copied by the tests that change it."""
    out = tmp_path_factory.mktemp("trained") / "run"
    assert train_cli.main([*TINY, "--total-timesteps", "128", "--out", str(out)]) == 0
    return out


def _copy(trained: pathlib.Path, tmp_path: pathlib.Path) -> pathlib.Path:
    target = tmp_path / "run"
    shutil.copytree(trained, target)
    (target / ".lock").unlink(missing_ok=True)
    return target


# ------------------------------------------------------------------------------- bad input, every entry point
def _config_file(tmp_path, fields: dict) -> str:
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps(fields))
    return str(path)


TRAIN_BAD = [
    ({"truncation_as_termination": "false"}, "truncation_as_termination must be true or false, got 'false'"),
    ({"num_envs": "4096"}, "num_envs must be an integer, got '4096'"),
    ({"hidden": 64}, "hidden must be a list of integers, got 64"),
    ({"seeds": 1.5}, "seeds must be an integer, got 1.5"),
    ({"total_timesteps": 2048.5}, "total_timesteps must be an integer, got 2048.5"),
    ({"max_kl": float("nan")}, "max_kl must be finite"),
    ({"nope": 1}, "unknown config fields ['nope']"),
]


@pytest.mark.parametrize("fields, message", TRAIN_BAD)
def test_train_config_files_are_type_checked_before_anything_is_written(tmp_path, capsys, fields, message):
    out = tmp_path / "never"
    code, line = _call(train_cli.main, ["--config", _config_file(tmp_path, fields), "--out", str(out)], capsys)
    assert code == 2 and message in line and "--config" in line
    assert not out.exists()


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--truncation-as-termination", "maybe"], "must be one of true, false, 1, 0, yes, no"),
        (["--max-kl", "nan"], "max_kl must be finite"),
        (["--entcoeff", "nan"], "entcoeff must be finite"),
        (["--vf-stepsize", "inf"], "vf_stepsize must be finite"),
        (["--kappa", "nan"], "kappa must be finite"),
        (["--Q", "1", "2"], "Q must have one entry per sensor"),
        (["--Q", "nan", "1", "1", "1"], "Q must be finite"),
        (["--seeds", "1.5"], "seeds must be an integer"),
        (["--lr", "0.1"], "--lr: settings of ppo, but --algo is trpo"),
        (["--config", "/nonexistent/cfg.json"], "--config /nonexistent/cfg.json: No such file"),
    ],
)
def test_train_flags_are_checked_before_anything_is_written(tmp_path, capsys, flags, message):
    out = tmp_path / "never"
    code, line = _call(train_cli.main, [*TINY, *flags, "--out", str(out)], capsys)
    assert code == 2 and message in line, line
    assert not out.exists()


def test_train_out_must_be_a_folder_it_can_write(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out, message in ((a_file, "is a file, not a folder"), (a_file / "run", "is a file")):
        code, line = _call(train_cli.main, [*TINY, "--out", str(out)], capsys)
        assert code == 2 and message in line
    assert a_file.read_text() == "x"


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--seeds", "0"], "seeds must be >= 1"),
        (["--total-timesteps", "0"], "total_timesteps must be >= 1"),
        (["--episodes", "0"], "eval_episodes must be >= 1"),
        (["--cells", "CartPole-v1:C"], "not a cell of the paper's Table 1"),
    ],
)
def test_reproduce_refuses_zero_instead_of_taking_the_default(tmp_path, capsys, flags, message):
    out = tmp_path / "never"
    code, line = _call(reproduce_cli.main, ["--out", str(out), *flags], capsys)
    assert code == 2 and message in line, line
    assert not out.exists()


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--seeds", "0"], "seeds must be >= 1"),
        (["--total-timesteps", "0"], "total_timesteps must be >= 1"),
        (["--episodes", "0"], "--episodes must be >= 1"),
        (["--kappas", "nan"], "--kappas must be finite"),
        (["--kappas", "-1"], "--kappas must be finite and >= 0"),
        (["--baselines", "fixed-beta"], "unknown baselines"),
        (["--sensor-preset", "components"], "unknown sensor preset 'components' for CartPole-v1"),
        (["--preset", "fast"], "invalid choice: 'fast'"),
        (["--preset", "memory"], "--preset memory sets what the sweep's --features sets"),
        (["--preset", "kalman-fill"], "--preset kalman-fill sets what the sweep's --fill sets"),
        (["--set", "entcoef=0"], "--set entcoef: no such setting of trpo; valid: "),
        (["--set", "entcoeff"], "--set 'entcoeff' is not FIELD=VALUE"),
        (["--set", "entcoeff=much"], "entcoeff must be a number, got 'much'"),
        (["--set", "entcoeff=-1"], "entcoeff must be >= 0"),
        (["--set", "seeds=2"], "--set seeds: the sweep's --seeds sets it"),
        (["--set", "lr=0.1"], "--set lr: no such setting of trpo"),
    ],
)
def test_sweep_refuses_bad_values_before_writing(tmp_path, capsys, flags, message):
    out = tmp_path / "never"
    code, line = _call(sweep_cli.main, ["--out", str(out), *flags], capsys)
    assert code == 2 and message in line, line
    assert not out.exists()


def test_the_sweeps_set_flag_types_each_setting_as_its_field():
    settings = sweep_cli.parse_settings(
        ["Q=0.1,0.2,0.3,0.4", "hidden=32", "entcoeff=0", "mask-unread=yes", "kappa_warmup=1000"], TrainConfig()
    )
    assert settings == {"Q": (0.1, 0.2, 0.3, 0.4), "hidden": (32,), "entcoeff": 0.0, "mask_unread": True,
                        "kappa_warmup": 1000}  # fmt: skip
    with pytest.raises(ValueError, match="kappa_warmup must be an integer, got '1.5'"):
        sweep_cli.parse_settings(["kappa_warmup=1.5"], TrainConfig())


def test_evaluate_and_plot_refuse_bad_folders_with_one_line(tmp_path, capsys):
    code, line = _call(evaluate_cli.main, [str(tmp_path)], capsys)
    assert code == 2 and "not a run folder" in line
    code, line = _call(evaluate_cli.main, [str(tmp_path), "--episodes", "0"], capsys)
    assert code == 2 and "--episodes must be >= 1" in line
    code, line = _call(plot_cli.main, [str(tmp_path)], capsys)
    assert code == 2 and "python -m obsjax.evaluate" in line
    assert _files(tmp_path) == []


# ------------------------------------------------------------------------------- one writer per folder
HOLD = """
import sys, time
from obsjax.runs import FolderLock
locks = [FolderLock(folder).__enter__() for folder in sys.argv[1:]]
print("held", flush=True)
time.sleep(120)
"""


def test_a_second_writer_fails_at_once_and_the_lock_dies_with_its_holder(trained, tmp_path, capsys):
    run, fresh = _copy(trained, tmp_path), tmp_path / "fresh"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run), str(fresh)], stdout=subprocess.PIPE, text=True,
                              cwd=ROOT)  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        before = _files(run), (run / "checkpoint.msgpack").read_bytes()
        calls = [
            (train_cli.main, ["--resume", str(run)]),  # a resume while the original trains
            (evaluate_cli.main, [str(run)]),  # an evaluation while it trains
            (train_cli.main, [*TINY, "--total-timesteps", "64", "--out", str(fresh)]),  # two new runs, one folder
        ]
        for main, argv in calls:
            code, line = _call(main, argv, capsys)
            assert code == 2 and f"in use by another obsjax process (pid {holder.pid})" in line, line
        assert (_files(run), (run / "checkpoint.msgpack").read_bytes()) == before
        assert _files(fresh) == []
    finally:
        holder.kill()
        holder.wait()
    with runs.FolderLock(run):  # killed: the OS released its lock
        pass


def test_the_lock_refuses_a_second_process_but_nests_in_one(tmp_path):
    folder = tmp_path / "f"
    with runs.FolderLock(folder), runs.FolderLock(folder):  # the same process: nests
        take = "import sys; from obsjax.runs import FolderLock; FolderLock(sys.argv[1]).__enter__()"
        probe = subprocess.run([sys.executable, "-c", take, str(folder)], capture_output=True, text=True, cwd=ROOT,
                               timeout=120)  # fmt: skip
        assert probe.returncode != 0 and "in use by another obsjax process" in probe.stderr
    (folder / ".x.tmp").write_text("half a write")
    with runs.FolderLock(folder):
        assert not (folder / ".x.tmp").exists()  # a killed write's leftover is removed


def test_default_folders_cannot_collide(tmp_path):
    base = tmp_path / "runs" / "20261213-120000_CartPole-v1_B_trpo"
    first, second, third = (runs.unique_folder(base) for _ in range(3))
    assert [p.name for p in (first, second, third)] == [base.name, f"{base.name}-2", f"{base.name}-3"]


# ------------------------------------------------------------------------------- what the checkpoint knows
@pytest.mark.parametrize(
    "edit, named",
    [
        ({"seeds": 2}, "seeds 2 (checkpoint: 1)"),
        ({"hidden": [32, 32]}, "hidden"),
        ({"env": "Pendulum-v0"}, "env 'Pendulum-v0' (checkpoint: 'CartPole-v1')"),
        ({"scenario": "A"}, "scenario 'A'"),
        ({"max_kl": 0.5}, "max_kl 0.5"),
    ],
)
def test_resume_and_evaluate_refuse_a_config_json_the_checkpoint_was_not_trained_with(
    trained, tmp_path, capsys, edit, named
):
    run = _copy(trained, tmp_path)
    config = json.loads((run / "config.json").read_text())
    config.update(edit)
    (run / "config.json").write_text(json.dumps(config))
    before = _files(run), (run / "checkpoint.msgpack").read_bytes()
    for main, argv in ((train_cli.main, ["--resume", str(run)]), (evaluate_cli.main, [str(run)])):
        code, line = _call(main, argv, capsys)
        assert code == 2 and "trained with other settings" in line and named in line, line
    assert (_files(run), (run / "checkpoint.msgpack").read_bytes()) == before


def test_a_checkpoint_from_before_a_setting_existed_was_trained_with_its_default(tmp_path):
    # a checkpoint written before obsjax had some setting records nothing for it: it holds that
    # setting's default (an older version's behaviour), so the default is accepted and another value refused
    config = TrainConfig()
    meta = runs.checkpoint_meta(config, 3)
    for added in ("input_scaling", "stepping", "features", "fill"):
        del meta["settings"][added]
    runs.check_trained_with(tmp_path / "checkpoint.msgpack", meta, config)
    for changed, named in (({"input_scaling": "bounds"}, "input_scaling 'bounds' (checkpoint: 'raw')"),
                           ({"features": ("age",)}, "features ['age'] (checkpoint: [])")):  # fmt: skip
        with pytest.raises(runs.RunFolderError, match=re.escape(named)):
            runs.check_trained_with(tmp_path / "checkpoint.msgpack", meta, config.replace(**changed))


def test_resume_accepts_only_what_may_change(trained, tmp_path, capsys):
    run = _copy(trained, tmp_path)
    for flags, named in ((["--seeds", "2"], "--seeds"), (["--env", "Pendulum-v0"], "--env"),
                         (["--max-kl", "0.1"], "--max-kl"), (["--out", "x"], "--out")):  # fmt: skip
        code, line = _call(train_cli.main, ["--resume", str(run), *flags], capsys)
        assert code == 2 and named in line and "cannot change" in line, line
    # a larger budget continues the run; the evaluation's episode count may change too
    assert train_cli.main(["--resume", str(run), "--total-timesteps", "192", "--eval-episodes", "3"]) == 0
    result = json.loads((run / "eval.json").read_text())
    assert result["episodes"] == 3 and result["evaluated_update"] == 3 and result["training_finished"]
    assert max(int(r["update"]) for r in csv.DictReader(open(run / "metrics.csv"))) == 3
    code, line = _call(train_cli.main, ["--resume", str(run), "--total-timesteps", "64"], capsys)
    assert code == 2 and "past this config's 1 updates" in line


def test_an_evaluated_unfinished_run_is_not_finished(tmp_path, capsys):
    from obsjax.reproduction import run_cell

    config = TrainConfig.create(env="CartPole-v1", scenario="B", num_envs=4, timesteps_per_batch=64,
                                vf_minibatch=32, total_timesteps=128, eval_episodes=4, chunk_updates=1)  # fmt: skip
    folder = tmp_path / "cell"

    def stop_after_first_chunk(line):
        if line.startswith("update"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runs.train_run(config, folder, log=stop_after_first_chunk)
    assert evaluate_cli.main([str(folder), "--episodes", "4"]) == 0
    partial = json.loads((folder / "eval.json").read_text())
    assert partial["evaluated_update"] == 1 and partial["training_finished"] is False
    lines: list[str] = []
    result = run_cell(config, folder, log=lines.append)
    assert "   resuming from its checkpoint" in lines and result["evaluated_update"] == 2
    lines.clear()
    run_cell(config, folder, log=lines.append)
    assert lines == ["   finished earlier: skipped"]


# ------------------------------------------------------------------------------- corrupt or partial folders
@pytest.mark.parametrize(
    "damage",
    [lambda b: b[: len(b) // 2], lambda b: b"garbage" * 10, lambda b: b"", lambda b: b[:20]],
    ids=["truncated", "garbage", "empty", "header-only"],
)
def test_a_corrupt_checkpoint_is_named_in_one_line(trained, tmp_path, capsys, damage):
    run = _copy(trained, tmp_path)
    path = run / "checkpoint.msgpack"
    path.write_bytes(damage(path.read_bytes()))
    for main, argv in ((train_cli.main, ["--resume", str(run)]), (evaluate_cli.main, [str(run)])):
        code, line = _call(main, argv, capsys)
        assert code == 2 and "checkpoint.msgpack: corrupt or incomplete" in line, line


@pytest.mark.parametrize("text", ["{", "", "[1, 2]", '{"env": 5}'], ids=["truncated", "empty", "list", "wrong"])
def test_a_malformed_config_json_is_named(trained, tmp_path, capsys, text):
    run = _copy(trained, tmp_path)
    (run / "config.json").write_text(text)
    for main, argv in ((train_cli.main, ["--resume", str(run)]), (evaluate_cli.main, [str(run)])):
        code, line = _call(main, argv, capsys)
        assert code == 2 and "config.json" in line, line


def test_metrics_csv_torn_garbage_and_missing(trained, tmp_path, capsys):
    run = _copy(trained, tmp_path)
    text = (run / "metrics.csv").read_text()
    (run / "metrics.csv").write_text(text + "0,3,192,1.5")  # a row whose write was killed
    rows = runs.read_metrics(run / "metrics.csv")
    assert len(rows) == 2 and all(int(r["update"]) <= 2 for r in rows)
    (run / "metrics.csv").write_text("\x00\x01garbage\nmore,garbage\n" * 3)
    code, line = _call(train_cli.main, ["--resume", str(run), "--total-timesteps", "192"], capsys)
    assert code == 2 and "metrics.csv: corrupt or incomplete" in line
    (run / "metrics.csv").unlink()
    assert train_cli.main(["--resume", str(run), "--total-timesteps", "192"]) == 0
    assert "metrics.csv was missing; a new one starts with update 3" in capsys.readouterr().out


@pytest.mark.parametrize("damage", [lambda b: b[: len(b) // 2], lambda b: b"PK\x03\x04garbage"], ids=["cut", "garbage"])
def test_corrupt_bins_are_named(trained, tmp_path, capsys, damage):
    run = _copy(trained, tmp_path)
    path = run / "bins.npz"
    path.write_bytes(damage(path.read_bytes()))
    code, line = _call(plot_cli.main, [str(run)], capsys)
    assert code == 2 and "bins.npz: corrupt or incomplete" in line, line
    assert not (run / "figures").exists()


def test_ctrl_c_before_the_first_checkpoint_says_there_is_nothing_to_resume(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_cli, "train_run", interrupted)
    code, line = _call(train_cli.main, [*TINY, "--out", str(tmp_path / "run")], capsys)
    assert code == 130 and "nothing to resume" in line


def test_a_checkpoint_of_other_shapes_is_refused_by_name(trained):
    from obsjax.experiment import build_trainer

    config = runs.read_run_config(trained).replace(hidden=(16,))
    with pytest.raises(runs.RunFolderError, match="trained with other shapes: params/actor/net/params/Dense_0"):
        runs.load_checkpoint(trained / "checkpoint.msgpack", runs.initial_states(build_trainer(config)))


# ------------------------------------------------------------------------------- the library under jit
def _step(env, params, decision, control=0):
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    return env.step(jax.random.PRNGKey(1), state, (control, jnp.asarray(decision)), params)[-1]


@pytest.mark.parametrize(
    "scenario, valid, invalid",
    [
        ("levels", [0, 1, 2], [3, 99, -1, 0.5, float("nan")]),
        ("B", [0, 1], [0.7, 2, -1, float("nan")]),
        (
            "component-skip",
            [[0, 0, 0, 0], [0, 1, 0, 1], [1, 1, 1, 1]],
            [[2, 0, 0, 0], [0, 0, 0.5, 0], [0, float("nan"), 0, 0]],
        ),
    ],
)
def test_an_invalid_decision_is_a_full_accuracy_sample_at_full_cost(scenario, valid, invalid):
    env, params = obsjax.make("CartPole-v1", scenario)
    costs = []
    for d in valid:
        info = _step(env, params, d)
        assert not bool(info["invalid_decision"])
        costs.append(float(info["obs_cost"]))
    for d in invalid:
        info = _step(env, params, d)
        assert bool(info["invalid_decision"]), d
        assert float(info["obs_cost"]) == pytest.approx(max(costs)) and bool(np.all(info["sampled"]))
        assert float(np.max(info["beta"])) == 0.0  # read exactly
        assert bool(info["nonfinite_action"]) == (not np.all(np.isfinite(d)))


def test_a_nan_beta_reads_exactly_and_earns_no_bonus():
    env, params = obsjax.make("Pendulum-v0", "A")
    info = _step(env, params, [float("nan"), 0.5], control=jnp.array([0.0]))
    assert bool(info["invalid_decision"]) and bool(info["nonfinite_action"])
    assert float(info["obs_cost"]) == 0.0 and np.all(np.asarray(info["beta"]) == 0.0)  # A's bonus is -cost
    ok = _step(env, params, [0.2, 0.5], control=jnp.array([0.0]))
    assert not bool(ok["invalid_decision"]) and float(ok["obs_cost"]) < 0.0


@pytest.mark.parametrize("action, invalid", [(0, False), (1, False), (7, True), (-1, True), (0.7, True)])
def test_an_invalid_cartpole_action_is_flagged(action, invalid):
    env, params = obsjax.make("CartPole-v1")
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    info = env.step(jax.random.PRNGKey(1), state, jnp.asarray(action), params)[-1]
    assert bool(info["invalid_action"]) == invalid


@pytest.mark.parametrize("env_id", ["Pendulum-v0", "MountainCarContinuous-v0"])
def test_a_non_finite_continuous_action_is_flagged(env_id):
    env, params = obsjax.make(env_id)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    for value, flagged in ((0.5, False), (float("nan"), True), (float("inf"), True)):
        info = env.step(jax.random.PRNGKey(1), state, jnp.array([value]), params)[-1]
        assert bool(info["invalid_action"]) == flagged


def test_checked_mode_raises_with_the_env_step():
    env = CostlyObservation(obsjax.make("CartPole-v1")[0], "B", checked=True, kappa=0.04)
    params = env.default_params
    step = checkify.checkify(jax.jit(env.step))
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    for t in range(3):
        err, (obs, state, *_) = step(jax.random.PRNGKey(t), state, (0, jnp.asarray(0)), params)
        err.throw()  # valid: nothing raised
    err, _ = step(jax.random.PRNGKey(9), state, (0, jnp.asarray(2)), params)
    with pytest.raises(Exception, match="invalid decision or non-finite action at env step 3"):
        err.throw()


def test_a_restored_state_is_typed_as_a_fresh_one_so_a_resume_runs_the_same_program(tmp_path):
    """A checkpoint restores strongly typed arrays. A weakly typed leaf in a fresh state (a Python
    0 in an env's reset, as in gymnax's envs and ours) gave a resumed run's chunk another signature:
    it was traced and compiled again, and missed the persistent compilation cache. No fresh state
    has one, whatever env it wraps."""
    import gymnax

    from obsjax.agents.trainer import make_trainer
    from obsjax.envs import ENV_IDS
    from obsjax.experiment import build_trainer

    trainers = [
        build_trainer(TrainConfig.create(env=env, scenario=scenario, features=("age", "last-action")))
        for env in ENV_IDS
        for scenario in ("A", "B", "timer")
    ]
    base, base_params = gymnax.make("Acrobot-v1")
    acrobot = CostlyObservation(base, "B", Q=np.full(6, 0.1), kappa=0.1, env_params=base_params)
    trainers.append(make_trainer(TrainConfig.create(scenario="B"), acrobot, acrobot.default_params))
    for trainer in trainers:
        shapes = jax.eval_shape(lambda trainer=trainer: runs.initial_states(trainer))
        weak = [jax.tree_util.keystr(k) for k, a in jax.tree_util.tree_flatten_with_path(shapes)[0] if a.weak_type]
        assert not weak, (trainer.env, weak)
    trainer = build_trainer(TrainConfig.create(scenario="B", seeds=2))
    fresh = runs.initial_states(trainer)
    runs.save_checkpoint(tmp_path / runs.CHECKPOINT, fresh)
    restored = runs.load_checkpoint(tmp_path / runs.CHECKPOINT, fresh)
    assert [jax.typeof(jnp.asarray(x)) for x in jax.tree.leaves(restored)] == [
        jax.typeof(x) for x in jax.tree.leaves(fresh)
    ]
