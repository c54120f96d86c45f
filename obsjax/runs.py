"""The run folder as a library: config, checkpoints, metrics, resume, keys, and the chunked training loop.

A run folder, as ``python -m obsjax.train`` writes it:

    config.json         the fully resolved config (with the kappa and Q actually used)
    metrics.csv         one row per update per seed
    checkpoint.msgpack  the whole training state after the last finished chunk
    eval.json           the post-training evaluation (``eval_episodes`` episodes per seed)
    bins.npz            its binned beta / skip statistics (``obsjax.figures`` draws them)

Every file is written by ``atomic_write`` (a temporary file in the same folder, fsynced, then
renamed over the target), so a crash leaves the old file or the new one, never half of one; the
one exception is metrics.csv, which is appended to and rewritten atomically on resume.

``train_run`` trains a config into a folder (or resumes it) in jitted chunks of updates from a thin
Python loop (``run_in_chunks``, shared with the sweep); ``load_run`` restores one; ``evaluate_run``
evaluates one. Seed i trains with ``seed_keys(config)[i]`` and is evaluated with
``evaluation_key(config.seed, i)``, apart from every training key.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import os
import pathlib
import time
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization, traverse_util

from obsjax import binning, processes, program_cache
from obsjax.agents.algorithm import is_traced
from obsjax.agents.config import TrainConfig
from obsjax.agents.registry import ALGORITHMS, ALGOS, BUILT_IN
from obsjax.agents.trainer import Metrics, Trainer
from obsjax.envs import random_bits
from obsjax.evaluation import aggregate, make_evaluate, summarize
from obsjax.experiment import build_trainer
from obsjax.observation.presets import get_preset
from obsjax.observation.scenarios import SCHEDULES, get_scenario
from obsjax.processes import atomic_write  # every write of a run folder; also runs.atomic_write

CONFIG, METRICS, CHECKPOINT, EVAL, BINS = "config.json", "metrics.csv", "checkpoint.msgpack", "eval.json", "bins.npz"


class TrainingDiverged(RuntimeError):
    """Training produced non-finite parameters; the last good checkpoint was kept."""


class RunFolderError(ValueError):
    """A run folder is not what it must be: a file corrupt or incomplete, settings that do not match
    its checkpoint, or another process writing it. The message names the file and the problem."""


# config fields a resumed run may change (the budget may grow; evaluation and chunking are not
# part of what was trained); every other field is what the checkpoint was trained with
RESUMABLE = ("total_timesteps", "eval_episodes", "chunk_updates")
CHECKPOINT_FORMAT = 1
# config fields the compiled programs do not hold, besides ``RESUMABLE`` (the chunk length is a
# setting of its own) and the algorithm's traced settings: the coefficients ``Hyper`` carries as
# arguments, and the base seed (an argument of the initial states); a run that changes only these
# finds its programs in the program cache (``program_settings``; tested by lowering both)
NOT_IN_PROGRAMS = ("seed", "gamma", "lam", "kappa", "Q")


# ---------------------------------------------------------------------------------------------- one writer
class FolderLock:
    """An exclusive OS lock (``flock``) on ``folder/.lock``: one obsjax process writes a folder at a time.

    The second process fails at once with a message naming the holder's pid; the OS releases the
    lock when the holder exits, however it exits (a crash or ``kill -9`` included). On taking the
    lock, temporary files left by a write that was killed (``.*.tmp``) are removed.
    """

    _held: dict[str, int] = {}  # folders this process holds, with how many times (the lock nests)

    def __init__(self, folder: str | os.PathLike):
        self.folder = pathlib.Path(folder)
        self._file: Any = None
        self._key = ""

    def __enter__(self) -> FolderLock:
        import fcntl

        if not processes.is_writer():
            return self  # several processes (jax.distributed): only process 0 writes, so only it locks
        self.folder.mkdir(parents=True, exist_ok=True)
        self._key = str(self.folder.resolve())
        if self._key in FolderLock._held:
            FolderLock._held[self._key] += 1
            return self
        f = open(self.folder / ".lock", "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "?"
            f.close()
            raise RunFolderError(
                f"{self.folder} is in use by another obsjax process (pid {holder}); wait for it to finish, "
                "or use another folder"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        self._file = f
        FolderLock._held[self._key] = 1
        for stale in self.folder.glob(".*.tmp"):
            stale.unlink(missing_ok=True)
        return self

    def __exit__(self, *exc) -> None:
        if not self._key:
            return
        FolderLock._held[self._key] -= 1
        if FolderLock._held[self._key] == 0:
            del FolderLock._held[self._key]
            self._file.close()  # closing releases the lock
            self._file = None


def check_folder_path(folder: str | os.PathLike) -> pathlib.Path:
    """``folder`` as a path obsjax can create and write, or ``RunFolderError`` saying why not
    (it is a file, a file stands where a parent folder should, or the nearest folder is read-only)."""
    folder = pathlib.Path(folder)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"{folder} is a file, not a folder")
    parent = folder
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise RunFolderError(f"{folder} cannot be created: {parent} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunFolderError(f"{folder} cannot be written: {parent} is not writable")
    return folder


def unique_folder(base: str | os.PathLike) -> pathlib.Path:
    """Create and return ``base``, or ``base-2``, ``base-3``, ... if taken: never a folder another
    process created, since ``mkdir`` either creates a folder or fails."""
    base = pathlib.Path(base)
    base.parent.mkdir(parents=True, exist_ok=True)
    for i in range(1, 10_000):
        candidate = base if i == 1 else base.with_name(f"{base.name}-{i}")
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            continue
    raise RunFolderError(f"no free folder name beside {base}")


# ---------------------------------------------------------------------------------------------- files
def newer_than(paths, than: str | os.PathLike) -> bool:
    """Every one of ``paths`` exists and was written after ``than`` (a make-like freshness check:
    a figure need not be drawn again from data older than it)."""
    than = pathlib.Path(than)
    return than.exists() and all(
        pathlib.Path(p).exists() and pathlib.Path(p).stat().st_mtime >= than.stat().st_mtime for p in paths
    )


def write_json(path: str | os.PathLike, obj: Any) -> pathlib.Path:
    return atomic_write(path, json.dumps(obj, indent=2))


def save_figure(fig, path: str | os.PathLike, **kwargs) -> pathlib.Path:
    """A matplotlib figure as a PNG, written atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", **kwargs)
    return atomic_write(path, buffer.getvalue())


def save_checkpoint(path: str | os.PathLike, state: Any, meta: dict | None = None) -> None:
    """A whole training state as msgpack (``flax.serialization``), written atomically, with ``meta``:
    what it was trained with (``checkpoint_meta``), so that a resume or an evaluation can check it."""
    state = processes.to_host(state)  # across processes a gather: every process calls this
    payload = {"format": CHECKPOINT_FORMAT, "meta": json.dumps(meta or {}), "state": serialization.to_state_dict(state)}
    atomic_write(path, serialization.msgpack_serialize(payload))


def _read_checkpoint(path: pathlib.Path) -> tuple[dict | None, Any]:
    """``(meta or None for a checkpoint older than the format, state dict)``; ``RunFolderError`` if unreadable."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise RunFolderError(f"{path}: missing") from None
    if not raw:
        raise RunFolderError(f"{path}: corrupt or incomplete (empty)")
    try:
        payload = serialization.msgpack_restore(raw)
    except Exception as error:  # msgpack raises several kinds on truncated or garbage bytes
        raise RunFolderError(f"{path}: corrupt or incomplete (not a checkpoint: {type(error).__name__})") from None
    if not isinstance(payload, dict):
        raise RunFolderError(f"{path}: corrupt or incomplete (not a checkpoint)")
    if payload.get("format") == CHECKPOINT_FORMAT and "state" in payload:
        try:
            return json.loads(payload["meta"]), payload["state"]
        except (TypeError, ValueError):
            raise RunFolderError(f"{path}: corrupt or incomplete (unreadable metadata)") from None
    return None, payload


def read_checkpoint_meta(path: str | os.PathLike) -> dict | None:
    """What a checkpoint records of its training (``checkpoint_meta``), without restoring it."""
    return _read_checkpoint(pathlib.Path(path))[0]


def load_checkpoint(path: str | os.PathLike, template: Any) -> Any:
    """Restore a checkpoint into ``template``, a state of the same structure (freshly initialised).

    A checkpoint whose arrays do not have the template's structure and shapes is refused, naming
    the first that differs."""
    path = pathlib.Path(path)
    _, state_dict = _read_checkpoint(path)
    if not isinstance(state_dict, dict):
        raise RunFolderError(f"{path}: corrupt or incomplete (no state)")
    return _restore(template, state_dict, path)


def _restore(template: Any, state_dict: dict, path: pathlib.Path) -> Any:
    """``state_dict`` (read from ``path``) restored into ``template``'s structure, or
    ``RunFolderError`` naming the first array missing, extra or of another shape."""
    flat_expected = traverse_util.flatten_dict(serialization.to_state_dict(template), sep="/")
    flat_saved = traverse_util.flatten_dict(state_dict, sep="/")
    for key, leaf in flat_expected.items():
        if key not in flat_saved:
            raise RunFolderError(f"{path}: corrupt or incomplete (no {key})")
        saved_shape, want = np.shape(flat_saved[key]), np.shape(leaf)
        if saved_shape != want:
            raise RunFolderError(f"{path}: trained with other shapes: {key} is {saved_shape}, this config makes {want}")
    extra = sorted(set(flat_saved) - set(flat_expected))
    if extra:
        raise RunFolderError(f"{path}: trained with another structure (it has {extra[0]}, this config does not)")
    try:
        return serialization.from_state_dict(template, state_dict)
    except Exception as error:
        raise RunFolderError(f"{path}: corrupt or incomplete ({type(error).__name__}: {error})") from None


# what a run that starts from another's networks (``init_from``) must share with it: what the
# networks read, what they are, and the seeds they were trained for
INIT_FROM_SHARED = (
    "env", "scenario", "seeds", "features", "age_max", "fill", "sensor_preset", "noise", "hidden", "policy",
    "gru_size", "policy_head", "input_scaling",
)  # fmt: skip


def check_init_from(config: TrainConfig, out: pathlib.Path | None = None) -> TrainConfig | None:
    """The config of ``config.init_from``'s run (None if it names none), or ``RunFolderError``
    naming what is wrong: no run there, this run's own folder, a setting of ``INIT_FROM_SHARED``
    that differs, or a frozen decision that this config would thaw. Reads only the folder's
    config.json, so it can be asked before anything is compiled."""
    if config.init_from is None:
        return None
    source = pathlib.Path(config.init_from)
    if not is_run(source):
        raise RunFolderError(f"init_from {source}: no {CONFIG} and {CHECKPOINT} there (not a run folder)")
    if out is not None and source.resolve() == pathlib.Path(out).resolve():
        raise RunFolderError(f"init_from {source} is this run's own folder; to go on training it, resume it")
    trained = read_run_config(source)
    # a control alone may come from a fixed schedule's run (no decision), in another scenario
    from_schedule = config.init_parts == "control" and get_scenario(trained.scenario).decision_family is None
    shared = [k for k in INIT_FROM_SHARED if not (from_schedule and k == "scenario")]
    differ = [k for k in shared if getattr(trained, k) != getattr(config, k)]
    if differ:
        said = ", ".join(f"{k} {getattr(trained, k)!r} there, {getattr(config, k)!r} here" for k in differ)
        hint = ""
        if config.init_parts == "control" and "scenario" in differ:
            hint = f"; init_parts control takes a run of this scenario or of a fixed schedule ({', '.join(SCHEDULES)})"
        raise RunFolderError(f"init_from {source}: its networks were trained for other settings ({said}){hint}")
    if trained.freeze_decision != "off" and config.freeze_decision == "off" and config.init_parts != "control":
        raise RunFolderError(
            f"init_from {source}: its decision was held (freeze_decision {trained.freeze_decision}); start from "
            "it with freeze_decision sampled or mode, since its live actor's decision outputs were never trained"
        )
    return trained


def warm_started(state: Any, config: TrainConfig) -> Any:
    """``state`` (every seed's fresh initial state) with the actor and the critic of the run
    ``config.init_from`` names, seed by seed (``check_init_from`` first): the rest (the value
    optimiser, the envs, the key, the counters) stays fresh. Into a held decision
    (``freeze_decision``) a plain actor goes as both copies: the decision the run keeps is the one
    that run learned; with ``init_parts="decision"`` it goes in as the decision's copy alone, and
    the control's copy and the critic stay fresh. With ``init_parts="control"`` the actor (its
    control's copy, if its decision was held) and the critic go in grown to this run's networks
    (``grown``): the control is the source's and the decision a fresh run's."""
    source = pathlib.Path(str(config.init_from))
    _, _, trained = load_run(source)
    actor = trained.params["actor"]
    if config.init_parts == "control":
        control = actor["live"] if "live" in actor else actor
        return state.replace(params=grown(state.params, {**trained.params, "actor": control}, source / CHECKPOINT))
    if config.freeze_decision != "off" and "live" not in actor:
        actor = {"live": actor, "decision": actor}
    if config.init_parts == "decision":  # the held decision alone; the control and the critic as fresh
        params = {**state.params, "actor": {**state.params["actor"], "decision": actor["decision"]}}
    else:
        params = {**trained.params, "actor": actor}
    params = _restore(state.params, serialization.to_state_dict(params), source / CHECKPOINT)
    return state.replace(params=params)


def grown(fresh: Any, source: Any, path: pathlib.Path) -> Any:
    """``source``'s networks in ``fresh``'s structure, where this run's networks may be wider: a
    fixed schedule's run (no decision) reads no previous decision and writes no decision's outputs,
    which a learned scenario's networks with the previous action (``--features last-action``) read
    and write besides. Each array of ``source`` fills the leading block of ``fresh``'s (inputs and
    outputs keep their order: the control's first); a kernel's extra rows (new inputs) are zero, so
    a new input starts ignored, and its extra columns, biases and log stds (new outputs) are
    ``fresh``'s, a fresh run's. So at the start the control's distribution is the source's, exactly,
    and the decision's a fresh run's. ``RunFolderError`` names an array that does not fit (of
    another rank, or larger than this run's), and ``_restore``, as for any checkpoint, one that is
    missing or extra."""
    flat_fresh = traverse_util.flatten_dict(serialization.to_state_dict(fresh), sep="/")
    flat_source = traverse_util.flatten_dict(serialization.to_state_dict(source), sep="/")
    out = dict(flat_source)  # an array this config does not make stays, for _restore to refuse
    for key, leaf in flat_fresh.items():
        if key not in flat_source:
            continue  # missing: _restore refuses it
        have, want = np.shape(flat_source[key]), np.shape(leaf)
        if len(have) != len(want) or any(h > w for h, w in zip(have, want, strict=True)):
            raise RunFolderError(f"{path}: {key} is {have}, which does not fit in this config's {want}")
        value = np.array(leaf)
        if key.endswith("kernel"):  # (seeds, inputs, outputs): the new inputs' rows start at zero
            value[..., have[-2] :, :] = 0
        value[tuple(slice(0, h) for h in have)] = np.asarray(flat_source[key])
        out[key] = value
    return _restore(fresh, traverse_util.unflatten_dict(out, sep="/"), path)


def trained_settings(config: TrainConfig) -> dict[str, Any]:
    """The config's flat form without the fields a resume may change (``RESUMABLE``)."""
    return {k: v for k, v in json.loads(json.dumps(config.to_dict())).items() if k not in RESUMABLE}


def checkpoint_meta(config: TrainConfig, update: int) -> dict:
    """What a run's checkpoint records: the settings it was trained with, their hash, the update it holds."""
    settings = trained_settings(config)
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]
    return {
        "env": config.env,
        "scenario": config.scenario,
        "algo": config.algo,
        "seeds": config.seeds,
        "config_hash": digest,
        "settings": settings,
        "update": update,
        "num_updates": config.num_updates,
    }


def differences(now: dict, saved: dict, where: str) -> list[str]:
    """Each key whose value differs between ``now`` and ``saved``, sorted: ``key now (where: saved)``;
    a key one side lacks reads as None there."""
    return [
        f"{k} {now.get(k)!r} ({where}: {saved.get(k)!r})"
        for k in sorted(set(now) | set(saved))
        if now.get(k) != saved.get(k)
    ]


def check_trained_with(path: pathlib.Path, meta: dict | None, config: TrainConfig) -> None:
    """Refuse ``config`` if the checkpoint at ``path`` was trained with other settings, naming each."""
    if meta is None:
        return  # a checkpoint written before checkpoints recorded their settings
    settings = trained_settings(config)
    # a setting added to obsjax after the checkpoint was written is absent from its record: it was
    # trained with that setting's default (a new setting's default keeps the old behaviour)
    saved = {**trained_settings(TrainConfig(algo=config.algo)), **meta.get("settings", {})}
    differ = differences(settings, saved, "checkpoint")
    if differ:
        raise RunFolderError(f"{path} was trained with other settings than config.json says: {'; '.join(differ)}")


# ---------------------------------------------------------------------------------------------- compilation cache
_CACHE_OFF = ("off", "false", "0", "")


def default_compilation_cache() -> str:
    """$OBSJAX_COMPILATION_CACHE, else the user's cache folder: $XDG_CACHE_HOME/obsjax/xla or ~/.cache/obsjax/xla."""
    if os.environ.get("OBSJAX_COMPILATION_CACHE"):
        return os.environ["OBSJAX_COMPILATION_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "obsjax", "xla")


def enable_compilation_cache(setting: str | None = None, programs: bool = False) -> str | None:
    """Turn on JAX's persistent compilation cache in ``setting`` (a folder; ``"off"`` leaves it off;
    None: ``default_compilation_cache()``), so that a command run again skips compiling what it
    compiled before. ``programs`` also keeps whole compiled programs in ``FOLDER/programs``
    (``program_cache``), so that a run of the same config skips tracing them too; only a command
    should ask for it, since its key sees the code on disk, not code patched at run time. The
    caches hold compiled programs only: results are bit for bit the same with them or without.
    Returns the folder in use, or None."""
    folder = default_compilation_cache() if setting is None else setting
    program_cache.disable()
    if folder.lower() in _CACHE_OFF:
        return None
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None  # an unwritable cache folder only costs compile time
    jax.config.update("jax_compilation_cache_dir", folder)
    # cache every program that took half a second or more to compile (JAX's default is 1 s); a
    # lower threshold set before (the tests' 0) is kept
    threshold = jax.config.jax_persistent_cache_min_compile_time_secs  # type: ignore[attr-defined]
    if threshold > 0.5:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    if programs:
        program_cache.enable(folder)
    return folder


def program_settings(config: TrainConfig) -> dict[str, Any] | None:
    """What determines the programs of a run of ``config`` together with the code, as
    ``program_cache`` keys them; None (nothing kept) for an algorithm registered from outside
    obsjax, whose code the cache does not fingerprint. It holds how jax.random's hash is lowered in
    this process (``random_bits.jax_threefry_unrolled``), which the code on disk does not say."""
    if config.algo not in ALGOS or ALGORITHMS[config.algo] is not BUILT_IN[config.algo]:
        return None
    outside = {*RESUMABLE, *NOT_IN_PROGRAMS, *(f.name for f in dataclasses.fields(config.algo_config) if is_traced(f))}
    return {
        "config": {k: v for k, v in config.to_dict().items() if k not in outside},
        "threefry_unrolled": random_bits.jax_threefry_unrolled(),
    }


def add_compilation_cache_flag(parser) -> None:
    """``--compilation-cache DIR|off`` for a command's parser."""
    parser.add_argument(
        "--compilation-cache",
        metavar="DIR|off",
        help="JAX's persistent compilation cache, so a repeated command skips compiling "
        "(default: $OBSJAX_COMPILATION_CACHE, else ~/.cache/obsjax/xla; off: no cache)",
    )


# ---------------------------------------------------------------------------------------------- keys
def seed_keys(config: TrainConfig) -> jax.Array:
    """Every seed's training key: seed i uses fold_in(PRNGKey(config.seed), i)."""
    return _seed_keys(np.uint32(config.seed % 2**32), config.seeds)


def _seed_keys(seed, n: int) -> jax.Array:
    # PRNGKey of a Python int keeps its low 32 bits ([0, seed mod 2^32]), as of the uint32 here,
    # so the keys are the same traced or not
    base = jax.random.PRNGKey(seed)
    return jnp.stack([jax.random.fold_in(base, i) for i in range(n)])


def evaluation_key(seed: int, i: int) -> jax.Array:
    """The evaluation key of agent ``i`` of a run with base ``seed``: apart from every training key."""
    return jax.random.fold_in(jax.random.PRNGKey(seed + 1_000_003), i)


# ---------------------------------------------------------------------------------------------- state
def initial_states(trainer: Trainer, program: dict[str, Any] | None = None):
    """Every seed's freshly initialised training state (also the template a checkpoint loads into),
    in one compiled call that draws the seeds' keys too. ``program``: the run's
    ``program_settings``, to find that call in the program cache when it is on."""
    init, args = init_program(trainer)
    if program is None:
        return init(*args)
    compiled, _ = program_cache.compiled(lambda: init.lower(*args), "init", program, args)
    return compiled(*args)


def init_program(trainer: Trainer):
    """``initial_states``' jitted function and its arguments ``(seed, hyper)``: the seed's low 32
    bits, traced, so that one program serves every base seed."""
    seeds = trainer.config.seeds

    def init(seed, hyper):
        return jax.vmap(trainer.init, in_axes=(0, None))(_seed_keys(seed, seeds), hyper)

    return jax.jit(init), (np.uint32(trainer.config.seed % 2**32), trainer.hyper)


def is_run(run_dir: str | os.PathLike) -> bool:
    run_dir = pathlib.Path(run_dir)
    return (run_dir / CHECKPOINT).exists() and (run_dir / CONFIG).exists()


def read_json(path: str | os.PathLike) -> Any:
    """A JSON file, or ``RunFolderError`` naming it if it is missing, empty, truncated or not JSON."""
    path = pathlib.Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RunFolderError(f"{path}: missing") from None
    except (ValueError, UnicodeDecodeError) as error:
        raise RunFolderError(f"{path}: corrupt or incomplete (not JSON: {error})") from None


def read_run_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The validated config of a run folder (its config.json, without the resolved extras)."""
    path = pathlib.Path(run_dir) / CONFIG
    saved = read_json(path)
    if not isinstance(saved, dict):
        raise RunFolderError(f"{path}: corrupt or incomplete (not a JSON object)")
    saved.pop("resolved", None)
    try:
        return TrainConfig.from_dict(saved).validate()
    except ValueError as error:
        raise RunFolderError(f"{path}: {error}") from None


def devices_recorded(saved: Any) -> int | None:
    """How many devices a run's config.json (``saved``, as read) says it was trained on; None where
    it does not say."""
    resolved = saved.get("resolved") if isinstance(saved, dict) else None
    devices = resolved.get("devices") if isinstance(resolved, dict) else None
    return len(devices) if isinstance(devices, list) else None


def load_run(run_dir: str | os.PathLike, config: TrainConfig | None = None):
    """``(config, trainer, state)`` of a run folder, the state restored from its checkpoint.

    ``config`` (default: the folder's config.json) must be what the checkpoint was trained with,
    but for the fields a resume may change (``RESUMABLE``)."""
    run_dir = pathlib.Path(run_dir)
    if not is_run(run_dir):
        raise FileNotFoundError(f"{run_dir}: no {CONFIG} and {CHECKPOINT} there (not a run folder)")
    config = read_run_config(run_dir) if config is None else config
    check_trained_with(run_dir / CHECKPOINT, read_checkpoint_meta(run_dir / CHECKPOINT), config)
    trainer = build_trainer(config)
    return config, trainer, load_checkpoint(run_dir / CHECKPOINT, initial_states(trainer))


def checkpoint_update(path: str | os.PathLike) -> int | None:
    """The update a checkpoint holds, from its metadata (None for a checkpoint without it)."""
    meta = read_checkpoint_meta(path)
    return None if meta is None else int(meta["update"])


# ---------------------------------------------------------------------------------------------- metrics
def metrics_rows(
    metrics: Metrics, sensor_names, steps_per_s: float, chunk_start_s: float, chunk_s: float
) -> list[dict]:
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
    """Appends rows to metrics.csv; on resume keeps the rows up to the checkpoint's update, and
    for a new run (``keep_until_update`` None) starts the file anew.

    A torn last line (a write killed mid-row) is dropped; a file that is not metrics at all is
    refused, naming it. ``missing`` tells that a resumed run had no metrics.csv to continue. In a
    process other than 0 of several it writes nothing (``processes.is_writer``)."""

    def __init__(self, path: pathlib.Path, keep_until_update: int | None = None):
        self.path = path
        self.missing = keep_until_update is not None and not path.exists()
        if keep_until_update is not None and path.exists():
            self._rewrite([r for r in read_metrics(path) if int(r["update"]) <= keep_until_update])
        elif keep_until_update is None and path.exists() and processes.is_writer():
            path.unlink()

    def _rewrite(self, rows):
        text = io.StringIO()
        if rows:
            w = csv.DictWriter(text, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        atomic_write(self.path, text.getvalue())

    def append(self, rows):
        if not processes.is_writer():
            return
        new = not self.path.exists() or self.path.stat().st_size == 0
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            if new:
                w.writeheader()
            w.writerows(rows)


TENSORBOARD = "tensorboard"  # the run folder's event files, with --tensorboard


def check_tensorboard() -> None:
    """Raise ``ValueError`` saying how to install the event-file writer, if it is missing."""
    try:
        import tensorboardX  # noqa: F401
    except ImportError:
        raise ValueError(
            "--tensorboard writes event files with tensorboardX (a light package without TensorFlow): "
            "pip install 'obsjax[tensorboard]'"
        ) from None


class TensorBoardWriter:
    """Live logs a standard viewer reads (``tensorboard --logdir RUN_DIR/tensorboard``): each row
    of metrics.csv as scalars ``<key>/seed<i>``, and ``<key>/mean`` over seeds, at step env_steps.

    ``name`` and ``group`` relabel them (a sweep family names each agent by its setting and seed,
    and averages per setting). Written by tensorboardX (no TensorFlow), flushed after every chunk.
    On resume it starts with a purge of the steps past the checkpoint, so a viewer drops what the
    interrupted run had logged beyond it."""

    SKIP = ("seed", "update", "env_steps", "agent", "kappa", "schedule")

    def __init__(
        self,
        logdir: pathlib.Path,
        resume_after_steps: int | None = None,
        name: Callable[[dict], str] = lambda row: f"seed{row['seed']}",
        group: Callable[[dict], str] = lambda row: "mean",
    ):
        check_tensorboard()
        from tensorboardX import SummaryWriter

        self._name, self._group = name, group
        self._writer = None
        if processes.is_writer():  # several processes: process 0 alone writes the event files
            purge = None if resume_after_steps is None else resume_after_steps + 1
            self._writer = SummaryWriter(logdir=str(logdir), purge_step=purge, flush_secs=30)

    def append(self, rows: list[dict]) -> None:
        if self._writer is None:
            return
        by_step: dict[int, list[dict]] = {}
        for row in rows:
            by_step.setdefault(int(row["env_steps"]), []).append(row)
        for step, at_step in by_step.items():
            for key in at_step[0]:
                if key in self.SKIP:
                    continue
                groups: dict[str, list[float]] = {}
                for row in at_step:
                    self._writer.add_scalar(f"{key}/{self._name(row)}", float(row[key]), step)
                    if np.isfinite(float(row[key])):
                        groups.setdefault(self._group(row), []).append(float(row[key]))
                for label, values in groups.items():
                    self._writer.add_scalar(f"{key}/{label}", float(np.mean(values)), step)
        self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


def read_metrics(path: str | os.PathLike) -> list[dict]:
    """The rows of a metrics.csv; a torn last line is dropped, anything else unreadable is an error."""
    path = pathlib.Path(path)
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            header = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise RunFolderError(f"{path}: corrupt or incomplete ({error})") from None
    if rows and not {"seed", "update"} <= set(header):
        raise RunFolderError(f"{path}: corrupt or incomplete (no seed/update columns)")

    def whole(row: dict) -> bool:
        if None in row or any(v is None or v == "" for v in row.values()):
            return False
        try:
            int(row["update"])
            return True
        except ValueError:
            return False

    if rows and not whole(rows[-1]):
        rows = rows[:-1]  # a torn last line: the write of that row was killed
    if not all(whole(r) for r in rows):
        raise RunFolderError(f"{path}: corrupt or incomplete (unreadable rows before the last)")
    return rows


# ---------------------------------------------------------------------------------------------- training
class Chunk(NamedTuple):
    state: Any  # the batched training state after the chunk
    metrics: Metrics  # its per-update metrics on the host (NumPy), leaves (batch, n, ...)
    done: int  # updates done after it
    n: int  # updates in it
    started: float  # time.perf_counter() when it started
    seconds: float  # its run time, compile excluded


PIPELINE_AXIS = "pipeline"  # the mesh axis of a pipelined run's two devices (``Trainer.run_pipelined``)


def splits(algo: str, num_envs: int, policy: str = "mlp") -> bool:
    """Whether a run of ``algo`` with ``num_envs`` envs a seed and the ``policy`` network gains
    from a pipeline (``pipeline_mesh``): its update splits into a policy step and a value fit
    (``Algorithm.split``, TRPO's), it steps one env a seed (the paper's layout), so that its
    rollout, 1024 sequential steps of a one-row actor, is as long as the value fit, and its
    network is the MLP. Measured on this project's 2-core machine (2026-12-15,
    ``python -m obsjax.train`` with ``--cpu-devices 1`` and ``2`` one after the other, three
    times): one env 1.21-1.47x, three seeds of one env 1.09-1.57x; but 4 envs 0.89-1.03x and 16
    envs 0.83-1.05x (the rollout is 256 or 64 steps then), the large-batch preset (2048 envs) 0.56x
    in ``benchmarks/train_speed.py``, and the GRU 0.64-0.74x (its update is 9-16x the MLP's, so
    the rollout it would hide is a small part of it; why it loses rather than breaks even is not
    profiled)."""
    algorithm = ALGORITHMS.get(algo)
    return algorithm is not None and algorithm.split is not None and num_envs == 1 and policy == "mlp"


def pipeline_mesh(trainer: Trainer, batch: int) -> jax.sharding.Mesh | None:
    """Two of this process's devices to pipeline a batch of ``batch`` over, or None: where the run
    gains from it (``splits``), there is one process with two devices or more, and the batch does
    not divide over them (one seed), each update's value fit runs on the second device beside the
    next rollout on the first (``Trainer.run_pipelined``); seeds that divide go faster split over
    the devices (``processes.shard``)."""
    devices = jax.local_devices()
    config = trainer.config
    if not splits(config.algo, config.num_envs, config.policy) or trainer.run_pipelined is None:
        return None
    if processes.count() > 1 or len(devices) < 2 or batch % len(devices) == 0:
        return None
    return jax.sharding.Mesh(np.array(devices[:2]), (PIPELINE_AXIS,))


def chunk_run(trainer: Trainer, hyper_axis: int | None, mesh: jax.sharding.Mesh | None = None):
    """``run(state, hyper, num_updates, active)``: ``trainer.run_masked`` vmapped over the batch
    (``hyper`` batched along ``hyper_axis``, or shared: None), or with ``mesh`` (``pipeline_mesh``)
    ``trainer.run_pipelined`` on its two devices, the state replicated on both."""
    if mesh is None:
        return jax.vmap(trainer.run_masked, in_axes=(0, hyper_axis, None, None))
    spec = jax.sharding.PartitionSpec()

    def run(state, hyper, num_updates: int, active):
        def one(s, h, a):
            return trainer.run_pipelined(s, h, num_updates, a, PIPELINE_AXIS)

        batched = jax.vmap(one, in_axes=(0, hyper_axis, None))
        return jax.shard_map(batched, mesh=mesh, in_specs=(spec, spec, spec), out_specs=(spec, spec), check_vma=False)(
            state, hyper, active
        )

    return run


def placed(tree: Any, batch: int, mesh: jax.sharding.Mesh | None = None, what: str = "seeds", required: bool = True):
    """``tree`` where ``chunk_run``'s program takes it: whole on each of ``mesh``'s devices (a
    pipelined run), else its leading axis of ``batch`` split over the devices (``processes.shard``)."""
    if mesh is not None:
        return jax.device_put(tree, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
    return processes.shard(tree, batch, what, required)


def pipelined_note(mesh: jax.sharding.Mesh | None) -> str:
    """What a compile line adds for a pipelined program (``mesh`` from ``pipeline_mesh``)."""
    return ", each value fit beside the next rollout on a second CPU device" if mesh is not None else ""


def run_in_chunks(
    run,
    state,
    hyper,
    total: int,
    chunk: int,
    ckpt_path,
    members: str = "seeds",
    on_compile: Callable[[int, float, bool], None] | None = None,
    shard_required: bool = True,
    program: dict[str, Any] | None = None,
    mesh: jax.sharding.Mesh | None = None,
) -> Iterator[Chunk]:
    """Run a vmapped ``Trainer.run_masked`` from ``state``'s update count to ``total`` updates, ``chunk`` per call.

    The program is compiled once, for one chunk length (``on_compile(n, seconds, loaded)`` is told,
    ``loaded`` True when it came from the program cache); a shorter last chunk runs the same program
    with the updates past its end masked out, so a run never compiles twice. ``program``: what
    determines ``run`` with the code (``program_settings``), to find the compiled chunk in the
    program cache when it is on; None compiles it. Yields a ``Chunk`` after each call, so the caller can save and report
    between chunks. If any parameter became non-finite, raises ``TrainingDiverged`` (naming the
    ``members`` of the batch and the updates) instead, so the caller's last checkpoint at
    ``ckpt_path`` is never overwritten with it. ``mesh``: ``run`` is pipelined over its devices
    (``chunk_run``), which then hold the state and ``hyper`` whole, each of them.
    """
    updates = processes.to_host(state.update)  # (batch,)
    done = int(updates[0])
    length = min(chunk, max(total - done, 1))
    # the batch over every device of every process (``processes.shard``; a batch they do not divide
    # is refused across processes, or, not ``shard_required``, run whole by each), or, pipelined,
    # whole on each of the mesh's two devices with ``hyper``; across processes ``hyper`` as host
    # values, the same on every process
    state = placed(state, len(updates), mesh, members, shard_required)
    if mesh is not None:
        hyper = placed(hyper, len(updates), mesh)
    elif processes.count() > 1:
        hyper = processes.to_host(hyper)
    compiled = None
    while done < total:
        n = min(length, total - done)
        if compiled is None:
            t0 = time.perf_counter()
            args = (state, hyper, np.int32(n))

            def lower(args=args):
                return jax.jit(run, static_argnums=2).lower(args[0], args[1], length, args[2])

            if program is None:
                compiled, loaded = lower().compile(), False
            else:
                settings = {**program, "length": length, "members": members}
                if mesh is not None:
                    settings["pipelined"] = [str(d) for d in mesh.devices.flat]
                compiled, loaded = program_cache.compiled(lower, "chunk", settings, args)
            if on_compile is not None:
                on_compile(length, time.perf_counter() - t0, loaded)
        t0 = time.perf_counter()
        new_state, metrics = compiled(state, hyper, np.int32(n))
        jax.block_until_ready(new_state)
        seconds = time.perf_counter() - t0
        metrics = jax.tree.map(lambda x, n=n: x[:, :n], processes.to_host(metrics))  # gathered, across processes
        finite = metrics.params_finite
        if not finite.all():
            bad = np.flatnonzero(~finite.all(axis=1)).tolist()
            kept = (
                f"The last good checkpoint ({ckpt_path}, update {done}) is intact."
                if ckpt_path is not None and pathlib.Path(ckpt_path).exists()
                else "No checkpoint was written: nothing to resume."
            )
            raise TrainingDiverged(
                f"parameters became non-finite ({members} {bad}) in updates {done + 1}-{done + n}; training stopped. "
                + kept
            )
        state, done = _sharded_as(new_state, state), done + n
        yield Chunk(state, metrics, done, n, t0, seconds)


def _sharded_as(new: Any, old: Any) -> Any:
    """``new`` with ``old``'s sharding wherever that is a ``NamedSharding`` (a zero-size leaf comes
    out of a sharded program replicated, and the compiled chunk takes only the sharding it was
    compiled for)."""

    def leaf(n, o):
        wanted = getattr(o, "sharding", None)
        if isinstance(wanted, jax.sharding.NamedSharding) and n.sharding != wanted:
            return jax.device_put(n, wanted)
        return n

    return jax.tree.map(leaf, new, old)


def write_config(out: pathlib.Path, config: TrainConfig, trainer: Trainer, eval_mode: str | None = None) -> None:
    """config.json: the config's flat form, and what it resolved to (kappa, Q, sensors, sizes,
    devices) and the policy mode its evaluation takes (``recorded_eval_mode``)."""
    hyper = trainer.hyper
    resolved = {
        **config.to_dict(),
        "resolved": {
            "kappa": float(hyper.env_params.kappa),
            "Q": np.asarray(hyper.env_params.Q).tolist(),
            "sensors": list(trainer.env.sensors.names),
            "num_steps_per_env": config.num_steps,
            "num_updates": config.num_updates,
            "devices": [str(d) for d in jax.devices()],  # every process's, with jax.distributed
            "processes": processes.count(),
            "jax": jax.__version__,
            **({} if eval_mode is None else {"eval_mode": eval_mode}),
        },
    }
    write_json(out / CONFIG, resolved)


def recorded_eval_mode(run_dir: str | os.PathLike) -> str | None:
    """The policy mode a run's evaluation takes, as its folder records it: config.json's, else (a
    run written before config.json said) its eval.json's; None where neither says. A resume
    evaluates so unless told otherwise."""
    run_dir = pathlib.Path(run_dir)
    saved = read_json(run_dir / CONFIG)
    resolved = saved.get("resolved") if isinstance(saved, dict) else None
    if isinstance(resolved, dict) and resolved.get("eval_mode") is not None:
        return str(resolved["eval_mode"])
    if (run_dir / EVAL).exists():
        result = read_json(run_dir / EVAL)
        if isinstance(result, dict) and result.get("policy_mode") is not None:
            return str(result["policy_mode"])
    return None


def train_run(
    config: TrainConfig,
    out: pathlib.Path,
    resume: bool = False,
    eval_mode: str = "stochastic",
    log: Callable[[str], None] = print,
    tensorboard: bool = False,
) -> dict:
    """Train ``config`` into the run folder ``out`` (or continue it from its checkpoint), then
    evaluate it. Returns the evaluation summary.

    The folder is locked for the whole call (``FolderLock``: a second writer fails at once). On
    resume, ``config`` must be what the checkpoint was trained with but for ``RESUMABLE`` fields (a
    larger ``total_timesteps`` continues training); a mismatch is refused by name. ``tensorboard``
    also writes the metrics as event files into ``RUN_DIR/tensorboard`` (``TensorBoardWriter``).
    """
    if tensorboard:
        check_tensorboard()
    check_init_from(config, out)
    with FolderLock(out):
        return _train_locked(config, out, resume, eval_mode, log, tensorboard)


def _train_locked(config: TrainConfig, out: pathlib.Path, resume: bool, eval_mode: str, log, tensorboard=False) -> dict:
    trainer = build_trainer(config)
    env, hyper = trainer.env, trainer.hyper
    sensor_names = list(env.sensors.names)
    ckpt_path = out / CHECKPOINT

    program = program_settings(config)
    state = initial_states(trainer, program)
    if resume:
        check_trained_with(ckpt_path, read_checkpoint_meta(ckpt_path), config)
        state = load_checkpoint(ckpt_path, state)
    elif config.init_from is not None:
        state = warm_started(state, config)
        log(f"started from the networks of {config.init_from}")
    done = int(np.asarray(state.update)[0])
    if done > config.num_updates:
        raise RunFolderError(
            f"{ckpt_path} holds update {done}, past this config's {config.num_updates} updates "
            f"(total_timesteps {config.total_timesteps}); a resume can only extend a run"
        )
    devices_before = devices_recorded(read_json(out / CONFIG)) if resume else None
    write_config(out, config, trainer, eval_mode)  # on resume too: the budget or evaluation may have changed
    if resume:
        log(f"resumed {out} at update {done}/{config.num_updates}")
        if devices_before is not None and devices_before != jax.device_count():
            log(
                f"warning: {out} was trained on {devices_before} device(s) and goes on on {jax.device_count()}: "
                "its seeds split otherwise, so it rounds otherwise than an uninterrupted run "
                f"(--cpu-devices {devices_before} continues it exactly)"
            )
    writer = MetricsWriter(out / METRICS, keep_until_update=done if resume else None)
    if writer.missing:
        log(f"warning: {writer.path} was missing; a new one starts with update {done + 1}")
    board = None
    if tensorboard:
        steps_done = done * config.timesteps_per_batch
        board = TensorBoardWriter(out / TENSORBOARD, resume_after_steps=steps_done if resume else None)

    mesh = pipeline_mesh(trainer, config.seeds)
    run = chunk_run(trainer, None, mesh)
    batch = config.timesteps_per_batch * config.seeds
    t_start = time.perf_counter()

    def on_compile(n, s, loaded):
        how = "loaded the compiled chunk" if loaded else "compiled a chunk"
        log(
            f"{how} of {n} updates x {config.seeds} seed(s){pipelined_note(mesh)} in {s:.1f} s"
            + (" (program cache)" if loaded else "")
        )

    first, run_seconds = done, 0.0
    chunks = run_in_chunks(
        run, state, hyper, config.num_updates, config.chunk_updates, ckpt_path, "seeds", on_compile, program=program,
        mesh=mesh,
    )  # fmt: skip
    for c in chunks:
        state, done, n, dt = c.state, c.done, c.n, c.seconds
        metrics = c.metrics  # on the host (run_in_chunks gathers it), for the rows and the line
        rows = metrics_rows(metrics, sensor_names, batch * n / dt, c.started - t_start, dt)
        writer.append(rows)
        if board is not None:
            board.append(rows)
        save_checkpoint(ckpt_path, state, checkpoint_meta(config, done))
        run_seconds += dt
        eta = (config.num_updates - done) * run_seconds / (done - first)
        log(progress_line(env, metrics, done, config.num_updates, batch * n / dt)
            + f" | {_clock(time.perf_counter() - t_start)} elapsed, {_clock(eta)} to go")  # fmt: skip
    if board is not None:
        board.close()
    # evaluated from host values: a computation local to each process (only process 0 writes)
    return evaluate_run(trainer, processes.to_host(state), out, eval_mode, log=log)


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return (
        f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
        if seconds >= 3600
        else f"{seconds // 60}:{seconds % 60:02d}"
    )


def progress_line(env, m: Metrics, done: int, total: int, rate: float) -> str:
    """A chunk's line: update, env-steps/s, task return and what this scenario chooses, as it
    declares it: the observation fraction for a skip-type scenario (``shows == "skip"``), the mean
    beta per sensor for a noise-level one, neither for a scenario that chooses nothing."""
    ret = np.nanmean(m.task_return[:, -1]) if np.isfinite(m.task_return[:, -1]).any() else float("nan")
    line = f"update {done:5d}/{total} | {rate:9,.0f} env-steps/s | task return {ret:9.2f}"
    scenario = getattr(env, "scenario", None)
    if scenario is not None and scenario.chooses_accuracy:
        if scenario.shows == "skip":
            line += f" | obs fraction {m.obs_fraction[:, -1].mean():.3f}"
        else:
            names = env.sensors.names
            betas = m.mean_beta[:, -1].mean(0)
            line += " | mean beta " + " ".join(f"{name} {b:.3f}" for name, b in zip(names, betas))
    return line + f" | kl {m.kl[:, -1].mean():.2e}"


# ---------------------------------------------------------------------------------------------- evaluation
def default_spec(trainer: Trainer, num_bins: int = 20) -> binning.BinSpec:
    """Bins over the paper's ranges of each sensor (``PRESETS``), else the finite observation bounds."""
    preset = get_preset(trainer.config.env, trainer.config.sensor_preset)
    if preset is not None:
        return binning.make_spec(preset.sensor_ranges, num_bins)
    space = trainer.env.observation_space(trainer.hyper.env_params)
    return binning.make_spec(list(zip(np.asarray(space.low), np.asarray(space.high))), num_bins)


def evaluate_run(
    trainer: Trainer,
    state,
    out: pathlib.Path,
    mode: str = "stochastic",
    episodes: int | None = None,
    num_bins: int = 20,
    log: Callable[[str], None] = print,
) -> dict:
    """Evaluate every seed of a trained state; write ``eval.json`` and ``bins.npz`` into ``out``.

    ``eval.json`` records the update it evaluated and whether training had finished. The caller
    holds the folder's lock (``train_run`` does; ``python -m obsjax.evaluate`` takes it)."""
    config = trainer.config
    episodes = episodes or config.eval_episodes
    spec = default_spec(trainer, num_bins)
    names = list(trainer.env.sensors.names)
    evaluate = make_evaluate(trainer.env, trainer.policy, episodes, mode, bins=spec)
    per_seed: list[dict] = []
    bins: dict[str, list[dict]] = {b: [] for b in ("observed", "true")}
    t0 = time.perf_counter()
    for s in range(config.seeds):
        actor = jax.tree.map(lambda x, s=s: x[s], state.params["actor"])
        result = evaluate(actor, evaluation_key(config.seed, s), trainer.hyper.env_params)
        per_seed.append(summarize(result.stats, names, mode, seed=s))
        bins["observed"].append(binning.means(result.observed_bins))
        bins["true"].append(binning.means(result.true_bins))
    means = np.array([r["task_return_mean"] for r in per_seed])
    update = int(np.asarray(state.update).reshape(-1)[0])
    summary = {
        "env": config.env,
        "scenario": config.scenario,
        "algo": config.algo,
        "evaluated_update": update,
        "training_finished": update >= config.num_updates,
        "episodes": episodes,
        "policy_mode": mode,
        **aggregate(per_seed),  # every key of a seed's summary, over seeds (episodes pooled for the std)
        "task_return_std_over_seeds": float(means.std()),
        "seeds": per_seed,
    }
    out = pathlib.Path(out)
    write_json(out / EVAL, summary)
    arrays = {f"{basis}_{k}": np.stack([m[k] for m in ms]) for basis, ms in bins.items() for k in ms[0]}
    scenario = trainer.env.scenario
    meta = {
        "env": config.env,
        "scenario": config.scenario,
        "sensors": names,
        "policy_mode": mode,
        "episodes": episodes,
        "shows": scenario.shows,
        "per_sensor": scenario.per_sensor,
        "chooses_accuracy": scenario.chooses_accuracy,
        "edges": [spec.edges(i).tolist() for i in range(spec.n)],
        "pairs": [list(p) for p in spec.pairs],
    }
    buffer = io.BytesIO()
    np.savez_compressed(buffer, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
    atomic_write(out / BINS, buffer.getvalue())
    spread = (
        f"+- {summary['task_return_std_over_seeds']:.2f} over seeds"
        if config.seeds > 1
        else f"(std {per_seed[0]['task_return_std']:.2f} over episodes)"
    )
    log(
        f"evaluation ({episodes} episodes x {config.seeds} seed(s), {mode}, {time.perf_counter() - t0:.1f} s): "
        f"task return {summary['task_return_mean']:.2f} {spread}, "
        f"observation fraction {summary['observation_fraction']:.3f}"
    )
    return summary
