"""Several processes on jax.distributed (``obsjax.processes``): the same results as one process, clear errors."""

from __future__ import annotations

import csv
import json
import os
import pathlib
import socket
import subprocess
import sys
import time

import jax
import pytest

from obsjax import processes, runs
from obsjax import sweep as sweep_cli
from obsjax import train as train_cli

ROOT = pathlib.Path(__file__).resolve().parent.parent
VOLATILE = {"env_steps_per_s", "wall_s"}
TRAIN = [
    "--env", "Pendulum-v0", "--scenario", "A", "--num-envs", "4", "--timesteps-per-batch", "64",
    "--vf-minibatch", "32", "--eval-episodes", "8", "--chunk-updates", "1", "--total-timesteps", "128",
    "--seeds", "2", "--cg-damping", "0.1",
]  # fmt: skip
SWEEP = [
    "--env", "CartPole-v1", "--scenario", "B", "--kappas", "0.04", "--seeds", "2", "--total-timesteps", "2048",
    "--episodes", "20", "--baselines", "--chunk-updates", "1",
]  # fmt: skip


def _env(devices: int = 1, **extra: str) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", **extra}
    if devices > 1:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={devices}").strip()
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(command: str, args: list[str], devices: int = 1, timeout: int = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", command, *args], env=_env(devices), cwd=ROOT, capture_output=True, text=True,
        timeout=timeout,
    )  # fmt: skip


def _together(argvs: list[list[str]], envs: list[dict] | None = None, timeout: int = 240):
    """``python -m ...`` for each of ``argvs``, started together and each waited for with a timeout."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", *argv],
            env=(envs or [_env()] * len(argvs))[i],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )  # fmt: skip
        for i, argv in enumerate(argvs)
    ]
    done = []
    try:
        for p in procs:
            out, _ = p.communicate(timeout=timeout)
            done.append(subprocess.CompletedProcess(p.args, p.returncode, out, ""))
    finally:
        for p in procs:
            p.kill()
    return done


def _processes(command: str, args: list[str], n: int = 2, timeout: int = 240) -> list[subprocess.CompletedProcess]:
    """``n`` processes of ``command`` meeting on 127.0.0.1."""
    flags = ["--coordinator", f"127.0.0.1:{_free_port()}", "--num-processes", str(n)]
    return _together([[command, *args, *flags, "--process-id", str(i)] for i in range(n)], timeout=timeout)


def _rows(path: pathlib.Path) -> list[dict]:
    with open(path) as f:
        return [{k: v for k, v in r.items() if k not in VOLATILE} for r in csv.DictReader(f)]


@pytest.mark.slow
def test_two_processes_train_exactly_as_one_process_with_two_devices(tmp_path, capsys):
    """Each process holds one device, each device one seed: the same program as one process with
    two devices, so metrics, evaluation and checkpoint agree to the last bit; only process 0 writes.
    And both equal the plain single-device run, but for the last bits: one device compiles a batch-2
    program where each of two compiles batch 1 (cg damping 0.1 keeps CG from amplifying them).

    The two processes start with ``--distributed`` under a (simulated) SLURM step of two tasks on
    this host: jax's cluster detection finds the coordinator, count and ids (the sweep's test below
    meets by the explicit flags)."""
    assert len(jax.local_devices()) == 1  # this process: the single-device run
    config = train_cli.resolve_config(train_cli.build_parser().parse_args(TRAIN))
    runs.train_run(config, tmp_path / "plain", log=lambda s: None)
    # one process with two CPU devices, made by --cpu-devices (XLA's device-count flag makes the same)
    one = _run("obsjax.train", [*TRAIN, "--out", str(tmp_path / "one"), "--cpu-devices", "2"])
    assert one.returncode == 0, one.stderr
    assert "2 CPU devices" in one.stdout
    slurm = {"SLURM_JOB_ID": str(_free_port()), "SLURM_STEP_NODELIST": "localhost", "SLURM_NTASKS": "2",
             "SLURM_LOCALID": "0"}  # fmt: skip
    argv = ["obsjax.train", *TRAIN, "--out", str(tmp_path / "two"), "--distributed"]
    two = _together([argv, argv], [_env(**slurm, SLURM_PROCID=str(i)) for i in range(2)])
    assert [p.returncode for p in two] == [0, 0], two[0].stdout[-3000:] + two[1].stdout[-3000:]
    assert "2 processes" in two[0].stdout and "evaluation" in two[0].stdout
    assert "evaluation" not in two[1].stdout  # process 1 says nothing and writes nothing
    a, b = tmp_path / "one", tmp_path / "two"
    assert _rows(a / "metrics.csv") == _rows(b / "metrics.csv") and len(_rows(a / "metrics.csv")) == 4

    assert json.loads((a / "eval.json").read_text()) == json.loads((b / "eval.json").read_text())
    assert (a / "checkpoint.msgpack").read_bytes() == (b / "checkpoint.msgpack").read_bytes()
    resolved = json.loads((b / "config.json").read_text())["resolved"]
    assert resolved["processes"] == 2 and len(resolved["devices"]) == 2
    assert not list(b.glob(".*.tmp"))
    assert len(json.loads((a / "config.json").read_text())["resolved"]["devices"]) == 2
    for r1, r2 in zip(_rows(tmp_path / "plain" / "metrics.csv"), _rows(a / "metrics.csv"), strict=True):
        for k in r1:
            assert float(r1[k]) == pytest.approx(float(r2[k]), rel=1e-4, abs=1e-6, nan_ok=True), k
    # resumed on one device (this process), it goes on, and says it will not round as before
    capsys.readouterr()
    assert train_cli.main(["--resume", str(a), "--total-timesteps", "192"]) == 0
    assert "was trained on 2 device(s) and goes on on 1" in capsys.readouterr().out
    assert len(_rows(a / "metrics.csv")) == 6


@pytest.mark.slow
def test_two_processes_sweep_exactly_as_one_process_with_two_devices(tmp_path):
    one = _run("obsjax.sweep", [*SWEEP, "--out", str(tmp_path / "one")], devices=2)
    assert one.returncode == 0, one.stderr
    two = _processes("obsjax.sweep", [*SWEEP, "--out", str(tmp_path / "two")])
    assert [p.returncode for p in two] == [0, 0], two[0].stdout[-3000:] + two[1].stdout[-3000:]
    a, b = (json.loads((tmp_path / d / "sweep.json").read_text()) for d in ("one", "two"))
    assert a["points"] == b["points"] and len(a["points"]) == 2  # the learned family alone, 2 seeds
    assert _rows(tmp_path / "one" / "learned" / "metrics.csv") == _rows(tmp_path / "two" / "learned" / "metrics.csv")


@pytest.mark.slow
def test_a_coordinator_that_cannot_be_reached_or_a_process_that_never_comes_fails_clearly_within_the_timeout(
    tmp_path,
):
    """Process 1 alone cannot reach process 0; process 0 alone waits for a process 1 that never
    comes (XLA's client would abort it with its own stack trace at JAX's deadline): each exits with
    status 2 and a message after --init-timeout, and neither writes anything."""
    t0 = time.perf_counter()
    argvs = [
        ["obsjax.train", *TRAIN, "--out", str(tmp_path / f"never{i}"), "--coordinator", f"127.0.0.1:{_free_port()}",
         "--num-processes", "2", "--process-id", str(i), "--init-timeout", "2"]
        for i in (1, 0)
    ]  # fmt: skip
    alone_1, alone_0 = _together(argvs, timeout=60)
    assert alone_1.returncode == 2, alone_1.stdout
    assert "cannot reach the coordinator 127.0.0.1:" in alone_1.stdout and "within 2 s" in alone_1.stdout
    assert alone_0.returncode == 2, alone_0.stdout[-3000:]
    assert "error: the processes did not all meet at coordinator 127.0.0.1:" in alone_0.stdout
    assert "within 2 s: are the other 1 process(es) started" in alone_0.stdout
    assert "Check failure" not in alone_0.stdout  # XLA's abort, which the watchdog forestalls
    assert time.perf_counter() - t0 < 45  # the timeout, an interpreter start and JAX's import
    assert not (tmp_path / "never0").exists() and not (tmp_path / "never1").exists()


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--coordinator", "127.0.0.1:1234"], "go together"),
        (["--coordinator", "127.0.0.1:1234", "--num-processes", "2", "--process-id", "2"], "must be in 0..1"),
        (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"], "must be ADDR:PORT"),
        (["--coordinator", "h:1", "--num-processes", "2", "--process-id", "0", "--distributed"], "detects the cluster"),
        (["--num-processes", "0", "--process-id", "0", "--coordinator", "h:1"], "--num-processes must be >= 1"),
        (["--distributed", "--init-timeout", "0"], "--init-timeout must be >= 1"),
        (["--cpu-devices", "0"], "--cpu-devices must be auto or a whole number >= 1, got '0'"),
        (["--cpu-devices", "two"], "--cpu-devices must be auto or a whole number >= 1, got 'two'"),
        (["--distributed", "--cpu-devices", "2"], "--cpu-devices above 1 is for one process"),
    ],
)
@pytest.mark.parametrize("cli", [train_cli, sweep_cli], ids=["train", "sweep"])
def test_bad_process_flags_are_refused_before_anything_starts(tmp_path, capsys, cli, flags, message):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*flags, "--out", str(out)])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_several_processes_need_one_named_run_folder(capsys):
    with pytest.raises(SystemExit):
        train_cli.main(["--coordinator", "127.0.0.1:1234", "--num-processes", "2", "--process-id", "0"])
    assert "give --out (or --resume)" in capsys.readouterr().err


@pytest.mark.slow
def test_processes_that_disagree_on_the_count_or_share_an_id_fail_clearly(tmp_path):
    """--num-processes 2 beside --num-processes 3: every process stops with the same message, before
    anything is written (the coordinator's count would otherwise pass silently). Two processes 0: the
    second finds the port taken."""
    port = _free_port()
    common = [*TRAIN, "--out", str(tmp_path / "never"), "--coordinator", f"127.0.0.1:{port}", "--init-timeout", "20"]
    procs = _together([["obsjax.train", *common, "--num-processes", n, "--process-id", i]
                       for n, i in (("2", "0"), ("3", "1"))], timeout=120)  # fmt: skip
    assert [p.returncode for p in procs] == [2, 2], [p.stdout for p in procs]
    for p in procs:
        assert "the processes disagree: 2 met, but process 1 was started with --num-processes 3" in p.stdout
    assert not (tmp_path / "never").exists()

    first = subprocess.Popen(
        [sys.executable, "-m", "obsjax.train", *common, "--num-processes", "2", "--process-id", "0"],
        env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        for _ in range(200):  # until the first process 0 serves the port
            if "meeting 2 processes" in (first.stderr.readline() if first.stderr else ""):
                break
        time.sleep(1.0)
        second = _run("obsjax.train", [*common, "--num-processes", "2", "--process-id", "0"], timeout=60)
    finally:
        first.kill()
        first.communicate()
    assert second.returncode == 2
    assert f"process 0 cannot serve 127.0.0.1:{port}: port {port} is taken" in second.stderr


def test_process_flags_after_jax_has_started_say_how_to_run_them(tmp_path, capsys):
    """In a program that has already used JAX (this one), jax.distributed cannot start: the command
    says so and how to run it, instead of jax's own message."""
    jax.devices()  # JAX has started here, whichever tests ran before in this process
    flags = ["--coordinator", f"127.0.0.1:{_free_port()}", "--num-processes", "2", "--process-id", "0"]
    assert train_cli.main([*TRAIN, "--out", str(tmp_path / "never"), *flags, "--init-timeout", "2"]) == 2
    assert "jax.distributed must start before JAX does: run the command as python -m obsjax.train" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "never").exists()


def test_cpu_devices_auto_takes_the_most_devices_up_to_the_cores_that_divide_the_batch():
    """``--cpu-devices auto``: the largest count up to the cores that divides the batch; where only
    one does (one seed), two for an algorithm whose update splits (pipelined), else one."""
    assert processes.cpu_devices_for("auto", None, 2) == 1 and processes.cpu_devices_for("auto", 1, 2) == 1
    assert processes.cpu_devices_for("auto", 16, 2) == 2 and processes.cpu_devices_for("auto", 3, 2) == 1
    assert processes.cpu_devices_for("auto", 24, 16) == 12 and processes.cpu_devices_for("auto", 7, 16) == 7
    assert processes.cpu_devices_for("auto", 16, 1) == 1 and processes.cpu_devices_for("3", 16, 2) == 3
    # a resumed run under auto goes on with the devices it was trained on, to continue exactly
    assert processes.cpu_devices_for("auto", 16, 2, recorded=1) == 1
    assert processes.cpu_devices_for("auto", 3, 2, recorded=2) == 2
    assert processes.cpu_devices_for("1", 16, 2, recorded=2) == 1
    # a batch no count divides, for an update that splits (TRPO's): two devices, pipelined
    assert processes.cpu_devices_for("auto", 1, 2, pipelines=True) == 2
    assert processes.cpu_devices_for("auto", None, 2, pipelines=True) == 2
    assert processes.cpu_devices_for("auto", 3, 4, pipelines=True) == 3  # seeds that divide split instead
    assert processes.cpu_devices_for("auto", 1, 1, pipelines=True) == 1  # one core
    assert processes.cpu_devices_for("auto", 1, 2, recorded=1, pipelines=True) == 1


def test_a_resume_is_asked_for_the_seeds_and_devices_its_run_recorded(tmp_path):
    """Read before JAX starts: ``--seeds``, else the resumed run's (or ``--config`` file's) seeds,
    and the device count the resumed run's config.json recorded."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"seeds": 16, "resolved": {"devices": ["cpu:0"]}}))
    parse = train_cli.build_parser().parse_args
    assert train_cli._asked_before_jax(parse(["--resume", str(run)])) == (16, 1, True)  # TRPO: its update splits
    assert train_cli._asked_before_jax(parse(["--seeds", "4"])) == (4, None, True)
    assert train_cli._asked_before_jax(parse([])) == (None, None, True)
    assert train_cli._asked_before_jax(parse(["--algo", "ppo"])) == (None, None, False)  # a joint update
    assert not train_cli._asked_before_jax(parse(["--num-envs", "4"]))[2]  # a short rollout: nothing to overlap
    assert not train_cli._asked_before_jax(parse(["--policy", "gru"]))[2]  # the GRU's policy step dominates
    assert not train_cli._asked_before_jax(parse(["--preset", "large-batch"]))[2]
    assert train_cli._asked_before_jax(parse(["--preset", "large-batch", "--num-envs", "1"]))[2]  # flags last
    (tmp_path / "c.json").write_text(json.dumps({"seeds": 6, "algo": "ppo"}))
    assert train_cli._asked_before_jax(parse(["--config", str(tmp_path / "c.json")])) == (6, None, False)
    assert train_cli._asked_before_jax(parse(["--config", str(tmp_path / "c.json"), "--algo", "trpo"]))[2]
    (run / "config.json").write_text(json.dumps({"seeds": 1, "algo": "ppo", "resolved": {"devices": ["cpu:0"]}}))
    assert train_cli._asked_before_jax(parse(["--resume", str(run)])) == (1, 1, False)
    (run / "config.json").write_text(json.dumps({"seeds": 1, "algo": "trpo", "num_envs": 8}))
    assert train_cli._asked_before_jax(parse(["--resume", str(run)])) == (1, None, False)
    (run / "config.json").write_text("{not json")
    assert train_cli._asked_before_jax(parse(["--resume", str(run)])) == (None, None, True)


@pytest.mark.parametrize("cli", [train_cli, sweep_cli], ids=["train", "sweep"])
def test_cpu_devices_asked_after_jax_has_started_say_how_to_run_them(tmp_path, capsys, cli):
    """In a process whose JAX backend has started (this one) ``auto`` keeps its devices, and a
    number it cannot have is refused before anything is written."""
    jax.devices()  # started
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--cpu-devices", str(jax.local_device_count() + 1), "--out", str(out)])
    assert exit_info.value.code == 2
    assert "JAX's backend has already started" in capsys.readouterr().err
    assert not out.exists()
