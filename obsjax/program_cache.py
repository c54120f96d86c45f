"""Compiled programs kept between runs, found without tracing them.

JAX's persistent compilation cache (``runs.enable_compilation_cache``) skips XLA's compile, but
a command run again still traces and lowers each program to compute that cache's key: for the
default ``python -m obsjax.train`` that was 1.1 s of its 1.35 s from a warm cache. This cache
sits one level up. It keys a compiled executable by what determines the program, so a hit skips
tracing, lowering and compiling, and only loads the executable
(``jax.experimental.serialize_executable``).

The key (``key``) is a SHA-256 of:

- the program's name and the settings that build it (the caller's ``settings``: a
  ``TrainConfig``'s flat form, a chunk length), and the algorithm's source file when the
  algorithm is registered from outside obsjax;
- the arguments' abstract values: tree structure, shapes, dtypes, weak types, shardings;
- the code: every source file of the obsjax package, and the versions of Python, jax, jaxlib,
  flax, optax, chex, gymnax and numpy;
- the machine: the devices, the backend's platform version, the CPU's model and feature flags
  (XLA compiles for the host's CPU);
- the process's JAX settings: every ``jax.config`` value and the ``XLA_*`` / ``JAX_*``
  environment variables.

What the key cannot see is code changed at run time (a test's monkeypatch, a module edited
after import) or a dependency edited in place under the same version. So only the commands turn
the cache on (``enable``, from ``enable_compilation_cache(..., programs=True)``), never an
import; ``OBSJAX_PROGRAM_CACHE=off`` keeps it off (the test suite sets it), and
``--compilation-cache off`` turns off both caches. A program found here is the same executable
XLA compiled for the first run, so results are bit for bit the same with it or without (tested).

The entries are files ``FOLDER/programs/<key>.bin``: a header with the payload's checksum, then
the pickled executable, its trees, its devices and whether it calls jaxlib's LAPACK kernels
(which a process registers only when it lowers such a program, so a loading process registers them
first: ``_cpu_kernels_ready``). They are written atomically; an entry whose checksum does
not match, or that fails to load, is compiled again and replaced; the ``MAX_ENTRIES`` most
recently used are kept. Loading an entry runs what it holds: it is your own cache folder, as
trusted as JAX's own cache, which stores executables the same way.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import os
import pathlib
import pickle
import platform
import sys
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from obsjax.processes import atomic_write

# 2: each entry holds the devices its program runs on; 3: and whether it calls LAPACK kernels
MAGIC = b"obsjax-program-3\n"
MAX_ENTRIES = 32
PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "gymnax", "numpy")
OFF = ("off", "false", "0")

_folder: pathlib.Path | None = None
_fingerprint: str | None = None


def enable(cache_folder: str | os.PathLike) -> pathlib.Path | None:
    """Keep compiled programs in ``cache_folder/programs`` (the compilation cache's folder), unless
    ``$OBSJAX_PROGRAM_CACHE`` says off or there are several processes (each would load programs
    meant for its own devices). With several devices in one process each program is kept with the
    devices it runs on and loaded onto them (``deserialize_and_load`` would otherwise put it on
    every device, which a one-device program refuses). Returns the folder in use, or None."""
    global _folder
    if os.environ.get("OBSJAX_PROGRAM_CACHE", "").lower() in OFF or jax.process_count() > 1:
        _folder = None
        return None
    _folder = pathlib.Path(cache_folder) / "programs"
    return _folder


def disable() -> None:
    global _folder
    _folder = None


def folder() -> pathlib.Path | None:
    """The folder in use, or None when the cache is off."""
    return _folder


def _code_and_machine() -> str:
    """The part of every key that does not change within a process: the code and the machine."""
    global _fingerprint
    if _fingerprint is None:
        h = hashlib.sha256(sources_digest(pathlib.Path(__file__).resolve().parent).encode())
        versions: dict[str, str | None] = {"python": sys.version}
        for name in PACKAGES:
            try:
                versions[name] = importlib.metadata.version(name)
            except importlib.metadata.PackageNotFoundError:
                versions[name] = None
        devices = [(d.platform, d.device_kind, d.id, d.process_index) for d in jax.devices()]
        machine = {
            "platform": platform.platform(),
            "machine": platform.machine(),
            "cpu": _cpu(),
            "devices": devices,
            "backend": jax.devices()[0].client.platform_version,
        }
        h.update(json.dumps({"versions": versions, "machine": machine}, sort_keys=True, default=str).encode())
        _fingerprint = h.hexdigest()
    return _fingerprint


def sources_digest(root: pathlib.Path) -> str:
    """A SHA-256 of every ``*.py`` file under ``root``: their paths and contents."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _cpu() -> str:
    """The CPU's model and feature flags (Linux: /proc/cpuinfo's first processor), else what
    ``platform`` says."""
    try:
        lines = pathlib.Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    wanted = ("model name", "flags", "Features", "CPU implementer", "CPU part")
    found = {}
    for line in lines:
        name, _, value = line.partition(":")
        name = name.strip()
        if name in wanted and name not in found:
            found[name] = value.strip()
    return json.dumps(found, sort_keys=True) if found else platform.processor()


def _abstract(args: Any) -> str:
    leaves, tree = jax.tree.flatten(args)

    def one(x):
        return (
            type(x).__name__,
            tuple(np.shape(x)),
            str(x.dtype if hasattr(x, "dtype") else np.result_type(x)),
            bool(getattr(x, "weak_type", False)),
            str(getattr(x, "sharding", "")),
        )

    return json.dumps([str(tree), [one(x) for x in leaves]])


def key(name: str, settings: dict[str, Any], args: Any) -> str:
    """The entry's name for program ``name`` built from ``settings`` and called with ``args``."""
    process = {
        "jax_config": {k: v for k, v in sorted(jax.config.values.items())},
        "environment": {k: v for k, v in sorted(os.environ.items()) if k.startswith(("XLA_", "JAX_"))},
    }
    material = {
        "name": name,
        "settings": settings,
        "args": _abstract(args),
        "process": process,
        "code_and_machine": _code_and_machine(),
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True, default=repr).encode()).hexdigest()


def _load(path: pathlib.Path):
    try:
        data = path.read_bytes()
    except OSError:
        return None
    head = len(MAGIC) + 65  # the magic, the payload's hex SHA-256 and a newline
    if not data.startswith(MAGIC) or len(data) < head:
        return None
    digest, payload = data[len(MAGIC) : head - 1].decode(errors="replace"), data[head:]
    if hashlib.sha256(payload).hexdigest() != digest:
        return None
    try:
        from jax.experimental import serialize_executable

        serialized, in_tree, out_tree, device_ids, calls_lapack = pickle.loads(payload)
        if calls_lapack and not _cpu_kernels_ready():
            return None  # it would call LAPACK kernels this process has not registered: compiled again
        by_id = {d.id: d for d in jax.local_devices()}
        devices = [by_id[i] for i in device_ids]  # the devices it was compiled for (KeyError: not here)
        compiled = serialize_executable.deserialize_and_load(serialized, in_tree, out_tree, execution_devices=devices)
    except Exception:  # an entry another jax cannot read, or damaged: compiled again
        return None
    try:
        os.utime(path)  # most recently used, for the pruning
    except OSError:
        pass
    return compiled


def _cpu_kernels_ready() -> bool:
    """Register jaxlib's CPU LAPACK kernels (solve, Cholesky, ...: the Kalman fill's) in this process.

    JAX registers them lazily, while it lowers a program that calls one. A program loaded from
    here was never lowered in this process, so without this its first LAPACK call jumps to a kernel
    that is not there and the process dies with a segmentation fault (measured: a second
    ``train --fill kalman``). ``jax.export`` registers them the same way before it runs a
    deserialized program. False when this jax has no such hook: then a program that calls LAPACK is
    compiled again rather than loaded."""
    try:
        from jax._src.lax import linalg

        linalg.initialize_lapack()
    except Exception:
        return False
    return True


def _store(path: pathlib.Path, compiled) -> None:
    from jax.experimental import serialize_executable

    try:
        device_ids = [d.id for d in compiled.runtime_executable().local_devices()]
        calls_lapack = 'custom_call_target="lapack_' in compiled.as_text()
        payload = pickle.dumps((*serialize_executable.serialize(compiled), device_ids, calls_lapack))
    except Exception:  # a program XLA cannot serialize (e.g. closed-over constants): not kept
        return
    data = MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, data)
        _prune(path.parent)
    except OSError:  # an unwritable cache only costs compile time
        return


def _prune(where: pathlib.Path) -> None:
    entries = sorted(where.glob("*.bin"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in entries[MAX_ENTRIES:]:
        old.unlink(missing_ok=True)


def compiled(
    lower: Callable[[], jax.stages.Lowered], name: str, settings: dict[str, Any], args: Any
) -> tuple[jax.stages.Compiled, bool]:
    """The compiled program ``name``: loaded from the cache when it holds it, else
    ``lower().compile()`` (kept in the cache when it is on). ``settings`` and ``args`` (the
    arguments it will be called with, static ones excluded) must determine the program together
    with the code. Returns ``(compiled, loaded)``, ``loaded`` True when it came from the cache.

    A program this cache misses is compiled afresh, past JAX's own cache: an executable that
    JAX's cache loaded serializes without its compiled functions (jaxlib 0.10's CPU client; loaded
    again, it fails with "Function ... not found"). Should JAX's cache serve it anyway, it is used
    and not kept."""
    if _folder is None:
        return lower().compile(), False
    path = _folder / f"{key(name, settings, args)}.bin"
    found = _load(path)
    if found is not None:
        return found, True
    _listen()
    hits = _jax_cache_hits
    with _without_jax_cache():
        program = lower().compile()
    if _jax_cache_hits == hits:
        _store(path, program)
    return program, False


_jax_cache_hits = 0
_listening = False


def _listen() -> None:
    global _listening
    if not _listening:
        jax.monitoring.register_event_listener(_count_jax_cache_hits)
        _listening = True


def _count_jax_cache_hits(event: str, **_: Any) -> None:
    global _jax_cache_hits
    if event == "/jax/compilation_cache/cache_hits":
        _jax_cache_hits += 1


@contextlib.contextmanager
def _without_jax_cache():
    """JAX's persistent compilation cache off for what compiles inside (it is set up again, from
    ``jax_compilation_cache_dir``, on the next compile after)."""
    from jax.experimental.compilation_cache import compilation_cache as jax_cache

    was = jax.config.jax_enable_compilation_cache
    jax_cache.reset_cache()
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", was)
        jax_cache.reset_cache()
