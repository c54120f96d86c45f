"""Test-session settings.

A persistent XLA compilation cache in a fresh temporary folder: many tests build identical tiny
training programs (the same HLO from different ``make_trainer`` calls), and within one session
each is then compiled once. The folder is new every session, so no test depends on an old cache.

XLA's CPU backend compiles at LLVM optimisation level 0 in tests, and with its older, elemental
fusion emitters (``--xla_cpu_use_fusion_emitters=false``). The tests' budgets are tiny, so their
time is mostly compilation: level 0 cuts it by about a sixth, the elemental emitters by half again
(a tiny TRPO chunk 3.3 -> 1.5 s; the whole suite 11.5 -> 6 CPU-minutes, measured 2026-12-14). Neither
changes semantics (no fast-math), and tests that compare two runs compile both under the same flags.
But under the elemental emitters two differently built programs can round the same expression
differently (Pendulum's cos inside and outside the wrapper, by one ulp), where the default emitters,
which users run, agree: the tests that check such agreement to the last bit compile with the default
emitters (``tests/exact.py``). Set before jax is imported, so that subprocesses started by tests
inherit it too.
"""

from __future__ import annotations

import gc
import os
import shutil
import tempfile

FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + FAST_COMPILE).strip()

import jax  # noqa: E402

# one folder for the whole session: pytest-xdist's controller loads this file before it starts its
# workers, which inherit the folder through the environment, so a program compiled by one worker
# is loaded by the others (identical tiny programs recur across test files, which worksteal spreads
# over the workers); the controller, which made it, removes it
_OWNER = "OBSJAX_TEST_XLA_CACHE" not in os.environ
if _OWNER:
    os.environ["OBSJAX_TEST_XLA_CACHE"] = tempfile.mkdtemp(prefix="obsjax-test-xla-cache-")
_CACHE = os.environ["OBSJAX_TEST_XLA_CACHE"]
os.environ["OBSJAX_COMPILATION_CACHE"] = _CACHE  # the commands' cache, in tests and their subprocesses
# no program cache (obsjax.program_cache): its key sees the code on disk, and tests patch code at run
# time; the tests of the program cache turn it on themselves
os.environ["OBSJAX_PROGRAM_CACHE"] = "off"
# jax.random's hash lowered as JAX lowers it (a rolled loop), not unrolled as the commands lower it
# (envs.random_bits.unroll_jax_threefry_on_cpu): the same words (tests/test_random_bits.py checks
# both lowerings), and a sixth less CPU time for the whole suite (user time 13m20s -> 11m29s, pytest
# 444 -> 385 s, measured 2026-12-24, AMD EPYC, 2 cores). The variable makes the commands' call a
# no-op, in this process and in the commands tests start, so a test that runs a command in-process
# and compares it with programs it built itself sees one lowering
os.environ["OBSJAX_THREEFRY_LOWERING"] = "rolled"
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

# Python's cyclic garbage collector, run less often: tracing allocates objects by the million, and
# at the default thresholds (700, 10, 10) a session's worker spends about 3% of its time collecting
# (3.1 s of test_train_cli.py's 97 s, 2.5 s of it in full collections; at these 0.8 s, and its peak
# memory 3% higher, measured 2026-12-22). What the imports made is frozen out of the collections.
gc.freeze()
gc.set_threshold(50_000, 20, 20)


def pytest_unconfigure(config):
    if _OWNER:  # the controller under xdist, or the one process of -n 0
        shutil.rmtree(_CACHE, ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    """The slow tests first (a stable sort: the rest keep their order). pytest-xdist's worksteal
    hands each worker a contiguous share and lets an idle one steal from the end of another's:
    so the long end-to-end runs start at once and the session ends on short tests, not on one
    worker finishing a 45 s run while the other waits."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
