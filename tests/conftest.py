"""Test-session settings.

A persistent XLA compilation cache in a fresh temporary folder: many tests build identical tiny
training programs (the same HLO from different ``make_trainer`` calls), and within one session
each is then compiled once. The folder is new every session, so no test depends on an old cache.
"""

from __future__ import annotations

import shutil
import tempfile

import jax
import pytest

_CACHE = tempfile.mkdtemp(prefix="obsjax-test-xla-cache-")
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture(scope="session", autouse=True)
def _remove_compilation_cache():
    yield
    shutil.rmtree(_CACHE, ignore_errors=True)
