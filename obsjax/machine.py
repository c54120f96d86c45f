"""What machine a number came from: CPU model, cores, JAX version and backend (for results files)."""

from __future__ import annotations

import os
import platform


def describe() -> dict[str, str | int]:
    import jax

    model = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 0,
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": str(jax.devices()),
    }


def summary() -> str:
    """One line: "Intel(R) Xeon(R) Processor, 2 cores, JAX 0.10.2 (cpu)"."""
    m = describe()
    return f"{m['cpu']}, {m['cores']} cores, JAX {m['jax']} ({m['backend']})"
