"""``jit`` for the tests that check two differently built programs agree to the last bit.

The suite compiles with XLA's elemental fusion emitters, which compile twice as fast (``conftest``),
but which can round one expression differently in two programs (Pendulum's cos inside and outside
the wrapper, a masked chunk against a plain one, by one ulp). Users run XLA's default emitters,
under which those agreements hold, so these tests compile their programs with them: ``jit`` is
``jax.jit`` with the default emitters asked for per compile (programs it calls inline are compiled
with it).
"""

from __future__ import annotations

import functools

import jax

DEFAULT_EMITTERS = {"xla_cpu_use_fusion_emitters": True}

jit = functools.partial(jax.jit, compiler_options=DEFAULT_EMITTERS)
