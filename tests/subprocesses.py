"""The environment of the commands that tests start as processes of their own.

XLA's CPU backend compiles about twice as fast with its older, elemental fusion emitters
(``--xla_cpu_use_fusion_emitters=false``: a tiny TRPO chunk 3.3 -> 1.5 s, PPO's 2.9 -> 1.4 s,
measured 2026-12-14). The test process itself keeps the default emitters, which users run:
under the old ones two separately compiled programs can differ in the last bit where the default
ones agree (the sin and cos of Pendulum's observation inside and outside the wrapper, a masked
chunk against a plain one; eight tests failed so), and the suite checks such agreements. The
processes a test starts are compared with each other bit for bit, or with the test process to a
tolerance, so they take the faster compile.
"""

from __future__ import annotations

import os

FAST_COMPILE = "--xla_cpu_use_fusion_emitters=false"


def env(devices: int = 1, **extra: str) -> dict[str, str]:
    """This process's environment for a command started by a test, on the CPU with the faster
    compile and ``devices`` host devices, plus ``extra``."""
    flags = [os.environ.get("XLA_FLAGS", ""), FAST_COMPILE]
    if devices > 1:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    return {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": " ".join(f for f in flags if f), **extra}
