"""Agents: factored policies, acting, GAE, the algorithms (TRPO, PPO) in a registry, and ``make_train``."""

from obsjax.agents.algorithm import Algorithm, UpdateStats
from obsjax.agents.config import PRESETS, Hyper, TrainConfig, apply_preset, hyper_from_config
from obsjax.agents.registry import ALGORITHMS, ALGOS, get_algorithm, register
from obsjax.agents.trainer import Metrics, Trainer, TrainState, make_train, make_trainer

__all__ = [
    "ALGORITHMS",
    "ALGOS",
    "PRESETS",
    "Algorithm",
    "Hyper",
    "Metrics",
    "TrainConfig",
    "TrainState",
    "Trainer",
    "UpdateStats",
    "apply_preset",
    "get_algorithm",
    "hyper_from_config",
    "make_train",
    "make_trainer",
    "register",
]
