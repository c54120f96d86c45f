"""One run over several processes and hosts, on ``jax.distributed``.

``python -m obsjax.train --seeds N`` and ``python -m obsjax.sweep`` take the same flags here:
``--coordinator ADDR:PORT --num-processes N --process-id I`` start each process explicitly, and
``--distributed`` alone lets ``jax.distributed.initialize`` detect the cluster (SLURM, Open MPI, ...).
Every process then runs the same program (SPMD): the batch of seeds (a sweep's agents) is sharded
over the global device mesh, every process's devices together, and the compiled chunks run on all
of them at once. The rules that keeps, learned by probing two CPU processes:

- every computation on a sharded array is run by every process, in the same order; so is every
  gather to the host (``to_host``), which each process calls at the same points;
- a computation on host arrays alone (evaluation, after ``to_host``) is local to a process;
- only process 0 writes (``is_writer``): run folder, checkpoints, metrics, figures. The others
  hold no folder lock and write nothing. A resumed run reads its folder from every process, so
  resuming across hosts needs the folder on a filesystem they share.

With one process (no flags) all of this is the identity, and nothing changes.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import re
import sys
import tempfile
from typing import Any

import jax
import numpy as np

DEFAULT_TIMEOUT_S = 60
WATCHDOG_LEAD_S = 5  # JAX's own deadline this long after --init-timeout, when XLA would abort the process
COMMANDS = ("obsjax.train", "obsjax.sweep")  # the commands that take the flags
_early_error: str | None = None  # why starting from the command line failed, told by initialize()


def start_from_command_line() -> None:
    """Start ``jax.distributed`` for ``python -m obsjax.train|sweep`` given the process flags.

    ``obsjax/__init__`` calls this first, since ``jax.distributed.initialize`` must run before
    anything starts JAX's backend (importing all of gymnax does; ``obsjax.lazy_gymnax`` keeps obsjax's own
    import from it, but a user's ``import gymnax`` first would not). It reads the flags from
    ``sys.orig_argv`` only for those two commands; otherwise, or with flags the command's own
    parser will refuse, it does nothing (the command's ``initialize`` then reports the error)."""
    global _early_error
    argv = list(getattr(sys, "orig_argv", []))
    if "-m" not in argv:
        return
    i = argv.index("-m")
    if i + 1 >= len(argv) or argv[i + 1] not in COMMANDS:
        return
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    add_process_flags(parser)
    try:
        args, _ = parser.parse_known_args(argv[i + 2 :])
    except SystemExit:
        return
    if check_process_flags(args) is not None or not wants_processes(args):
        return
    try:
        initialize(args)
    except RuntimeError as error:
        _early_error = str(error)


def add_process_flags(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("several processes (jax.distributed; the same flags for train and sweep)")
    group.add_argument(
        "--coordinator",
        metavar="ADDR:PORT",
        help="process 0's address, where every process meets (with --num-processes and --process-id)",
    )
    group.add_argument("--num-processes", type=int, metavar="N", help="how many processes run this job")
    group.add_argument("--process-id", type=int, metavar="I", help="this process's index, 0 to N - 1 (0 writes)")
    group.add_argument(
        "--distributed",
        action="store_true",
        help="start jax.distributed from the cluster's environment (SLURM, Open MPI, ...) without the flags above",
    )
    add_cpu_devices_flag(group)
    group.add_argument(
        "--init-timeout",
        type=int,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help=f"seconds to wait for every process to meet before giving up (default {DEFAULT_TIMEOUT_S})",
    )


def add_cpu_devices_flag(parser: Any) -> None:
    """``--cpu-devices N|auto`` (train, sweep, reproduce): the CPU devices to split the seeds over."""
    parser.add_argument(
        "--cpu-devices",
        default="auto",
        metavar="N|auto",
        help="CPU devices to split the batch of seeds over, one per core at most (XLA's CPU backend runs "
        "a program's many small ops on one core, so 16 seeds on two devices train about twice as fast "
        "here). auto: the most, up to the cores, that divide the batch; a batch no count divides (one "
        "seed) gets two where the update splits and one env steps a seed (TRPO's MLP at the paper's batch: "
        "each value fit runs beside the next rollout, pipelined), else one; 1: one device. One process "
        "only (default auto)",
    )


def check_cpu_devices(value: str) -> str | None:
    """What is wrong with a ``--cpu-devices`` value, or None."""
    if value == "auto":
        return None
    try:
        devices = int(value)
    except ValueError:
        devices = 0
    return None if devices >= 1 else f"--cpu-devices must be auto or a whole number >= 1, got {value!r}"


def check_process_flags(args: argparse.Namespace) -> str | None:
    """What is wrong with the process flags, or None: checked before anything starts."""
    explicit = [args.coordinator is not None, args.num_processes is not None, args.process_id is not None]
    if any(explicit) and not all(explicit):
        return "--coordinator, --num-processes and --process-id go together: give all three, or none"
    if all(explicit) and args.distributed:
        return "--distributed detects the cluster itself: give it, or --coordinator/--num-processes/--process-id"
    if args.init_timeout < 1:
        return f"--init-timeout must be >= 1 second, got {args.init_timeout}"
    problem = check_cpu_devices(args.cpu_devices)
    if problem:
        return problem
    if args.cpu_devices != "auto" and int(args.cpu_devices) > 1 and (args.distributed or any(explicit)):
        return "--cpu-devices above 1 is for one process; with several, each process has its own devices"
    if all(explicit):
        if args.num_processes < 1:
            return f"--num-processes must be >= 1, got {args.num_processes}"
        if not 0 <= args.process_id < args.num_processes:
            last = args.num_processes - 1
            return f"--process-id must be in 0..{last} for --num-processes {args.num_processes}, got {args.process_id}"
        if not re.fullmatch(r"[^\s:]+:\d{1,5}", args.coordinator):
            return f"--coordinator must be ADDR:PORT (such as 127.0.0.1:12355), got {args.coordinator!r}"
    return None


def wants_processes(args: argparse.Namespace) -> bool:
    return bool(args.distributed or args.coordinator is not None)


def initialize(args: argparse.Namespace) -> None:
    """Start ``jax.distributed`` as the flags say; raises ``RuntimeError`` with a clear message when the
    processes do not meet within ``--init-timeout`` (an unreachable coordinator, a missing process)."""
    if not wants_processes(args) or args.num_processes == 1:
        return  # one process: nothing to meet
    if _early_error is not None:
        raise RuntimeError(_early_error)
    if jax.distributed.is_initialized():
        return  # started from the command line (start_from_command_line)
    # XLA's client aborts the whole process (SIGABRT, its own stack trace) when the processes do not
    # all register by JAX's deadline: ours (_watchdog) comes first and exits with a clear message
    kwargs: dict[str, Any] = {"initialization_timeout": args.init_timeout + WATCHDOG_LEAD_S}
    if args.coordinator is not None:
        # check first what can be checked: process 0's port is free, the others can reach it
        if args.process_id == 0:
            _check_port_free(args.coordinator)
        else:
            _wait_for(args.coordinator, args.init_timeout)
        print(
            f"process {args.process_id}: meeting {args.num_processes} processes at {args.coordinator} "
            f"(up to {args.init_timeout} s)",
            file=sys.stderr,
            flush=True,
        )
        kwargs.update(
            coordinator_address=args.coordinator, num_processes=args.num_processes, process_id=args.process_id
        )
    where = f"coordinator {args.coordinator}" if args.coordinator else "the cluster's coordinator"
    watchdog = _watchdog(
        args.init_timeout,
        f"the processes did not all meet at {where} within {args.init_timeout} s: "
        + (
            f"are the other {args.num_processes - 1} process(es) started, with the same --coordinator and "
            f"--num-processes {args.num_processes}?"
            if args.coordinator is not None and args.process_id == 0
            else "are every process and process 0 started, with the same --num-processes?"
        ),
    )
    try:
        jax.distributed.initialize(**kwargs)
    except Exception as error:  # jax's RuntimeError, XLA's runtime error: DEADLINE_EXCEEDED, UNAVAILABLE, ...
        if "must be called before" in str(error):
            raise RuntimeError(
                "jax.distributed must start before JAX does: run the command as python -m obsjax.train (or "
                "obsjax.sweep) with the process flags, not from a program that has already used JAX"
            ) from None
        raise RuntimeError(
            f"the processes did not meet at {where} within {args.init_timeout} s "
            f"(is process 0 running, and are --num-processes and the address the same everywhere?): "
            f"{str(error).splitlines()[0] if str(error) else type(error).__name__}"
        ) from None
    finally:
        watchdog.cancel()
    if args.coordinator is not None:
        _check_agreement(args.num_processes, args.process_id)


def _watchdog(timeout_s: float, message: str):
    """A started timer that, unless cancelled within ``timeout_s``, prints ``error: message`` and ends
    the process with exit status 2: nothing is written before the processes meet, and XLA's client
    would otherwise abort the process a little later."""
    import threading

    def expire() -> None:
        print(f"error: {message}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(2)

    timer = threading.Timer(timeout_s, expire)
    timer.daemon = True
    timer.start()
    return timer


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def cpu_devices_for(
    flag: str, batch: int | None, available: int | None = None, recorded: int | None = None, pipelines: bool = False
) -> int:
    """The CPU devices ``--cpu-devices`` asks for: a number as given; for ``auto`` the count a
    resumed run was trained on (``recorded``), so that it continues exactly, else the largest count
    up to ``available`` cores that divides ``batch`` (the batch of seeds, None: one). Where only 1
    does (one seed), 2 when ``pipelines`` (the run gains from its value fits beside its rollouts:
    ``runs.splits``, ``Trainer.run_pipelined``) and there are two cores, else 1."""
    if flag != "auto":
        return int(flag)
    if recorded is not None:
        return recorded
    available = cores() if available is None else available
    batch = batch or 1
    best = max(d for d in range(1, max(1, available) + 1) if batch % d == 0)
    return 2 if best == 1 and pipelines and available >= 2 else best


def set_cpu_devices(flag: str, batch: int | None, recorded: int | None = None, pipelines: bool = False) -> None:
    """Give JAX's CPU backend the devices ``--cpu-devices`` asks for, before the backend starts (its
    device count is fixed then). A backend already started (a test calling a command's ``main``, a
    program that used JAX first) keeps its devices under ``auto``; a number it cannot have is an
    error. The batch of seeds is then sharded over the devices (``sharding``), as over several
    processes' devices; with one device nothing changes, and a batch they do not divide is pipelined
    over two of them where the update splits (``pipelines``; ``runs.pipeline_mesh``)."""
    from jax._src import xla_bridge

    wanted = cpu_devices_for(flag, batch, recorded=recorded, pipelines=pipelines)
    if xla_bridge.backends_are_initialized():
        have = jax.local_device_count("cpu") if "cpu" in xla_bridge.backends() else 1
        if flag != "auto" and wanted != have:
            raise RuntimeError(
                f"--cpu-devices {flag}: JAX's backend has already started, with {have} CPU device(s); "
                "run the command as python -m obsjax.train (or obsjax.sweep) to choose them"
            )
        return
    chosen_outside = xla_bridge.num_cpu_devices.value >= 0 or "host_platform_device_count" in os.environ.get(
        "XLA_FLAGS", ""
    )  # $JAX_NUM_CPU_DEVICES or XLA's own flag: the environment's choice stands under auto
    if flag != "auto" or (wanted > 1 and not chosen_outside):
        jax.config.update("jax_num_cpu_devices", wanted)


def start(
    parser: argparse.ArgumentParser,
    args: argparse.Namespace,
    batch: int | None = None,
    recorded: int | None = None,
    pipelines: bool = False,
) -> int | None:
    """A command's start: the process flags checked (``parser.error`` says what is wrong), the CPU
    devices set for a batch of ``batch`` seeds (``pipelines``: the algorithm's update splits), or
    as a resumed run had them (``recorded``; ``--cpu-devices``, one process only) and
    ``jax.distributed`` started; the exit status 2, after the message, if the processes did not meet."""
    problem = check_process_flags(args)
    if problem:
        parser.error(problem)
    if not wants_processes(args):
        try:
            set_cpu_devices(args.cpu_devices, batch, recorded, pipelines)
        except RuntimeError as error:
            parser.error(str(error))
    try:
        initialize(args)
    except RuntimeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return None


def say(line: str) -> None:
    """A command's progress line, printed by process 0 alone."""
    if is_writer():
        print(line, flush=True)


def note() -> str:
    """``, N processes`` (or ``, N CPU devices`` in one process) for a command's first line when
    there are several; else nothing."""
    if count() > 1:
        return f", {count()} processes"
    return f", {jax.device_count()} CPU devices" if jax.device_count() > 1 and jax.default_backend() == "cpu" else ""


def _check_agreement(num_processes: int, process_id: int) -> None:
    """Every process's ``--num-processes`` and ``--process-id`` against what the coordinator made of
    them (its count rules, and a mismatch would otherwise pass silently); the same ``RuntimeError``
    in every process, since each sees every process's flags (one gather, right after meeting)."""
    from jax.experimental import multihost_utils

    mine = np.array([[num_processes, process_id, jax.process_index()]], np.int32)
    table = np.asarray(multihost_utils.process_allgather(mine, tiled=True)).reshape(-1, 3)
    wrong = [
        f"process {index} was started with --num-processes {n} --process-id {i}"
        for n, i, index in table.tolist()
        if n != jax.process_count() or i != index
    ]
    if wrong:
        raise RuntimeError(
            f"the processes disagree: {jax.process_count()} met, but {'; '.join(wrong)}. Give every process the "
            "same --num-processes and each its own --process-id"
        )


def _check_port_free(coordinator: str) -> None:
    """``RuntimeError`` if ``coordinator``'s port is taken here (another process 0, or another program)."""
    import socket

    port = int(coordinator.rsplit(":", 1)[1])
    with socket.socket() as probe:
        try:
            probe.bind(("", port))
        except OSError as error:
            raise RuntimeError(
                f"process 0 cannot serve {coordinator}: port {port} is taken ({error.strerror}); is another "
                "process 0 running? Give one process --process-id 0 and the others 1..N-1, or use another port"
            ) from None


def _wait_for(coordinator: str, timeout_s: float) -> None:
    """Return once ``coordinator`` (ADDR:PORT) accepts a TCP connection; ``RuntimeError`` after ``timeout_s``."""
    import socket
    import time

    host, port = coordinator.rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=1.0):
                return
        except OSError as error:
            if time.monotonic() >= deadline:
                raise RuntimeError(
                    f"cannot reach the coordinator {coordinator} (process 0) within {timeout_s:g} s ({error}); "
                    "start process 0 with the same --coordinator, or check the address"
                ) from None
            time.sleep(0.2)


def count() -> int:
    return jax.process_count()


def is_writer() -> bool:
    """Whether this process writes the run's files: process 0 (the only one, without jax.distributed)."""
    return jax.process_index() == 0


def atomic_write(path: str | os.PathLike, data: bytes | str) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically: a temporary file beside it, flushed, fsynced, renamed over it.
    In a process other than 0 of several (``is_writer``), nothing is written."""
    path = pathlib.Path(path)
    if not is_writer():
        return path
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def sharding(size: int, what: str = "seeds", required: bool = True):
    """A ``NamedSharding`` of a batch axis of ``size`` over every device of every process, or None
    (one device, or a batch the devices do not divide). Across processes the devices must divide
    it (``ValueError``), unless not ``required``: then every process runs the whole batch itself."""
    devices = jax.devices()
    if len(devices) < 2:
        return None
    if size % len(devices):
        if count() > 1 and required:
            raise ValueError(
                f"{size} {what} cannot be shared by the {len(devices)} devices of {count()} processes: "
                f"use a multiple of {len(devices)}"
            )
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


def shard(tree: Any, size: int, what: str = "seeds", required: bool = True) -> Any:
    """``tree`` (the same values on every process) with its leading axis sharded as ``sharding`` says."""
    target = sharding(size, what, required)
    return tree if target is None else jax.device_put(tree, target)


def to_host(tree: Any) -> Any:
    """Every leaf as a whole NumPy array on this process. A leaf sharded across processes is
    gathered, so every process must call this at the same point of the program."""
    from jax.experimental import multihost_utils

    def leaf(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree.map(leaf, tree)
