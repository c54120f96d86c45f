"""The algorithms ``make_trainer`` can train, by name: one line each (see ``agents.algorithm``).

Adding an algorithm is one module (its ``Config``, ``init``, ``update`` and an ``ALGORITHM``
value) and one line in ``ALGORITHMS`` below; ``register`` adds one from outside the package
(a research prototype) in the same way. The trainer, ``TrainConfig`` and the command line's flags
and help all read this registry.
"""

from __future__ import annotations

import dataclasses

from obsjax.agents import ppo, trpo
from obsjax.agents.algorithm import Algorithm

ALGORITHMS: dict[str, Algorithm] = {
    "trpo": trpo.ALGORITHM,
    "ppo": ppo.ALGORITHM,
}
ALGOS: tuple[str, ...] = tuple(ALGORITHMS)  # the built-in ones, in order (the paper's first)
BUILT_IN: dict[str, Algorithm] = dict(ALGORITHMS)  # what those names held before any ``register``

# each algorithm setting's name -> the algorithm that declares it (filled below)
SETTING_OWNER: dict[str, str] = {}


def get_algorithm(name: str) -> Algorithm:
    """The registered algorithm ``name``; ``ValueError`` naming the valid ones otherwise."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algo {name!r}; valid: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def _claim(algorithm: Algorithm) -> None:
    """Record the algorithm's setting names: unique across algorithms, since the command line and
    config files are flat (``--max-kl`` is TRPO's, ``--lr`` PPO's)."""
    names = [f.name for f in dataclasses.fields(algorithm.Config)]
    taken = {n: SETTING_OWNER[n] for n in names if SETTING_OWNER.get(n, algorithm.name) != algorithm.name}
    if taken:
        raise ValueError(f"{algorithm.name}: settings already declared by other algorithms: {taken}")
    SETTING_OWNER.update(dict.fromkeys(names, algorithm.name))


def register(algorithm: Algorithm) -> Algorithm:
    """Make ``algorithm`` trainable by name (``TrainConfig(algo=...)``, ``--algo``). Returns it."""
    if algorithm.name in ALGORITHMS and ALGORITHMS[algorithm.name] is not algorithm:
        raise ValueError(f"an algorithm named {algorithm.name!r} is already registered")
    _claim(algorithm)
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


def unregister(name: str) -> None:
    """Remove a registered algorithm (for tests and notebooks that registered one)."""
    ALGORITHMS.pop(name)
    for setting in [s for s, owner in SETTING_OWNER.items() if owner == name]:
        del SETTING_OWNER[setting]


for _algorithm in ALGORITHMS.values():
    _claim(_algorithm)
