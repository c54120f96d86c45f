"""The algorithms ``make_trainer`` can train, by name: one line each (see ``agents.algorithm``)."""

from __future__ import annotations

import dataclasses

from obsjax.agents import ppo, trpo
from obsjax.agents.algorithm import Algorithm

ALGORITHMS: dict[str, Algorithm] = {
    "trpo": trpo.ALGORITHM,
    "ppo": ppo.ALGORITHM,
}
ALGOS: tuple[str, ...] = tuple(ALGORITHMS)


def get_algorithm(name: str) -> Algorithm:
    """The registered algorithm ``name``; ``ValueError`` naming the valid ones otherwise."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algo {name!r}; valid: {', '.join(ALGOS)}")
    return ALGORITHMS[name]


def setting_owner() -> dict[str, str]:
    """Each algorithm setting's name -> the algorithm that declares it. Names are unique across
    algorithms, since the command line and config files are flat (checked here, at import)."""
    owner: dict[str, str] = {}
    for name, algo in ALGORITHMS.items():
        for f in dataclasses.fields(algo.Config):
            if f.name in owner:
                raise ValueError(f"setting {f.name!r} is declared by both {owner[f.name]} and {name}")
            owner[f.name] = name
    return owner


SETTING_OWNER = setting_owner()
