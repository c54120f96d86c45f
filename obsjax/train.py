"""Command line: ``python -m obsjax.train`` trains agents that choose, and pay for, their observations.

A thin entry point: it parses flags into a ``TrainConfig`` and calls ``obsjax.runs.train_run``,
which trains in jitted chunks of updates, vmapped over seeds (and sharded over devices when there
are several), and writes a run folder (``obsjax.runs`` lists its files).

``--resume RUN_DIR`` continues from the checkpoint and ends exactly where an uninterrupted run
ends; its evaluation takes the run's own policy mode (config.json records it) unless
``--eval-mode`` says otherwise. Defaults are the paper's (TRPO, Table 3). Every config field is a flag, and so is every
setting of every registered algorithm (``obsjax.agents.registry``), listed under its name;
``--config FILE`` reads a JSON of fields first, and flags override it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time
import typing
from typing import Any

from obsjax import processes
from obsjax.agents.acting import POLICY_MODES
from obsjax.agents.algorithm import parse_text, without_none
from obsjax.agents.config import INIT_PARTS, PRESETS, TrainConfig, apply_preset
from obsjax.agents.networks import WEIGHT_INITS
from obsjax.agents.policy import AR1_PARTS, EXPLORATIONS, FREEZES, HEADS, INPUT_SCALINGS, NETWORKS
from obsjax.agents.ppo import GRAD_CLIPS
from obsjax.agents.registry import ALGORITHMS
from obsjax.envs import ENV_IDS
from obsjax.envs.batched import STEPPINGS
from obsjax.envs.random_bits import unroll_jax_threefry_on_cpu
from obsjax.experiment import check_buildable
from obsjax.observation import FEATURES, SCENARIOS
from obsjax.observation.wrapper import FILLS
from obsjax.runs import (
    CHECKPOINT,
    RESUMABLE,
    RunFolderError,
    TrainingDiverged,
    add_compilation_cache_flag,
    check_folder_path,
    check_init_from,
    check_tensorboard,
    devices_recorded,
    enable_compilation_cache,
    is_run,
    read_run_config,
    recorded_eval_mode,
    splits,
    train_run,
    unique_folder,
)


def _choices() -> dict[str, tuple[str, ...]]:
    return {
        "env": ENV_IDS,
        "scenario": SCENARIOS,
        "algo": tuple(ALGORITHMS),
        "policy_head": HEADS,
        "features": FEATURES,
        "fill": FILLS,
        "policy": NETWORKS,
        "input_scaling": INPUT_SCALINGS,
        "exploration": EXPLORATIONS,
        "ar1_parts": AR1_PARTS,
        "freeze_decision": FREEZES,
        "init_parts": INIT_PARTS,
        "stepping": STEPPINGS,
        "grad_clip": GRAD_CLIPS,
        "weight_init": WEIGHT_INITS,
    }


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parser_for(name: str, hint: Any):
    """argparse's ``type=``: the one typed parser of config fields (``agents.algorithm.parse_text``)."""

    def parse(text: str) -> Any:
        try:
            return parse_text(name, text, hint)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parse.__name__ = name
    return parse


def _add_flags(group, cls) -> list[str]:
    """One flag per field of the dataclass ``cls``, typed from its annotation; returns the names."""
    hints = typing.get_type_hints(cls)
    choices = _choices()
    names = []
    for f in dataclasses.fields(cls):
        if f.name == "algo_config":
            continue
        kw: dict[str, Any] = {"default": None, "help": f"{f.metadata['help']} (default: {f.default})"}
        hint = hints[f.name]
        if f.name in choices:
            kw["choices"] = choices[f.name]
        base = without_none(hint)
        kw["type"] = _parser_for(f.name, hint)
        if base is bool:
            kw["metavar"] = "{true,false}"
        elif typing.get_origin(base) is tuple:
            kw["nargs"] = "+"
        group.add_argument(_flag(f.name), dest=f.name, **kw)
        names.append(f.name)
    return names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m obsjax.train",
        description=__doc__.split("\n\n")[0].removeprefix("Command line: "),
    )
    parser.add_argument("--out", help="run folder (default: runs/<time>_<env>_<scenario>_<algo>)")
    parser.add_argument("--config", help="JSON file of config fields, applied before the flags")
    parser.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        help="named settings: " + "; ".join(f"{k}: {v}" for k, v in PRESETS.items()),
    )
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its checkpoint")
    parser.add_argument(
        "--eval-mode",
        choices=POLICY_MODES,
        default=None,
        help="policy mode of the final evaluation (default: stochastic; with --resume, the run's own)",
    )
    parser.set_defaults(_fields=_add_flags(parser, TrainConfig))
    for name, algorithm in ALGORITHMS.items():
        group = parser.add_argument_group(f"{name} settings (with --algo {name})")
        parser.set_defaults(**{f"_{name}": _add_flags(group, algorithm.Config)})
    parser.add_argument(
        "--tensorboard",
        action="store_true",
        help="also write the metrics as TensorBoard event files into RUN_DIR/tensorboard (needs tensorboardX: "
        "pip install 'obsjax[tensorboard]'; off by default)",
    )
    add_compilation_cache_flag(parser)
    processes.add_process_flags(parser)
    return parser


def _given(args: argparse.Namespace) -> dict[str, Any]:
    """The config fields and algorithm settings the command line sets."""
    names = list(args._fields) + [n for name in ALGORITHMS for n in getattr(args, f"_{name}")]
    return {n: getattr(args, n) for n in names if getattr(args, n) is not None}


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """The config a parsed command line asks for: the file, then the preset, then the flags."""
    try:
        config = TrainConfig.from_json(args.config).validate() if args.config else TrainConfig()
    except OSError as error:
        raise ValueError(f"--config {args.config}: {error.strerror or error}") from None
    except ValueError as error:
        raise ValueError(f"--config {args.config}: {error}") from None
    changes = {name: getattr(args, name) for name in args._fields if getattr(args, name) is not None}
    if "algo" in changes:
        config = config.replace(algo=changes.pop("algo"))
    if args.preset:
        config = apply_preset(config, args.preset)
    for name in ALGORITHMS:
        given = {k: getattr(args, k) for k in getattr(args, f"_{name}") if getattr(args, k) is not None}
        if given and name != config.algo:
            flags = ", ".join(_flag(k) for k in given)
            raise ValueError(f"{flags}: settings of {name}, but --algo is {config.algo}")
        changes.update(given)
    for key in ("Q", "hidden", "features"):
        if key in changes:
            changes[key] = tuple(changes[key])
    config = config.replace(**changes).validate()
    return check_buildable(config)  # what only the env and the policy can check


def resume_config(args: argparse.Namespace) -> tuple[pathlib.Path, TrainConfig]:
    """The run folder and config of ``--resume RUN_DIR``: its config.json, with only the fields a
    resume may change (``runs.RESUMABLE``) taken from the command line; any other flag is refused."""
    out = pathlib.Path(args.resume)
    if not is_run(out):
        raise ValueError(f"--resume {out}: no config.json and checkpoint.msgpack there")
    given = _given(args)
    refused = sorted(k for k in given if k not in RESUMABLE) + [
        f for f in ("config", "preset", "out") if getattr(args, f)
    ]
    if refused:
        allowed = ", ".join(_flag(k) for k in RESUMABLE)
        raise ValueError(
            f"--resume continues the run as it was trained; {', '.join(_flag(k) for k in refused)} "
            f"cannot change (a resume may change {allowed} and --eval-mode)"
        )
    config = read_run_config(out)
    return out, config.replace(**given).validate() if given else config


def _asked_before_jax(args: argparse.Namespace) -> tuple[int | None, int | None, bool]:
    """``(seeds, devices, pipelines)`` a command line asks for, read before JAX starts, for
    ``--cpu-devices``: the seeds from ``--seeds``, else the resumed run's or the ``--config``
    file's (None: the default, one); the devices a resumed run recorded (None: not a resume, or
    not recorded); whether a batch the devices do not divide would be pipelined over two
    (``runs.splits``: the algorithm's update splits, one env a seed, the MLP), each setting read as
    ``resolve_config`` takes it (the file, then the preset, then the flags) or from the resumed run."""
    saved: Any = {}
    if args.resume:
        try:
            saved = json.loads((pathlib.Path(args.resume) / "config.json").read_text())
        except (OSError, ValueError):
            pass  # the command's own checks report an unreadable folder
    written: Any = {}
    if not args.resume and args.config:
        try:
            written = json.loads(pathlib.Path(args.config).read_text())
        except (OSError, ValueError):
            pass  # the command's own checks report an unreadable file
    saved = saved if isinstance(saved, dict) else {}  # a malformed file: the command's own checks name it
    if args.resume:  # the run's own settings; of the flags only --seeds (the checks after refuse the rest)
        layers = [saved, {"seeds": args.seeds}]
    else:  # as resolve_config takes them: the file, then the preset, then the flags
        preset = {k: v for k, v in PRESETS.get(args.preset or "", {}).items() if k not in ALGORITHMS}
        flags = {k: getattr(args, k) for k in ("seeds", "algo", "num_envs", "policy")}
        layers = [written if isinstance(written, dict) else {}, preset, flags]

    def asked(name: str, default: Any) -> Any:
        """The last layer's value of ``name`` that is given, else ``default``."""
        given = [layer[name] for layer in layers if layer.get(name) is not None]
        return given[-1] if given else default

    seeds, algo, num_envs = asked("seeds", None), asked("algo", TrainConfig.algo), asked("num_envs", 1)
    policy = asked("policy", TrainConfig.policy)
    known = isinstance(algo, str) and isinstance(num_envs, int) and isinstance(policy, str)
    pipelines = known and splits(algo, num_envs, policy)
    return (seeds if isinstance(seeds, int) else None), devices_recorded(saved), pipelines


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if processes.wants_processes(args) and not (args.out or args.resume):
        parser.error("with several processes give --out (or --resume): every process must name the same run folder")
    seeds, devices, pipelines = _asked_before_jax(args)
    failed = processes.start(parser, args, seeds, devices, pipelines)  # before JAX's backend starts; nothing written
    if failed is not None:
        return failed
    try:
        if args.tensorboard:
            check_tensorboard()  # before anything is compiled or written
        if args.resume:
            out, config = resume_config(args)
            resume = True
            eval_mode = args.eval_mode or recorded_eval_mode(out) or "stochastic"
        else:
            config = resolve_config(args)
            stamp = time.strftime("%Y%m%d-%H%M%S")
            if args.out:
                out = check_folder_path(args.out)
                if is_run(out):
                    parser.error(f"--out {out} already holds a run; use --resume {out} or another --out")
            else:
                out = unique_folder(check_folder_path(f"runs/{stamp}_{config.env}_{config.scenario}_{config.algo}"))
            check_init_from(config, out)  # the run it starts from, before anything is compiled or written
            resume = False
            eval_mode = args.eval_mode or "stochastic"
    except ValueError as error:
        parser.error(str(error))
    try:
        processes.sharding(config.seeds)  # the seeds must divide among every process's devices
    except ValueError as error:
        parser.error(str(error))
    processes.say(
        f"run folder {out}: {config.env} / scenario {config.scenario} / {config.algo}, "
        f"{config.seeds} seed(s) x {config.num_updates} updates of {config.timesteps_per_batch} env-steps "
        f"({config.num_envs} envs x {config.num_steps} steps)" + processes.note()
    )
    enable_compilation_cache(args.compilation_cache, programs=True)  # a command: the code is what is on disk
    unroll_jax_threefry_on_cpu()  # a command: jax.random's hash unrolled (envs.random_bits)
    try:
        train_run(
            config,
            out,
            resume=resume,
            eval_mode=eval_mode,
            log=processes.say,
            tensorboard=args.tensorboard,
        )
    except TrainingDiverged as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except RunFolderError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if (out / CHECKPOINT).exists():
            print(
                f"\ninterrupted; the last finished chunk is saved. Continue: python -m obsjax.train --resume {out}",
                file=sys.stderr,
            )
        else:
            print(
                "\ninterrupted before the first checkpoint: there is nothing to resume; run the command again",
                file=sys.stderr,
            )
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
