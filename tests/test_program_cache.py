"""The program cache (``obsjax.program_cache``): whole compiled programs kept between runs, keyed by
what makes them, loaded without tracing; and the initial states drawn in one compiled call. The
command's round trip (a repeated ``python -m obsjax.train`` loads both programs, bit for bit the
same run) is in test_train_cli.py."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from obsjax import program_cache, runs
from obsjax.agents import TrainConfig
from obsjax.envs import random_bits
from obsjax.experiment import build_trainer


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OBSJAX_PROGRAM_CACHE", "")  # on (the suite turns it off)
    assert program_cache.enable(tmp_path) == tmp_path / "programs"
    yield tmp_path / "programs"
    program_cache.disable()


def _f(x, y):
    return {"sum": x * 2.0 + y, "n": jnp.sum(x > 0)}


ARGS = (jnp.arange(6.0).reshape(2, 3), jnp.float32(0.5))


def _get(name="f", settings=None, args=ARGS):
    return program_cache.compiled(lambda: jax.jit(_f).lower(*args), name, settings or {"a": 1}, args)


def test_a_kept_program_loads_and_computes_the_same(cache):
    first, loaded = _get()
    assert not loaded and len(list(cache.glob("*.bin"))) == 1
    again, loaded = _get()
    assert loaded
    out, want = again(*ARGS), _f(*ARGS)
    assert jax.tree.structure(out) == jax.tree.structure(want)
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(want)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(TypeError):  # a loaded program checks its arguments as a compiled one does
        again(jnp.zeros((3, 3)), ARGS[1])


def test_the_key_changes_with_whatever_makes_the_program(monkeypatch):
    base = program_cache.key("f", {"a": 1}, ARGS)
    assert program_cache.key("f", {"a": 1}, ARGS) == base  # stable
    others = [
        program_cache.key("g", {"a": 1}, ARGS),  # another program
        program_cache.key("f", {"a": 2}, ARGS),  # other settings
        program_cache.key("f", {"a": 1}, (jnp.zeros((2, 4)), ARGS[1])),  # another shape
        program_cache.key("f", {"a": 1}, (ARGS[0].astype(jnp.int32), ARGS[1])),  # another dtype
        program_cache.key("f", {"a": 1}, (ARGS[0], 0.5)),  # a weakly typed Python float
        program_cache.key("f", {"a": 1}, [ARGS[0], ARGS[1]]),  # another tree
    ]
    jax.config.update("jax_default_matmul_precision", "highest")
    try:
        others.append(program_cache.key("f", {"a": 1}, ARGS))  # another jax setting
    finally:
        jax.config.update("jax_default_matmul_precision", None)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_experimental_ynn_fusion_type=-reduce")
    others.append(program_cache.key("f", {"a": 1}, ARGS))  # other XLA flags
    monkeypatch.setattr(program_cache, "_fingerprint", "other code or another machine")
    others.append(program_cache.key("f", {"a": 1}, ARGS))
    assert len(set(others)) == len(others) and base not in others


def test_the_code_digest_sees_every_source_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    digests = [program_cache.sources_digest(tmp_path)]
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")  # an edit
    digests.append(program_cache.sources_digest(tmp_path))
    (tmp_path / "c.py").write_text("")  # a new file
    digests.append(program_cache.sources_digest(tmp_path))
    (tmp_path / "c.py").rename(tmp_path / "sub" / "c.py")  # a move
    digests.append(program_cache.sources_digest(tmp_path))
    assert len(set(digests)) == 4
    assert program_cache.sources_digest(tmp_path) == digests[-1]


def test_a_damaged_entry_is_compiled_again_and_replaced(cache):
    _get()
    (entry,) = cache.glob("*.bin")
    good = entry.read_bytes()
    for bad in (good[:-100], good[:-1] + bytes([good[-1] ^ 1]), b"not a program"):
        entry.write_bytes(bad)
        _, loaded = _get()
        assert not loaded and entry.read_bytes() == good  # compiled again, and the entry written anew
        assert _get()[1]


def test_off_keeps_nothing_and_the_folder_keeps_the_newest(cache, monkeypatch, tmp_path):
    monkeypatch.setattr(program_cache, "MAX_ENTRIES", 2)
    for a in (1, 2, 3):
        _get(settings={"a": a})
    kept = {p.name for p in cache.glob("*.bin")}
    assert len(kept) == 2 and f"{program_cache.key('f', {'a': 1}, ARGS)}.bin" not in kept  # the oldest went
    monkeypatch.setenv("OBSJAX_PROGRAM_CACHE", "off")
    assert program_cache.enable(tmp_path) is None and program_cache.folder() is None
    assert not _get(settings={"a": 4})[1] and {p.name for p in cache.glob("*.bin")} == kept
    assert runs.enable_compilation_cache("off", programs=True) is None and program_cache.folder() is None
    monkeypatch.setenv("OBSJAX_PROGRAM_CACHE", "")
    monkeypatch.setattr(jax, "process_count", lambda: 2)  # several processes: off
    assert program_cache.enable(tmp_path) is None and program_cache.folder() is None


def test_initial_states_are_the_old_eager_keys_traced_and_what_the_key_leaves_out_is_not_in_the_programs(
    cache, monkeypatch
):
    """The initial states are the eager keys' states bit for bit, compiled or loaded. And
    ``runs.program_settings`` leaves out the budget, evaluation, chunking, the base seed and every
    traced coefficient: two configs that differ in all of them lower to the same programs, so they
    may share the cache's entries; a static setting changes the key."""
    import dataclasses

    from obsjax.agents.algorithm import is_traced

    base = TrainConfig.create(
        scenario="A", num_envs=2, timesteps_per_batch=16, seeds=2, seed=-3, hidden=(8,), vf_minibatch=16
    )
    trainer = build_trainer(base)
    old = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(runs.seed_keys(base), trainer.hyper)
    program = runs.program_settings(base)
    # without the cache, then compiled (past JAX's cache, which holds it from the first call), then loaded
    states = [runs.initial_states(trainer, p) for p in (None, program, program)]
    for state in states:
        for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(old)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert len(list(cache.glob("*.bin"))) == 1
    np.testing.assert_array_equal(  # seed i is fold_in(PRNGKey(seed), i), a Python int's low 32 bits
        np.asarray(runs.seed_keys(base)[1]), np.asarray(jax.random.fold_in(jax.random.PRNGKey(-3), 1))
    )

    algo = base.algo_config
    traced = {f.name: getattr(algo, f.name) * 0.5 for f in dataclasses.fields(algo) if is_traced(f)}
    other = base.replace(
        seed=12345, gamma=0.9, lam=0.8, kappa=0.3, Q=(0.5, 0.4, 0.03, 0.6),
        total_timesteps=999, eval_episodes=3, chunk_updates=7, **traced,
    )  # fmt: skip
    assert set(traced) and runs.program_settings(other) == program
    texts = []
    for config in (base, other):
        trainer = build_trainer(config) if config is other else trainer
        init, args = runs.init_program(trainer)
        state = states[0]  # the same shapes for both: lowering needs no more
        run = jax.jit(jax.vmap(trainer.run_masked, in_axes=(0, None, None, None)), static_argnums=2)
        chunk_args = (state, trainer.hyper, np.int32(2))
        texts.append((init.lower(*args).as_text(), run.lower(state, trainer.hyper, 2, np.int32(2)).as_text()))
        assert program_cache.key("chunk", runs.program_settings(config), chunk_args) == program_cache.key(
            "chunk", program, chunk_args
        )
    assert texts[0] == texts[1]
    assert runs.program_settings(base.replace(hidden=(16,))) != program
    # how jax.random's hash is lowered changes the program, not the code on disk: the key holds it
    assert program["threefry_unrolled"] is random_bits.jax_threefry_unrolled()  # rolled in tests (conftest)
    monkeypatch.setattr(random_bits, "_unrolled", not program["threefry_unrolled"])
    assert runs.program_settings(base) != program


_SOLVE = """
import sys, jax, jax.numpy as jnp, numpy as np
from obsjax import program_cache
program_cache.enable(sys.argv[1])
a = jnp.array([[4.0, 1.0], [1.0, 3.0]]); b = jnp.array([1.0, 2.0])
run, loaded = program_cache.compiled(lambda: jax.jit(jnp.linalg.solve).lower(a, b), "solve", {}, (a, b))
print("loaded" if loaded else "compiled", np.asarray(run(a, b)).tolist())
"""


def test_a_program_that_calls_lapack_runs_when_a_fresh_process_loads_it(tmp_path):
    """A linear solve (the Kalman fill's) calls a LAPACK kernel that JAX registers only while it
    lowers one; a fresh process that loads the program instead died with a segmentation fault."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "OBSJAX_PROGRAM_CACHE": ""}
    runs_ = [
        subprocess.run([sys.executable, "-c", _SOLVE, str(tmp_path)], env=env, capture_output=True, text=True)
        for _ in range(2)
    ]
    assert [r.returncode for r in runs_] == [0, 0], runs_[1].stderr[-500:]
    first, second = (r.stdout.split(maxsplit=1) for r in runs_)
    assert first[0] == "compiled" and second[0] == "loaded" and first[1] == second[1]


def test_without_jaxs_lapack_hook_only_a_program_that_calls_lapack_is_compiled_again(cache, monkeypatch):
    a, b = jnp.array([[4.0, 1.0], [1.0, 3.0]]), jnp.array([1.0, 2.0])

    def solve():
        return program_cache.compiled(lambda: jax.jit(jnp.linalg.solve).lower(a, b), "solve", {}, (a, b))

    assert not solve()[1] and not _get()[1]  # both compiled and kept
    monkeypatch.setattr(program_cache, "_cpu_kernels_ready", lambda: False)
    assert not solve()[1]  # not loaded: it would call an unregistered kernel
    assert _get()[1]  # a program without LAPACK calls still loads
