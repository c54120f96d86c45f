"""``python -m obsjax.train``: train agents that choose, and pay for, their observations.

Runs the pure ``train`` function of ``obsjax.agents`` in jitted chunks of updates, vmapped over
seeds (and sharded over devices when there are several), and writes a run folder:

    config.json      the fully resolved config (with the kappa and Q actually used)
    metrics.csv      one row per update per seed
    checkpoint.msgpack  the whole training state after the last finished chunk (atomic writes)
    eval.json        the post-training evaluation (``--eval-episodes`` episodes per seed)
    bins.npz         its binned beta / skip statistics (``python -m obsjax.plot RUN_DIR`` draws them)

``--resume RUN_DIR`` continues from the checkpoint and ends exactly where an uninterrupted run
ends. Defaults are the paper's (TRPO, Table 3). Every config field is a flag; ``--config FILE``
reads a JSON of fields first, and flags override it.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import pathlib
import sys
import time
import typing
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from obsjax import checkpoint
from obsjax.agents.config import ALGOS, PRESETS, TrainConfig
from obsjax.agents.trainer import Metrics, make_trainer
from obsjax.envs import ENV_IDS
from obsjax.evaluation import POLICY_MODES
from obsjax.observation import SCENARIOS

CHOICES = {"env": ENV_IDS, "scenario": SCENARIOS, "algo": ALGOS}


class TrainingDiverged(RuntimeError):
    pass


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m obsjax.train",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--out", help="run folder (default: runs/<time>_<env>_<scenario>_<algo>)")
    parser.add_argument("--config", help="JSON file of config fields, applied before the flags")
    parser.add_argument("--preset", choices=sorted(PRESETS), help="batch layout: " + "; ".join(f"{k}: {v}" for k, v in PRESETS.items()))
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its checkpoint")
    parser.add_argument("--eval-mode", choices=POLICY_MODES, default="stochastic", help="policy mode of the final evaluation")
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        kw: dict[str, Any] = {"default": None, "help": f"{f.metadata['help']} (default: {f.default})"}
        hint = hints[f.name]
        if f.name in CHOICES:
            kw["choices"] = CHOICES[f.name]
        if hint is bool:
            kw["type"] = lambda s: s.lower() in ("1", "true", "yes")
            kw["metavar"] = "{true,false}"
        elif f.name in ("Q", "hidden"):
            kw["type"] = float if f.name == "Q" else int
            kw["nargs"] = "+"
        elif f.name in ("kappa", "schedule"):
            kw["type"] = float
        else:
            kw["type"] = type(f.default)
        parser.add_argument(_flag(f.name), dest=f.name, **kw)
    return parser


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    config = TrainConfig.from_json(args.config) if args.config else TrainConfig()
    if args.preset:
        config = config.replace(**PRESETS[args.preset])
    changes = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if getattr(args, f.name) is not None}
    for key in ("Q", "hidden"):
        if key in changes:
            changes[key] = tuple(changes[key])
    return config.replace(**changes).validate()


def metrics_rows(metrics: Metrics, sensor_names, steps_per_s: float, chunk_start_s: float, chunk_s: float) -> list[dict]:
    """Rows of metrics.csv for one chunk; ``wall_s`` is interpolated over the chunk's updates."""
    m = jax.tree.map(np.asarray, metrics)  # leaves (seeds, updates, ...)
    rows = []
    seeds, updates = m.update.shape
    for u in range(updates):
        wall_s = chunk_start_s + chunk_s * (u + 1) / updates
        for s in range(seeds):
            row = {
                "seed": s,
                "update": int(m.update[s, u]),
                "env_steps": int(m.env_steps[s, u]),
                "task_return": float(m.task_return[s, u]),
                "shaped_return": float(m.shaped_return[s, u]),
                "episode_length": float(m.episode_length[s, u]),
                "episodes": int(m.episodes[s, u]),
                "obs_fraction": float(m.obs_fraction[s, u]),
                **{f"mean_beta_{n}": float(m.mean_beta[s, u, i]) for i, n in enumerate(sensor_names)},
                "kl": float(m.kl[s, u]),
                "entropy": float(m.entropy[s, u]),
                "value_loss": float(m.value_loss[s, u]),
                "accepted": int(m.accepted[s, u]),
                "env_steps_per_s": steps_per_s,
                "wall_s": wall_s,
            }
            rows.append(row)
    return rows


class MetricsWriter:
    """Appends rows to metrics.csv; on resume drops rows past the checkpoint's update."""

    def __init__(self, path: pathlib.Path, keep_until_update: int | None = None):
        self.path = path
        if keep_until_update is not None and path.exists():
            with open(path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["update"]) <= keep_until_update]
            self._rewrite(rows)

    def _rewrite(self, rows):
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            if rows:
                w = csv.DictWriter(f, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
        tmp.replace(self.path)

    def append(self, rows):
        new = not self.path.exists() or self.path.stat().st_size == 0
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            if new:
                w.writeheader()
            w.writerows(rows)


def seed_keys(config: TrainConfig) -> jax.Array:
    """Every seed's training key: seed i uses fold_in(PRNGKey(config.seed), i)."""
    base = jax.random.PRNGKey(config.seed)
    return jnp.stack([jax.random.fold_in(base, i) for i in range(config.seeds)])


def _sharding(seeds: int):
    """Shard the seed axis over local devices when there are several and they divide the seeds."""
    devices = jax.local_devices()
    if len(devices) < 2 or seeds % len(devices):
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("seeds",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))


def _initial_states(trainer):
    """Every seed's freshly initialised training state (also the template a checkpoint loads into)."""
    init = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))
    return init(seed_keys(trainer.config), trainer.hyper)


def read_run_config(run_dir: pathlib.Path) -> TrainConfig:
    """The validated config of a run folder (its config.json, without the resolved extras)."""
    saved = json.loads((run_dir / "config.json").read_text())
    saved.pop("resolved", None)
    return TrainConfig.from_dict(saved).validate()


def load_run(run_dir: str | pathlib.Path):
    """``(config, trainer, state)`` of a run folder, the state restored from its checkpoint."""
    run_dir = pathlib.Path(run_dir)
    if not (run_dir / "checkpoint.msgpack").exists() or not (run_dir / "config.json").exists():
        raise FileNotFoundError(f"{run_dir}: no config.json and checkpoint.msgpack there (not a run folder)")
    config = read_run_config(run_dir)
    trainer = make_trainer(config)
    return config, trainer, checkpoint.load(run_dir / "checkpoint.msgpack", _initial_states(trainer))


class Chunk(NamedTuple):
    state: Any  # the batched training state after the chunk
    metrics: Metrics  # its per-update metrics, leaves (batch, n, ...)
    done: int  # updates done after it
    n: int  # updates in it
    started: float  # time.perf_counter() when it started
    seconds: float  # its run time, compile excluded


def run_in_chunks(run, state, hyper, total: int, chunk: int, ckpt_path, members: str = "seeds", on_compile=None):
    """Run a vmapped ``Trainer.run`` from ``state``'s update count to ``total`` updates, ``chunk`` per call.

    Each chunk length is compiled once (``on_compile(n, seconds)`` is told). Yields a ``Chunk`` after
    each call, so the caller can save and report between chunks. If any parameter became non-finite,
    raises ``TrainingDiverged`` (naming the ``members`` of the batch and the updates) instead, so
    the caller's last checkpoint at ``ckpt_path`` is never overwritten with it.
    """
    compiled: dict[int, Any] = {}
    done = int(np.asarray(state.update)[0])
    while done < total:
        n = min(chunk, total - done)
        if n not in compiled:
            t0 = time.perf_counter()
            compiled[n] = jax.jit(run, static_argnums=2).lower(state, hyper, n).compile()
            if on_compile is not None:
                on_compile(n, time.perf_counter() - t0)
        t0 = time.perf_counter()
        new_state, metrics = compiled[n](state, hyper)
        jax.block_until_ready(new_state)
        seconds = time.perf_counter() - t0
        finite = np.asarray(metrics.params_finite)
        if not finite.all():
            bad = np.flatnonzero(~finite.all(axis=1)).tolist()
            raise TrainingDiverged(
                f"parameters became non-finite ({members} {bad}) in updates {done + 1}-{done + n}; training stopped. "
                f"The last good checkpoint ({ckpt_path}, update {done}) is intact."
            )
        state, done = new_state, done + n
        yield Chunk(state, metrics, done, n, t0, seconds)


def train_run(config: TrainConfig, out: pathlib.Path, resume: bool = False, eval_mode: str = "stochastic", log=print) -> dict:
    """Train ``config`` into the run folder ``out``. Returns the evaluation summary."""
    trainer = make_trainer(config)
    env, hyper = trainer.env, trainer.hyper
    sensor_names = list(env.sensors.names)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.msgpack"

    state = _initial_states(trainer)
    if resume:
        state = checkpoint.load(ckpt_path, state)
    sharding = _sharding(config.seeds)
    if sharding is not None:
        state = jax.device_put(state, sharding)
    if resume:
        log(f"resumed {out} at update {int(np.asarray(state.update)[0])}/{config.num_updates}")
    else:
        resolved = {
            **config.to_dict(),
            "resolved": {
                "kappa": float(hyper.env_params.kappa),
                "Q": np.asarray(hyper.env_params.Q).tolist(),
                "sensors": sensor_names,
                "num_steps_per_env": config.num_steps,
                "num_updates": config.num_updates,
                "devices": [str(d) for d in jax.local_devices()],
                "jax": jax.__version__,
            },
        }
        (out / "config.json").write_text(json.dumps(resolved, indent=2))
    done = int(np.asarray(state.update)[0])
    writer = MetricsWriter(out / "metrics.csv", keep_until_update=done if resume else None)
    if not resume and writer.path.exists():
        writer.path.unlink()

    run = jax.vmap(trainer.run, in_axes=(0, None, None))
    batch = config.timesteps_per_batch * config.seeds
    t_start = time.perf_counter()
    on_compile = lambda n, s: log(f"compiled a chunk of {n} updates x {config.seeds} seed(s) in {s:.1f} s")  # noqa: E731
    for c in run_in_chunks(run, state, hyper, config.num_updates, config.chunk_updates, ckpt_path, "seeds", on_compile):
        state, metrics, done, n, dt = c.state, c.metrics, c.done, c.n, c.seconds
        writer.append(metrics_rows(metrics, sensor_names, batch * n / dt, c.started - t_start, dt))
        checkpoint.save(ckpt_path, state)
        m = jax.tree.map(np.asarray, metrics)
        ret = np.nanmean(m.task_return[:, -1]) if np.isfinite(m.task_return[:, -1]).any() else float("nan")
        log(
            f"update {done:5d}/{config.num_updates} | {batch * n / dt:9,.0f} env-steps/s | "
            f"task return {ret:9.2f} | obs fraction {m.obs_fraction[:, -1].mean():.3f} | "
            f"mean beta [{' '.join(f'{b:.3f}' for b in m.mean_beta[:, -1].mean(0))}] | kl {m.kl[:, -1].mean():.2e}"
        )
    from obsjax.evaluate import evaluate_run

    return evaluate_run(trainer, state, out, eval_mode, log=log)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.resume:
            out = pathlib.Path(args.resume)
            if not (out / "checkpoint.msgpack").exists() or not (out / "config.json").exists():
                parser.error(f"--resume {out}: no config.json and checkpoint.msgpack there")
            config = read_run_config(out)
            resume = True
        else:
            config = resolve_config(args)
            stamp = time.strftime("%Y%m%d-%H%M%S")
            out = pathlib.Path(args.out or f"runs/{stamp}_{config.env}_{config.scenario}_{config.algo}")
            if (out / "checkpoint.msgpack").exists():
                parser.error(f"--out {out} already holds a run; use --resume {out} or another --out")
            resume = False
    except ValueError as error:
        parser.error(str(error))
    print(f"run folder {out}: {config.env} / scenario {config.scenario} / {config.algo}, "
          f"{config.seeds} seed(s) x {config.num_updates} updates of {config.timesteps_per_batch} env-steps "
          f"({config.num_envs} envs x {config.num_steps} steps)", flush=True)
    try:
        train_run(config, out, resume=resume, eval_mode=args.eval_mode, log=lambda s: print(s, flush=True))
    except TrainingDiverged as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\ninterrupted; the last finished chunk is saved. Continue with: python -m obsjax.train --resume {out}", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
