"""The paper's reported numbers and figures, in one place (Table 1, A.4, Figures 1-10).

``TABLE1[(env, scenario)]`` is the average task return over 1000 episodes the paper reports for
an agent trained with TRPO (Table 3) at Table 2's kappa. ``FIGURES`` maps each of the paper's
figures to the run (env, scenario) and the kind of plot (``1d`` against one observation variable,
``2d`` over pairs) that ``obsjax.plot`` draws for it.

``BUDGET`` is the training length per seed. *Choice*: the paper does not state how long it
trained. Its Table 3 is the rl-baselines-zoo's tuned TRPO row for Pendulum-v0, trained there for
1M steps; we use 1M env-steps for Pendulum and 300k for CartPole and Mountain Car, where our
agents reach the paper's original-task returns in 100-200k (README, "Learning").
"""

from __future__ import annotations

TABLE1: dict[tuple[str, str], float] = {
    ("MountainCarContinuous-v0", "none"): 94,
    ("MountainCarContinuous-v0", "A"): 94,
    ("MountainCarContinuous-v0", "B"): 94,
    ("Pendulum-v0", "none"): -152,
    ("Pendulum-v0", "A"): -158,
    ("Pendulum-v0", "B"): -170,
    ("CartPole-v1", "none"): 494,
    ("CartPole-v1", "A"): 482,
    ("CartPole-v1", "B"): 472,
    ("MountainCarContinuousVertical-v0", "A"): 93,  # A.4
}

CELLS: tuple[tuple[str, str], ...] = tuple(TABLE1)
# a seed succeeds when its evaluation's mean task return reaches this (*choice*: Mountain Car pays
# about 90-95 for reaching the goal, about 0 for not pushing; the paper reports 94)
SUCCESS: dict[str, float] = {"MountainCarContinuous-v0": 90.0, "MountainCarContinuousVertical-v0": 90.0}
TABLE1_COLUMNS: tuple[str, ...] = ("none", "A", "B")  # the scenarios of Table 1's columns, in order

BUDGET: dict[str, int] = {
    "CartPole-v1": 300_000,
    "Pendulum-v0": 1_000_000,
    "Pendulum-v1": 1_000_000,
    "MountainCarContinuous-v0": 300_000,
    "MountainCarContinuousVertical-v0": 300_000,
}

# figure number -> [(env, scenario, kind)], as the paper lays them out
FIGURES: dict[int, list[tuple[str, str, str]]] = {
    1: [("MountainCarContinuous-v0", "A", "1d"), ("MountainCarContinuous-v0", "B", "1d")],
    2: [("MountainCarContinuous-v0", "A", "2d"), ("MountainCarContinuous-v0", "B", "2d")],
    3: [("Pendulum-v0", "A", "1d"), ("Pendulum-v0", "B", "1d")],
    4: [("Pendulum-v0", "A", "2d"), ("Pendulum-v0", "B", "2d")],
    5: [("MountainCarContinuousVertical-v0", "A", "1d")],
    6: [("MountainCarContinuousVertical-v0", "A", "2d")],
    7: [("CartPole-v1", "A", "1d")],
    8: [("CartPole-v1", "B", "1d")],
    9: [("CartPole-v1", "A", "2d")],
    10: [("CartPole-v1", "B", "2d")],
}

SCENARIO_TITLES = {"none": "original", "A": "Scenario A (noise level)", "B": "Scenario B (skip)"}
