"""Command line: ``python -m obsjax.sweep`` trains the cost/benefit frontier of observing.

A thin entry point over ``obsjax.frontier.sweep``: a kappa grid x seeds in one compiled, vmapped
call, evaluated and plotted against the scenario's fixed-schedule baselines (``obsjax.frontier``
describes the outputs).
"""

from __future__ import annotations

import argparse
import math
import sys
import typing

from obsjax import processes
from obsjax.agents.acting import POLICY_MODES
from obsjax.agents.algorithm import parse_text, without_none
from obsjax.agents.config import PRESETS, TrainConfig, apply_preset
from obsjax.agents.policy import NETWORKS
from obsjax.agents.registry import ALGORITHMS
from obsjax.envs import ENV_IDS
from obsjax.envs.random_bits import unroll_jax_threefry_on_cpu
from obsjax.experiment import check_buildable
from obsjax.frontier import (
    KAPPA_MULTIPLES,
    MEMORY_SETTINGS,
    QUICK_KAPPA_MULTIPLES,
    agent_memory,
    default_kappas,
    sweep,
)
from obsjax.observation.memory import FEATURES
from obsjax.observation.scenarios import SWEEPABLE, get_scenario
from obsjax.observation.wrapper import FILLS
from obsjax.paper import BUDGET
from obsjax.runs import (
    RunFolderError,
    add_compilation_cache_flag,
    check_folder_path,
    check_tensorboard,
    enable_compilation_cache,
    splits,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m obsjax.sweep", description=__doc__.split("\n\n")[0].removeprefix("Command line: ")
    )
    parser.add_argument("--env", default="CartPole-v1", choices=ENV_IDS, help="environment (default CartPole-v1)")
    parser.add_argument(
        "--scenario",
        default="B",
        choices=SWEEPABLE,
        help="A (frontier over mean beta) or B (over observation fraction; the default)",
    )
    parser.add_argument(
        "--kappas",
        type=float,
        nargs="+",
        help=f"cost weights to train (default: the paper's kappa x {list(KAPPA_MULTIPLES)})",
    )
    parser.add_argument("--seeds", type=int, default=3, help="seeds per kappa and per baseline setting (default 3)")
    parser.add_argument("--total-timesteps", type=int, help=f"env-steps per agent (default: per env, {BUDGET})")
    parser.add_argument("--episodes", type=int, default=1000, help="evaluation episodes per agent (default 1000)")
    parser.add_argument(
        "--mode", choices=POLICY_MODES, default="stochastic", help="evaluation policy mode (default stochastic)"
    )
    parser.add_argument(
        "--baselines",
        nargs="*",
        help="fixed schedules to compare (default: the scenario's: "
        + "; ".join(f"{s}: {' '.join(get_scenario(s).baselines)}" for s in SWEEPABLE)
        + "); --baselines with no names: none, the learned family alone",
    )
    parser.add_argument(
        "--features",
        nargs="+",
        choices=FEATURES,
        default=(),
        help="also train an agent with these memory features (beyond the paper) over the same kappas; the "
        "baselines then get them too (default: none, the paper's memoryless agent only)",
    )
    parser.add_argument(
        "--memory-only",
        action="store_true",
        help="with --features, --policy gru or --fill predict/kalman: train that agent and the baselines matched "
        "to its rates only, not the paper's memoryless agent beside it (default: both)",
    )
    defaults = TrainConfig()
    parser.add_argument(
        "--age-max",
        type=int,
        default=defaults.age_max,
        help="that agent's age feature: the steps at which the scaled age reads 1, min(age, K) / K (default "
        f"{defaults.age_max}; with K steps or more between samples, it cannot tell how long it has waited)",
    )
    parser.add_argument(
        "--policy",
        choices=NETWORKS,
        default="mlp",
        help="the network of that agent with memory: gru adds a recurrent one (default mlp: the paper's)",
    )
    parser.add_argument(
        "--gru-size", type=int, default=defaults.gru_size, help=f"units of its GRU cell (default {defaults.gru_size})"
    )
    parser.add_argument(
        "--fill",
        choices=FILLS,
        default="hold",
        help="what that agent is shown: predict or kalman adds one that believes the env's dynamics (default hold)",
    )
    parser.add_argument(
        "--timer-max",
        type=int,
        default=defaults.timer_max,
        help=f"--scenario timer: the longest delay K (default {defaults.timer_max})",
    )
    parser.add_argument("--algo", choices=tuple(ALGORITHMS), default="trpo", help="training algorithm (default trpo)")
    parser.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        help="named training settings for every family (as train's --preset): "
        + "; ".join(f"{k}: {v}" for k, v in PRESETS.items())
        + " (default: the paper's)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="any other training setting for every family, by its config name (repeatable; e.g. --set "
        "entcoeff=0 --set kappa_warmup=100000), applied after --preset",
    )
    parser.add_argument(
        "--sensor-preset",
        default=defaults.sensor_preset,
        help="what the sensors read (Pendulum: angle, the default, or components: cos, sin, theta_dot)",
    )
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument(
        "--chunk-updates",
        type=int,
        default=25,
        help="updates per compiled chunk, with progress and a checkpoint between (default 25)",
    )
    parser.add_argument(
        "--quick", action="store_true", help="a fast look: 4 kappas, 2 seeds, 50k env-steps, 100 episodes"
    )
    parser.add_argument("--out", help="output folder (default: runs/sweep_<env>_<scenario>)")
    parser.add_argument(
        "--tensorboard",
        action="store_true",
        help="also write each family's metrics as TensorBoard event files into OUT/<family>/tensorboard (needs "
        "tensorboardX: pip install 'obsjax[tensorboard]'; off by default)",
    )
    add_compilation_cache_flag(parser)
    processes.add_process_flags(parser)
    return parser


# what the sweep's own flags set (or the sweep varies): not for --set
OWN_FLAGS = {"env": "--env", "scenario": "--scenario", "algo": "--algo", "seeds": "--seeds", "seed": "--seed",
             "total_timesteps": "--total-timesteps", "eval_episodes": "--episodes", "kappa": "--kappas",
             "chunk_updates": "--chunk-updates", "timer_max": "--timer-max", "features": "--features",
             "age_max": "--age-max", "policy": "--policy", "gru_size": "--gru-size", "fill": "--fill",
             "sensor_preset": "--sensor-preset", "schedule": "--baselines"}  # fmt: skip


def check_sweep_preset(name: str) -> str:
    """``name``, or ``ValueError`` for a preset that sets what the sweep's own flags set (``memory``
    sets the features, ``kalman-fill`` the fill): applied to every family, it would give the paper's
    memoryless agent and the baselines the memory too, under the memoryless families' names."""
    preset = PRESETS[name]
    own = [f for f in preset if f in OWN_FLAGS]
    if own:

        def flag(field: str, value) -> str:
            words = " ".join(map(str, value)) if isinstance(value, tuple) else str(value)
            return f"{OWN_FLAGS[field]} {words}" if field in OWN_FLAGS else f"--set {field}={words}"

        instead = " ".join(flag(f, v) for f, v in preset.items())
        valid = ", ".join(p for p in PRESETS if not any(f in OWN_FLAGS for f in PRESETS[p]))
        raise ValueError(
            f"--preset {name} sets what the sweep's {', '.join(OWN_FLAGS[f] for f in own)} sets, which the sweep "
            f"gives only its agent with memory: use {instead}; presets for every family: {valid}"
        )
    return name


# settings of one train run that a sweep's families cannot take, and why
TRAIN_ONLY = {
    "init_from": "a python -m obsjax.train option: one run starts from another's networks, a sweep's families "
    "start fresh",
    "freeze_decision": "a python -m obsjax.train option (with --init-from): a sweep's learned families learn "
    "their decision",
    "init_parts": "a python -m obsjax.train option (with --init-from): a sweep's families start fresh",
    "clock_prior": "a python -m obsjax.train option: a sweep's families are its baselines' schedules or learn "
    "their decision from none",
}


def parse_settings(pairs: list[str], config: TrainConfig) -> dict:
    """``--set FIELD=VALUE`` words as typed settings of ``config`` (a TrainConfig field or its
    algorithm's); a tuple's elements separated by commas. ``ValueError`` naming what is wrong."""
    hints = {**typing.get_type_hints(TrainConfig), **typing.get_type_hints(type(config.algo_config))}
    hints.pop("algo_config", None)
    settings = {}
    for text in pairs:
        name, sep, value = text.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or not name:
            raise ValueError(f"--set {text!r} is not FIELD=VALUE")
        if name in OWN_FLAGS:
            raise ValueError(f"--set {name}: the sweep's {OWN_FLAGS[name]} sets it")
        if name in TRAIN_ONLY:
            raise ValueError(f"--set {name}: {TRAIN_ONLY[name]}")
        if name not in hints:
            valid = ", ".join(sorted(set(hints) - set(OWN_FLAGS) - set(TRAIN_ONLY)))
            raise ValueError(f"--set {name}: no such setting of {config.algo}; valid: {valid}")
        parsed = [parse_text(name, v.strip(), hints[name]) for v in value.split(",")]
        settings[name] = tuple(parsed) if typing.get_origin(without_none(hints[name])) is tuple else parsed[0]
    return settings


def _num_envs_asked(args: argparse.Namespace) -> int:
    """The envs a seed the command line asks for, read before JAX starts (``--preset``, then
    ``--set num_envs=N``; 1 by default, and where unreadable: the checks later say why)."""
    num_envs = PRESETS[args.preset].get("num_envs", 1) if args.preset in PRESETS else 1
    for text in args.set:
        name, _, value = text.partition("=")
        if name.strip().replace("-", "_") == "num_envs":
            try:
                num_envs = int(value)
            except ValueError:
                pass
    return num_envs


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    kappas = args.kappas or default_kappas(
        args.env, args.scenario, QUICK_KAPPA_MULTIPLES if args.quick else KAPPA_MULTIPLES
    )
    seeds = 2 if args.quick and args.seeds == 3 else args.seeds
    # before JAX's backend starts; nothing written yet. The learned family's batch, kappas x seeds,
    # sets the CPU devices (--cpu-devices auto); a family they do not divide is pipelined over two
    # where the run gains from it (runs.splits; the learned family's network is the MLP), else runs on one
    pipelines = splits(args.algo, _num_envs_asked(args))
    failed = processes.start(parser, args, batch=len(kappas) * seeds, pipelines=pipelines)
    if failed is not None:
        return failed
    episodes = 100 if args.quick and args.episodes == 1000 else args.episodes
    if args.total_timesteps is not None:
        budget = args.total_timesteps
    else:
        budget = 50_000 if args.quick else BUDGET[args.env]
    if not all(math.isfinite(k) and k >= 0 for k in kappas):
        parser.error(f"--kappas must be finite and >= 0, got {kappas}")
    if episodes < 1:
        parser.error("--episodes must be >= 1")
    valid = get_scenario(args.scenario).baselines
    bad = [b for b in (args.baselines or []) if b not in valid]
    if bad:
        parser.error(f"unknown baselines {bad} for scenario {args.scenario}; valid: {', '.join(valid)}")
    try:
        config = TrainConfig(
            env=args.env,
            scenario=args.scenario,
            algo=args.algo,
            seeds=seeds,
            seed=args.seed,
            total_timesteps=budget,
            chunk_updates=args.chunk_updates,
            eval_episodes=episodes,
            timer_max=args.timer_max,
            sensor_preset=args.sensor_preset,
        )
        if args.preset is not None:
            config = apply_preset(config, check_sweep_preset(args.preset))
        config = check_buildable(config.replace(**parse_settings(args.set, config)).validate())
        # the agent with memory: every setting the sweep's memory takes, each from its flag
        memory = {name: getattr(args, name) for name in MEMORY_SETTINGS} | {"features": tuple(args.features)}
        check_buildable(config.replace(**memory).validate())  # the agent with memory's settings, checked now
        if args.memory_only and not agent_memory(memory):
            raise ValueError(
                "--memory-only trains only the agent with memory: give it --features (any of "
                f"{' '.join(FEATURES)}), --policy {' or '.join(n for n in NETWORKS if n != 'mlp')} or --fill "
                f"{' or '.join(f for f in FILLS if f != 'hold')}"
            )
    except ValueError as error:
        parser.error(str(error))
    try:
        out = check_folder_path(args.out or f"runs/sweep_{args.env}_{args.scenario}")
        if args.tensorboard:
            check_tensorboard()  # before anything is compiled or written
    except (RunFolderError, ValueError) as error:
        parser.error(str(error))
    processes.say(
        f"sweep {args.env} / {args.scenario}: kappas {[f'{k:.3g}' for k in kappas]} x {seeds} seeds, "
        f"{config.num_updates} updates of {config.timesteps_per_batch} env-steps each -> {out}" + processes.note()
    )
    enable_compilation_cache(args.compilation_cache)
    unroll_jax_threefry_on_cpu()  # a command: jax.random's hash unrolled (envs.random_bits)
    try:
        sweep(
            config,
            kappas,
            out,
            args.baselines,
            episodes,
            args.mode,
            log=processes.say,
            memory=memory,
            tensorboard=args.tensorboard,
            paper_agent=not args.memory_only,
        )
    except KeyboardInterrupt:
        print("\ninterrupted; finished chunks are saved. Rerun the same command to continue.", file=sys.stderr)
        return 130
    except RunFolderError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except (ValueError, RuntimeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
