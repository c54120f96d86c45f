"""Test-session settings.

A persistent XLA compilation cache in a fresh temporary folder: many tests build identical tiny
training programs (the same HLO from different ``make_trainer`` calls), and within one session
each is then compiled once. The folder is new every session, so no test depends on an old cache.

XLA's CPU backend compiles at LLVM optimisation level 0 in tests. The tests' budgets are tiny, so
their time is mostly compilation, which this cuts by about a sixth; it changes no semantics (no
fast-math), and tests that compare two runs compile both under the same flags. Set before jax
is imported, so that subprocesses started by tests inherit it too.
"""

from __future__ import annotations

import os
import shutil
import tempfile

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402
import pytest

_CACHE = tempfile.mkdtemp(prefix="obsjax-test-xla-cache-")
os.environ["OBSJAX_COMPILATION_CACHE"] = _CACHE  # the commands' cache, in tests and their subprocesses
# no program cache (obsjax.program_cache): its key sees the code on disk, and tests patch code at run
# time; the tests of the program cache turn it on themselves
os.environ["OBSJAX_PROGRAM_CACHE"] = "off"
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture(scope="session", autouse=True)
def _remove_compilation_cache():
    yield
    shutil.rmtree(_CACHE, ignore_errors=True)
